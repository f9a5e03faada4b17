"""The C export for an AVR board (``--target avr``): weights in flash, and the board's budget.

An ATmega328P (the Arduino Uno's chip) has 32 KB of flash and 2 KB of RAM. ``static const``
arrays would be copied into RAM at start-up, so :func:`avr_sources` rewrites the C export's
weight arrays as ``PROGMEM`` (flash) and every read of them as ``pgm_read_float`` (``<avr/pgmspace.h>``);
on any other compiler (no ``__AVR__``) the same source keeps plain ``const`` arrays, so one
file builds for the board and for a host test. No ``double``, no ``malloc``: the law computes in
``float`` (on AVR ``double`` is ``float`` anyway) with fixed-size arrays on the stack.

:func:`policy_footprint` counts what a policy needs (its tables in flash, its state and
buffers in RAM), and :func:`check_fits` refuses one that a board cannot hold
(:class:`PolicyTooLargeError`, a one-line message naming the limit). The budgets leave room for the
firmware around the policy (:data:`FIRMWARE_FLASH_RESERVE`, :data:`FIRMWARE_RAM_RESERVE`: the
on-board loop's measured use without a policy, rounded up; ``docs/onboard.md``).
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from typing import Any

from cartpole_lab.export.c_code import HEADER_NAME, SOURCE_NAME, c_sources
from cartpole_lab.export.errors import ExportError
from cartpole_lab.export.quantize import quantize_mlp, quantized_law_source

TARGETS = ("host", "avr")


@dataclass(frozen=True)
class Board:
    """An AVR board: its chip, clock and memories (bytes)."""

    name: str
    mcu: str
    f_cpu: int
    flash: int
    bootloader: int
    ram: int

    @property
    def program_flash(self) -> int:
        """Flash left for a program after the bootloader, bytes."""
        return self.flash - self.bootloader


BOARDS: dict[str, Board] = {
    "uno": Board("uno", "atmega328p", 16_000_000, 32_768, 512, 2_048),
    "nano": Board("nano", "atmega328p", 16_000_000, 32_768, 512, 2_048),
    "mega2560": Board("mega2560", "atmega2560", 16_000_000, 262_144, 8_192, 8_192),
}
"""The boards ``--board`` knows (Optiboot's 512 B bootloader on the Uno and Nano, the
Mega's 8 KB STK500v2 one)."""

FIRMWARE_FLASH_RESERVE = 12_288
"""Flash kept for the firmware around a policy, bytes: the rig firmware's budget
(``docs/hardware.md``: the frame protocol, the modes, the UART, the soft-float and math library;
7.1 KB measured, 8.3 KB with the plant in the firmware). The on-board loop of ``firmware/onboard``
takes less (3.8 KB)."""

FIRMWARE_RAM_RESERVE = 768
"""Static RAM kept for the firmware around a policy, bytes (the rig firmware's budget; 477 B
measured); the rest (1.25 KB on an Uno) holds the policy's state, buffers and the stack."""


class PolicyTooLargeError(ExportError):
    """The policy does not fit the chosen board's flash or RAM budget."""


def board(name: str) -> Board:
    """The :class:`Board` called ``name`` (:data:`BOARDS`)."""
    try:
        return BOARDS[name]
    except KeyError:
        raise ExportError(f"board {name!r}: expected one of {', '.join(BOARDS)}") from None


_PRELUDE = """\
#ifdef __AVR__
#include <avr/pgmspace.h>
#define CP_ROM PROGMEM
#define CP_LDF(a) pgm_read_float(&(a))
#else
#define CP_ROM
#define CP_LDF(a) (a)
#endif
"""

_ARRAY = re.compile(r"^static const float (\w+)\[(\d+)\] = \{", re.M)


def flash_source(source: str) -> str:
    """``source`` (a :func:`~cartpole_lab.export.c_sources` body) with its ``static const float``
    tables in flash on AVR: declared ``CP_ROM`` and read through ``CP_LDF``.

    Raises
    ------
    ExportError
        A table is used other than by indexing (its address taken or passed on): it cannot be
        moved to flash by this rewrite.
    """
    names = _ARRAY.findall(source)
    out = _ARRAY.sub(r"static const float \1[\2] CP_ROM = {", source)
    for name, _ in names:
        read = re.compile(rf"\b{name}\[([^\]\[]+)\]")
        head, sep, tail = out.partition(f"{name}[")  # the declaration stays as it is
        decl_end = tail.index("\n")
        body = tail[decl_end:]
        body = read.sub(rf"CP_LDF({name}[\1])", body)
        if re.search(rf"\b{name}\b(?!\[)", body.replace(f"CP_LDF({name}[", "")):
            raise ExportError(f"{name}: a table used other than by index cannot be placed in flash")
        out = head + sep + tail[:decl_end] + body
    include = "#include <string.h>\n"
    return out.replace(include, include + "\n" + _PRELUDE, 1) if names else out


def avr_sources(sources: dict[str, str]) -> dict[str, str]:
    """The C export ``sources`` (``{file name: text}``) for an AVR target: tables in flash."""
    out = dict(sources)
    out[SOURCE_NAME] = flash_source(sources[SOURCE_NAME])
    out[HEADER_NAME] = sources[HEADER_NAME].replace(
        " * Computes in",
        " * AVR target: weights in flash (PROGMEM), read with pgm_read_*.\n * Computes in",
        1,
    )
    return out


@dataclass(frozen=True)
class Footprint:
    """What a policy needs on a board, bytes: tables in flash, code (an estimate), RAM."""

    tables: int
    code: int
    ram: int

    @property
    def flash(self) -> int:
        """Tables and code."""
        return self.tables + self.code


_CODE_BYTES = {"lqr": 640, "pid": 900, "energy-lqr": 1_800, "linear": 400, "mlp": 800}
"""Code of each law with its entry points, bytes (avr-gcc 5.4 -Os: measured 592 for lqr, 874 for
pid, 772 for a float MLP, rounded up; the soft-float routines are counted in
:data:`FIRMWARE_FLASH_RESERVE`)."""
_QUANTIZED_CODE_BYTES = 1_800
"""Code of an integer MLP (the unrolled input scaling, the loops, the requantisation): measured
1,498 (int8) and 1,504 (q15) bytes for 4-64-64-2, 1,696 for the 10-input q15, rounded up."""


def policy_footprint(desc: dict[str, Any], quantized: dict[str, Any] | None = None) -> Footprint:
    """The flash and RAM that the policy of description ``desc`` needs on an AVR.

    ``quantized``: the law of :func:`cartpole_lab.export.quantize.quantize_mlp` when the weights
    are stored as integers (then 1 or 2 bytes a weight and 4 a bias, not 4 each).
    """
    law = desc["law"]
    kind = law["type"]
    tables = 0
    if kind in ("lqr", "linear"):  # the tables the C writer emits
        tables += 4 * _count(law["K" if kind == "lqr" else "W"])
    if kind == "energy-lqr":
        tables += 4 * (_count(law["lqr"]["K"]) + _count(law["lqr"]["P"]))
    ram = 16 + 4 * 4  # the caller's state and the observation
    if kind == "mlp":
        sizes = law["sizes"]
        if quantized is None:
            tables += 4 * sum(a * b + b for a, b in itertools.pairwise(sizes))
            ram += 2 * 4 * max(sizes)
        else:
            tables += quantized_table_bytes(quantized)
            width = 1 if quantized["scheme"] == "int8" else 2
            ram += 2 * width * max(sizes) + 4 * max(sizes)
    if desc["adapter"] is not None:
        tables += 4 * len(desc["adapter"]["forces"])
    code = _QUANTIZED_CODE_BYTES if quantized is not None else _CODE_BYTES[kind]
    return Footprint(tables=tables, code=code, ram=ram)


def quantized_table_bytes(quantized: dict[str, Any]) -> int:
    """Bytes of a quantised network's tables in flash (weights, biases, per-layer factors)."""
    width = 1 if quantized["scheme"] == "int8" else 2
    total = 0
    for layer in quantized["layers"]:
        total += width * _count(layer["W"]) + 4 * len(layer["b"]) + 4
    return total


def _count(values: Any) -> int:
    if isinstance(values, (list, tuple)):
        return sum(_count(v) for v in values)
    return 1


def check_fits(desc: dict[str, Any], board_name: str, quantized: dict[str, Any] | None = None) -> Footprint:
    """The policy's :class:`Footprint`; :class:`PolicyTooLargeError` when it exceeds the board's
    flash (program flash less :data:`FIRMWARE_FLASH_RESERVE`) or RAM (less
    :data:`FIRMWARE_RAM_RESERVE`)."""
    b = board(board_name)
    need = policy_footprint(desc, quantized)
    flash_budget = b.program_flash - FIRMWARE_FLASH_RESERVE
    ram_budget = b.ram - FIRMWARE_RAM_RESERVE
    if need.flash > flash_budget:
        raise PolicyTooLargeError(
            f"{desc['name']}: needs {need.flash:,} B of flash, more than the {b.name}'s {flash_budget:,} B "
            f"for a policy ({b.program_flash:,} B of program flash less {FIRMWARE_FLASH_RESERVE:,} B "
            "kept for the rig firmware); try smaller hidden layers or --quantize int8"
        )
    if need.ram > ram_budget:
        raise PolicyTooLargeError(
            f"{desc['name']}: needs {need.ram:,} B of RAM, more than the {b.name}'s {ram_budget:,} B for a "
            f"policy ({b.ram:,} B less {FIRMWARE_RAM_RESERVE:,} B kept for the rig firmware)"
        )
    return need


def export_sources(
    desc: dict[str, Any],
    *,
    target: str = "host",
    quantize: str | None = None,
    calibration: Any = None,
) -> tuple[dict[str, str], dict[str, Any] | None]:
    """The C export of ``desc`` for ``target`` (``host`` or ``avr``), its network's weights as
    integers with ``quantize`` (``int8`` or ``q15``, calibrated on the observations
    ``calibration``; see :mod:`cartpole_lab.export.quantize`); ``(sources, integer law or None)``.

    Raises
    ------
    ExportError
        An unknown target or scheme, ``quantize`` for a law that is not a network, or no
        calibration for it.
    """
    if target not in TARGETS:
        raise ExportError(f"--target: expected one of {', '.join(TARGETS)}, got {target!r}")
    qlaw = None
    if quantize is not None:
        if calibration is None:
            raise ExportError("--quantize: the activation ranges need calibration observations")
        qlaw = quantize_mlp(desc["law"], quantize, calibration)
        bits = (
            "8-bit weights and activations, per-layer scales"
            if quantize == "int8"
            else ("Q15 fixed point: 16-bit weights and activations, power-of-two scales")
        )
        notes = (f"Quantised ({quantize}): {bits}; integer sums (int32), argmax over them.",)
        sources = c_sources(desc, law_source=quantized_law_source(qlaw), notes=notes)
    else:
        sources = c_sources(desc)
    if target == "avr":
        sources = avr_sources(sources)
    return sources, qlaw
