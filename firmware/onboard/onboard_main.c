/*
 * onboard_main: the policy and the plant both on the ATmega328P. Each episode starts the
 * cart-pole model (cp_model, float) from an initial state in flash (onboard_episodes.h,
 * written by cartpole_lab.onboard), then for up to ONBOARD_MAX_STEPS steps: the policy
 * (cartpole_policy.h, exported with --target avr) chooses an action from the observation, the
 * model advances ONBOARD_DT seconds with that action's force (after ONBOARD_LATENCY steps of
 * actuator delay), and the state goes out over USART0. The episode ends when |x| or |theta|
 * leaves the CartPole-v1 box. The host only watches the stream (cartpole_lab.onboard.decode).
 *
 * Stream (USART0, 8N1, ONBOARD_BAUD): per step a 22-byte frame
 *   0xA5, episode u8, step u16, action i8, x, x_dot, theta, theta_dot (float32 LE), sum u8
 * (step counts from 1; sum: the low byte of the sum of the 20 bytes after 0xA5), per episode
 * 0x5A, episode u8, steps u16, sum u8, and at the end 0x55 0xAA, then the stack's high-water
 * mark u16 (bytes: free RAM is painted at start, the unpainted part counted at the end).
 *
 * Timing: GPIOR0 = 1 before and 2 after each policy call (one OUT instruction each); the simavr
 * harness (onboard_sim.c) reads the cycle counter at both. 3/4 first: the empty-pair overhead.
 * Interrupts stay off, so nothing but the policy runs between the markers.
 */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/pgmspace.h>
#include <avr/sleep.h>
#include <stdint.h>
#include <string.h>

#include "cartpole_policy.h"
#include "cp_model.h"
#include "onboard_episodes.h"

#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#ifndef ONBOARD_BAUD
#define ONBOARD_BAUD 1000000UL
#endif

#define OBS_SIZE (4 + ONBOARD_HISTORY)

static uint8_t frame_sum;

static void uart_init(void) {
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)(F_CPU / (8UL * ONBOARD_BAUD) - 1UL);
    UCSR0B = _BV(TXEN0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
}

static void uart_put(uint8_t b) {
    while (!(UCSR0A & _BV(UDRE0))) {
    }
    UDR0 = b;
    frame_sum = (uint8_t)(frame_sum + b);
}

static void uart_put_bytes(const void *p, uint8_t n) {
    const uint8_t *b = (const uint8_t *)p;
    while (n--) uart_put(*b++);
}

static void uart_flush(void) {
    UCSR0A |= _BV(TXC0); /* a one clears the flag; then wait for the last byte to leave */
    while (!(UCSR0A & _BV(TXC0))) {
    }
}

static int outside(const float s[4]) {
    return s[0] < -ONBOARD_X_LIMIT || s[0] > ONBOARD_X_LIMIT || s[2] < -ONBOARD_THETA_LIMIT ||
           s[2] > ONBOARD_THETA_LIMIT;
}

#define PAINT 0xC5
extern uint8_t _end; /* the linker's end of static data: the heap (unused) and stack above it */

static void paint_stack(void) {
    uint8_t *p = &_end;
    while (p < (uint8_t *)SP - 16) *p++ = PAINT;
}

static uint16_t stack_used(void) {
    const uint8_t *p = &_end;
    while (p <= (const uint8_t *)RAMEND && *p == PAINT) ++p;
    return (uint16_t)(RAMEND + 1 - (uint16_t)p);
}

static cp_model_params params;
static cartpole_policy_state policy_state;

static uint16_t run_episode(uint8_t episode) {
    float s[4], obs[OBS_SIZE];
    int8_t pending[ONBOARD_LATENCY + 1]; /* commanded actions not yet applied, oldest first */
    uint16_t step;
    uint8_t i;

    memcpy_P(s, onboard_initial[episode], sizeof s);
    memset(obs, 0, sizeof obs); /* the action history starts at 0, as the envs' */
    memset(pending, -1, sizeof pending);
    cartpole_policy_reset(&policy_state);
    for (step = 1; step <= ONBOARD_MAX_STEPS; ++step) {
        int action;
        float force;
        for (i = 0; i < 4; ++i) obs[i] = s[i];
        GPIOR0 = 1;
        action = cartpole_policy_action(&policy_state, obs);
        GPIOR0 = 2;
#if ONBOARD_HISTORY > 0
        /* newest commanded action first: obs[4] = this action's force / force_mag */
        for (i = OBS_SIZE - 1; i > 4; --i) obs[i] = obs[i - 1];
        obs[4] = action < 0 ? 0.0f : pgm_read_float(&onboard_forces[action]) / ONBOARD_FORCE_MAG;
#endif
#if ONBOARD_LATENCY > 0
        memmove(pending, pending + 1, ONBOARD_LATENCY);
#endif
        pending[ONBOARD_LATENCY] = (int8_t)action;
        force = pending[0] < 0 ? 0.0f : pgm_read_float(&onboard_forces[pending[0]]);
        cp_model_step(&params, s, force, ONBOARD_DT);
        uart_put(0xA5);
        frame_sum = 0; /* the sync byte stays out of the sum */
        uart_put(episode);
        uart_put_bytes(&step, 2);
        uart_put((uint8_t)(int8_t)action);
        uart_put_bytes(s, sizeof s);
        uart_put(frame_sum);
        if (outside(s)) break;
    }
    if (step > ONBOARD_MAX_STEPS) step = ONBOARD_MAX_STEPS;
    return step;
}

int main(void) {
    uint8_t episode;
    cli();
    paint_stack();
    uart_init();
    cp_model_default_params(&params);
    GPIOR0 = 3; /* the markers' own cost */
    GPIOR0 = 4;
    for (episode = 0; episode < ONBOARD_EPISODES; ++episode) {
        uint16_t steps = run_episode(episode);
        uart_put(0x5A);
        frame_sum = 0;
        uart_put(episode);
        uart_put_bytes(&steps, 2);
        uart_put(frame_sum);
    }
    uart_put(0x55);
    uart_put(0xAA);
    {
        uint16_t stack = stack_used();
        uart_put_bytes(&stack, 2);
    }
    uart_flush();
    GPIOR0 = 0xFF;
    sleep_mode(); /* interrupts off: simavr ends the run here */
    for (;;) {
    }
}
