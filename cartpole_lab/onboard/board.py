"""Build a policy into the on-board firmware, run it cycle-accurately in simavr, read the stream.

:func:`build_onboard` compiles ``firmware/onboard/onboard_main.c`` (the closed loop), the float
model ``firmware/core/cp_model.c`` and an AVR export of the policy with ``avr-gcc -mmcu=atmega328p
-Os`` (strict C99, warnings as errors) and reads its flash and RAM use with ``avr-size``.
:func:`run_onboard` runs the ELF in ``firmware/onboard/onboard_sim.c`` (a libsimavr harness
built by :func:`build_harness`) at 16 MHz: the firmware streams the state over its UART, which
the harness writes to a file that :func:`decode_stream` reads, and brackets each policy call with
writes to ``GPIOR0``, at which the harness reads simavr's cycle counter.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cartpole_lab.export.avr import BOARDS, PolicyTooLargeError
from cartpole_lab.export.c_code import SOURCE_NAME
from cartpole_lab.export.compiled import find_compiler
from cartpole_lab.onboard.rollout import THETA_LIMIT, X_LIMIT, Plant
from cartpole_lab.rig.firmware import FIRMWARE_DIR, FirmwareError, SectionSizes

ONBOARD_DIR = FIRMWARE_DIR / "onboard"
MAIN_SOURCE = "onboard_main.c"
HARNESS_SOURCE = "onboard_sim.c"
AVR_CFLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-Os")
"""The AVR build's flags (with ``-mmcu`` and ``-DF_CPU``): strict C99, every warning an error."""
BAUD = 1_000_000
"""The stream's baud rate: 16 MHz / (8 * 2), exact with U2X."""
STEP_FRAME = 22
EPISODE_FRAME = 5


def onboard_dir() -> Path:
    """``firmware/onboard`` of the source tree; :class:`FirmwareError` where it is not there."""
    if not (ONBOARD_DIR / MAIN_SOURCE).is_file():
        raise FirmwareError(f"the on-board firmware is not at {ONBOARD_DIR} (a source checkout has it)")
    return ONBOARD_DIR


def avr_toolchain() -> tuple[str, str] | None:
    """``(avr-gcc, avr-size)`` paths, or ``None`` where either is missing."""
    gcc, size = shutil.which("avr-gcc"), shutil.which("avr-size")
    return (gcc, size) if gcc and size else None


def simavr_missing() -> str | None:
    """Why the simavr harness cannot be built here (``None``: it can)."""
    if find_compiler() is None:
        return "no C compiler (cc, gcc, clang)"
    for header in ("/usr/include/simavr/sim_avr.h",):
        if not Path(header).is_file():
            return "libsimavr-dev is not installed (apt-get install simavr libsimavr-dev)"
    return None


def _c_float(v: float) -> str:
    return f"{np.float32(v)!r}".replace("np.float32(", "").rstrip(")") + "f"


def episodes_header(initial: np.ndarray, plant: Plant) -> str:
    """``onboard_episodes.h``: the episodes' start states (flash), the task's limits, the plant."""
    rows = ",\n    ".join("{" + ", ".join(_c_float(v) for v in s) + "}" for s in np.asarray(initial))
    forces = ", ".join(_c_float(f) for f in plant.forces)
    if len(initial) > 255:
        raise FirmwareError(f"{len(initial)} episodes: the on-board stream numbers at most 255")
    return (
        "/* onboard_episodes.h: written by cartpole_lab.onboard (the on-board loop's episodes). */\n"
        "#ifndef ONBOARD_EPISODES_H\n#define ONBOARD_EPISODES_H\n#include <avr/pgmspace.h>\n\n"
        f"#define ONBOARD_EPISODES {len(initial)}\n"
        f"#define ONBOARD_MAX_STEPS {plant.max_steps}\n"
        f"#define ONBOARD_DT {_c_float(plant.params.dt)}\n"
        f"#define ONBOARD_X_LIMIT {_c_float(X_LIMIT)}\n"
        f"#define ONBOARD_THETA_LIMIT {_c_float(THETA_LIMIT)}\n"
        f"#define ONBOARD_FORCE_MAG {_c_float(plant.params.force_mag)}\n"
        f"#define ONBOARD_LATENCY {plant.latency}\n"
        f"#define ONBOARD_HISTORY {plant.history}\n\n"
        f"static const float onboard_forces[{len(plant.forces)}] PROGMEM = {{{forces}}};\n"
        f"static const float onboard_initial[{len(initial)}][4] PROGMEM = {{\n    {rows}\n}};\n\n"
        "#endif\n"
    )


@dataclass(frozen=True)
class Build(SectionSizes):
    """An on-board firmware: its ELF and its memory use
    (:class:`~cartpole_lab.rig.firmware.SectionSizes`), with the policy's share of the flash."""

    elf: Path
    policy_flash: int


