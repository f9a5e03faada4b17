/*
 * cartpole_rig: the reference firmware (firmware/core) on an Arduino Uno (ATmega328P) or any
 * Arduino with two external interrupts. The core speaks the serial protocol of docs/hardware.md;
 * this sketch is its hardware layer only: a clock, two quadrature encoders, a motor driver
 * (PWM + direction), two limit switches and an e-stop.
 *
 * Build: copy the core next to the sketch (make -C firmware arduino copies the .c and .h files of
 * firmware/core into firmware/arduino/cartpole_rig/src/), open this folder in the Arduino IDE or run
 *   arduino-cli compile --fqbn arduino:avr:uno firmware/arduino/cartpole_rig
 *   arduino-cli upload -p /dev/ttyACM0 --fqbn arduino:avr:uno firmware/arduino/cartpole_rig
 * then: cartpole-lab loop lqr --plant serial:/dev/ttyACM0 --baud 250000 --rate 50 --timeout 0.006
 *
 * Wiring (Uno):
 *   cart encoder  A -> D2 (INT0), B -> D4      pole encoder A -> D3 (INT1), B -> D5
 *   motor driver  PWM -> D9, DIR -> D8         (a driver taking sign-magnitude PWM)
 *   limit switches (normally closed, to GND): -x end -> D6, +x end -> D7
 *   e-stop (normally closed, to GND) -> A0     an open circuit (a cut wire) reads as pressed
 *
 * Power-up: the cart at the centre of the track (x = 0) and the pole hanging at rest
 * (theta = pi): the encoders count from there. A RESET's requested state cannot move a physical
 * rig and is ignored; the host reads the state in the STATE answer.
 */
#include <Arduino.h>

#include "src/cp_rig.h"

/* calibration: edit for your rig */
static const float CART_M_PER_COUNT = 0.0001f;         /* m per counted edge of the cart encoder */
static const float POLE_RAD_PER_COUNT = 0.00307f;      /* rad per counted edge (2 pi / 2048) */
static const float FORCE_AT_FULL_PWM = 12.0f;          /* N on the cart at PWM 255 */
static const float VELOCITY_FILTER = 0.2f;             /* first-order filter of the finite difference */
static const unsigned long SAMPLE_US = 1000UL;         /* velocity estimate every 1 ms */

static const uint8_t PIN_CART_A = 2, PIN_CART_B = 4, PIN_POLE_A = 3, PIN_POLE_B = 5;
static const uint8_t PIN_PWM = 9, PIN_DIR = 8, PIN_LIMIT_NEG = 6, PIN_LIMIT_POS = 7, PIN_ESTOP = A0;

static volatile long cart_counts = 0;
static volatile long pole_counts = 0;

static void on_cart_edge() { cart_counts += digitalRead(PIN_CART_B) ? -1 : 1; }
static void on_pole_edge() { pole_counts += digitalRead(PIN_POLE_B) ? -1 : 1; }

typedef struct {
    float x, theta, x_dot, theta_dot;
    unsigned long t_sample;
} sensors;

static sensors sense;
static cp_rig rig;

static long read_counts(volatile long *counts) {
    long value;
    noInterrupts();
    value = *counts;
    interrupts();
    return value;
}

static void update_sensors() {
    unsigned long now = micros();
    unsigned long elapsed = now - sense.t_sample;
    if (elapsed < SAMPLE_US) return;
    float x = read_counts(&cart_counts) * CART_M_PER_COUNT;
    float theta = 3.14159265f + read_counts(&pole_counts) * POLE_RAD_PER_COUNT;
    float h = elapsed * 1e-6f;
    sense.x_dot += VELOCITY_FILTER * ((x - sense.x) / h - sense.x_dot);
    sense.theta_dot += VELOCITY_FILTER * ((theta - sense.theta) / h - sense.theta_dot);
    sense.x = x;
    sense.theta = theta;
    sense.t_sample = now;
}

static uint32_t hw_now_us(void *) { return (uint32_t)micros(); }

static void hw_read_state(void *, float state[4]) {
    update_sensors();
    state[0] = sense.x;
    state[1] = sense.x_dot;
    state[2] = sense.theta;
    state[3] = sense.theta_dot;
}

static void hw_set_force(void *, float force) {
    float duty = force / FORCE_AT_FULL_PWM;
    if (duty < 0.0f) duty = -duty;
    if (duty > 1.0f) duty = 1.0f;
    digitalWrite(PIN_DIR, force < 0.0f ? LOW : HIGH);
    analogWrite(PIN_PWM, (int)(duty * 255.0f + 0.5f));
}

static void hw_reset_state(void *, const float *) {} /* a physical rig cannot be moved by a frame */

static uint8_t hw_inputs(void *) {
    uint8_t in = 0;
    if (digitalRead(PIN_ESTOP) == HIGH) in |= CP_FAULT_ESTOP; /* normally closed: open = pressed */
    if (digitalRead(PIN_LIMIT_NEG) == HIGH) in |= CP_FAULT_LIMIT_NEG;
    if (digitalRead(PIN_LIMIT_POS) == HIGH) in |= CP_FAULT_LIMIT_POS;
    return in;
}

static void hw_write(void *, const uint8_t *data, size_t n) { Serial.write(data, n); }

void setup() {
    pinMode(PIN_PWM, OUTPUT);
    pinMode(PIN_DIR, OUTPUT);
    analogWrite(PIN_PWM, 0); /* the motor off before anything else */
    pinMode(PIN_CART_A, INPUT_PULLUP);
    pinMode(PIN_CART_B, INPUT_PULLUP);
    pinMode(PIN_POLE_A, INPUT_PULLUP);
    pinMode(PIN_POLE_B, INPUT_PULLUP);
    pinMode(PIN_LIMIT_NEG, INPUT_PULLUP);
    pinMode(PIN_LIMIT_POS, INPUT_PULLUP);
    pinMode(PIN_ESTOP, INPUT_PULLUP);
    attachInterrupt(digitalPinToInterrupt(PIN_CART_A), on_cart_edge, RISING);
    attachInterrupt(digitalPinToInterrupt(PIN_POLE_A), on_pole_edge, RISING);
    Serial.begin(250000); /* exact at 16 MHz (115200 is 2.1% off: see docs/hardware.md) */
    sense.t_sample = micros();
    sense.theta = 3.14159265f;

    cp_hw hw;
    hw.ctx = 0;
    hw.now_us = hw_now_us;
    hw.read_state = hw_read_state;
    hw.set_force = hw_set_force;
    hw.reset_state = hw_reset_state;
    hw.inputs = hw_inputs;
    hw.write = hw_write;
    cp_rig_config cfg;
    cfg.rate_hz = 50.0f;
    cfg.max_rate_hz = 500.0f; /* 250000 baud: a 12-byte COMMAND and a 28-byte STATE take 1.6 ms */
    cfg.watchdog_s = 0.0f;    /* five periods, at least 50 ms */
    cfg.force_limit_n = 10.0f;
    cfg.track_limit_m = 0.4f; /* where the limit switches sit on this rig */
    cp_rig_init(&rig, &hw, &cfg);
}

void loop() {
    while (Serial.available() > 0) {
        uint8_t byte = (uint8_t)Serial.read();
        cp_rig_receive(&rig, &byte, 1);
    }
    update_sensors();
    cp_rig_poll(&rig);
}
