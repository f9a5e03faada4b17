/*
 * rig_host: the reference firmware (firmware/core) on a POSIX host, driving the simulated
 * cart-pole (cp_model, the model's own equations in float) in real time behind a pseudo-terminal.
 *
 *   rig_host [--rate HZ] [--watchdog S] [--force-limit N] [--track-limit M] [--tick S]
 *            [--param NAME=VALUE ...]
 *
 * Prints the pty's device path on the first line of stdout, then serves until SIGINT/SIGTERM
 * (a summary on stderr). The physics advances with the wall clock in ticks of --tick (1 ms):
 * the force of the last COMMAND keeps acting until the next one arrives, whatever the host does.
 * Limit switches close at |x| >= --track-limit; a hard end stop 5 cm further stops the cart.
 * SIGUSR1 presses the e-stop, SIGUSR2 releases it.
 */
#define _XOPEN_SOURCE 600

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "cp_model.h"
#include "cp_rig.h"

#define END_STOP_TRAVEL 0.05f

typedef struct {
    cp_model_params params;
    float state[4];
    float force;
    float tick_s;
    float track_limit;
    uint32_t sim_us; /* the physics' own clock, advanced in whole ticks */
    uint32_t tick_us;
    int fd;
} plant;

static volatile sig_atomic_t running = 1;
static volatile sig_atomic_t estop = 0;

static void on_term(int sig) {
    (void)sig;
    running = 0;
}
static void on_estop(int sig) { estop = sig == SIGUSR1; }

static uint32_t now_us(void *ctx) {
    struct timespec ts;
    (void)ctx;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u);
}

static void advance(plant *pl) {
    uint32_t now = now_us(NULL);
    while ((uint32_t)(now - pl->sim_us) >= pl->tick_us) {
        float *s = pl->state;
        float stop = pl->track_limit + END_STOP_TRAVEL;
        cp_model_step(&pl->params, s, pl->force, pl->tick_s);
        if (s[0] > stop || s[0] < -stop) { /* the hard end stop: the cart stops dead */
            s[0] = s[0] > 0.0f ? stop : -stop;
            s[1] = 0.0f;
        }
        pl->sim_us += pl->tick_us;
    }
}

static void hw_read_state(void *ctx, float out[4]) {
    plant *pl = (plant *)ctx;
    advance(pl);
    memcpy(out, pl->state, sizeof pl->state);
}

static void hw_set_force(void *ctx, float force) {
    plant *pl = (plant *)ctx;
    advance(pl); /* the previous force acted until now */
    pl->force = force;
}

static void hw_reset_state(void *ctx, const float *state) {
    plant *pl = (plant *)ctx;
    static const float start[4] = {0.0f, 0.0f, 0.02f, 0.0f};
    memcpy(pl->state, state != NULL ? state : start, sizeof pl->state);
    pl->sim_us = now_us(NULL);
}

static uint8_t hw_inputs(void *ctx) {
    plant *pl = (plant *)ctx;
    uint8_t in = estop ? CP_FAULT_ESTOP : 0u;
    advance(pl);
    if (pl->state[0] <= -pl->track_limit) in |= CP_FAULT_LIMIT_NEG;
    if (pl->state[0] >= pl->track_limit) in |= CP_FAULT_LIMIT_POS;
    return in;
}

static void hw_write(void *ctx, const uint8_t *data, size_t n) {
    plant *pl = (plant *)ctx;
    while (n > 0) {
        ssize_t w = write(pl->fd, data, n);
        if (w < 0) {
            if (errno == EINTR) continue;
            return; /* nobody listening: the frame is lost, as on a cut cable */
        }
        data += w;
        n -= (size_t)w;
    }
}

