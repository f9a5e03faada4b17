/* cp_rig: the rig's state machine, watchdog and fault inputs; see cp_rig.h and docs/hardware.md. */
#include "cp_rig.h"

#include <float.h>
#include <string.h>

static float seconds_since(const cp_rig *rig, uint32_t then) {
    uint32_t now = rig->hw.now_us(rig->hw.ctx);
    return (float)(uint32_t)(now - then) * 1e-6f;
}

static int finite(float v) { return v == v && v <= FLT_MAX && v >= -FLT_MAX; }

static float default_watchdog(float rate_hz) {
    float w = 5.0f / rate_hz;
    return w < 0.05f ? 0.05f : w;
}

static void send(cp_rig *rig, uint8_t type, uint16_t seq, const float *values, uint8_t n) {
    size_t size = cp_frame_encode(type, seq, values, n, rig->tx);
    rig->hw.write(rig->hw.ctx, rig->tx, size);
}

static void set_force(cp_rig *rig, float force) {
    rig->force = force;
    rig->hw.set_force(rig->hw.ctx, force);
}

static void send_state(cp_rig *rig, uint16_t seq) {
    rig->last_state[0] = seconds_since(rig, rig->t_reset_us);
    rig->hw.read_state(rig->hw.ctx, rig->last_state + 1);
    send(rig, CP_STATE, seq, rig->last_state, 5);
}

static void send_status(cp_rig *rig, uint16_t seq) {
    float v[CP_STATUS_COUNT];
    v[CP_STATUS_T] = seconds_since(rig, rig->t_reset_us);
    rig->hw.read_state(rig->hw.ctx, v + CP_STATUS_X);
    v[CP_STATUS_FORCE] = rig->force;
    v[CP_STATUS_MODE] = (float)rig->mode;
    v[CP_STATUS_FAULTS] = (float)rig->faults;
    v[CP_STATUS_INPUTS] = (float)rig->hw.inputs(rig->hw.ctx);
    v[CP_STATUS_CRC_ERRORS] = (float)rig->parser.crc_errors;
    v[CP_STATUS_BAD_FRAMES] = (float)(rig->parser.bad_headers + rig->bad_frames);
    v[CP_STATUS_COMMANDS] = (float)rig->commands;
    v[CP_STATUS_WATCHDOG_TRIPS] = (float)rig->watchdog_trips;
    v[CP_STATUS_T_LAST_COMMAND] = (float)(uint32_t)(rig->t_command_us - rig->t_reset_us) * 1e-6f;
    send(rig, CP_STATUS, seq, v, CP_STATUS_COUNT);
}

static void enter_fault(cp_rig *rig, uint8_t bits) {
    int entering = rig->mode != CP_MODE_FAULT || (bits & ~rig->faults);
    set_force(rig, 0.0f);
    rig->faults |= bits;
    rig->mode = CP_MODE_FAULT;
    if (entering) send_status(rig, rig->last_seq); /* unasked: the host learns why at once */
}

void cp_rig_init(cp_rig *rig, const cp_hw *hw, const cp_rig_config *cfg) {
    memset(rig, 0, sizeof *rig);
    rig->hw = *hw;
    if (cfg != NULL) {
        rig->cfg = *cfg;
    } else {
        rig->cfg.rate_hz = 50.0f;
        rig->cfg.max_rate_hz = 1000.0f;
        rig->cfg.watchdog_s = 0.0f;
        rig->cfg.force_limit_n = 10.0f;
        rig->cfg.track_limit_m = 2.4f;
    }
    cp_parser_init(&rig->parser);
    rig->rate_hz = rig->cfg.rate_hz;
    rig->watchdog_s = rig->cfg.watchdog_s > 0.0f ? rig->cfg.watchdog_s : default_watchdog(rig->rate_hz);
    rig->mode = CP_MODE_IDLE;
    rig->t_reset_us = rig->t_command_us = hw->now_us(hw->ctx);
    set_force(rig, 0.0f);
}

static void on_hello(cp_rig *rig, const cp_frame *f) {
    float v[CP_INFO_COUNT];
    if (f->n_values > 2u) {
        rig->bad_frames++;
        return;
    }
    if (f->n_values == 2u) {
        float rate = f->values[1];
        if (finite(rate) && rate > 0.0f && rate <= rig->cfg.max_rate_hz) {
            rig->rate_hz = rate;
            if (rig->cfg.watchdog_s <= 0.0f) rig->watchdog_s = default_watchdog(rate);
        } /* a rate the rig cannot run is not adopted: INFO reports the one it keeps */
    }
    v[CP_INFO_VERSION] = (float)CP_PROTOCOL_VERSION;
    v[CP_INFO_RATE_HZ] = rig->rate_hz;
    v[CP_INFO_WATCHDOG_S] = rig->watchdog_s;
    v[CP_INFO_FORCE_LIMIT_N] = rig->cfg.force_limit_n;
    v[CP_INFO_TRACK_LIMIT_M] = rig->cfg.track_limit_m;
    v[CP_INFO_MAX_RATE_HZ] = rig->cfg.max_rate_hz;
    send(rig, CP_INFO, f->seq, v, CP_INFO_COUNT);
}

