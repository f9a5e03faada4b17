"""The predictive safety filter: the force nearest the proposal after which the backup stays safe.

After Wabersich and Zeilinger's predictive safety filter, with a backup controller in place of
the optimised input sequence (the backup-trajectory form of the certificate). A force ``F`` is
*certified* at the loop state ``z`` when, on the true nonlinear model (the shared CasADi
equations, the plant's integrator), commanding ``F`` now and then the saturated (slew-limited,
for a discrete task: nearest allowed) :mod:`backup <cartpole_lab.safety.backup>` for
``horizon`` steps keeps ``|x| <= x_max`` and ``|theta| <= theta_max`` at every step and ends in
the backup's terminal (invariant) set. The commands already in flight act first: the
prediction runs through the actuator's delay.

The filter solves ``min |F - F_proposed|`` over certified ``F`` in the allowed window
(saturation, slew). The certificate is one compiled CasADi function of ``(z, F, F_previous)``
(``margin``: the smallest normalised slack of all constraints, >= 0 when certified), evaluated
for many candidates in one call; the one-dimensional problem is solved exactly up to a
tolerance: the proposal if certified, else a grid of ``grid`` candidates across the window (the
backup's own force among them), then bisection between the nearest certified candidate and
its uncertified neighbour towards the proposal. A discrete task's candidates are its allowed
forces. Where no candidate is certified (the state has left the backup's reach: a push, noise)
the filter falls back to the candidate whose backup rollout comes nearest to certified (the
largest margin; the backup's own force is a candidate) and says so (``fallback``).

**Pushes** (``disturbances``): a plant that is pushed (an environment's random or scheduled
pushes) can be knocked out of the backup's reach by a push that arrives while the force acts.
Given the pushes' bound, the filter certifies a force only when the backup also recovers from a
push of that size, in either direction, during the step the force acts: a pole kick changes
the pole's angular velocity by up to ``magnitude`` rad/s (the certificate is also evaluated at
the kicked states), a cart push adds up to ``magnitude / dt`` N to the force applied during
that step. One push at a time: the next step certifies again from wherever the push left it.
"""

from __future__ import annotations

import functools
from typing import Any

import casadi
import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.dynamics import step
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.safety.backup import Backup, design_backup
from cartpole_lab.safety.base import SafetyFilter
from cartpole_lab.safety.limits import SafetyLimits

GRID = 9
"""Candidates across the window when the proposal is not certified."""

DWELL = 10
"""A discrete task's (bang-bang) backup chatters about the origin: its rollout must enter the
terminal set during the last ``DWELL`` steps, not exactly at the last one."""

BISECTIONS = 7
"""Bisection steps between the nearest certified candidate and its neighbour (a grid step / 2^8)."""


