"""The reference firmware on an Arduino Uno's ATmega328P: cross builds, their sizes, and simavr.

``firmware/Makefile`` builds the firmware for the ATmega328P (``avr``: the real sensor and motor
layer; ``avr-sim``: the cart-pole model in the firmware instead, for simavr), the core for a
Cortex-M4 (``arm``) and the simavr runner (``sim``, ``firmware/sim/cp_simavr.c``). This module
drives it from Python::

    from cartpole_lab.rig.avr import SimulatedUno
    with SimulatedUno() as uno:          # builds once (cached), starts simavr, pty path in uno.path
        ...                              # cartpole-lab loop lqr --plant serial:<uno.path>

:func:`uart_setting` and :func:`check_baud` say what the Uno's 16 MHz clock makes of a baud rate
(the build refuses one more than 2% off); :func:`build_firmware` runs ``make``;
:func:`firmware_sizes` reads flash and RAM use back with ``avr-size`` / ``arm-none-eabi-size``.
See ``docs/hardware.md``.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import signal
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO

from cartpole_lab.rig.firmware import FirmwareError, SectionSizes, firmware_dir

UNO_F_CPU = 16_000_000
"""The Uno's crystal, Hz."""
DEFAULT_BAUD = 250_000
"""The reference firmware's line speed: exact at 16 MHz (115200 is 2.1% off)."""
BAUD_TOLERANCE = 0.02
"""The largest baud-rate error the build accepts (a UART receiver tolerates about 2%)."""
DEFAULT_PLANT_HZ = 250
"""The in-firmware plant's step rate (each float step costs 14,600 cycles: 23% of the CPU at 250 Hz)."""
FIRMWARE_TARGETS = ("host", "avr", "avr-sim", "arm", "sim")
"""The builds :func:`build_firmware` knows (the Makefile's targets of the same names)."""

_TOOLS = {
    "host": (("cc", "a C compiler (apt-get install gcc)"),),
    "avr": (("avr-gcc", "gcc-avr and avr-libc"),),
    "avr-sim": (("avr-gcc", "gcc-avr and avr-libc"),),
    "arm": (("arm-none-eabi-gcc", "gcc-arm-none-eabi and libnewlib-arm-none-eabi"),),
    "sim": (("cc", "a C compiler (apt-get install gcc)"), ("pkg-config", "pkg-config")),
}
_SIMAVR_HEADER = Path("/usr/include/simavr/sim_avr.h")


@dataclass(frozen=True)
class UartSetting:
    """What a USART at ``f_cpu`` makes of a requested baud rate (the closer of the two modes)."""

    baud: int
    ubrr: int
    double_speed: bool
    actual: float
    error: float
    """Relative error of ``actual`` against ``baud`` (signed)."""


def uart_setting(baud: int, f_cpu: int = UNO_F_CPU) -> UartSetting:
    """The AVR USART's divisor for ``baud``: UBRR in normal (16x) and double-speed (8x) mode, the closer.

    Raises
    ------
    FirmwareError
        ``baud`` is not a positive whole number.
    """
    if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
        raise FirmwareError(f"baud {baud!r}: expected a positive whole number")
    best: UartSetting | None = None
    for divisor, double in ((16, False), (8, True)):
        ubrr = min(max(round(f_cpu / (divisor * baud)) - 1, 0), 4095)
        actual = f_cpu / (divisor * (ubrr + 1))
        error = (actual - baud) / baud
        if best is None or abs(error) < abs(best.error):
            best = UartSetting(baud, ubrr, double, actual, error)
    assert best is not None
    return best


def check_baud(baud: int, f_cpu: int = UNO_F_CPU) -> UartSetting:
    """:func:`uart_setting`, refusing a baud rate more than :data:`BAUD_TOLERANCE` off.

    Raises
    ------
    FirmwareError
        One line: the rate the clock makes, its error and the limit.
    """
    setting = uart_setting(baud, f_cpu)
    if abs(setting.error) > BAUD_TOLERANCE:
        mode = "U2X" if setting.double_speed else "normal speed"
        raise FirmwareError(
            f"baud {baud}: the ATmega328P at {f_cpu / 1e6:g} MHz makes {setting.actual:.0f} baud "
            f"(UBRR {setting.ubrr}, {mode}), {100 * abs(setting.error):.2f}% off; the limit is "
            f"{100 * BAUD_TOLERANCE:g}% (take 250000, 500000, 1000000, 76800, 57600 or 38400)"
        )
    return setting


