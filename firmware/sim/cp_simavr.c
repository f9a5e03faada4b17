/*
 * cp_simavr: run an AVR firmware (an ELF) cycle by cycle in simavr with its USART0 on a
 * pseudo-terminal (simavr's uart_pty part), simulated time paced to the wall clock.
 *
 *   cp_simavr [--mcu NAME] [--freq HZ] [--seconds S] [--no-pace] [--exit-with-parent] FIRMWARE.elf
 *
 *   --mcu NAME   the chip (atmega328p, the Uno's)
 *   --freq HZ    its clock (16000000, the Uno's crystal)
 *   --seconds S  stop after S simulated seconds (default: run until SIGINT/SIGTERM)
 *   --no-pace    run as fast as the host can (simulated time runs ahead of the wall clock)
 *   --exit-with-parent  stop when the process that started it dies (Linux: a test killed half-way
 *                leaves no simulator running)
 *
 * Prints the pty's device path on the first line of stdout (everything simavr prints goes to
 * stderr), then runs until SIGINT/SIGTERM, the --seconds limit or the firmware's end; a summary
 * on stderr: simulated and wall seconds, the speed the host reached, the worst lag behind the
 * wall clock. Exit 0; 2 on bad arguments; 1 when the firmware cannot be loaded or crashes.
 *
 * Pacing: simavr executes instructions as fast as the host allows and, while the core sleeps,
 * skips to the next timer event. Left alone it runs ahead of real time (a firmware that sleeps
 * until its 1 ms tick costs the host a few percent of one core), or behind it when the host is
 * loaded. This runner holds simulated time at the wall clock: every 4096 instructions and at every
 * sleep it waits until the wall clock has caught up with the simulated cycle count. When the host
 * is too slow it cannot catch up and the lag is reported; the firmware's own clock (and its
 * watchdog) always runs on simulated time.
 *
 * The e-stop: pin PC0 (Arduino A0) is driven low (closed) at start; SIGUSR1 drives it high (the
 * e-stop pressed, or a cut wire), SIGUSR2 low again.
 */
#define _GNU_SOURCE

#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#ifdef __linux__
#include <sys/prctl.h>
#endif
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_ioport.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <uart_pty.h>

#define PACE_EVERY 4096u      /* instructions between two looks at the wall clock */
#define PACE_SLACK_NS 200000u /* run ahead by at most this before sleeping */

static volatile sig_atomic_t running = 1;
static volatile sig_atomic_t estop_request = 0;

static void on_term(int sig) {
    (void)sig;
    running = 0;
}
static void on_estop(int sig) { estop_request = sig == SIGUSR1; }

typedef struct {
    int pace;
    uint64_t t0_ns;
    uint64_t max_lag_ns; /* worst wall-clock time ahead of the simulated time */
    uint64_t lag_ns;     /* the lag at the last look */
} pacer;

static pacer pc;

static uint64_t wall_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static uint64_t sim_ns(const avr_t *avr, avr_cycle_count_t cycle) {
    return (uint64_t)((double)cycle * 1e9 / (double)avr->frequency);
}

/* Wait until the wall clock reaches simulated cycle `cycle`; note the lag when it is past it. */
static void pace_to(avr_t *avr, avr_cycle_count_t cycle) {
    uint64_t sim = sim_ns(avr, cycle);
    uint64_t wall = wall_ns() - pc.t0_ns;
    if (wall > sim) {
        pc.lag_ns = wall - sim;
        if (pc.lag_ns > pc.max_lag_ns) pc.max_lag_ns = pc.lag_ns;
        return;
    }
    pc.lag_ns = 0;
    if (pc.pace && sim - wall > PACE_SLACK_NS) {
        struct timespec ts;
        uint64_t wait = sim - wall;
        ts.tv_sec = (time_t)(wait / 1000000000ull);
        ts.tv_nsec = (long)(wait % 1000000000ull);
        while (nanosleep(&ts, &ts) != 0 && errno == EINTR && running) {
        }
    }
}

/* simavr calls this when the core sleeps until the next timer event, how_long cycles away. */
static void on_sleep(avr_t *avr, avr_cycle_count_t how_long) { pace_to(avr, avr->cycle + how_long); }

/* The e-stop's contact on PC0: an external level that wins over the firmware's pull-up. */
static void set_estop(avr_t *avr, avr_irq_t *pin, int pressed) {
    avr_ioport_external_t ext;
    memset(&ext, 0, sizeof ext);
    ext.name = 'C';
    ext.mask = 1u;
    ext.value = pressed ? 1u : 0u;
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('C'), &ext);
    if (pin != NULL) avr_raise_irq(pin, pressed ? 1u : 0u);
}

static int usage(const char *why) {
    fprintf(stderr, "cp_simavr: %s (usage: cp_simavr [--mcu NAME] [--freq HZ] [--seconds S] [--no-pace] "
                    "[--exit-with-parent] FIRMWARE.elf)\n",
            why);
    return 2;
}

static void make_raw(int fd) {
    struct termios t;
    if (tcgetattr(fd, &t) != 0) return;
    cfmakeraw(&t);
    tcsetattr(fd, TCSANOW, &t);
}

