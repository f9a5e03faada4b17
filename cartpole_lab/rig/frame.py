"""The serial frame shared by the host (:class:`~cartpole_lab.rig.serial_plant.SerialPlant`) and a rig.

Byte by byte (all multi-byte fields little-endian; see ``docs/hardware.md``)::

    0      0xAA        sync 1
    1      0x55        sync 2
    2      type        0x01 COMMAND, 0x02 STATE, 0x03 RESET, 0x04 STOP
    3..4   seq         uint16, the host's sequence number (a STATE echoes the command's)
    5      length      payload bytes n, a multiple of 4, at most 64
    6..    payload     n / 4 IEEE-754 float32 values
    6+n    crc         uint16, CRC-16/CCITT (poly 0x1021, init 0xFFFF, no reflection, no final
                       XOR) of bytes 2 .. 5+n (type, seq, length, payload)

The CRC is :func:`binascii.crc_hqx` with initial value 0xFFFF (the standard library's CRC-CCITT).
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
TYPES = {COMMAND: "COMMAND", STATE: "STATE", RESET: "RESET", STOP: "STOP"}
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
