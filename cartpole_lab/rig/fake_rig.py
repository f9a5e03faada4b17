"""A simulated rig behind a pseudo-terminal: the serial protocol's other end, for tests and demos.

:class:`FakeRig` answers the frames of :mod:`cartpole_lab.rig.frame` with a
:class:`~cartpole_lab.rig.plant.SimulatedPlant`, and can misbehave on purpose
(:class:`LinkFaults`): drop bytes, corrupt frames, insert garbage between frames, or go silent
after a number of commands. :func:`open_pty` gives the device path a host opens.

It speaks protocol version 2 as the reference firmware (``firmware/core/cp_rig.c``) does: HELLO
and INFO, QUERY and STATUS, STOP latched until RESET, and, with a real-time plant, the watchdog
(no COMMAND for ``watchdog`` s: zero force, fault until RESET). Its plant decides its time: a
real-time :class:`SimulatedPlant` moves on between commands (a command applies when it arrives
and is answered with the state then); a simulated-time one steps one period per command.
"""

from __future__ import annotations

import logging
import os
import select
import threading
import time
import tty
from dataclasses import dataclass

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
    encode,
)
from cartpole_lab.rig.plant import PlantError, Reading, SimulatedPlant

MODE_IDLE, MODE_RUN, MODE_STOPPED, MODE_FAULT = 0, 1, 2, 3
FAULT_WATCHDOG = 0x08

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinkFaults:
    """Deliberate faults of the rig's transmissions (all off by default).

    Parameters
    ----------
    drop_bytes : float
        Probability that each transmitted byte is lost.
    corrupt_frames : float
        Probability that a frame has one bit flipped.
    garbage : float
        Probability that 1 to 8 random bytes precede a frame.
    silent_after : int or None
        Stop answering after this many commands (the rig "hangs").
    """

    drop_bytes: float = 0.0
    corrupt_frames: float = 0.0
    garbage: float = 0.0
    silent_after: int | None = None

    def __post_init__(self) -> None:
        for name in ("drop_bytes", "corrupt_frames", "garbage"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{name}: expected a probability in [0, 1], got {value!r}")
        if self.silent_after is not None and self.silent_after < 0:
            raise ConfigError(
                f"silent_after: expected a non-negative number of commands, got {self.silent_after!r}"
            )


def open_pty() -> tuple[int, int, str]:
    """A raw pseudo-terminal: ``(master_fd, slave_fd, slave_path)``; the rig keeps both open."""
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    return master, slave, os.ttyname(slave)


class FakeRig:
    """Serve one simulated rig on file descriptor ``fd`` (the master side of a pty).

    Parameters
    ----------
    plant : SimulatedPlant
        The rig's physics and effects.
    fd : int
        Read and written with ``os.read`` / ``os.write``.
    faults : LinkFaults, optional
        Deliberate transmission faults.
    seed : int
        Seed of the faults' generator.
    end_stop : float or None
        The track's end stops at ``+-end_stop`` m: a cart that reaches one *crashes* (a logged
        error, counted in :attr:`crashes`): it stops dead at the stop, the pole keeps its motion.
    """

    def __init__(
        self,
        plant: SimulatedPlant,
        fd: int,
        faults: LinkFaults | None = None,
        seed: int = 0,
        end_stop: float | None = None,
        watchdog: float | None = None,
        force_limit: float = 10.0,
        track_limit: float = 2.4,
    ) -> None:
        if end_stop is not None and not (np.isfinite(end_stop) and end_stop > 0):
            raise ConfigError(f"end_stop: expected a positive number of metres, got {end_stop!r}")
        self.end_stop = end_stop
        self.crashes = 0
        self.plant = plant
        self.fd = fd
        self.faults = faults or LinkFaults()
        self.rng = np.random.default_rng(seed)
        self.decoder = FrameDecoder()
        self.commands = 0
        self.last_seq: int | None = None
        self.last_reply = b""
        self.stopped = False
        self.stops = 0
        self.steps = 0
        self.rate_hz = 1.0 / plant.dt
        realtime = bool(getattr(plant, "realtime", False))
        if watchdog is None:
            watchdog = max(5.0 / self.rate_hz, 0.05) if realtime else 0.0
        self.watchdog = float(watchdog)
        """Seconds without a COMMAND that fault a running rig (0: no watchdog)."""
        self.force_limit = float(force_limit)
        self.track_limit = float(track_limit)
        self.mode = MODE_IDLE
        self.fault_bits = 0
        self.bad_frames = 0
        self.watchdog_trips = 0
        self.force = 0.0
        self._t_reset = self._t_command = time.monotonic()

    def _transmit(self, frame: bytes) -> None:
        f = self.faults
        data = bytearray(frame)
        if f.corrupt_frames and self.rng.random() < f.corrupt_frames:
            i = int(self.rng.integers(len(data)))
            data[i] ^= 1 << int(self.rng.integers(8))
        if f.drop_bytes:
            keep = self.rng.random(len(data)) >= f.drop_bytes
            data = bytearray(b for b, k in zip(data, keep, strict=True) if k)
        if f.garbage and self.rng.random() < f.garbage:
            data = (
                bytearray(self.rng.integers(0, 256, int(self.rng.integers(1, 9)), dtype=np.uint8).tobytes())
                + data
            )
        if data:
            os.write(self.fd, bytes(data))

    def _state_frame(self, seq: int, reading: Reading) -> bytes:
        return encode(STATE, seq, (reading.timestamp, *(float(v) for v in reading.obs)))

    def status_values(self) -> tuple[float, ...]:
        """The payload of a STATUS frame now (:data:`~cartpole_lab.rig.frame.STATUS_FIELDS`)."""
        reading = self._reading_now()
        return (
            reading.timestamp,
            *(float(v) for v in reading.obs),
            self.force,
            float(self.mode),
            float(self.fault_bits),
            0.0,
            float(self.decoder.crc_errors),
            float(self.bad_frames),
            float(self.commands),
            float(self.watchdog_trips),
            self._t_command - self._t_reset,
        )

    def _reading_now(self) -> Reading:
        try:
            return self.plant.read()
        except PlantError:  # never reset: a rig at rest
            return Reading(0.0, np.zeros(4))

    def _silent(self) -> bool:
        silent = self.faults.silent_after
        return silent is not None and self.commands > silent

    def poll(self) -> None:
        """The watchdog: a running rig that has had no COMMAND for :attr:`watchdog` s faults."""
        if self.mode == MODE_RUN and self.watchdog and time.monotonic() - self._t_command > self.watchdog:
            self.plant.stop()
            self.force = 0.0
            self.mode = MODE_FAULT
            self.fault_bits |= FAULT_WATCHDOG
            self.watchdog_trips += 1
            logger.info("fake rig: watchdog, no command for %g s: zero force", self.watchdog)
            self._transmit(encode(STATUS, self.last_seq or 0, self.status_values()))

    def _on_reset(self, frame: Frame) -> None:
        if len(frame.values) not in (0, 4):
            self.bad_frames += 1
            return
        state = np.array(frame.values) if len(frame.values) == 4 else None
        reading = self.plant.reset(state)
        self.commands = 0
        self.stopped = False
        self.mode = MODE_RUN
        self.fault_bits = 0
        self.force = 0.0
        self._t_reset = self._t_command = time.monotonic()
        self.last_seq = frame.seq
        self.last_reply = self._state_frame(frame.seq, reading)
        self._transmit(self.last_reply)

    def _on_command(self, frame: Frame) -> None:
        if len(frame.values) != 1 or not np.isfinite(frame.values[0]):
            self.bad_frames += 1
            self._transmit(encode(STATUS, frame.seq, self.status_values()))
            return
        self.commands += 1
        if self._silent():
            return
        if self.mode != MODE_RUN:  # idle, stopped (latched) or in fault: never acted on
            self._transmit(encode(STATUS, frame.seq, self.status_values()))
            return
        self._t_command = time.monotonic()
        if frame.seq != self.last_seq:
            self.force = min(max(frame.values[0], -self.force_limit), self.force_limit)
            self.plant.apply(self.force)
            self.steps += 1
            self._end_stops()
            self.last_seq = frame.seq
            self.last_reply = self._state_frame(frame.seq, self.plant.read())
        self._transmit(self.last_reply)

    def _on_stop(self, frame: Frame) -> None:
        self.plant.stop()  # zero force first, whatever happens to the answer
        self.force = 0.0
        self.stopped = True
        self.stops += 1
        if self.mode in (MODE_RUN, MODE_IDLE):
            self.mode = MODE_STOPPED
        if self._silent():
            return
        self.last_seq = frame.seq
        reading = self._reading_now()
        self.last_reply = self._state_frame(frame.seq, reading)
        self._transmit(self.last_reply)

    def _on_hello(self, frame: Frame) -> None:
        if len(frame.values) > 2:
            self.bad_frames += 1
            return
        info = (
            float(PROTOCOL_VERSION),
            self.rate_hz,
            self.watchdog,
            self.force_limit,
            self.track_limit,
            self.rate_hz,
        )
        self._transmit(encode(INFO, frame.seq, info))

    def handle(self, data: bytes) -> None:
        """Process received bytes: answer every complete frame."""
        for frame in self.decoder.feed(data):
            self.poll()
            if frame.type == RESET:
                self._on_reset(frame)
            elif frame.type == COMMAND:
                self._on_command(frame)
            elif frame.type == STOP:
                self._on_stop(frame)
            elif frame.type == HELLO:
                self._on_hello(frame)
            elif frame.type == QUERY:
                self._transmit(encode(STATUS, frame.seq, self.status_values()))
            else:  # STATE, INFO, STATUS travel the other way
                self.bad_frames += 1

    def _end_stops(self) -> None:
        """A cart past an end stop crashes into it: logged, counted, stopped dead at the stop."""
        if self.end_stop is None:
            return
        x, _, theta, theta_dot = self.plant.state
        if abs(x) <= self.end_stop:
            return
        self.crashes += 1
        logger.error("crash: the cart hit the end stop at x = %+.3f m (|x| <= %g m)", x, self.end_stop)
        self.plant.reset(np.array([np.copysign(self.end_stop, x), 0.0, theta, theta_dot]))

    def serve(self, stop: threading.Event | None = None, poll: float = 0.1) -> None:
        """Answer frames until ``stop`` is set (or forever); the watchdog is checked every 5 ms."""
        wait = min(poll, 0.005) if self.watchdog else poll
        while stop is None or not stop.is_set():
            ready, _, _ = select.select([self.fd], [], [], wait)
            self.poll()
            if not ready:
                continue
            try:
                data = os.read(self.fd, 4096)
            except OSError:  # the other side went away; a pty master reports EIO
                time.sleep(wait)
                continue
            if data:
                self.handle(data)
