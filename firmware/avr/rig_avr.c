/*
 * rig_avr: the reference firmware (firmware/core) on a bare ATmega328P, the Arduino Uno's chip,
 * with avr-libc only (no Arduino core). Built by `make -C firmware avr` (rig_uno.elf: the real
 * sensor and motor layer) and `make -C firmware avr-sim` (rig_uno_sim.elf: CP_PLANT_MODEL, the
 * cart-pole model in the firmware in place of the sensors and the motor, for simavr).
 *
 * Clock   Timer0 in CTC mode, prescaler 64: a compare interrupt every 1 ms (CP_TICK_HZ) counts
 *         ticks; now_us() is ticks * 1000 + TCNT0 * 4 (4 us resolution).
 * UART    USART0 at BAUD (default 250000: exact at 16 MHz), 8N1; received bytes go into a ring
 *         buffer from the RX interrupt, sent bytes leave from a ring buffer on the UDRE interrupt.
 *         The build refuses a BAUD the clock cannot make within 2% (the #error below).
 * Main    drains the received bytes into cp_rig_receive, updates the sensors (or steps the
 *         plant), calls cp_rig_poll, and sleeps (idle mode) until the next interrupt: the tick
 *         wakes it at least every millisecond.
 *
 * Real layer (Uno pins; the Arduino sketch in firmware/arduino uses the same ones):
 *   cart encoder A -> D2 (PD2, INT0), B -> D4 (PD4)   pole encoder A -> D3 (PD3, INT1), B -> D5 (PD5)
 *   motor driver PWM -> D9 (PB1, OC1A, 20 kHz), DIR -> D8 (PB0)
 *   limit switches (normally closed to GND, pull-ups on): -x end D6 (PD6), +x end D7 (PD7)
 *   e-stop (normally closed to GND, pull-up on) -> A0 (PC0): open (pressed or a cut wire) reads high
 *
 * Simulated layer (CP_PLANT_MODEL): the plant is cp_model_step (float, the model's own equations)
 * integrated in whole ticks of 1 / CP_PLANT_HZ s counted by the Timer0 interrupt, the force of the
 * last COMMAND acting between commands; limit switches close at |x| >= CP_TRACK_LIMIT_M and a hard
 * end stop 5 cm further stops the cart; the e-stop is still pin A0 (the simavr runner drives it).
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "cp_rig.h"
#ifdef CP_PLANT_MODEL
#include "cp_model.h"
#endif

#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#ifndef BAUD
#define BAUD 250000UL
#endif
#ifndef CP_WATCHDOG_S
#define CP_WATCHDOG_S 0 /* seconds; 0: five periods of the rate, at least 50 ms */
#endif
#ifndef CP_RATE_HZ
#define CP_RATE_HZ 50.0f
#endif
#ifndef CP_TRACK_LIMIT_M
#ifdef CP_PLANT_MODEL
#define CP_TRACK_LIMIT_M 2.4f /* CartPole-v1's track, as the host build */
#else
#define CP_TRACK_LIMIT_M 0.4f /* where the limit switches sit on your rig: edit */
#endif
#endif

#define CP_TICK_HZ 1000UL
#define CP_US_PER_COUNT 4UL /* Timer0 at F_CPU / 64 = 250 kHz at 16 MHz */
#if F_CPU != 16000000UL
#error "rig_avr: the Timer0 tick assumes F_CPU = 16 MHz (the Uno's crystal)"
#endif

/* The baud rate: UBRR for the normal (16x) and double-speed (8x, U2X) modes, the closer one wins. */
#define UBRR_1X ((F_CPU + 8UL * (BAUD)) / (16UL * (BAUD)) - 1UL)
#define UBRR_2X ((F_CPU + 4UL * (BAUD)) / (8UL * (BAUD)) - 1UL)
#define BAUD_1X (F_CPU / (16UL * (UBRR_1X + 1UL)))
#define BAUD_2X (F_CPU / (8UL * (UBRR_2X + 1UL)))
#define BAUD_DIFF(b) ((b) > (BAUD) ? (b) - (BAUD) : (BAUD) - (b))
#if BAUD_DIFF(BAUD_1X) <= BAUD_DIFF(BAUD_2X) && UBRR_1X <= 4095UL
#define CP_UBRR UBRR_1X
#define CP_U2X 0
#define CP_BAUD_ACTUAL BAUD_1X
#else
#define CP_UBRR UBRR_2X
#define CP_U2X 1
#define CP_BAUD_ACTUAL BAUD_2X
#endif
#if BAUD_DIFF(CP_BAUD_ACTUAL) * 1000UL > 20UL * (BAUD)
#error "rig_avr: the clock cannot make BAUD within 2% (the limit); at 16 MHz take 38400, 57600, 76800, 250000, 500000 or 1000000"
#endif