int main(int argc, char **argv) {
    const char *mcu = "atmega328p";
    const char *elf = NULL;
    double freq = 16000000.0, seconds = 0.0;
    elf_firmware_t fw;
    avr_t *avr;
    static uart_pty_t uart;
    avr_irq_t *estop_pin;
    int estop_now = 0, path_out, slave, i, state = cpu_Running;
    unsigned count = 0;
    char link_target[128];
    struct sigaction sa;
    uint64_t t_end_ns;

    pc.pace = 1;
    for (i = 1; i < argc; ++i) {
        char *end = NULL;
        if (strcmp(argv[i], "--no-pace") == 0) {
            pc.pace = 0;
        } else if (strcmp(argv[i], "--exit-with-parent") == 0) {
#ifdef __linux__
            prctl(PR_SET_PDEATHSIG, SIGTERM);
            if (getppid() == 1) return 0; /* the parent is already gone */
#endif
        } else if (strcmp(argv[i], "--mcu") == 0 && i + 1 < argc) {
            mcu = argv[++i];
        } else if (strcmp(argv[i], "--freq") == 0 && i + 1 < argc) {
            freq = strtod(argv[++i], &end);
            if (*end != '\0' || !(freq >= 1e3 && freq <= 1e8)) return usage("--freq: expected 1e3 to 1e8 Hz");
        } else if (strcmp(argv[i], "--seconds") == 0 && i + 1 < argc) {
            seconds = strtod(argv[++i], &end);
            if (*end != '\0' || !(seconds >= 0.0 && seconds < 1e6))
                return usage("--seconds: expected a non-negative number");
        } else if (argv[i][0] == '-') {
            return usage("unknown option or a missing value");
        } else if (elf == NULL) {
            elf = argv[i];
        } else {
            return usage("one firmware file only");
        }
    }
    if (elf == NULL) return usage("no firmware file");

    /* simavr prints its chatter on stdout: keep stdout for the path alone */
    fflush(stdout);
    path_out = dup(STDOUT_FILENO);
    dup2(STDERR_FILENO, STDOUT_FILENO);

    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "cp_simavr: cannot read the ELF %s\n", elf);
        return 1;
    }
    avr = avr_make_mcu_by_name(mcu);
    if (avr == NULL) {
        fprintf(stderr, "cp_simavr: simavr does not know the chip %s\n", mcu);
        return 2;
    }
    avr_init(avr);
    fw.frequency = (uint32_t)freq;
    avr_load_firmware(avr, &fw);
    avr->frequency = (uint32_t)freq;
    avr->sleep = on_sleep;

    /* uart_pty points /tmp/simavr-uart0 at the pty: take the link away again (two runners would
     * fight over it, and nothing here uses it) */
    uart_pty_init(avr, &uart);
    uart_pty_connect(&uart, '0');
    fflush(stdout);
    if (uart.pty.s == 0 || uart.pty.slavename[0] == '\0') {
        fprintf(stderr, "cp_simavr: no pseudo-terminal\n");
        return 1;
    }
    memset(link_target, 0, sizeof link_target);
    if (readlink("/tmp/simavr-uart0", link_target, sizeof link_target - 1) > 0 &&
        strcmp(link_target, uart.pty.slavename) == 0)
        unlink("/tmp/simavr-uart0");
    slave = open(uart.pty.slavename, O_RDWR | O_NOCTTY); /* kept open: a host may come and go */
    if (slave >= 0) make_raw(slave);

    estop_pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('C'), 0);
    set_estop(avr, estop_pin, 0);

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_term;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sa.sa_handler = on_estop;
    sigaction(SIGUSR1, &sa, NULL);
    sigaction(SIGUSR2, &sa, NULL);

    dprintf(path_out, "%s\n", uart.pty.slavename); /* the first and only line of stdout */
    close(path_out);

    t_end_ns = (uint64_t)(seconds * 1e9);
    pc.t0_ns = wall_ns();
    while (running) {
        state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) break;
        if (++count >= PACE_EVERY) {
            count = 0;
            if (estop_now != estop_request) {
                estop_now = estop_request;
                set_estop(avr, estop_pin, estop_now);
            }
            pace_to(avr, avr->cycle);
            if (t_end_ns && sim_ns(avr, avr->cycle) >= t_end_ns) break;
        }
    }
    {
        double sim_s = (double)sim_ns(avr, avr->cycle) * 1e-9;
        double wall_s = (double)(wall_ns() - pc.t0_ns) * 1e-9;
        fprintf(stderr,
                "cp_simavr: %.3f simulated s in %.3f wall s (%.2f x real time, %s), worst lag %.1f ms, "
                "%llu cycles, %s\n",
                sim_s, wall_s, wall_s > 0 ? sim_s / wall_s : 0.0, pc.pace ? "paced" : "unpaced",
                (double)pc.max_lag_ns * 1e-6, (unsigned long long)avr->cycle,
                state == cpu_Crashed ? "crashed" : (state == cpu_Done ? "firmware ended" : "stopped"));
    }
    if (slave >= 0) close(slave);
    return state == cpu_Crashed ? 1 : 0;
}