static void on_reset(cp_rig *rig, const cp_frame *f) {
    uint8_t inputs;
    uint8_t i;
    if (f->n_values != 0u && f->n_values != 4u) {
        rig->bad_frames++;
        return;
    }
    for (i = 0; i < f->n_values; ++i)
        if (!finite(f->values[i])) {
            rig->bad_frames++;
            return;
        }
    set_force(rig, 0.0f);
    rig->last_seq = f->seq;
    rig->have_seq = 0;
    inputs = (uint8_t)(rig->hw.inputs(rig->hw.ctx) & CP_INPUT_MASK);
    if (inputs) { /* refused: a fault input is active; the answer says which */
        rig->faults = inputs;
        rig->mode = CP_MODE_FAULT;
        send_status(rig, f->seq);
        return;
    }
    rig->hw.reset_state(rig->hw.ctx, f->n_values == 4u ? f->values : NULL);
    rig->faults = 0;
    rig->mode = CP_MODE_RUN;
    rig->t_reset_us = rig->t_command_us = rig->hw.now_us(rig->hw.ctx);
    send_state(rig, f->seq);
}

static void on_command(cp_rig *rig, const cp_frame *f) {
    float force;
    if (f->n_values != 1u || !finite(f->values[0])) {
        rig->bad_frames++;
        send_status(rig, f->seq);
        return;
    }
    if (rig->mode != CP_MODE_RUN) { /* idle, stopped or in fault: never acted on */
        send_status(rig, f->seq);
        return;
    }
    rig->t_command_us = rig->hw.now_us(rig->hw.ctx); /* a resend is a live host too */
    if (rig->have_seq && f->seq == rig->last_seq) {   /* a resend: the same answer, no new force */
        send(rig, CP_STATE, f->seq, rig->last_state, 5);
        return;
    }
    force = f->values[0];
    if (force > rig->cfg.force_limit_n) force = rig->cfg.force_limit_n;
    if (force < -rig->cfg.force_limit_n) force = -rig->cfg.force_limit_n;
    set_force(rig, force);
    rig->commands++;
    rig->have_seq = 1;
    rig->last_seq = f->seq;
    send_state(rig, f->seq);
}

static void on_stop(cp_rig *rig, const cp_frame *f) {
    set_force(rig, 0.0f); /* first, whatever else happens */
    if (f->n_values != 0u) rig->bad_frames++;
    if (rig->mode == CP_MODE_RUN || rig->mode == CP_MODE_IDLE) rig->mode = CP_MODE_STOPPED;
    rig->last_seq = f->seq;
    rig->have_seq = 0;
    send_state(rig, f->seq);
}

static void dispatch(cp_rig *rig, const cp_frame *f) {
    switch (f->type) {
    case CP_HELLO: on_hello(rig, f); break;
    case CP_RESET: on_reset(rig, f); break;
    case CP_COMMAND: on_command(rig, f); break;
    case CP_STOP: on_stop(rig, f); break;
    case CP_QUERY:
        if (f->n_values != 0u) rig->bad_frames++;
        send_status(rig, f->seq);
        break;
    default: rig->bad_frames++; break; /* STATE, INFO, STATUS travel the other way */
    }
}

void cp_rig_receive(cp_rig *rig, const uint8_t *data, size_t n) {
    cp_frame frame;
    size_t i;
    for (i = 0; i < n; ++i) {
        cp_parser_push(&rig->parser, data[i]);
        while (cp_parser_next(&rig->parser, &frame)) {
            cp_rig_poll(rig); /* a fault that is already there wins over the frame */
            dispatch(rig, &frame);
        }
    }
}

void cp_rig_poll(cp_rig *rig) {
    uint8_t inputs = (uint8_t)(rig->hw.inputs(rig->hw.ctx) & CP_INPUT_MASK);
    if (inputs && (rig->mode != CP_MODE_FAULT || (inputs & ~rig->faults))) enter_fault(rig, inputs);
    if (rig->mode == CP_MODE_RUN && seconds_since(rig, rig->t_command_us) > rig->watchdog_s) {
        rig->watchdog_trips++;
        enter_fault(rig, CP_FAULT_WATCHDOG);
    }
}

uint32_t cp_rig_crc_errors(const cp_rig *rig) { return rig->parser.crc_errors; }

uint32_t cp_rig_bad_frames(const cp_rig *rig) { return rig->parser.bad_headers + rig->bad_frames; }
