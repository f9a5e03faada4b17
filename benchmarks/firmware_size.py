"""The reference firmware's flash and RAM on the ATmega328P and a Cortex-M4, and the cost of the in-firmware
plant's step on the Uno (issue 28).

Builds ``make -C firmware avr avr-sim arm`` into a temporary folder, reads the sizes with ``avr-size`` /
``arm-none-eabi-size`` (flash = text + data, static RAM = data + bss), and times one ``cp_model_step``
(float, soft-float on the 8-bit core) in simulated cycles: a small program built with ``avr-gcc -Os``
runs in ``simavr -m atmega328p -f 16000000`` and prints Timer1's count around 100 steps. Prints the
markdown section for benchmarks/RESULTS.md.

    PYTHONPATH=. python benchmarks/firmware_size.py
"""

from __future__ import annotations

import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from cartpole_lab.rig.avr import DEFAULT_PLANT_HZ, UNO_F_CPU, build_firmware, firmware_sizes
from cartpole_lab.rig.firmware import firmware_dir

UNO_FLASH = 32768 - 512  # optiboot takes the top 512 bytes
UNO_RAM = 2048

STEP_TIMER = r"""
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdio.h>
#include "cp_model.h"
static int put(char c, FILE *f) { (void)f; while (!(UCSR0A & (1 << UDRE0))) {} UDR0 = c; return 0; }
static FILE out = FDEV_SETUP_STREAM(put, NULL, _FDEV_SETUP_WRITE);
int main(void) {
    cp_model_params p;
    float s[4] = {0.1f, 0.2f, 0.05f, -0.1f};
    int i;
    UBRR0 = 3; UCSR0B = (1 << TXEN0); stdout = &out;
    cp_model_default_params(&p);
    TCCR1B = 1; /* Timer1 at the CPU clock */
    for (i = 0; i < 100; ++i) {
        uint16_t t0 = TCNT1, t1;
        cp_model_step(&p, s, 1.0f, 0.004f);
        t1 = TCNT1;
        printf("cycles %u\n", (unsigned)(uint16_t)(t1 - t0));
    }
    cli();
    sleep_cpu();
}
"""


def step_cycles(work: Path) -> list[int]:
    """Simulated cycles of each of 100 ``cp_model_step`` calls on the ATmega328P at 16 MHz."""
    source = work / "step_timer.c"
    source.write_text(STEP_TIMER)
    elf = work / "step_timer.elf"
    core = firmware_dir() / "core"
    subprocess.run(
        [
            "avr-gcc",
            "-mmcu=atmega328p",
            "-Os",
            "-I",
            str(core),
            str(source),
            str(core / "cp_model.c"),
            "-o",
            str(elf),
            "-lm",
        ],
        check=True,
    )
    proc = subprocess.run(
        ["timeout", "20", "simavr", "-m", "atmega328p", "-f", str(UNO_F_CPU), str(elf)],
        capture_output=True,
        text=True,
        check=False,
    )
    cycles = [int(m) for m in re.findall(r"cycles (\d+)", proc.stdout + proc.stderr)]
    if len(cycles) != 100:
        raise SystemExit(f"simavr printed {len(cycles)} timings, expected 100: {proc.stderr.strip()}")
    return cycles


def main() -> int:
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    versions = {
        tool: subprocess.run([tool, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
        for tool in ("avr-gcc", "arm-none-eabi-gcc")
    }
    with tempfile.TemporaryDirectory() as tmp:
        build = build_firmware(["avr", "avr-sim", "arm"], Path(tmp) / "build")
        sizes = firmware_sizes(build)
        cycles = step_cycles(Path(tmp))
    median = statistics.median(cycles)
    lines = [
        "## The firmware on the ATmega328P and a Cortex-M4: flash and RAM "
        f"(numbers recorded in commit {commit})",
        "",
        "Command: `PYTHONPATH=. python benchmarks/firmware_size.py` (`make -C firmware size` prints the",
        f"same sizes and fails over budget). Compilers: {versions['avr-gcc']};",
        f"{versions['arm-none-eabi-gcc']}. Flags: `-std=c99 -pedantic -Wall -Wextra -Werror -Os",
        "-ffunction-sections -fdata-sections`, `--gc-sections`; AVR `-mmcu=atmega328p`, ARM",
        "`-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16`. Flash = text + data, static RAM =",
        "data + bss (the stack comes on top).",
        "",
        "| build | text | data | bss | flash | of the Uno's 32,256 B | static RAM | of the Uno's 2,048 B |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for s in sizes:
        uno = s.name.startswith("avr/")
        flash_share = f"{100 * s.flash / UNO_FLASH:.1f} %" if uno else "–"
        ram_share = f"{100 * s.ram / UNO_RAM:.1f} %" if uno else "–"
        lines.append(
            f"| `{s.name}` | {s.text:,} | {s.data:,} | {s.bss:,} | {s.flash:,} | {flash_share} "
            f"| {s.ram:,} | {ram_share} |"
        )
    lines += [
        "",
        "Budget (`firmware/Makefile`, checked by `make size` and `tests/test_firmware_avr.py`): the rig",
        "firmware at most 12,288 B of flash and 768 B of static RAM, so that a policy compiled in beside",
        "it keeps at least 19.5 KB of flash and the stack and the policy's buffers 1.25 KB of RAM.",
        "`rig_uno.elf` is the real sensor and motor layer, `rig_uno_sim.elf` the cart-pole model in the",
        "firmware (for simavr); the ARM row is the core's three objects alone (no libm, no start-up code).",
        "",
        f"One `cp_model_step` (float, soft-float on the 8-bit core): median {median:,.0f} cycles, worst",
        f"{max(cycles):,} ({median / UNO_F_CPU * 1e3:.2f} ms at 16 MHz; 100 calls timed with Timer1 in",
        f"simavr). At the simulated plant's {DEFAULT_PLANT_HZ} Hz it takes "
        f"{100 * median * DEFAULT_PLANT_HZ / UNO_F_CPU:.0f} % of the CPU; at 1 kHz it would take",
        f"{100 * median * 1000 / UNO_F_CPU:.0f} %.",
    ]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
