"""A simulated rig behind a pseudo-terminal: the serial protocol's other end, for tests and demos.

:class:`FakeRig` answers the frames of :mod:`cartpole_lab.rig.frame` with a
:class:`~cartpole_lab.rig.plant.SimulatedPlant`, and can misbehave on purpose
(:class:`LinkFaults`): drop bytes, corrupt frames, insert garbage between frames, or go silent
after a number of commands. :func:`open_pty` gives the device path a host opens.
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
from cartpole_lab.rig.frame import COMMAND, RESET, STATE, STOP, FrameDecoder, encode
from cartpole_lab.rig.plant import Reading, SimulatedPlant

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

    def handle(self, data: bytes) -> None:
        """Process received bytes: answer every complete frame."""
        for frame in self.decoder.feed(data):
            if frame.type == RESET:
                state = np.array(frame.values) if len(frame.values) == 4 else None
                reading = self.plant.reset(state)
                self.commands = 0
                self.stopped = False
                self.last_seq = frame.seq
                self.last_reply = self._state_frame(frame.seq, reading)
                self._transmit(self.last_reply)
            elif frame.type == COMMAND and len(frame.values) == 1:
                self.commands += 1
                silent = self.faults.silent_after
                if silent is not None and self.commands > silent:
                    continue
                if frame.seq != self.last_seq:
                    self.plant.apply(frame.values[0])
                    self.steps += 1
                    self._end_stops()
                    self.last_seq = frame.seq
                    self.last_reply = self._state_frame(frame.seq, self.plant.read())
                self._transmit(self.last_reply)
            elif frame.type == STOP:
                self.plant.stop()  # zero force first, whatever happens to the answer
                self.stopped = True
                self.stops += 1
                silent = self.faults.silent_after
                if silent is not None and self.commands > silent:
                    continue
                self.last_seq = frame.seq
                self.last_reply = self._state_frame(frame.seq, self.plant.read())
                self._transmit(self.last_reply)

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
        """Answer frames until ``stop`` is set (or forever)."""
        while stop is None or not stop.is_set():
            ready, _, _ = select.select([self.fd], [], [], poll)
            if not ready:
                continue
            try:
                data = os.read(self.fd, 4096)
            except OSError:  # the other side went away; a pty master reports EIO
                time.sleep(poll)
                continue
            if data:
                self.handle(data)
