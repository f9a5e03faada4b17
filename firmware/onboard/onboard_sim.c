/*
 * onboard_sim: runs an on-board policy firmware (onboard_main.c) cycle-accurately in simavr
 * (libsimavr) and records what it reports:
 *
 *   onboard_sim FIRMWARE.elf UART_OUT CYCLES_OUT [MAX_SECONDS]
 *
 * - every byte the firmware sends on USART0 is written to UART_OUT (the state stream);
 * - the firmware writes GPIOR0 (I/O 0x1E, data 0x3E, unused by the firmware otherwise) around
 *   each policy call: 1 before, 2 after; this harness reads simavr's cycle counter at both writes
 *   and appends the difference to CYCLES_OUT, one decimal line per call. The first line is the
 *   marker overhead: a 3/4 pair with nothing between (subtract it from the others);
 * - 0xFF in GPIOR0 means "done": the run stops.
 *
 * The MCU is an ATmega328P at 16 MHz. Exit status: 0 done, 2 bad arguments or firmware,
 * 3 MAX_SECONDS of simulated time passed (default 600), 4 the core crashed or stopped early.
 * On exit it prints "cycles <total simulated cycles>" on stdout.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_io.h>
#include <simavr/sim_irq.h>

#define MARKER_ADDR 0x3E /* GPIOR0's data-space address on the ATmega328P */
#define F_CPU_HZ 16000000UL

static FILE *uart_out, *cycles_out;
static avr_cycle_count_t start_cycle;
static int done;

static void uart_byte(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    fputc((int)(value & 0xFF), uart_out);
}

static void marker_write(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param) {
    (void)param;
    avr->data[addr] = v;
    if (v == 1 || v == 3) {
        start_cycle = avr->cycle;
    } else if (v == 2 || v == 4) {
        fprintf(cycles_out, "%llu\n", (unsigned long long)(avr->cycle - start_cycle));
    } else if (v == 0xFF) {
        done = 1;
    }
}

int main(int argc, char **argv) {
    elf_firmware_t firmware;
    avr_t *avr;
    uint32_t flags = 0;
    double max_seconds = 600.0;
    avr_cycle_count_t max_cycles;
    int state = cpu_Running;

    if (argc < 4 || argc > 5) {
        fprintf(stderr, "usage: %s FIRMWARE.elf UART_OUT CYCLES_OUT [MAX_SECONDS]\n", argv[0]);
        return 2;
    }
    if (argc == 5) max_seconds = atof(argv[4]);
    memset(&firmware, 0, sizeof firmware);
    if (elf_read_firmware(argv[1], &firmware) != 0) {
        fprintf(stderr, "%s: not a readable AVR ELF\n", argv[1]);
        return 2;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "simavr has no atmega328p core\n");
        return 2;
    }
    avr_init(avr);
    firmware.frequency = F_CPU_HZ;
    avr_load_firmware(avr, &firmware);
    avr->frequency = F_CPU_HZ;
    avr->log = 0;
    uart_out = fopen(argv[2], "wb");
    cycles_out = fopen(argv[3], "w");
    if (!uart_out || !cycles_out) {
        fprintf(stderr, "cannot write %s or %s\n", argv[2], argv[3]);
        return 2;
    }
    /* bytes straight to the file, not simavr's line-buffered console echo */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_byte, NULL);
    avr_register_io_write(avr, MARKER_ADDR, marker_write, NULL);

    max_cycles = (avr_cycle_count_t)(max_seconds * (double)F_CPU_HZ);
    while (!done && avr->cycle < max_cycles) {
        state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) break;
    }
    fclose(uart_out);
    fclose(cycles_out);
    printf("cycles %llu\n", (unsigned long long)avr->cycle);
    if (done) return 0;
    if (avr->cycle >= max_cycles) {
        fprintf(stderr, "%s: still running after %g simulated seconds\n", argv[1], max_seconds);
        return 3;
    }
    fprintf(stderr, "%s: the core %s before reporting done\n", argv[1],
            state == cpu_Crashed ? "crashed" : "stopped");
    return 4;
}