def missing_tools(target: str) -> list[str]:
    """What the build of ``target`` needs and this machine lacks (Debian package names); ``[]``: all there."""
    if target not in FIRMWARE_TARGETS:
        raise FirmwareError(
            f"unknown firmware target {target!r}; the targets are {', '.join(FIRMWARE_TARGETS)}"
        )
    missing = [] if shutil.which("make") else ["make"]
    missing += [package for tool, package in _TOOLS[target] if shutil.which(tool) is None]
    if target == "sim" and not _SIMAVR_HEADER.is_file():
        missing.append("libsimavr-dev, libsimavrparts1 and libelf-dev (simavr's headers)")
    return missing


def build_firmware(
    targets: str | list[str] | tuple[str, ...],
    build_dir: str | Path,
    baud: int = DEFAULT_BAUD,
    plant_hz: int = DEFAULT_PLANT_HZ,
    watchdog_s: float = 0.0,
) -> Path:
    """Run ``make -C firmware BUILD=build_dir BAUD=baud PLANT_HZ=plant_hz WATCHDOG_S=... TARGETS``.

    ``watchdog_s`` 0 is the firmware's default (five periods of the rate, at least 50 ms). Returns
    ``build_dir``.

    Outputs: ``rig_host``, ``cp_simavr``, ``avr/rig_uno.elf`` (and ``.hex``),
    ``avr/rig_uno_sim.elf``, ``arm/libcp_core.a`` under ``build_dir``.

    Raises
    ------
    FirmwareError
        An unknown target, a baud rate the Uno cannot make within 2% (:func:`check_baud`), a plant
        rate that does not divide the 1 kHz tick, a missing tool (named with its package), or a
        compiler error (its messages included).
    """
    names = [targets] if isinstance(targets, str) else list(targets)
    for name in names:
        missing = missing_tools(name)
        if missing:
            raise FirmwareError(f"the firmware's {name} build needs {', '.join(missing)}")
    if any(name != "host" and name != "arm" for name in names):
        check_baud(baud)
    if isinstance(plant_hz, bool) or not isinstance(plant_hz, int) or plant_hz <= 0 or 1000 % plant_hz:
        raise FirmwareError(
            f"plant rate {plant_hz!r} Hz: expected a divisor of the 1000 Hz tick (250, 500, 1000)"
        )
    watchdog = _watchdog_text(watchdog_s)
    out = Path(build_dir).resolve()
    cmd = ["make", "-s", "-C", str(firmware_dir()), f"BUILD={out}", f"BAUD={baud}", f"PLANT_HZ={plant_hz}"]
    cmd.append(f"WATCHDOG_S={watchdog}")
    proc = subprocess.run([*cmd, *names], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FirmwareError(f"{' '.join(cmd + names)} failed:\n{proc.stderr.strip()}")
    return out


def _watchdog_text(watchdog_s: float) -> str:
    if isinstance(watchdog_s, bool) or not isinstance(watchdog_s, (int, float)) or not 0 <= watchdog_s <= 60:
        raise FirmwareError(f"watchdog {watchdog_s!r} s: expected 0 (five periods) to 60 seconds")
    return f"{float(watchdog_s):.6f}".rstrip("0").rstrip(".") or "0"


def _sources_digest(extra: str) -> str:
    root = firmware_dir()
    digest = hashlib.sha256(extra.encode())
    for path in sorted(
        [root / "Makefile", *root.glob("core/*.[ch]"), root / "avr/rig_avr.c", root / "sim/cp_simavr.c"]
    ):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def cached_simavr_build(
    baud: int = DEFAULT_BAUD,
    plant_hz: int = DEFAULT_PLANT_HZ,
    watchdog_s: float = 0.0,
    cache_dir: str | Path | None = None,
) -> tuple[Path, Path]:
    """The runner and the simulated-plant ELF for the current sources: ``(cp_simavr, rig_uno_sim.elf)``.

    Built once into ``cache_dir`` (default ``$XDG_CACHE_HOME/cartpole-lab/firmware`` or
    ``~/.cache/cartpole-lab/firmware``), one folder per SHA-256 of the sources and the settings; a
    build goes to a temporary folder first and is moved in whole (two processes may race).
    """
    check_baud(baud)
    watchdog = _watchdog_text(watchdog_s)
    base = (
        Path(cache_dir)
        if cache_dir is not None
        else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cartpole-lab" / "firmware"
    )
    target = base / f"simavr-{_sources_digest(f'{baud}/{plant_hz}/{watchdog}')}"
    runner, elf = target / "cp_simavr", target / "avr" / "rig_uno_sim.elf"
    if runner.is_file() and elf.is_file():
        return runner, elf
    base.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix="build-", dir=base))
    build_firmware(["avr-sim", "sim"], staging, baud=baud, plant_hz=plant_hz, watchdog_s=watchdog_s)
    try:
        os.replace(staging, target)
    except OSError:  # another process got there first: use its build
        shutil.rmtree(staging, ignore_errors=True)
        if not (runner.is_file() and elf.is_file()):
            raise
    return runner, elf