static void make_raw(int fd) {
    struct termios t;
    if (tcgetattr(fd, &t) != 0) return;
    t.c_iflag &= ~(tcflag_t)(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON);
    t.c_oflag &= ~(tcflag_t)OPOST;
    t.c_lflag &= ~(tcflag_t)(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    t.c_cflag &= ~(tcflag_t)(CSIZE | PARENB);
    t.c_cflag |= CS8;
    t.c_cc[VMIN] = 1;
    t.c_cc[VTIME] = 0;
    tcsetattr(fd, TCSANOW, &t);
}

static int number(const char *text, float *out) {
    char *end;
    double v = strtod(text, &end);
    if (end == text || *end != '\0') return 0;
    *out = (float)v;
    return 1;
}

static int set_param(cp_model_params *p, const char *item) {
    static const char *names[] = {"gravity", "cart_mass", "pole_mass", "pole_half_length", "cart_friction",
                                  "pole_friction"};
    float *fields[6];
    const char *eq = strchr(item, '=');
    size_t i;
    fields[0] = &p->gravity;
    fields[1] = &p->cart_mass;
    fields[2] = &p->pole_mass;
    fields[3] = &p->pole_half_length;
    fields[4] = &p->cart_friction;
    fields[5] = &p->pole_friction;
    if (eq == NULL) return 0;
    for (i = 0; i < 6; ++i)
        if (strlen(names[i]) == (size_t)(eq - item) && strncmp(item, names[i], (size_t)(eq - item)) == 0)
            return number(eq + 1, fields[i]);
    return 0;
}

static int usage(const char *why) {
    fprintf(stderr, "rig_host: %s\n", why);
    return 2;
}

int main(int argc, char **argv) {
    cp_rig_config cfg;
    cp_hw hw;
    static cp_rig rig;
    static plant pl;
    struct sigaction sa;
    int master, slave, i;
    const char *path;
    float tick = 0.001f;

    memset(&cfg, 0, sizeof cfg);
    cfg.rate_hz = 50.0f;
    cfg.max_rate_hz = 1000.0f;
    cfg.force_limit_n = 10.0f;
    cfg.track_limit_m = 2.4f;
    cp_model_default_params(&pl.params);
    for (i = 1; i < argc; ++i) {
        float *target = NULL;
        if (strcmp(argv[i], "--rate") == 0) target = &cfg.rate_hz;
        else if (strcmp(argv[i], "--watchdog") == 0) target = &cfg.watchdog_s;
        else if (strcmp(argv[i], "--force-limit") == 0) target = &cfg.force_limit_n;
        else if (strcmp(argv[i], "--track-limit") == 0) target = &cfg.track_limit_m;
        else if (strcmp(argv[i], "--tick") == 0) target = &tick;
        else if (strcmp(argv[i], "--param") == 0) {
            if (i + 1 >= argc || !set_param(&pl.params, argv[i + 1]))
                return usage("--param: expected NAME=VALUE with NAME one of gravity, cart_mass, pole_mass, "
                             "pole_half_length, cart_friction, pole_friction");
            ++i;
            continue;
        } else
            return usage("unknown option (see the comment at the top of rig_host.c)");
        if (i + 1 >= argc || !number(argv[i + 1], target) || !(*target >= 0.0f))
            return usage("expected a non-negative number after an option");
        ++i;
    }
    if (!(cfg.rate_hz > 0.0f) || !(tick > 0.0f) || tick > 0.1f) return usage("--rate > 0 and 0 < --tick <= 0.1");
    pl.tick_s = tick;
    pl.tick_us = (uint32_t)(tick * 1e6f + 0.5f);
    pl.track_limit = cfg.track_limit_m;

    master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0 || (path = ptsname(master)) == NULL) {
        perror("rig_host: pseudo-terminal");
        return 1;
    }
    slave = open(path, O_RDWR | O_NOCTTY); /* kept open: a host that closes its end is no error */
    if (slave < 0) {
        perror("rig_host: open the pty");
        return 1;
    }
    make_raw(slave);
    make_raw(master);
    pl.fd = master;

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_term;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sa.sa_handler = on_estop;
    sigaction(SIGUSR1, &sa, NULL);
    sigaction(SIGUSR2, &sa, NULL);

    hw.ctx = &pl;
    hw.now_us = now_us;
    hw.read_state = hw_read_state;
    hw.set_force = hw_set_force;
    hw.reset_state = hw_reset_state;
    hw.inputs = hw_inputs;
    hw.write = hw_write;
    pl.sim_us = now_us(NULL);
    hw_reset_state(&pl, NULL);
    cp_rig_init(&rig, &hw, &cfg);

    printf("%s\n", path);
    fflush(stdout);
    while (running) {
        struct pollfd pfd;
        uint8_t buf[256];
        pfd.fd = master;
        pfd.events = POLLIN;
        pfd.revents = 0;
        if (poll(&pfd, 1, 1) > 0 && (pfd.revents & POLLIN)) {
            ssize_t n = read(master, buf, sizeof buf);
            if (n > 0) cp_rig_receive(&rig, buf, (size_t)n);
        }
        advance(&pl);
        cp_rig_poll(&rig);
    }
    fprintf(stderr,
            "rig_host: %lu commands applied, %lu bad CRC, %lu bad frames, %lu watchdog trips, mode %u, "
            "faults 0x%02x\n",
            (unsigned long)rig.commands, (unsigned long)cp_rig_crc_errors(&rig),
            (unsigned long)cp_rig_bad_frames(&rig), (unsigned long)rig.watchdog_trips, (unsigned)rig.mode,
            (unsigned)rig.faults);
    close(slave);
    close(master);
    return 0;
}
