"""Test fixture: loop-schema logs made with the model, for the identification tests.

Not a plant: a stand-in for ``cartpole-lab loop`` on a simulated plant until that exists here.
The true state follows :func:`cartpole_lab.model.step` with known parameters; a stabilising LQR
(designed on the nominal model) plus a seeded PRBS drives it; the logged observation adds
Gaussian sensor noise and encoder quantisation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cartpole_lab.controllers import LQRController
from cartpole_lab.model import CartPoleParams, step
from cartpole_lab.sysid import TrajectoryLog, actuator_response, write_log

NOISE = (2e-4, 5e-3, 5e-4, 1e-2)  # m, m/s, rad, rad/s
QUANTUM = (1e-4, 0.0, 2 * np.pi / 4096, 0.0)  # encoder steps of x and theta


def make_log(
    true: CartPoleParams,
    seconds: float = 20.0,
    amplitude: float = 3.0,
    seed: int = 0,
    gain: float = 1.0,
    lag: float = 0.0,
    log_applied: bool = True,
    delay: int = 0,
    noise: tuple[float, float, float, float] | float = NOISE,
    quantum: tuple[float, float, float, float] = QUANTUM,
) -> tuple[TrajectoryLog, np.ndarray]:
    """Simulate the closed loop; returns the log and the true states ``(N, 4)``.

    ``delay``: whole steps between a command and the force acting (the actuator's dead time);
    ``noise``: the sensor noise per channel (one number: the same on every channel, as the
    environments' ``sensor_noise``); ``log_applied=False`` logs only the command, as a serial rig.
    """
    noise = (float(noise),) * 4 if isinstance(noise, (int, float)) else noise
    rng = np.random.default_rng(seed)
    n = round(seconds / true.dt)
    lqr = LQRController(CartPoleParams(dt=true.dt))
    prbs = amplitude * np.repeat(rng.choice([-1.0, 1.0], size=n // 3 + 1), 3)[:n]
    s = np.array([0.0, 0.0, 0.05, 0.0])
    states, obs, cmd, forces = np.empty((n, 4)), np.empty((n, 4)), np.empty(n), np.empty(n)
    actuator = _Actuator(gain, lag, true.dt, delay)
    for k in range(n):
        states[k] = s
        o = s + rng.normal(0.0, noise)
        obs[k] = [np.round(v / q) * q if q else v for v, q in zip(o, quantum, strict=True)]
        cmd[k] = np.clip(lqr.force(obs[k]) + prbs[k], -true.force_mag, true.force_mag)
        forces[k] = actuator.push(float(cmd[k]))
        s = step(s, forces[k], true)
    # the step-by-step actuator is the one the fit models: one call over the whole command agrees
    np.testing.assert_array_equal(forces, actuator_response(cmd, gain, lag, true.dt, delay))
    applied = forces if log_applied else cmd.copy()
    t = np.arange(n) * true.dt
    return TrajectoryLog(t=t, obs=obs, force_cmd=cmd, force_applied=applied), states


class _Actuator:
    """:func:`~cartpole_lab.sysid.actuator_response` one command at a time, with the same arithmetic.

    The response of a whole command list is the recurrence's last value; computed afresh each
    step it made a log cost quadratic in its length (seconds of a test for a 20 s log).
    """

    def __init__(self, gain: float, lag: float, dt: float, delay: int) -> None:
        self.gain, self.delay = gain, delay
        self.alpha = 1.0 if lag == 0 else -math.expm1(-dt / lag)
        self.commands: list[float] = []
        self.force = 0.0

    def push(self, command: float) -> float:
        """The force of the step whose command is ``command``."""
        self.commands.append(command)
        k = len(self.commands) - 1
        delayed = self.commands[k - self.delay] if k >= self.delay else 0.0
        self.force = self.force + self.alpha * (self.gain * delayed - self.force)
        return self.force


def write_fixture(path: Path, true: CartPoleParams, **kwargs) -> Path:
    """Write :func:`make_log`'s log as a loop CSV at ``path``."""
    log, _ = make_log(true, **kwargs)
    write_log(path, log)
    return path