def _sizes(size_tool: str, path: Path) -> tuple[int, int, int]:
    """``(flash code and tables, .data, .bss)`` of an object or ELF, bytes (``avr-size -A``; an
    object's ``.progmem.*`` tables and ``.rodata`` count as flash, as the link puts them in .text)."""
    out = subprocess.run([size_tool, "-A", str(path)], capture_output=True, text=True, check=True).stdout
    sections = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.[\w.]+)\s+(\d+)", out, re.M)}
    flash = sum(v for k, v in sections.items() if k.startswith((".text", ".progmem", ".rodata")))
    return flash, sections.get(".data", 0), sections.get(".bss", 0)


def build_onboard(
    sources: dict[str, str],
    out_dir: str | Path,
    initial: np.ndarray,
    plant: Plant,
    board: str = "uno",
) -> Build:
    """Compile the on-board loop around the AVR export ``sources`` into ``out_dir/onboard.elf``.

    Raises
    ------
    FirmwareError
        No avr-gcc / avr-size, or a compiler error (its messages included).
    PolicyTooLargeError
        The program does not fit the board's flash or its static data its RAM.
    """
    tools = avr_toolchain()
    if tools is None:
        raise FirmwareError("avr-gcc / avr-size not found (apt-get install gcc-avr avr-libc binutils-avr)")
    gcc, size_tool = tools
    b = BOARDS[board]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name, body in sources.items():
        (out / name).write_text(body)
    (out / "onboard_episodes.h").write_text(episodes_header(initial, plant))
    root = onboard_dir()
    core = FIRMWARE_DIR / "core"
    flags = [*AVR_CFLAGS, f"-mmcu={b.mcu}", f"-DF_CPU={b.f_cpu}UL", f"-DONBOARD_BAUD={BAUD}UL"]
    policy_obj = out / "cartpole_policy.o"
    cmds = [
        [gcc, *flags, "-c", str(out / SOURCE_NAME), "-o", str(policy_obj)],
        [
            gcc,
            *flags,
            "-I",
            str(out),
            "-I",
            str(core),
            str(root / MAIN_SOURCE),
            str(core / "cp_model.c"),
            str(policy_obj),
            "-o",
            str(out / "onboard.elf"),
            "-lm",
        ],
    ]
    for cmd in cmds:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        over = re.search(r"will not fit in region `(text|data)'", proc.stderr)
        if over:  # the link overflows the chip: name the limit and the policy's own size
            p_flash, p_data, p_bss = _sizes(size_tool, policy_obj)
            memory, size, limit = (
                ("flash", p_flash + p_data, b.program_flash)
                if over.group(1) == "text"
                else ("RAM", p_data + p_bss, b.ram)
            )
            raise PolicyTooLargeError(
                f"the on-board firmware does not fit the {b.name}'s {limit:,} B of {memory} "
                f"(the policy alone takes {size:,} B of it)"
            )
        if proc.returncode != 0:
            raise FirmwareError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    text, data, bss = _sizes(size_tool, out / "onboard.elf")
    p_text, p_data, _ = _sizes(size_tool, policy_obj)
    # a link that fits the chip's whole flash may still overrun the bootloader's part
    result = Build(elf=out / "onboard.elf", text=text, data=data, bss=bss, policy_flash=p_text + p_data)
    if result.flash > b.program_flash:
        raise PolicyTooLargeError(
            f"the on-board firmware needs {result.flash:,} B of flash, more than the {b.name}'s "
            f"{b.program_flash:,} B of program flash"
        )
    if result.ram > b.ram:
        raise PolicyTooLargeError(
            f"the on-board firmware needs {result.ram:,} B of static RAM, "
            f"more than the {b.name}'s {b.ram:,} B"
        )
    return result


