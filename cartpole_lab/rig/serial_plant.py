"""A rig behind a serial line (pyserial), speaking the frame of :mod:`cartpole_lab.rig.frame`.

The exchange is lock-step: before its first ``RESET`` the host sends ``HELLO`` (payload
``[protocol version, rate Hz]``), and a version-2 rig answers ``INFO`` (its version, the rate it
adopted, its watchdog, force and track limits); a version-1 rig does not answer and the host goes
on without. The host sends ``RESET`` (payload: the start state, or empty for the rig's own), the
rig answers ``STATE`` with the same sequence number (payload ``[t, x, x_dot, theta, theta_dot]``,
``t`` the rig's time in seconds since the reset). Each loop step the host sends ``COMMAND`` with
the next sequence number (payload ``[force]``); the rig applies it and answers ``STATE`` with that
number. A command the rig has already applied (the same number again) is answered with the same
``STATE`` without applying it again, so the host may resend a command whose answer was lost.
``STOP`` (no payload) sets the force to zero, latched until the next ``RESET``, and is answered
with ``STATE`` of its sequence number; it is resent like any request until it is answered. A rig
that refuses a request (stopped, in fault: e-stop, limit switch, watchdog) answers ``STATUS``;
the host reports it as a :class:`~cartpole_lab.rig.plant.PlantError` naming the faults.

The waits are sized from the loop's rate (:func:`link_defaults`): each answer is waited for a
tenth of the period, and the resends of one request fit within the period; a frame that fails its
CRC during the wait is taken for the damaged answer and the request is resent at once.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
from types import FrameType
from typing import Any

import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.rig.frame import (
    COMMAND,
    HELLO,
    INFO,
    PROTOCOL_VERSION,
    QUERY,
    RESET,
    STATE,
    STATUS,
    STOP,
    Frame,
    FrameDecoder,
    decode_info,
    decode_status,
    encode,
)
from cartpole_lab.rig.plant import PlantError, PlantTimeout, Reading

logger = logging.getLogger(__name__)

MIN_TIMEOUT = 0.001
"""The shortest wait for one answer, s (a pty or a USB-serial adapter with its latency timer at 1 ms)."""

HANDSHAKE_TIMEOUT = 0.05
"""Wait for the answer to ``HELLO``, s (three tries; a version-1 rig never answers)."""


def link_defaults(rate_hz: float) -> tuple[float, int]:
    """``(timeout, retries)`` for a loop at ``rate_hz``: a tenth of the period per answer (1 to 20 ms),
    and as many resends as fit within the period (at least 2).

    At 50 Hz: 2 ms and 9 resends, so one step gives up after 20 ms, its whole period. A timeout
    that equals the period faults at the first lost answer; one well under it resends in time.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"rate_hz: expected a positive rate, got {rate_hz!r}")
    period = 1.0 / rate_hz
    timeout = min(max(period / 10.0, MIN_TIMEOUT), 0.02)
    retries = max(2, round(period / timeout) - 1)
    return timeout, retries


def _describe_refusal(values: tuple[float, ...]) -> str:
    try:
        status = decode_status(values)
    except ValueError:
        return "refused (a malformed STATUS)"
    faults = status["faults"]
    why = f"mode {status['mode']}" + (f", faults: {', '.join(faults)}" if faults else "")  # type: ignore[arg-type]
    if status["mode"] == "stopped":
        why += " (STOP latches until RESET)"
    return why