/* ---- clock ---------------------------------------------------------------------------------- */

static volatile uint32_t ticks;

ISR(TIMER0_COMPA_vect) { ++ticks; }

static void clock_init(void) {
    TCCR0A = (uint8_t)(1u << WGM01); /* CTC, TOP = OCR0A */
    TCCR0B = (uint8_t)((1u << CS01) | (1u << CS00)); /* F_CPU / 64 */
    OCR0A = (uint8_t)(F_CPU / 64UL / CP_TICK_HZ - 1UL);
    TIMSK0 = (uint8_t)(1u << OCIE0A);
}

static uint32_t ticks_now(void) {
    uint32_t t;
    uint8_t sreg = SREG;
    cli();
    t = ticks;
    SREG = sreg;
    return t;
}

static uint32_t hw_now_us(void *ctx) {
    uint32_t t;
    uint8_t count;
    uint8_t sreg = SREG;
    (void)ctx;
    cli();
    t = ticks;
    count = TCNT0;
    if ((TIFR0 & (1u << OCF0A)) && count < 128u) ++t; /* the compare matched, its interrupt waits */
    SREG = sreg;
    return t * 1000UL + (uint32_t)count * CP_US_PER_COUNT;
}

/* ---- UART ----------------------------------------------------------------------------------- */

#define RX_SIZE 64u  /* powers of two */
#define TX_SIZE 128u /* more than the longest frame (STATUS, 64 bytes) */

static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail, rx_overruns;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;

ISR(USART_RX_vect) {
    uint8_t status = UCSR0A;
    uint8_t byte = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & (RX_SIZE - 1u));
    if ((status & (1u << DOR0)) || next == rx_tail) {
        ++rx_overruns; /* a byte lost: the parser resynchronises on the next frame */
        if (next == rx_tail) return;
    }
    rx_buf[rx_head] = byte;
    rx_head = next;
}

ISR(USART_UDRE_vect) {
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~(1u << UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & (TX_SIZE - 1u));
}

static void uart_init(void) {
    UBRR0H = (uint8_t)(CP_UBRR >> 8);
    UBRR0L = (uint8_t)(CP_UBRR & 0xFFu);
    UCSR0A = CP_U2X ? (uint8_t)(1u << U2X0) : 0u;
    UCSR0C = (uint8_t)((1u << UCSZ01) | (1u << UCSZ00)); /* 8N1 */
    UCSR0B = (uint8_t)((1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0));
}

static int rx_pop(uint8_t *byte) {
    if (rx_head == rx_tail) return 0;
    *byte = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & (RX_SIZE - 1u));
    return 1;
}

static void hw_write(void *ctx, const uint8_t *data, size_t n) {
    (void)ctx;
    while (n--) {
        uint8_t next = (uint8_t)((tx_head + 1u) & (TX_SIZE - 1u));
        while (next == tx_tail) {
        } /* full: wait for the UDRE interrupt (interrupts are on in the main loop) */
        tx_buf[tx_head] = *data++;
        tx_head = next;
        UCSR0B |= (uint8_t)(1u << UDRIE0);
    }
}

/* ---- the e-stop and the limit switches ------------------------------------------------------- */

static uint8_t estop_pressed(void) { return (PINC & (1u << PC0)) ? CP_FAULT_ESTOP : 0u; }

#ifdef CP_PLANT_MODEL
/* ---- simulated sensors and motor: the model in the firmware ------------------------------------ */

#ifndef CP_PLANT_HZ
#define CP_PLANT_HZ 250UL
#endif
#if CP_TICK_HZ % CP_PLANT_HZ != 0
#error "rig_avr: CP_PLANT_HZ must divide the 1 kHz tick"
#endif
#define END_STOP_TRAVEL 0.05f