def build_harness(out_dir: str | Path | None = None) -> Path:
    """The simavr harness (``onboard_sim``), compiled once per source hash into ``out_dir``
    (default: the user's cache, ``~/.cache/cartpole-lab/onboard``); its path."""
    why = simavr_missing()
    if why:
        raise FirmwareError(f"the simavr harness cannot be built: {why}")
    source = onboard_dir() / HARNESS_SOURCE
    digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
    base = (
        Path(out_dir)
        if out_dir
        else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cartpole-lab" / "onboard"
    )
    target = base / f"onboard_sim-{digest}"
    if target.is_file():
        return target
    base.mkdir(parents=True, exist_ok=True)
    cc = find_compiler()
    assert cc is not None
    with tempfile.TemporaryDirectory(dir=base) as tmp:
        binary = Path(tmp) / "onboard_sim"
        cmd = [cc, "-O2", "-Wall", "-Wextra", "-Werror", str(source), "-o", str(binary), "-lsimavr", "-lelf"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise FirmwareError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
        os.replace(binary, target)  # atomic: a parallel build sees the whole binary or none
    return target


@dataclass(frozen=True)
class Episode:
    """One on-board episode as streamed: actions ``(T,)`` and states after each step ``(T, 4)``."""

    actions: np.ndarray
    states: np.ndarray

    @property
    def length(self) -> int:
        """Steps balanced (the return)."""
        return len(self.actions)


@dataclass(frozen=True)
class Stream:
    """The decoded UART stream: the episodes and the stack's high-water mark, bytes."""

    episodes: list[Episode]
    stack: int


def decode_stream(data: bytes) -> Stream:
    """The episodes and the stack use of the firmware's UART stream (``firmware/onboard/onboard_main.c``).

    Raises
    ------
    FirmwareError
        A frame with a bad checksum, a step out of order, an episode end that disagrees with its
        steps, or no end marker.
    """
    episodes: list[Episode] = []
    actions: list[int] = []
    states: list[tuple[float, ...]] = []
    i = 0
    while i < len(data):
        tag = data[i]
        if tag == 0xA5:
            frame = data[i + 1 : i + STEP_FRAME]
            if len(frame) < STEP_FRAME - 1 or sum(frame[:20]) & 0xFF != frame[20]:
                raise FirmwareError(f"on-board stream: a bad step frame at byte {i}")
            episode, step, action = struct.unpack_from("<BHb", frame)
            if episode != len(episodes) or step != len(actions) + 1:
                raise FirmwareError(
                    f"on-board stream: episode {episode} step {step} out of order at byte {i}"
                )
            actions.append(action)
            states.append(struct.unpack_from("<4f", frame, 4))
            i += STEP_FRAME
        elif tag == 0x5A:
            frame = data[i + 1 : i + EPISODE_FRAME]
            if len(frame) < EPISODE_FRAME - 1 or sum(frame[:3]) & 0xFF != frame[3]:
                raise FirmwareError(f"on-board stream: a bad episode frame at byte {i}")
            episode, steps = struct.unpack_from("<BH", frame)
            if episode != len(episodes) or steps != len(actions):
                raise FirmwareError(
                    f"on-board stream: episode {episode} ends after {steps}, streamed {len(actions)}"
                )
            episodes.append(
                Episode(np.asarray(actions, dtype=np.int64), np.asarray(states, dtype=np.float64))
            )
            actions, states = [], []
            i += EPISODE_FRAME
        elif data[i : i + 2] == b"\x55\xaa" and len(data) >= i + 4:
            return Stream(episodes, int.from_bytes(data[i + 2 : i + 4], "little"))
        else:
            raise FirmwareError(f"on-board stream: an unexpected byte 0x{tag:02x} at {i}")
    raise FirmwareError("on-board stream: it ends without the end marker (the run was cut short)")


@dataclass(frozen=True)
class OnboardRun:
    """What the simulated board did: its episodes, the cycles of each policy call (the markers'
    own cost taken off), the simulated cycles in all and the stack's high-water mark, bytes."""

    episodes: list[Episode]
    cycles: np.ndarray
    total_cycles: int
    f_cpu: int
    stack: int

    @property
    def lengths(self) -> np.ndarray:
        """Steps balanced per episode."""
        return np.asarray([e.length for e in self.episodes], dtype=np.int64)

    @property
    def median_cycles(self) -> float:
        """Median cycles per policy call."""
        return float(np.median(self.cycles))

    @property
    def max_cycles(self) -> int:
        """Worst-case (largest observed) cycles per policy call."""
        return int(np.max(self.cycles))

    def microseconds(self, cycles: float) -> float:
        """``cycles`` at the board's clock, microseconds."""
        return cycles * 1e6 / self.f_cpu


def run_onboard(
    elf: str | Path, harness: str | Path, work_dir: str | Path, max_seconds: float = 3600.0
) -> OnboardRun:
    """Run the on-board firmware ``elf`` in the simavr harness; its episodes and timings.

    ``max_seconds`` bounds the simulated time. Raises :class:`FirmwareError` when the harness
    fails or the stream does not decode.
    """
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    uart, cycles = work / "uart.bin", work / "cycles.txt"
    cmd = [str(harness), str(elf), str(uart), str(cycles), repr(float(max_seconds))]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FirmwareError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()}")
    total = int(proc.stdout.split()[-1])
    counts = np.loadtxt(cycles, dtype=np.int64, ndmin=1)
    overhead, calls = int(counts[0]), counts[1:] - int(counts[0])
    del overhead
    stream = decode_stream(uart.read_bytes())
    return OnboardRun(
        episodes=stream.episodes, cycles=calls, total_cycles=total, f_cpu=16_000_000, stack=stream.stack
    )