class SerialPlant:
    """The host side of the serial rig.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyUSB0``, ``/dev/pts/3``) or a pyserial URL.
    baudrate : int
        Line speed (ignored by pseudo-terminals).
    timeout : float, optional
        Seconds to wait for each answer before resending the request (default: from ``rate_hz``,
        :func:`link_defaults`).
    retries : int, optional
        Resends of one request before :class:`PlantTimeout` (default: from ``rate_hz``).
    link : object, optional
        An open pyserial-like object (``read``, ``write``, ``in_waiting``, ``close``) instead of
        opening ``port``.
    rate_hz : float
        The loop's rate: sizes the waits and is sent in ``HELLO``.
    handshake : bool
        Send ``HELLO`` before the first ``RESET`` (a rig that does not answer is taken as protocol
        version 1); ``False`` never sends it.
    max_lost_steps : int
        A ``COMMAND`` unanswered after all its tries is a *lost step*: the loop goes on with the
        last state (the rig holds the last force; its watchdog bounds how long) and the loss is
        counted; this many lost steps in a row are tolerated, one more is :class:`PlantTimeout`.
        (2: with the defaults at 50 Hz the host gives up after 60 ms, within the rig's 100 ms
        watchdog.)
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 115200,
        timeout: float | None = None,
        retries: int | None = None,
        link: Any = None,
        rate_hz: float = 50.0,
        handshake: bool = True,
        max_lost_steps: int = 2,
    ) -> None:
        default_timeout, default_retries = link_defaults(rate_hz)
        timeout = default_timeout if timeout is None else timeout
        retries = default_retries if retries is None else retries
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
        self.rate_hz = float(rate_hz)
        self.handshake = bool(handshake)
        self.max_lost_steps = int(max_lost_steps)
        self.lost_steps = 0
        self._lost_in_a_row = 0
        self.info: dict[str, float] | None = None
        """The rig's INFO (its answer to HELLO), ``None`` before it or for a version-1 rig."""
        self._greeted = False
        self._running = False  # a RESET answered and no STOP sent since
        self._reading: Reading | None = None
        self._previous_sigterm: Any = None

    def _send(self, data: bytes) -> None:
        try:
            self.link.write(data)
            flush = getattr(self.link, "flush", None)
            if flush is not None:
                flush()
        except OSError as exc:
            raise PlantError(f"{self.port}: write failed ({exc})") from None

    def _exchange(
        self,
        request: bytes,
        seq: int,
        what: str,
        answers: tuple[int, ...] = (STATE, STATUS),
        timeout: float | None = None,
        retries: int | None = None,
    ) -> Frame:
        wait = self.timeout if timeout is None else timeout
        tries = (self.retries if retries is None else retries) + 1
        for attempt in range(tries):
            if attempt:
                self.resends += 1
                logger.debug("%s: resending %s seq %d (try %d)", self.port, what, seq, attempt + 1)
            self._send(request)
            deadline = time.monotonic() + wait
            damaged = self.decoder.crc_errors
            while True:
                # read before looking at the clock: a host descheduled past the deadline still
                # finds the answer that arrived meanwhile
                try:
                    data = self.link.read(max(1, getattr(self.link, "in_waiting", 0) or 0))
                except OSError as exc:
                    raise PlantError(f"{self.port}: read failed ({exc})") from None
                for frame in self.decoder.feed(data) if data else ():
                    if frame.type in answers and frame.seq == seq:
                        if frame.type == STATE and len(frame.values) != 5:
                            continue
                        return frame
                if time.monotonic() >= deadline or self.decoder.crc_errors != damaged:
                    break  # a frame that failed its CRC was (most likely) this answer: resend at once
        raise PlantTimeout(
            f"rig at {self.port} did not answer {what} seq {seq} ({tries} tries of {wait * 1e3:g} ms)"
        )

    def _state(self, frame: Frame, what: str) -> Reading:
        if frame.type != STATE:
            raise PlantError(
                f"rig at {self.port} refused {what} seq {frame.seq}: {_describe_refusal(frame.values)}"
            )
        self._reading = Reading(frame.values[0], np.array(frame.values[1:], dtype=np.float64))
        return self._reading

    def hello(self) -> dict[str, float] | None:
        """Send ``HELLO`` ``[version, rate]``; the rig's INFO, or ``None`` when it does not answer
        (protocol version 1). Refuses (:class:`PlantError`) a rig that did not adopt the rate or
        whose watchdog is shorter than two periods (0: it has none)."""
        self.seq = (self.seq + 1) & 0xFFFF
        request = encode(HELLO, self.seq, (float(PROTOCOL_VERSION), self.rate_hz))
        self._greeted = True
        try:
            frame = self._exchange(request, self.seq, "HELLO", (INFO,), HANDSHAKE_TIMEOUT, 2)
        except PlantTimeout:
            logger.info("%s: no answer to HELLO: a protocol version 1 rig", self.port)
            self.info = None
            return None
        try:
            info = decode_info(frame.values)
        except ValueError as exc:
            raise PlantError(f"rig at {self.port}: {exc}") from None
        if abs(info["rate_hz"] - self.rate_hz) > 1e-3 * self.rate_hz:
            raise PlantError(
                f"rig at {self.port} runs at {info['rate_hz']:g} Hz, not the loop's {self.rate_hz:g} Hz "
                f"(its maximum: {info['max_rate_hz']:g} Hz)"
            )
        if 0 < info["watchdog_s"] < 2.0 / self.rate_hz:  # 0: the rig has no watchdog
            raise PlantError(
                f"rig at {self.port}: its watchdog ({info['watchdog_s'] * 1e3:g} ms) is shorter than two "
                f"periods of {1e3 / self.rate_hz:g} ms"
            )
        self.info = info
        return info

    def query(self) -> dict[str, object]:
        """Send ``QUERY``; the rig's STATUS (:func:`~cartpole_lab.rig.frame.decode_status`)."""
        self.seq = (self.seq + 1) & 0xFFFF
        frame = self._exchange(encode(QUERY, self.seq), self.seq, "QUERY", (STATUS,))
        return decode_status(frame.values)

    def _hook_sigterm(self) -> None:
        """While a run is on: SIGTERM (default action: die at once) raises ``SystemExit`` so that the
        loop's ``finally`` sends STOP. Only from the main thread, and only over the default action."""
        if self._previous_sigterm is not None or threading.current_thread() is not threading.main_thread():
            return
        if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
            return

        def terminate(signum: int, frame: FrameType | None) -> None:
            raise SystemExit(128 + signum)

        self._previous_sigterm = signal.signal(signal.SIGTERM, terminate)

    def _unhook_sigterm(self) -> None:
        if self._previous_sigterm is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self._previous_sigterm)
        self._previous_sigterm = None

    def reset(self, state: np.ndarray | None = None) -> Reading:
        """Send ``HELLO`` once, then ``RESET`` (with ``state`` if given); the rig's first state.

        A rig that refuses the reset (a fault input active: e-stop, a limit switch) raises
        :class:`PlantError` naming it."""
        if self.handshake and not self._greeted:
            self.hello()
        self.seq = 0
        values = () if state is None else tuple(float(v) for v in np.asarray(state).reshape(4))
        reading = self._state(self._exchange(encode(RESET, 0, values), 0, "RESET"), "RESET")
        self._running = True
        self._hook_sigterm()
        return reading

    def read(self) -> Reading:
        """The state the rig last reported."""
        if self._reading is None:
            raise PlantError(f"{self.port}: no state yet (call reset)")
        return self._reading

    def apply(self, force: float) -> float:
        """Send ``COMMAND``, wait for the rig's state; returns ``force`` (the host cannot know more).

        A rig that refuses it (stopped, in fault) raises :class:`PlantError` naming why; an
        unanswered one is a lost step (see ``max_lost_steps``)."""
        self.seq = (self.seq + 1) & 0xFFFF
        try:
            frame = self._exchange(encode(COMMAND, self.seq, (float(force),)), self.seq, "COMMAND")
        except PlantTimeout as exc:
            self.lost_steps += 1
            self._lost_in_a_row += 1
            if self._lost_in_a_row > self.max_lost_steps:
                raise PlantTimeout(f"{exc}, {self._lost_in_a_row} steps in a row") from None
            logger.debug("%s: step lost (%s)", self.port, exc)
            return float(force)
        self._lost_in_a_row = 0
        self._state(frame, "COMMAND")
        return float(force)

    def stop(self) -> None:
        """Send ``STOP`` (zero force, latched until ``RESET``) until the rig acknowledges it; a rig
        that never does is reported as :class:`PlantTimeout` (it has still been sent ``retries + 1``
        times)."""
        self.seq = (self.seq + 1) & 0xFFFF
        self._running = False
        self._exchange(encode(STOP, self.seq), self.seq, "STOP")

    def stats(self) -> dict[str, int]:
        """Link statistics: requests resent, steps lost (no answer after every try), frames with a
        bad CRC, bytes discarded while resynchronising."""
        return {
            "resends": self.resends,
            "lost_steps": self.lost_steps,
            "crc_errors": self.decoder.crc_errors,
            "discarded_bytes": self.decoder.discarded,
        }

    def close(self) -> None:
        """Send ``STOP`` if a run is still on (best effort), then close the serial port."""
        try:
            if self._running:
                try:
                    self.stop()
                except PlantError as exc:
                    logger.warning("%s: STOP at close not acknowledged: %s", self.port, exc)
            try:
                self.link.close()
            except OSError:  # pragma: no cover
                pass
        finally:
            self._unhook_sigterm()
