"""A rig behind a serial line (pyserial), speaking the frame of :mod:`cartpole_lab.rig.frame`.

The exchange is lock-step: the host sends ``RESET`` (payload: the start state, or empty for the
rig's own), the rig answers ``STATE`` with the same sequence number (payload ``[t, x, x_dot,
theta, theta_dot]``, ``t`` the rig's time in seconds since the reset). Each loop step the host
sends ``COMMAND`` with the next sequence number (payload ``[force]``); the rig applies it for
one period and answers ``STATE`` with that number. A command the rig has already applied (the
same number again) is answered with the same ``STATE`` without stepping, so the host may resend a
command whose answer was lost. ``STOP`` (no payload) sets the force to zero and is answered with
``STATE`` of its sequence number; it is resent like any request until it is answered.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from cartpole_lab.rig.frame import COMMAND, RESET, STATE, STOP, FrameDecoder, encode
from cartpole_lab.rig.plant import PlantError, PlantTimeout, Reading

logger = logging.getLogger(__name__)


class SerialPlant:
    """The host side of the serial rig.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyUSB0``, ``/dev/pts/3``) or a pyserial URL.
    baudrate : int
        Line speed (ignored by pseudo-terminals).
    timeout : float
        Seconds to wait for each answer before resending the request.
    retries : int
        Resends of one request before :class:`PlantTimeout`.
    link : object, optional
        An open pyserial-like object (``read``, ``write``, ``in_waiting``, ``close``) instead of
        opening ``port``.
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 115200,
        timeout: float = 0.02,
        retries: int = 3,
        link: Any = None,
    ) -> None:
        if link is None:
            try:
                import serial
            except ModuleNotFoundError:  # pragma: no cover - pyserial is a dependency
                raise PlantError("the serial plant needs pyserial (pip install pyserial)") from None
            try:
                link = serial.serial_for_url(port, baudrate=baudrate, timeout=min(timeout, 0.01))
            except (serial.SerialException, OSError, ValueError) as exc:
                raise PlantError(f"cannot open serial port {port}: {exc}") from None
        self.port = port
        self.link = link
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.decoder = FrameDecoder()
        self.seq = 0
        self.resends = 0
        self._reading: Reading | None = None

    def _send(self, data: bytes) -> None:
        try:
            self.link.write(data)
            flush = getattr(self.link, "flush", None)
            if flush is not None:
                flush()
        except OSError as exc:
            raise PlantError(f"{self.port}: write failed ({exc})") from None

    def _exchange(self, request: bytes, seq: int, what: str) -> Reading:
        for attempt in range(self.retries + 1):
            if attempt:
                self.resends += 1
                logger.debug("%s: resending %s seq %d (try %d)", self.port, what, seq, attempt + 1)
            self._send(request)
            deadline = time.monotonic() + self.timeout
            while time.monotonic() < deadline:
                try:
                    data = self.link.read(max(1, getattr(self.link, "in_waiting", 0) or 0))
                except OSError as exc:
                    raise PlantError(f"{self.port}: read failed ({exc})") from None
                if not data:
                    continue
                for frame in self.decoder.feed(data):
                    if frame.type == STATE and frame.seq == seq and len(frame.values) == 5:
                        self._reading = Reading(frame.values[0], np.array(frame.values[1:], dtype=np.float64))
                        return self._reading
        raise PlantTimeout(
            f"rig at {self.port} did not answer {what} seq {seq} "
            f"({self.retries + 1} tries of {self.timeout * 1e3:g} ms)"
        )

    def reset(self, state: np.ndarray | None = None) -> Reading:
        """Send ``RESET`` (with ``state`` if given) and return the rig's first state."""
        self.seq = 0
        values = () if state is None else tuple(float(v) for v in np.asarray(state).reshape(4))
        return self._exchange(encode(RESET, 0, values), 0, "RESET")

    def read(self) -> Reading:
        """The state the rig last reported."""
        if self._reading is None:
            raise PlantError(f"{self.port}: no state yet (call reset)")
        return self._reading

    def apply(self, force: float) -> float:
        """Send ``COMMAND``, wait for the rig's next state; returns ``force`` (the host cannot know more)."""
        self.seq = (self.seq + 1) & 0xFFFF
        self._exchange(encode(COMMAND, self.seq, (float(force),)), self.seq, "COMMAND")
        return float(force)

    def stop(self) -> None:
        """Send ``STOP`` (zero force) until the rig acknowledges it; a rig that never does is
        reported as :class:`PlantTimeout` (it has still been sent ``retries + 1`` times)."""
        self.seq = (self.seq + 1) & 0xFFFF
        self._exchange(encode(STOP, self.seq), self.seq, "STOP")

    def stats(self) -> dict[str, int]:
        """Link statistics: requests resent, frames with a bad CRC, bytes discarded while resynchronising."""
        return {
            "resends": self.resends,
            "crc_errors": self.decoder.crc_errors,
            "discarded_bytes": self.decoder.discarded,
        }

    def close(self) -> None:
        """Close the serial port."""
        try:
            self.link.close()
        except OSError:  # pragma: no cover
            pass