static cp_model_params params;
static float plant_state[4];
static float plant_force;
static uint32_t plant_tick; /* the plant's own clock, in ticks */

static void plant_advance(void) {
    const uint32_t step_ticks = CP_TICK_HZ / CP_PLANT_HZ;
    const float h = 1.0f / (float)CP_PLANT_HZ;
    const float stop = CP_TRACK_LIMIT_M + END_STOP_TRAVEL;
    uint32_t now = ticks_now();
    while ((uint32_t)(now - plant_tick) >= step_ticks) {
        float *s = plant_state;
        cp_model_step(&params, s, plant_force, h);
        if (s[0] > stop || s[0] < -stop) { /* the hard end stop: the cart stops dead */
            s[0] = s[0] > 0.0f ? stop : -stop;
            s[1] = 0.0f;
        }
        plant_tick += step_ticks;
    }
}

static void hw_read_state(void *ctx, float state[4]) {
    (void)ctx;
    plant_advance();
    memcpy(state, plant_state, sizeof plant_state);
}

static void hw_set_force(void *ctx, float force) {
    (void)ctx;
    plant_advance(); /* the previous force acted until now */
    plant_force = force;
}

static void hw_reset_state(void *ctx, const float *state) {
    static const float start[4] = {0.0f, 0.0f, 0.02f, 0.0f};
    (void)ctx;
    memcpy(plant_state, state != NULL ? state : start, sizeof plant_state);
    plant_tick = ticks_now();
}

static uint8_t hw_inputs(void *ctx) {
    uint8_t in = estop_pressed();
    (void)ctx;
    plant_advance();
    if (plant_state[0] <= -CP_TRACK_LIMIT_M) in |= CP_FAULT_LIMIT_NEG;
    if (plant_state[0] >= CP_TRACK_LIMIT_M) in |= CP_FAULT_LIMIT_POS;
    return in;
}

static void layer_init(void) {
    cp_model_default_params(&params);
    hw_reset_state(NULL, NULL);
}

static void layer_update(void) { plant_advance(); }

#else
/* ---- real sensors and motor ----------------------------------------------------------------- */

/* calibration: edit for your rig (the same constants as the Arduino sketch) */
#define CART_M_PER_COUNT 0.0001f    /* m per counted edge of the cart encoder */
#define POLE_RAD_PER_COUNT 0.00307f /* rad per counted edge (2 pi / 2048) */
#define FORCE_AT_FULL_PWM 12.0f     /* N on the cart at full duty */
#define VELOCITY_FILTER 0.2f        /* first-order filter of the finite difference */
#define PWM_TOP 400u                /* Timer1 phase-correct PWM at 16 MHz / (2 * 400) = 20 kHz */

static volatile int32_t cart_counts, pole_counts;
static float sense_x, sense_x_dot, sense_theta, sense_theta_dot;
static uint32_t sense_tick;

/* Rising edges of channel A; channel B's level gives the direction (as the sketch). */
ISR(INT0_vect) { cart_counts += (PIND & (1u << PD4)) ? -1 : 1; }
ISR(INT1_vect) { pole_counts += (PIND & (1u << PD5)) ? -1 : 1; }

static int32_t read_counts(volatile int32_t *counts) {
    int32_t value;
    uint8_t sreg = SREG;
    cli();
    value = *counts;
    SREG = sreg;
    return value;
}

static void sensors_update(void) {
    uint32_t now = ticks_now();
    uint32_t elapsed = now - sense_tick;
    float x, theta, h;
    if (elapsed == 0u) return; /* once per 1 ms tick */
    x = (float)read_counts(&cart_counts) * CART_M_PER_COUNT;
    theta = 3.14159265f + (float)read_counts(&pole_counts) * POLE_RAD_PER_COUNT;
    h = (float)elapsed / (float)CP_TICK_HZ;
    sense_x_dot += VELOCITY_FILTER * ((x - sense_x) / h - sense_x_dot);
    sense_theta_dot += VELOCITY_FILTER * ((theta - sense_theta) / h - sense_theta_dot);
    sense_x = x;
    sense_theta = theta;
    sense_tick = now;
}

