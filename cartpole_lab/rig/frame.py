"""The serial frame shared by the host (:class:`~cartpole_lab.rig.serial_plant.SerialPlant`) and a rig.

Byte by byte (all multi-byte fields little-endian; see ``docs/hardware.md``)::

    0      0xAA        sync 1
    1      0x55        sync 2
    2      type        0x01 COMMAND, 0x02 STATE, 0x03 RESET, 0x04 STOP (protocol version 1);
                       0x05 HELLO, 0x06 INFO, 0x07 QUERY, 0x08 STATUS (version 2)
    3..4   seq         uint16, the host's sequence number (a STATE echoes the command's)
    5      length      payload bytes n, a multiple of 4, at most 64
    6..    payload     n / 4 IEEE-754 float32 values
    6+n    crc         uint16, CRC-16/CCITT (poly 0x1021, init 0xFFFF, no reflection, no final
                       XOR) of bytes 2 .. 5+n (type, seq, length, payload)

The CRC is :func:`binascii.crc_hqx` with initial value 0xFFFF (the standard library's CRC-CCITT).
The reference firmware's C implementation is ``firmware/core/cp_frame.c``; the payload layouts of
INFO and STATUS are :data:`INFO_FIELDS` and :data:`STATUS_FIELDS`.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

SYNC = b"\xaa\x55"
COMMAND = 0x01
STATE = 0x02
RESET = 0x03
STOP = 0x04
HELLO = 0x05
INFO = 0x06
QUERY = 0x07
STATUS = 0x08
TYPES = {
    COMMAND: "COMMAND",
    STATE: "STATE",
    RESET: "RESET",
    STOP: "STOP",
    HELLO: "HELLO",
    INFO: "INFO",
    QUERY: "QUERY",
    STATUS: "STATUS",
}
PROTOCOL_VERSION = 2
"""The protocol this host speaks: 1 (COMMAND, STATE, RESET, STOP) plus the handshake and status frames."""

INFO_FIELDS: tuple[str, ...] = (
    "version",
    "rate_hz",
    "watchdog_s",
    "force_limit_N",
    "track_limit_m",
    "max_rate_hz",
)
"""The payload of INFO, the rig's answer to HELLO."""

STATUS_FIELDS: tuple[str, ...] = (
    "t",
    "x",
    "x_dot",
    "theta",
    "theta_dot",
    "force_N",
    "mode",
    "faults",
    "inputs",
    "crc_errors",
    "bad_frames",
    "commands",
    "watchdog_trips",
    "t_last_command",
)
"""The payload of STATUS, the rig's answer to QUERY, to a refused request, and its fault report."""

MODES = {0: "idle", 1: "run", 2: "stopped", 3: "fault"}
"""STATUS ``mode`` values."""

FAULTS = {0x01: "e-stop", 0x02: "limit switch -x", 0x04: "limit switch +x", 0x08: "watchdog"}
"""STATUS ``faults`` and ``inputs`` bits."""
MAX_PAYLOAD = 64
HEADER_SIZE = 6
CRC_SIZE = 2
CRC_INIT = 0xFFFF


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data``: poly 0x1021, init 0xFFFF, not reflected (``123456789`` -> 0x29B1)."""
    return binascii.crc_hqx(data, CRC_INIT)


@dataclass(frozen=True)
class Frame:
    """A decoded frame: its type, sequence number and float32 payload."""

    type: int
    seq: int
    values: tuple[float, ...]


def encode(frame_type: int, seq: int, values: tuple[float, ...] | list[float] = ()) -> bytes:
    """The bytes of one frame."""
    if frame_type not in TYPES:
        raise ValueError(f"frame type: expected one of {sorted(TYPES)}, got {frame_type!r}")
    if len(values) * 4 > MAX_PAYLOAD:
        raise ValueError(f"payload: at most {MAX_PAYLOAD // 4} floats, got {len(values)}")
    body = struct.pack("<BHB", frame_type, seq & 0xFFFF, 4 * len(values))
    body += struct.pack(f"<{len(values)}f", *values)
    return SYNC + body + struct.pack("<H", crc16_ccitt(body))


def decode_status(values: tuple[float, ...]) -> dict[str, object]:
    """A STATUS payload as a ``dict`` of :data:`STATUS_FIELDS`, with ``mode`` and ``faults`` named.

    ``mode`` becomes its name (:data:`MODES`), ``faults`` and ``inputs`` the list of their bits'
    names (:data:`FAULTS`), the counters ``int``; a payload of another length raises ``ValueError``.
    """
    if len(values) != len(STATUS_FIELDS):
        raise ValueError(f"STATUS: expected {len(STATUS_FIELDS)} values, got {len(values)}")
    out: dict[str, object] = dict(zip(STATUS_FIELDS, values, strict=True))
    out["mode"] = MODES.get(int(values[6]), f"unknown {values[6]:g}")
    for name in ("faults", "inputs"):
        bits = int(out[name])  # type: ignore[call-overload]
        out[name] = [label for bit, label in FAULTS.items() if bits & bit]
    for name in ("crc_errors", "bad_frames", "commands", "watchdog_trips"):
        out[name] = int(out[name])  # type: ignore[call-overload]
    return out


def decode_info(values: tuple[float, ...]) -> dict[str, float]:
    """An INFO payload as a ``dict`` of :data:`INFO_FIELDS` (a longer payload's extra values ignored)."""
    if len(values) < len(INFO_FIELDS):
        raise ValueError(f"INFO: expected {len(INFO_FIELDS)} values, got {len(values)}")
    return dict(zip(INFO_FIELDS, values[: len(INFO_FIELDS)], strict=True))


class FrameDecoder:
    """Frames from a byte stream that may lose, corrupt or insert bytes.

    :meth:`feed` buffers bytes and returns every complete frame whose CRC matches. On a bad
    header or a CRC mismatch it drops one byte and searches for the next sync pair
    (resynchronisation); :attr:`discarded` and :attr:`crc_errors` count what was lost.
    """

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.discarded = 0
        self.crc_errors = 0

    def feed(self, data: bytes) -> list[Frame]:
        """Add ``data`` and return the frames it completes."""
        buf = self.buffer
        buf.extend(data)
        frames: list[Frame] = []
        while True:
            i = buf.find(SYNC)
            if i < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                self.discarded += len(buf) - keep
                del buf[: len(buf) - keep]
                return frames
            if i:
                self.discarded += i
                del buf[:i]
            if len(buf) < HEADER_SIZE:
                return frames
            frame_type, seq, length = struct.unpack_from("<BHB", buf, 2)
            if frame_type not in TYPES or length % 4 or length > MAX_PAYLOAD:
                self.discarded += 1
                del buf[:1]
                continue
            total = HEADER_SIZE + length + CRC_SIZE
            if len(buf) < total:
                return frames
            body = bytes(buf[2 : HEADER_SIZE + length])
            (crc,) = struct.unpack_from("<H", buf, HEADER_SIZE + length)
            if crc != crc16_ccitt(body):
                self.crc_errors += 1
                self.discarded += 1
                del buf[:1]
                continue
            values = struct.unpack_from(f"<{length // 4}f", buf, HEADER_SIZE)
            frames.append(Frame(frame_type, seq, tuple(float(v) for v in values)))
            del buf[:total]
