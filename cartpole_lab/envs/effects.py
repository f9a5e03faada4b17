"""The effects pipeline, written once on arrays: what the real-world effects do to N cart-poles.

:class:`EffectsPipeline` keeps the state of the declared :class:`~cartpole_lab.envs.options.Effects`
per (sub-)environment, as arrays with a leading axis of length N, and runs them stage by stage.
The vector env (:mod:`cartpole_lab.envs.vector`) runs it for its N sub-environments; the single env
(:mod:`cartpole_lab.envs.single`) runs it with N = 1 whenever an effect is on or a push is pending
(with every effect off it keeps its scalar fast path), and so does the loop's simulated plant
(:class:`cartpole_lab.rig.SimulatedPlant`, its rig-only stages around it). All therefore compute
the very same numbers.

One step, in this order (``docs/environments.md``); the env calls each stage:

1. :meth:`~EffectsPipeline.next_row`: every sub-env moves to its next row of the counter-based
   noise stream (:mod:`cartpole_lab.envs.draws`), computed for all sub-envs and a block of rows
   at once; a reset uses one row too (the sensor noise of its first observation);
2. :meth:`~EffectsPipeline.actuate`: the commanded force waits ``actuator_latency`` steps (a ring
   of the last commanded forces), gets ``force_noise`` and is clipped at ``force_limit``;
3. :meth:`~EffectsPipeline.pushes`: scheduled pushes (a table by step index), external pushes
   and random pushes (precomputed for the rows of the block);
   :func:`apply_pushes` turns them into the model's inputs;
4. the model step, termination and reward (the env's);
5. :meth:`~EffectsPipeline.observe`: the state of ``observation_delay`` steps ago (a ring of the
   last states), plus ``sensor_noise`` (:meth:`~EffectsPipeline.sense`);
6. :meth:`~EffectsPipeline.augment`: the task's observation followed by the last
   ``history_actions`` commanded actions, which :meth:`~EffectsPipeline.remember` records at
   stage 2, and the previous ``history_observations`` observations
   (:mod:`cartpole_lab.envs.history`).

:meth:`~EffectsPipeline.reset` resets the rings of some sub-envs (an index array or mask, as the
vector env's autoresets need) and, when ``dt`` is randomized, their push probability.
Parameter randomization itself is drawn at reset (:func:`~cartpole_lab.envs.draws.reset_draws`)
and applied to the parameters by the envs.

Every stage writes what it did into ``info`` as arrays of shape ``(N,)`` (``(N, 4)`` for the
sensor noise), under the vector env's names: ``commanded_force``, ``force_noise``, ``saturated``,
``push_cart``, ``push_pole``, ``sensor_noise``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cartpole_lab.envs.draws import NOISE_BLOCK, noise_key, noise_rows, push_probability
from cartpole_lab.envs.options import Effects

Index = slice | np.ndarray
"""Which sub-envs a reset concerns: a slice, an integer index array or a boolean mask."""

ALL: slice = slice(None)
"""Every sub-env."""


def apply_pushes(theta_dot: Any, force: Any, cart: Any, pole: Any, dt: Any) -> tuple[Any, Any]:
    """The model's inputs under pushes: ``(theta_dot + pole, force + cart / dt)``.

    A cart push is the impulse ``cart`` (N s) applied as a force over the step; a pole push is a
    jump ``pole`` (rad/s) of the pole's angular velocity. Works on floats and on arrays alike.
    """
    return theta_dot + pole, force + cart / dt


class EffectsPipeline:
    """The effects of ``num_envs`` cart-poles, each stage on arrays of shape ``(num_envs, ...)``.

    Parameters
    ----------
    effects : Effects
        What acts (any, including none: then every stage passes its input through).
    num_envs : int
        N, the length of the leading axis of every array.
    dt : float or ndarray
        Time step of each sub-env now (for the random pushes' probability per step).
    block : int
        Noise rows computed at once (a free choice: rows are a function of the key and the row
        index only).
    """

    def __init__(
        self, effects: Effects, num_envs: int, dt: float | np.ndarray, block: int = NOISE_BLOCK
    ) -> None:
        self.effects = eff = effects
        self.num_envs = n = num_envs
        self.noisy = eff.noisy
        self._block_rows = block
        # noise stream: the key of each sub-env, the rows used so far (equal for every sub-env)
        self._keys = np.zeros(n, dtype=np.uint64)
        self.seeded = False
        self._counter = 0
        self._start = -1  # counter of the first row of the current block; -1: no block
        self._t = 0  # index in the block of the current row
        self._sensor_std = np.asarray(eff.sensor_noise) if any(eff.sensor_noise) else None
        self._sensor: np.ndarray | None = None  # block of sensor noise (B, N, 4)
        self._force_noise: np.ndarray | None = None  # block of force noise (B, N)
        # actuator: ring of the last commanded forces, slot-major; with randomize_latency the
        # ring holds the largest latency and each sub-env reads its own slot
        latency_range = eff.randomize_latency
        self._per_env = latency_range is not None
        self.latency = latency_range.high if latency_range is not None else eff.actuator_latency
        self.latencies = np.full(n, latency_range.low if latency_range is not None else self.latency)
        self._columns = np.arange(n)
        self._forces = np.zeros((self.latency + 1, n))
        self._force_clock = 0
        self.limit = eff.force_limit
        if self.limit is not None:  # as arrays: faster than a Python float operand for small N
            self._low, self._high = np.full(n, -self.limit), np.full(n, self.limit)
        # pushes: scheduled ones as a table by step index (a zero row past the last one)
        self._schedule_len = eff.pushes[-1].step + 1 if eff.pushes else 0
        self._cart_at = np.zeros(self._schedule_len + 1)
        self._pole_at = np.zeros(self._schedule_len + 1)
        for p in eff.pushes:  # sorted by step; summed in that order
            (self._cart_at if p.target == "cart" else self._pole_at)[p.step] += p.magnitude
        rp = eff.random_pushes
        self._random = self.noisy and rp is not None and rp.rate > 0
        self._random_cart = rp is not None and rp.target == "cart"
        self._probability = np.array(push_probability(eff, np.broadcast_to(np.asarray(dt, float), (n,))))
        self._kick: np.ndarray | None = None  # block of random pushes (B, N), 0 where none
        self._push_u = self._signed = np.zeros((0, n))  # the block's push uniforms and signed sizes
        self.pushing = bool(eff.pushes) or self._random
        # observation: ring of the last states, slot-major
        self.delay = eff.observation_delay
        self._states = np.zeros((self.delay + 1, n, 4))
        self._obs_clock = 0
        # history observation: the last commanded actions (force / force_mag), most recent first
        self.history = eff.history_actions
        self._history = np.zeros((n, self.history))
        # and the previous observations (allocated at the first augment, when their width is known)
        self.past = eff.history_observations
        self._past: np.ndarray | None = None  # (past, N, d), most recent first
        self._fresh = np.ones(n, dtype=bool)  # sub-envs whose next observation starts an episode

    # --- noise -----------------------------------------------------------------------------
    def seed(self, seeds: Sequence[int | None]) -> None:
        """Key each sub-env's noise stream by its seed (fresh entropy for ``None``); row 0 next."""
        if not self.noisy:
            return
        self._keys = np.array([noise_key(s) for s in seeds], dtype=np.uint64)
        self.seeded = True
        self._counter = 0
        self._start = -1
        self._kick = None

    def next_row(self) -> None:
        """Move every sub-env to its next noise row (no-op when no effect draws noise)."""
        if not self.noisy:
            return
        c = self._counter
        if self._start < 0 or c - self._start >= self._block_rows:
            self._compute_block(c)
        self._t = c - self._start
        self._counter = c + 1

    def _compute_block(self, start: int) -> None:
        eff = self.effects
        counters = np.arange(start, start + self._block_rows, dtype=np.uint64)
        rows = noise_rows(self._keys, counters, eff)
        self._start = start
        if rows.sensor is not None:
            self._sensor = self._sensor_std * rows.sensor
        if rows.force is not None:
            self._force_noise = eff.force_noise * rows.force
        if self._random:
            assert rows.push_u is not None and rows.push_sign is not None and eff.random_pushes is not None
            self._push_u = rows.push_u
            self._signed = rows.push_sign * eff.random_pushes.magnitude
            self._kick = np.where(self._push_u < self._probability, self._signed, 0.0)

    # --- reset -----------------------------------------------------------------------------
    def reset(
        self,
        idx: Index,
        states: np.ndarray,
        dt: float | np.ndarray | None = None,
        latency: int | np.ndarray | None = None,
    ) -> None:
        """Reset sub-envs ``idx`` to the start ``states`` (``(k, 4)``).

        The actuator's ring holds 0 N, the observation's ring the start state; ``dt``, when
        given (``dt`` is randomized), is their new time step and sets their push probability;
        ``latency``, when given (``randomize_latency``), their new actuator latency.
        """
        if self.latency:
            self._forces[:, idx] = 0.0
        if latency is not None:
            self.latencies[idx] = latency
        if self.delay:
            self._states[:, idx] = states[None]
        if self.history:
            self._history[idx] = 0.0
        if self.past:
            self._fresh[idx] = True
        if dt is not None and self._random:
            self._probability[idx] = push_probability(self.effects, dt)
            if self._kick is not None:  # the rows still to come use the new probability
                r = self._counter - self._start
                self._kick[r:, idx] = np.where(
                    self._push_u[r:, idx] < self._probability[idx], self._signed[r:, idx], 0.0
                )

    def clear_actuator(self, idx: Index = ALL) -> None:
        """Empty the actuator's ring of sub-envs ``idx``: 0 N queued (a plant's fail-safe stop)."""
        if self.latency:
            self._forces[:, idx] = 0.0

    # --- actuator --------------------------------------------------------------------------
    def actuate(self, commanded: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The actuator force ``(N,)`` of this step: latency, then force noise, then saturation."""
        force = commanded
        if self.latency:
            size = self.latency + 1
            self._force_clock = c = self._force_clock + 1
            self._forces[c % size] = commanded
            if self._per_env:  # each sub-env's own latency (a new array)
                force = self._forces[(c - self.latencies) % size, self._columns]
            else:
                force = self._forces[(c + 1) % size]  # a view of the ring: copied below
            info["commanded_force"] = commanded
            if self._force_noise is None and self.limit is None and not self._per_env:
                force = force.copy()
        if self._force_noise is not None:
            noise = self._force_noise[self._t]
            force = force + noise
            info["force_noise"] = noise
        if self.limit is not None:
            clipped = np.minimum(np.maximum(force, self._low), self._high)
            info["saturated"] = clipped != force
            force = clipped
        return force

    def remember(self, units: np.ndarray) -> None:
        """Record this step's commanded actions ``(N,)`` (force / force_mag) in the history."""
        if self.history:
            h = self._history
            h[:, 1:] = h[:, :-1]
            h[:, 0] = units

    # --- pushes ----------------------------------------------------------------------------
    def pushes(
        self,
        steps: np.ndarray,
        info: dict[str, Any],
        external: tuple[float, float] | None = None,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Cart impulses and pole kicks ``(N,)`` of this step, or ``None`` when none can act.

        ``steps`` are the steps since each sub-env's reset (0 during the first one); ``external``
        adds a ``(cart, pole)`` push to every sub-env (the single env's :meth:`push`). Scheduled,
        external and random pushes add up, in that order.
        """
        if not self.pushing and external is None:
            return None
        if self._schedule_len:  # steps past the table's end read its last row, zero
            cart = self._cart_at.take(steps, mode="clip")
            pole = self._pole_at.take(steps, mode="clip")
        else:
            cart, pole = np.zeros(self.num_envs), np.zeros(self.num_envs)
        if external is not None:
            cart, pole = cart + external[0], pole + external[1]
        if self._kick is not None:  # random pushes (the block is computed before the first step)
            kick = self._kick[self._t]
            if self._random_cart:
                cart = cart + kick
            else:
                pole = pole + kick
        info["push_cart"] = cart
        info["push_pole"] = pole
        return cart, pole

    # --- observation -----------------------------------------------------------------------
    def observe(self, states: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """What the sub-envs observe ``(N, 4)`` after a step to ``states``: delay, then sensor noise."""
        if self.delay:
            size = self.delay + 1
            self._obs_clock = c = self._obs_clock + 1
            self._states[c % size] = states
            states = self._states[(c + 1) % size]
        return self.sense(states, info)

    def sense(self, states: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """``states`` plus this row's sensor noise (the first observation after a reset uses this alone)."""
        if self._sensor is None:
            return states
        noise = self._sensor[self._t]
        info["sensor_noise"] = noise
        observed: np.ndarray = states + noise
        return observed

    def augment(self, obs: np.ndarray) -> np.ndarray:
        """The task's observations ``(N, d)`` followed by the action history and the previous observations.

        ``(N, d + history_actions + history_observations * d)``; each call is one step (it
        records ``obs`` as the previous observation of the next one).
        """
        if not (self.history or self.past):
            return obs
        n, d = obs.shape
        width = d + self.history + self.past * d
        out = np.empty((n, width), dtype=obs.dtype)
        out[:, :d] = obs
        out[:, d : d + self.history] = self._history
        if self.past:
            if self._past is None:
                self._past = np.empty((self.past, n, d), dtype=obs.dtype)
            past = self._past
            fresh = self._fresh
            if fresh.any():  # a new episode: its first observation stands for the ones before it
                past[:, fresh] = obs[fresh]
                fresh[:] = False
            out[:, d + self.history :] = past.transpose(1, 0, 2).reshape(n, self.past * d)
            past[1:] = past[:-1]
            past[0] = obs
        return out