class PredictiveSafetyFilter(SafetyFilter):
    """Predictive safety filter (see the module docstring).

    Parameters
    ----------
    params, limits, latency, forces
        As :class:`~cartpole_lab.safety.base.SafetyFilter`.
    horizon : int
        Steps of the backup's simulation after the candidate force (>= 1).
    backup : {"auto", "lqr", "brake"}
        The backup controller (:func:`~cartpole_lab.safety.backup.design_backup`).
    tighten : float
        Fraction by which the predicted track and angle limits are tightened.
    terminal_scale : float
        Scale of the LQR backup's terminal level set.
    disturbances : sequence of (str, float), optional
        Pushes to certify against: ``("pole", rad/s)`` kicks of the pole's angular velocity and
        ``("cart", N s)`` impulses on the cart, each of at most that size in either direction,
        during the step a force acts (see the module docstring); ``()``: none.
    """

    name = "mpsf"

    def __init__(
        self,
        params: CartPoleParams,
        limits: SafetyLimits,
        latency: int = 0,
        forces: Any = None,
        horizon: int = 150,
        backup: str = "auto",
        tighten: float = 0.0,
        terminal_scale: float = 0.5,
        disturbances: Any = (),
    ) -> None:
        super().__init__(params, limits, latency, forces)
        self.disturbances = _disturbances(disturbances)
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ConfigError(f"safety.horizon: expected a positive number of steps, got {horizon!r}")
        self.horizon = int(horizon)
        self.tighten = float(tighten)
        # a discrete task's backup is bang-bang: it chatters about the origin, inside the inscribed
        # level set but not the scaled one, so its terminal set is the whole inscribed set
        scale = terminal_scale if self.forces is None else 1.0
        key = (params, limits, self.latency, None if self.forces is None else tuple(self.forces))
        self.backup, self.margin_function = _certificate(*key, self.horizon, backup, self.tighten, scale)

    # --- the certificate -------------------------------------------------------------------
    def nominal_margins(self, z: np.ndarray, forces: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Certificate margins ``(M,)`` of forces ``(M,)`` at loop states ``z`` (M, 4 + d), no push."""
        if len(z) == 0:
            return np.zeros(0)
        out = self.margin_function(z.T, forces[None, :], previous[None, :])
        return np.asarray(out, dtype=np.float64).reshape(len(z))

    def margins(self, z: np.ndarray, forces: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Certificate margins ``(M,)``: the smallest over no push and every push of ``disturbances``
        (either sign) during the step the force acts (all cases rolled out in one call)."""
        if not self.disturbances or len(z) == 0:
            return self.nominal_margins(z, forces, previous)
        cases_z, cases_f = [z], [forces]
        for target, size in self.disturbances:
            for sign in (-1.0, 1.0):
                kicked, force = z, forces
                if target == "pole":
                    kicked = z.copy()
                    kicked[:, 3] += sign * size
                elif self.latency:  # a cart impulse adds to the force applied during the step
                    kicked = z.copy()
                    kicked[:, 4] += sign * size / self.params.dt
                else:
                    force = forces + sign * size / self.params.dt
                cases_z.append(kicked)
                cases_f.append(force)
        k = len(cases_z)
        every = self.nominal_margins(np.vstack(cases_z), np.concatenate(cases_f), np.tile(previous, k))
        result: np.ndarray = every.reshape(k, len(z)).min(axis=0)
        return result

    def backup_force(self, z: np.ndarray) -> np.ndarray:
        """The backup's command at ``z`` in the allowed window (nearest allowed for a discrete task)."""
        u = self.backup.force(z, self.limits.force_max)
        lo, hi = self.window()
        u = np.clip(u, lo, hi)
        return self.nearest_allowed(u) if self.forces is not None else u

    def certified(self, states: np.ndarray) -> np.ndarray:
        """Whether the backup's own force is certified at ``states`` with nothing in flight."""
        s = np.atleast_2d(np.asarray(states, dtype=np.float64))[:, :4]
        z = np.hstack((s, np.zeros((len(s), self.latency))))
        u = np.clip(
            self.backup.force(z, self.limits.force_max), -self.limits.force_max, self.limits.force_max
        )
        if self.forces is not None:
            u = self.nearest_allowed(u)
        result: np.ndarray = self.nominal_margins(z, u, np.zeros(len(s))) >= 0.0
        return result

    # --- the choice ------------------------------------------------------------------------
    def choose(
        self, z: np.ndarray, proposed: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The certified force nearest each proposal; where none is, the most recoverable one."""
        if self.forces is not None:
            return self._choose_discrete(z, proposed)
        prev = self.previous
        up = np.clip(proposed, lo, hi)
        forces = up.copy()
        fallback = np.zeros(len(z), dtype=bool)
        ok = self.margins(z, up, prev) >= 0.0
        need = np.flatnonzero(~ok)
        if not len(need):
            return forces, fallback
        zn, upn, lon, hin, prevn = z[need], up[need], lo[need], hi[need], prev[need]
        m = len(need)
        t = np.linspace(0.0, 1.0, GRID)
        grid = lon[:, None] + (hin - lon)[:, None] * t[None, :]
        backup = np.clip(self.backup.force(zn, self.limits.force_max), lon, hin)
        cand = np.hstack((grid, backup[:, None]))  # (m, G + 1)
        g = cand.shape[1]
        margin = self.margins(np.repeat(zn, g, axis=0), cand.reshape(-1), np.repeat(prevn, g)).reshape(m, g)
        safe = margin >= 0.0
        none = ~safe.any(axis=1)
        closest = cand[np.arange(m), margin.argmax(axis=1)]  # no certified force: the most recoverable
        distance = np.where(safe, np.abs(cand - upn[:, None]), np.inf)
        best = distance.argmin(axis=1)
        good = cand[np.arange(m), best]  # certified (where any is)
        # the bracket: the nearest certified candidate and the point one grid step towards the proposal
        spacing = (hin - lon) / (GRID - 1)
        toward = np.sign(upn - good)
        bad = np.where(np.abs(upn - good) <= spacing, upn, good + toward * spacing)
        for _ in range(BISECTIONS):
            mid = 0.5 * (good + bad)
            mid_ok = self.margins(zn, mid, prevn) >= 0.0
            good = np.where(mid_ok, mid, good)
            bad = np.where(mid_ok, bad, mid)
        chosen = np.where(none, closest, good)
        forces[need] = chosen
        fallback[need] = none
        return forces, fallback

    def _choose_discrete(self, z: np.ndarray, proposed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The allowed force nearest each proposal that is certified. The proposal is certified
        first, alone: where it passes (most steps) it is the answer, and only the other loops'
        other candidates are rolled out (the same choice as certifying every candidate)."""
        assert self.forces is not None
        prop = self.nearest_allowed(proposed)
        forces, fallback = prop.copy(), np.zeros(len(z), dtype=bool)
        passed = self.margins(z, prop, self.previous) >= 0.0
        passed &= self._inside_slew(prop[:, None], self.previous)[:, 0]
        need = np.flatnonzero(~passed)
        if len(need):
            forces[need], fallback[need] = self._choose_among_allowed(
                z[need], prop[need], self.previous[need]
            )
        return forces, fallback

    def _inside_slew(self, cand: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Which candidates ``(n, c)`` the slew allows after ``previous`` ``(n,)``: all of a loop's
        allowed forces where the slew allows none of them (no slew limit: all)."""
        ok = np.ones(cand.shape, dtype=bool)
        if self.limits.slew is None:
            return ok
        assert self.forces is not None
        lo = np.maximum(-self.limits.force_max, previous - self.limits.slew)[:, None] - 1e-9
        hi = np.minimum(self.limits.force_max, previous + self.limits.slew)[:, None] + 1e-9
        any_inside: np.ndarray = np.asarray(
            ((self.forces[None, :] >= lo) & (self.forces[None, :] <= hi)).any(axis=1)
        )
        inside: np.ndarray = ((cand >= lo) & (cand <= hi)) | ~any_inside[:, None]
        return inside

    def _choose_among_allowed(
        self, z: np.ndarray, prop: np.ndarray, previous: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every allowed force certified: the nearest certified one to ``prop``; where none is, the
        one with the largest margin (``fallback``)."""
        assert self.forces is not None
        allowed = self.forces
        n, k = len(z), len(allowed)
        cand = np.broadcast_to(allowed, (n, k))
        margins = self.margins(np.repeat(z, k, axis=0), cand.reshape(-1), np.repeat(previous, k))
        safe = (margins.reshape(n, k) >= 0.0) & self._inside_slew(cand, previous)
        distance = np.where(safe, np.abs(cand - prop[:, None]), np.inf)
        best = cand[np.arange(n), distance.argmin(axis=1)]
        none = np.asarray(~safe.any(axis=1))
        closest = cand[np.arange(n), margins.reshape(n, k).argmax(axis=1)]
        return np.where(none, closest, best), none


def _disturbances(value: Any) -> tuple[tuple[str, float], ...]:
    """``disturbances`` validated: ``(target, magnitude)`` pairs, ``target`` ``"pole"`` or ``"cart"``."""
    out = []
    for item in value or ():
        try:
            target, size = item
            size = float(size)
        except (TypeError, ValueError):
            raise ConfigError(
                f"safety.disturbances: expected (target, magnitude) pairs, got {item!r}"
            ) from None
        if target not in ("pole", "cart") or not (np.isfinite(size) and size >= 0):
            raise ConfigError(
                f"safety.disturbances: expected a pole or cart push of a finite size >= 0, got {item!r}"
            )
        if size > 0:
            out.append((str(target), size))
    return tuple(out)


@functools.lru_cache(maxsize=32)
def _certificate(
    params: CartPoleParams,
    limits: SafetyLimits,
    latency: int,
    forces: tuple[float, ...] | None,
    horizon: int,
    backup: str,
    tighten: float,
    terminal_scale: float,
) -> tuple[Backup, casadi.Function]:
    """The backup and the compiled ``margin(z, force, previous)`` (cached: environments are made
    again for every evaluation)."""
    lim, d = limits, latency
    bk = design_backup(params, limits, latency, backup, terminal_scale)
    z = casadi.SX.sym("z", 4 + d)
    first = casadi.SX.sym("force")
    previous = casadi.SX.sym("previous")
    s = z[:4]
    queue = [z[4 + i] for i in range(d)]
    x_lim = lim.x_max * (1.0 - tighten)
    th_lim = None if lim.theta_max is None else lim.theta_max * (1.0 - tighten)
    slacks = []
    ends: list[Any] = []  # terminal margins of the last `dwell` steps
    dwell = 1 if forces is None else min(DWELL, horizon)
    last: Any = previous
    for j in range(horizon):
        if j == 0:
            command = first
        else:
            u = -casadi.dot(casadi.DM(bk.gain), casadi.vertcat(s, *queue))
            u = casadi.fmin(casadi.fmax(u, -lim.force_max), lim.force_max)
            if lim.slew is not None:
                u = casadi.fmin(casadi.fmax(u, last - lim.slew), last + lim.slew)
            command = _quantize(u, forces) if forces is not None else u
        if d:
            applied = queue[0]
            queue = [*queue[1:], command]
        else:
            applied = command
        s = step(s, applied, params)
        slacks.append((x_lim - casadi.fabs(s[0])) / lim.x_max)
        if th_lim is not None:
            slacks.append((th_lim - casadi.fabs(s[2])) / th_lim)
        last = command
        if j >= horizon - dwell:
            ends.append(_terminal(bk, casadi.vertcat(s, *queue)))
    slacks.append(casadi.mmax(casadi.vertcat(*ends)))
    margin = casadi.mmin(casadi.vertcat(*slacks))
    return bk, casadi.Function("safety_margin", [z, first, previous], [margin])


def _terminal(bk: Backup, end: Any) -> Any:
    """Normalised margin inside the backup's terminal set (symbolic)."""
    if bk.P is None:
        return (bk.level - casadi.fabs(end[1])) / bk.level
    return 1.0 - casadi.bilin(casadi.DM(bk.P), end, end) / bk.level


def _quantize(u: Any, forces: tuple[float, ...]) -> Any:
    """The allowed force nearest ``u`` (symbolic: thresholds at the midpoints of the sorted forces)."""
    out = casadi.SX(forces[0])
    for k in range(1, len(forces)):
        out = casadi.if_else(u > 0.5 * (forces[k - 1] + forces[k]), forces[k], out)
    return out