@dataclass(frozen=True)
class FirmwareSize(SectionSizes):
    """One build's sections (:class:`~cartpole_lab.rig.firmware.SectionSizes`), named."""

    name: str


def _berkeley(tool: str, files: list[Path]) -> list[tuple[int, int, int]]:
    proc = subprocess.run([tool, "-B", *map(str, files)], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FirmwareError(f"{tool} failed: {proc.stderr.strip()}")
    rows = []
    for line in proc.stdout.splitlines()[1:]:
        fields = line.split()
        rows.append((int(fields[0]), int(fields[1]), int(fields[2])))
    return rows


def firmware_sizes(build_dir: str | Path) -> list[FirmwareSize]:
    """Flash and RAM of the ``avr``, ``avr-sim`` and ``arm`` builds in ``build_dir`` (built before)."""
    build = Path(build_dir)
    sizes = []
    for elf in ("rig_uno.elf", "rig_uno_sim.elf"):
        ((text, data, bss),) = _berkeley("avr-size", [build / "avr" / elf])
        sizes.append(FirmwareSize(name=f"avr/{elf}", text=text, data=data, bss=bss))
    objects = sorted((build / "arm").glob("cp_*.o"))
    rows = _berkeley("arm-none-eabi-size", objects)
    text, data, bss = (sum(r[i] for r in rows) for i in range(3))
    sizes.append(FirmwareSize(name="arm/cp_*.o (the core)", text=text, data=data, bss=bss))
    return sizes


_SUMMARY = re.compile(r"cp_simavr: ([0-9.]+) simulated s in ([0-9.]+) wall s .*worst lag ([0-9.]+) ms")


class SimulatedUno:
    """The ATmega328P firmware with its in-firmware plant in simavr, its UART on a pseudo-terminal.

    Parameters
    ----------
    baud : int
        The firmware's line speed (refused when the Uno cannot make it within 2%).
    watchdog_s : float
        The firmware's watchdog, s (0: five periods of the rate, 100 ms at 50 Hz).
    pace : bool
        Hold simulated time at the wall clock (default); ``False`` lets simavr run as fast as it
        can (several times real time on an idle core).
    runner, elf : path, optional
        A built ``cp_simavr`` and firmware ELF (default: :func:`cached_simavr_build`).
    cache_dir : path, optional
        Where :func:`cached_simavr_build` keeps its builds.

    ``path`` is the pty to open (``cartpole-lab loop POLICY --plant serial:PATH``); ``close()``
    stops simavr and returns its summary (simulated and wall seconds, the worst lag).
    """

    def __init__(
        self,
        baud: int = DEFAULT_BAUD,
        watchdog_s: float = 0.0,
        pace: bool = True,
        runner: str | Path | None = None,
        elf: str | Path | None = None,
        cache_dir: str | Path | None = None,
    ) -> None:
        if runner is None or elf is None:
            runner, elf = cached_simavr_build(baud, watchdog_s=watchdog_s, cache_dir=cache_dir)
        self._log: IO[str] = tempfile.TemporaryFile(mode="w+")
        cmd = [str(runner), "--exit-with-parent", *([] if pace else ["--no-pace"]), str(elf)]
        self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._log, text=True)
        assert self._proc.stdout is not None
        self.path = self._proc.stdout.readline().strip()
        self._proc.stdout.close()
        if not self.path:
            self._proc.wait()
            raise FirmwareError(f"cp_simavr did not start: {self._stderr().strip()}")
        self.summary: dict[str, float] | None = None

    def _stderr(self) -> str:
        self._log.seek(0)
        return self._log.read()

    def press_estop(self) -> None:
        """Open the e-stop's contact (pin A0 high): the firmware faults with CP_FAULT_ESTOP."""
        self._proc.send_signal(signal.SIGUSR1)

    def release_estop(self) -> None:
        """Close the e-stop's contact again (a RESET is then accepted)."""
        self._proc.send_signal(signal.SIGUSR2)

    def close(self) -> dict[str, float]:
        """Stop simavr; its summary: ``simulated_s``, ``wall_s``, ``worst_lag_ms`` (empty if none)."""
        if self.summary is not None:
            return self.summary
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        match = _SUMMARY.search(self._stderr())
        self._log.close()
        self.summary = (
            {"simulated_s": float(match[1]), "wall_s": float(match[2]), "worst_lag_ms": float(match[3])}
            if match
            else {}
        )
        return self.summary

    def __enter__(self) -> SimulatedUno:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