static void hw_read_state(void *ctx, float state[4]) {
    (void)ctx;
    sensors_update();
    state[0] = sense_x;
    state[1] = sense_x_dot;
    state[2] = sense_theta;
    state[3] = sense_theta_dot;
}

static void hw_set_force(void *ctx, float force) {
    float duty = force / FORCE_AT_FULL_PWM;
    (void)ctx;
    if (duty < 0.0f) duty = -duty;
    if (duty > 1.0f) duty = 1.0f;
    if (force < 0.0f)
        PORTB &= (uint8_t)~(1u << PB0);
    else
        PORTB |= (uint8_t)(1u << PB0);
    OCR1A = (uint16_t)(duty * (float)PWM_TOP + 0.5f);
}

static void hw_reset_state(void *ctx, const float *state) { /* a frame cannot move a physical rig */
    (void)ctx;
    (void)state;
}

static uint8_t hw_inputs(void *ctx) {
    uint8_t in = estop_pressed();
    (void)ctx;
    if (PIND & (1u << PD6)) in |= CP_FAULT_LIMIT_NEG; /* normally closed: open = reached */
    if (PIND & (1u << PD7)) in |= CP_FAULT_LIMIT_POS;
    return in;
}

static void layer_init(void) {
    /* the motor off before anything else: PWM pin low, duty 0 */
    DDRB |= (uint8_t)((1u << PB1) | (1u << PB0));
    PORTB &= (uint8_t)~((1u << PB1) | (1u << PB0));
    OCR1A = 0u;
    ICR1 = PWM_TOP;
    TCCR1A = (uint8_t)(1u << COM1A1);              /* non-inverting on OC1A */
    TCCR1B = (uint8_t)((1u << WGM13) | (1u << CS10)); /* phase-correct, TOP = ICR1, F_CPU / 1 */
    /* encoders and limit switches: inputs with pull-ups */
    DDRD &= (uint8_t)~((1u << PD2) | (1u << PD3) | (1u << PD4) | (1u << PD5) | (1u << PD6) | (1u << PD7));
    PORTD |= (uint8_t)((1u << PD2) | (1u << PD3) | (1u << PD4) | (1u << PD5) | (1u << PD6) | (1u << PD7));
    EICRA = (uint8_t)((1u << ISC11) | (1u << ISC10) | (1u << ISC01) | (1u << ISC00)); /* rising edges */
    EIMSK = (uint8_t)((1u << INT1) | (1u << INT0));
    sense_theta = 3.14159265f; /* power-up: the pole hanging at rest */
    sense_tick = ticks_now();
}

static void layer_update(void) { sensors_update(); }
#endif

/* ---- main ----------------------------------------------------------------------------------- */

static cp_rig rig;

int main(void) {
    cp_hw hw;
    cp_rig_config cfg;
    uint8_t byte;

    DDRC &= (uint8_t)~(1u << PC0); /* the e-stop: input, pull-up on */
    PORTC |= (uint8_t)(1u << PC0);
    layer_init();
    clock_init();
    uart_init();
    set_sleep_mode(SLEEP_MODE_IDLE);

    hw.ctx = NULL;
    hw.now_us = hw_now_us;
    hw.read_state = hw_read_state;
    hw.set_force = hw_set_force;
    hw.reset_state = hw_reset_state;
    hw.inputs = hw_inputs;
    hw.write = hw_write;
    cfg.rate_hz = CP_RATE_HZ;
    cfg.max_rate_hz = 500.0f; /* a 28-byte STATE and a 12-byte COMMAND take 1.6 ms at 250000 baud */
    cfg.watchdog_s = (float)(CP_WATCHDOG_S);
    cfg.force_limit_n = 10.0f;
    cfg.track_limit_m = CP_TRACK_LIMIT_M;
    sei();
    cp_rig_init(&rig, &hw, &cfg);

    for (;;) {
        uint32_t tick = ticks_now();
        while (rx_pop(&byte)) cp_rig_receive(&rig, &byte, 1);
        layer_update();
        cp_rig_poll(&rig);
        cli();
        if (rx_head == rx_tail && ticks == tick) { /* nothing to do: sleep until an interrupt */
            sleep_enable();
            sei(); /* the instruction after sei runs before any interrupt: no wake-up is lost */
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
