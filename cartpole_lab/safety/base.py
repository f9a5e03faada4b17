"""What every safety filter does: keep the loop's state, bound the force, pick a safe one.

A filter acts on a batch of ``N`` loops at once (``N = 1`` for one environment or the rig; ``K``
seeds of a lockstep learner). Each :meth:`SafetyFilter.filter_batch` call is one control step:
it takes the states the loops observe and the forces their policies propose, and returns the
safe forces with what it did (:class:`FilterStep`). It keeps, per loop, the commands still in
flight (the actuator's latency: the filter *predicts through the delay*) and the last command
(the slew limit).
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.safety.limits import SafetyLimits


@dataclass(frozen=True)
class FilterStep:
    """What one filter step did for ``N`` loops.

    Attributes
    ----------
    forces : ndarray (N,)
        The forces to command, N.
    proposed : ndarray (N,)
        The forces the policy proposed, N.
    intervened : ndarray of bool (N,)
        Where the filter changed the proposal.
    fallback : ndarray of bool (N,)
        Where no force could be certified: the backup's force was commanded instead.
    seconds : float
        Wall-clock time of the step (all ``N`` loops).
    """

    forces: np.ndarray
    proposed: np.ndarray
    intervened: np.ndarray
    fallback: np.ndarray
    seconds: float


class SafetyFilter(abc.ABC):
    """A safety filter on ``N`` loops of the cart-pole ``params`` with ``latency`` steps of delay.

    Parameters
    ----------
    params : CartPoleParams
        The model the filter predicts with.
    limits : SafetyLimits
        The constraints.
    latency : int
        Loop delay, steps (actuator latency plus observation delay): the command of step ``k``
        acts from step ``k + latency``.
    forces : sequence of float or None
        A discrete task's allowed forces, N: the filter then picks one of them; ``None``: any
        force in ``[-force_max, force_max]``.
    """

    name = "filter"

    def __init__(
        self,
        params: CartPoleParams,
        limits: SafetyLimits,
        latency: int = 0,
        forces: Any = None,
    ) -> None:
        if isinstance(latency, bool) or not isinstance(latency, (int, np.integer)) or latency < 0:
            raise ConfigError(f"safety.latency: expected a non-negative integer of steps, got {latency!r}")
        self.params = params
        self.limits = limits
        self.latency = int(latency)
        self.forces = None if forces is None else np.sort(np.asarray(forces, dtype=np.float64))
        if self.forces is not None and (self.forces.ndim != 1 or len(self.forces) < 2):
            raise ConfigError(f"safety: expected at least two allowed forces, got {forces!r}")
        self.pending = np.zeros((1, self.latency))
        self.previous = np.zeros(1)

    # --- loop state ----------------------------------------------------------------------
    def reset(self, n: int = 1, rows: Any = None) -> None:
        """Start ``n`` loops (``rows``: only those loops, an index or mask): nothing in flight."""
        if rows is None or self.pending.shape[0] != n:
            self.pending = np.zeros((int(n), self.latency))
            self.previous = np.zeros(int(n))
            return
        self.pending[rows] = 0.0
        self.previous[rows] = 0.0

    def loop_states(self, states: np.ndarray) -> np.ndarray:
        """``z = (s, c[k-d], ..., c[k-1])`` of shape ``(N, 4 + d)`` for observed states ``(N, 4)``."""
        s = np.array(states, dtype=np.float64)[:, :4]
        s[:, 2] = (s[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        if self.pending.shape[0] != len(s):
            self.reset(len(s))
        return np.hstack((s, self.pending)) if self.latency else s

    def window(self) -> tuple[np.ndarray, np.ndarray]:
        """The forces allowed now ``(lo, hi)``, each ``(N,)``: saturation and slew."""
        f = self.limits.force_max
        n = len(self.previous)
        lo, hi = np.full(n, -f), np.full(n, f)
        if self.limits.slew is not None:
            lo = np.maximum(lo, self.previous - self.limits.slew)
            hi = np.minimum(hi, self.previous + self.limits.slew)
        return lo, hi

    # --- one step ------------------------------------------------------------------------
    def filter_batch(self, states: np.ndarray, proposed: np.ndarray) -> FilterStep:
        """The safe forces for ``N`` loops observing ``states`` (N, 4) whose policies propose
        ``proposed`` (N,); records them as this step's commands."""
        start = time.perf_counter()
        z = self.loop_states(states)
        prop = np.asarray(proposed, dtype=np.float64).reshape(len(z))
        lo, hi = self.window()
        forces, fallback = self.choose(z, prop, lo, hi)
        if self.latency:
            self.pending[:, :-1] = self.pending[:, 1:]
            self.pending[:, -1] = forces
        self.previous = forces.copy()
        intervened = np.abs(forces - prop) > 1e-9
        return FilterStep(forces, prop, intervened, fallback, time.perf_counter() - start)

    def filter(self, state: np.ndarray, proposed: float) -> tuple[float, dict[str, Any]]:
        """One loop: ``(safe force, {"intervened", "fallback", "seconds"})``."""
        out = self.filter_batch(np.asarray(state, dtype=np.float64)[None, :4], np.array([proposed]))
        info = {
            "intervened": bool(out.intervened[0]),
            "fallback": bool(out.fallback[0]),
            "seconds": out.seconds,
        }
        return float(out.forces[0]), info

    @abc.abstractmethod
    def choose(
        self, z: np.ndarray, proposed: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(forces, fallback)`` for loop states ``z`` and the allowed window ``[lo, hi]``."""

    @abc.abstractmethod
    def certified(self, states: np.ndarray) -> np.ndarray:
        """Whether the filter can keep the constraints from ``states`` (N, 4), nothing in flight."""

    def check_start(self, states: np.ndarray, where: str = "the initial state") -> None:
        """:class:`ConfigError` when some of ``states`` (N, 4) cannot be kept inside the constraints."""
        s = np.atleast_2d(np.asarray(states, dtype=np.float64))
        ok = self.certified(s)
        if not ok.all():
            bad = s[int(np.flatnonzero(~ok)[0])]
            raise ConfigError(
                f"safety: no backup keeps {self.describe_limits()} from {where} "
                f"[{', '.join(f'{v:.3g}' for v in bad)}]"
            )

    def describe_limits(self) -> str:
        """E.g. ``|x| <= 1 m, |theta| <= 0.209 rad, |F| <= 10 N``."""
        lim = self.limits
        parts = [f"|x| <= {lim.x_max:g} m"]
        if lim.theta_max is not None:
            parts.append(f"|theta| <= {lim.theta_max:.3g} rad")
        parts.append(f"|F| <= {lim.force_max:g} N")
        if lim.slew is not None:
            parts.append(f"|dF| <= {lim.slew:g} N/step")
        return ", ".join(parts)

    def nearest_allowed(self, u: np.ndarray) -> np.ndarray:
        """The allowed discrete force nearest to each of ``u`` (ties to the lower one)."""
        assert self.forces is not None
        idx = np.abs(u[:, None] - self.forces[None, :]).argmin(axis=1)
        nearest: np.ndarray = self.forces[idx]
        return nearest


def start_corners(start_angle: float = 0.0, half_width: float = 0.05) -> np.ndarray:
    """The 16 corners of a task's start box ``[0, 0, start_angle, 0] +- half_width`` (16, 4)."""
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 4, indexing="ij")).reshape(4, -1).T
    corners: np.ndarray = signs * half_width + np.array([0.0, 0.0, start_angle, 0.0])
    return corners
