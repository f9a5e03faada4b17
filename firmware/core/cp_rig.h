/*
 * cp_rig: the rig side of cartpole-lab's serial protocol (docs/hardware.md), portable C99.
 *
 * A state machine with four modes:
 *
 *   IDLE    after power-up; zero force; COMMAND refused (answered with STATUS).
 *   RUN     after a RESET with no fault input active: COMMAND sets the force, answered with STATE.
 *   STOPPED after STOP: zero force, latched: COMMAND refused until the next RESET.
 *   FAULT   e-stop, a limit switch or the watchdog: zero force, latched until a RESET with every
 *           fault input clear (a RESET while one is active is refused with STATUS).
 *
 * The watchdog: in RUN, no COMMAND for watchdog_s seconds -> zero force and FAULT (a host that
 * died without sending STOP, a cut cable). Entering FAULT sends one STATUS frame unasked.
 *
 * The hardware is behind cp_hw (a clock, the state sensors, the motor, the fault inputs, the
 * transmit line). Call cp_rig_receive with every received byte and cp_rig_poll often (every
 * millisecond or faster: the watchdog and the inputs are checked there). No allocation; one
 * cp_rig is 248 bytes of RAM on an 8-bit AVR (296 on x86-64, with 8-byte pointers).
 */
#ifndef CP_RIG_H
#define CP_RIG_H

#include <stddef.h>
#include <stdint.h>

#include "cp_frame.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Modes (STATUS value CP_STATUS_MODE). */
#define CP_MODE_IDLE 0u
#define CP_MODE_RUN 1u
#define CP_MODE_STOPPED 2u
#define CP_MODE_FAULT 3u

/* Fault and input bits (STATUS values CP_STATUS_FAULTS and CP_STATUS_INPUTS). */
#define CP_FAULT_ESTOP 0x01u     /* the emergency stop is pressed */
#define CP_FAULT_LIMIT_NEG 0x02u /* the limit switch at the -x end is closed */
#define CP_FAULT_LIMIT_POS 0x04u /* the limit switch at the +x end is closed */
#define CP_FAULT_WATCHDOG 0x08u  /* no COMMAND within watchdog_s while running */
#define CP_INPUT_MASK (CP_FAULT_ESTOP | CP_FAULT_LIMIT_NEG | CP_FAULT_LIMIT_POS)

typedef struct {
    void *ctx;
    /* Microseconds from any origin; may wrap (only differences are used). */
    uint32_t (*now_us)(void *ctx);
    /* The measured state [x m, x_dot m/s, theta rad, theta_dot rad/s]. */
    void (*read_state)(void *ctx, float state[4]);
    /* Drive the motor with force N (0: off). Called with 0 on every stop and fault. */
    void (*set_force)(void *ctx, float force);
    /* A new run: state is the host's requested start or NULL. A simulated rig moves there; a
     * physical one cannot, and ignores it (the host reads the STATE answer). */
    void (*reset_state)(void *ctx, const float *state);
    /* The fault inputs now: CP_FAULT_ESTOP | CP_FAULT_LIMIT_NEG | CP_FAULT_LIMIT_POS. */
    uint8_t (*inputs)(void *ctx);
    /* Send n bytes (the whole frame; the rig does not retry). */
    void (*write)(void *ctx, const uint8_t *data, size_t n);
} cp_hw;

typedef struct {
    float rate_hz;       /* the rate the rig expects until a HELLO names another (e.g. 50) */
    float max_rate_hz;   /* the fastest rate it accepts in a HELLO */
    float watchdog_s;    /* > 0: fixed; 0: five periods of the rate, at least 50 ms */
    float force_limit_n; /* commands are clipped to +-force_limit_n */
    float track_limit_m; /* where the limit switches sit (reported in INFO) */
} cp_rig_config;

typedef struct {
    cp_hw hw;
    cp_rig_config cfg;
    cp_parser parser;
    uint8_t mode;
    uint8_t faults;    /* latched fault bits */
    uint8_t have_seq;  /* a COMMAND has been applied since the reset */
    uint16_t last_seq; /* its seq */
    float last_state[5];
    float force;
    float rate_hz;
    float watchdog_s;
    uint32_t t_reset_us;
    uint32_t t_command_us; /* the last COMMAND applied (or the RESET) */
    uint32_t bad_frames;   /* well-formed frames with a bad payload (length, non-finite force) */
    uint32_t commands;     /* COMMANDs applied since power-up */
    uint32_t watchdog_trips;
    uint8_t tx[CP_FRAME_MAX];
} cp_rig;

/* Start in IDLE with zero force. cfg may be NULL (50 Hz, 1 kHz max, watchdog 0, 10 N, 2.4 m). */
void cp_rig_init(cp_rig *rig, const cp_hw *hw, const cp_rig_config *cfg);

/* Bytes received from the host (any split). */
void cp_rig_receive(cp_rig *rig, const uint8_t *data, size_t n);

/* Check the fault inputs and the watchdog. */
void cp_rig_poll(cp_rig *rig);

/* Frames dropped by the parser for a bad CRC, and every frame not acted on for its form. */
uint32_t cp_rig_crc_errors(const cp_rig *rig);
uint32_t cp_rig_bad_frames(const cp_rig *rig);

#ifdef __cplusplus
}
#endif

#endif /* CP_RIG_H */
