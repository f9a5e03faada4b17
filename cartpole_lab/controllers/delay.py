"""LQR that knows the loop's delay: ``control.dlqr`` on the delay-augmented discrete model.

With ``d`` steps of actuator latency the force applied at step ``k`` is the one commanded at
``k - d``: ``s[k+1] = A s[k] + B c[k-d]``. The state of that plant is the cart-pole's state plus
the ``d`` commands still in flight, ``z[k] = (s[k], c[k-d], ..., c[k-1])``, and it is linear::

    z[k+1] = Aa z[k] + Ba c[k],   Aa = [[A, B, 0 ... 0],      Ba = [0, ..., 0, 1]'
                                        [0, 0, 1 ... 0],
                                        ...
                                        [0, 0, 0 ... 1],
                                        [0, 0, 0 ... 0]]

(``A``, ``B`` the exact Jacobians of the integrator's step, as :class:`LQRController` uses).
``control.dlqr(Aa, Ba, blockdiag(Q, w I), R)`` gives the gain ``Ka = [Ks, Kc]``: the force is
``-Ks s - Kc c`` on the observed state and the controller's own record of the commands it sent.
The optimum of this cost is a state predictor in disguise (the Smith predictor of the delay):
it acts on where the pending commands will carry the state.

An observation delay of ``d_o`` steps has the same structure with ``d = d_a + d_o`` (the
observed state is ``s[k - d_o]``, with ``d_a + d_o`` commands after it), so ``latency`` is the
whole loop delay; :func:`delay_design_options` reads it from an environment's effects.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.linalg

from cartpole_lab.controllers.base import ForceController, wrap_angle
from cartpole_lab.controllers.lqr import DEFAULT_Q, DEFAULT_R, lqr_weights
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.linearize import linearize_discrete
from cartpole_lab.model.params import CartPoleParams

ENV_DESIGNED: frozenset[str] = frozenset({"lqr-delay"})
"""Registered names designed on the environment's effects (:func:`delay_design_options`)."""


def augmented_model(a: np.ndarray, b: np.ndarray, latency: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Aa, Ba)`` of the plant ``s[k+1] = A s[k] + B c[k - latency]`` with the pending commands as states.

    The augmented state is ``(s, c[k-d], ..., c[k-1])``: oldest pending command first.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float).reshape(len(a), 1)
    n, d = len(a), int(latency)
    if d == 0:
        return a.copy(), b.copy()
    aa = np.zeros((n + d, n + d))
    aa[:n, :n] = a
    aa[:n, n : n + 1] = b
    aa[n : n + d - 1, n + 1 : n + d] = np.eye(d - 1)
    ba = np.zeros((n + d, 1))
    ba[n + d - 1, 0] = 1.0
    return aa, ba


class DelayLQRController(ForceController):
    """LQR on the delay-augmented model, with its own record of the forces it commanded.

    Needs only the bare observation: the pending commands come from the controller's buffer
    (one row per parallel episode, zeros at :meth:`reset`, as the actuator's latency ring). Each
    :meth:`force_batch` call is one step: it appends the force it computed to the buffer, and
    :meth:`commanded` (called by the adapters) replaces that entry with the force actually sent
    (the discrete task's ``+-F``), clipped at ``force_limit`` when the plant's saturation is known.
    With ``latency=0`` it is :class:`~cartpole_lab.controllers.lqr.LQRController`.

    Parameters
    ----------
    params : CartPoleParams, optional
        The model it is designed on (CartPole-v1's by default).
    latency : int
        Loop delay in steps (actuator latency plus observation delay).
    q, r : optional
        State and force weights, as :class:`LQRController`'s.
    pending_weight : float
        Weight of each pending command in the augmented cost (0: only the state and the force cost).
    force_limit : float or None
        The actuator's saturation, N, applied to the recorded commands (the plant clips them).

    Attributes
    ----------
    K : ndarray (1, 4 + latency)
        Gain on ``(s, c[k-d], ..., c[k-1])``.
    P : ndarray
        Riccati solution of the augmented problem.
    poles : ndarray
        Closed-loop eigenvalues of the augmented linear model.
    """

    name = "lqr-delay"

    def __init__(
        self,
        params: CartPoleParams | None = None,
        latency: int = 0,
        q: Any = DEFAULT_Q,
        r: float = DEFAULT_R,
        pending_weight: float = 0.0,
        force_limit: float | None = None,
    ) -> None:
        super().__init__(params)
        if isinstance(latency, bool) or not isinstance(latency, (int, np.integer)) or latency < 0:
            raise ConfigError(f"latency: expected a non-negative integer number of steps, got {latency!r}")
        q_mat, self.R = lqr_weights(q, r)
        if not (np.isfinite(pending_weight) and pending_weight >= 0):
            raise ConfigError(f"pending_weight: expected a non-negative number, got {pending_weight!r}")
        if force_limit is not None and not (np.isfinite(force_limit) and force_limit > 0):
            raise ConfigError(f"force_limit: expected a positive number of newtons, got {force_limit!r}")
        self.latency = d = int(latency)
        self.force_limit = None if force_limit is None else float(force_limit)
        self.plant = linearize_discrete(self.params)
        self.A, self.B = augmented_model(self.plant.A, self.plant.B, d)
        self.Q = scipy.linalg.block_diag(q_mat, pending_weight * np.eye(d))
        import control  # lazy: python-control imports matplotlib, scipy.signal (1.5 CPU-s)

        k, p, e = control.dlqr(self.A, self.B, self.Q, self.R)
        self.K = np.asarray(k, dtype=float).reshape(1, 4 + d)
        self.P = np.asarray(p, dtype=float)
        self.poles = np.asarray(e)
        self._ks, self._kc = self.K[0, :4].copy(), self.K[0, 4:].copy()
        self.pending = np.zeros((1, d))

    def reset(self, n: int = 1) -> None:
        """Start ``n`` episodes: no command in flight."""
        self.pending = np.zeros((int(n), self.latency))

    def force_batch(self, obs: np.ndarray) -> np.ndarray:
        """Forces ``clip(-Ks s - Kc c)`` of shape ``(N,)``; records them as this step's commands."""
        s = np.asarray(obs, dtype=np.float64)
        if self.pending.shape[0] != len(s):
            self.reset(len(s))
        theta = wrap_angle(s[:, 2])
        k = self._ks
        u = -(s[:, 0] * k[0] + s[:, 1] * k[1] + theta * k[2] + s[:, 3] * k[3])
        if self.latency:
            u = u - self.pending @ self._kc
        u = self.saturate(u)
        self._record(u, shift=True)
        return u

    def commanded(self, forces: np.ndarray) -> None:
        """Replace this step's recorded commands with the forces actually sent."""
        self._record(np.asarray(forces, dtype=np.float64), shift=False)

    def _record(self, forces: np.ndarray, shift: bool) -> None:
        if not self.latency:
            return
        if self.force_limit is not None:
            forces = np.clip(forces, -self.force_limit, self.force_limit)
        if shift:
            self.pending[:, :-1] = self.pending[:, 1:]
        self.pending[:, -1] = forces


def delay_design_options(effects: Any) -> dict[str, Any]:
    """The :class:`DelayLQRController` options an environment's effects imply.

    ``latency``: actuator latency plus observation delay; ``force_limit``: the effects' saturation
    (when set); a randomized latency raises ``ValueError``. ``effects`` is an
    :class:`~cartpole_lab.envs.options.Effects` (or anything with its attributes), a mapping of
    environment keywords (an ``effects=`` entry and the per-field keywords over it; other keys
    are ignored), or ``None`` (no effect: ``{"latency": 0}``). Read by name, so this module
    need not import the environments (which import the controllers).
    """
    values = _design_fields(effects)
    randomized = values.get("randomize_latency")
    if randomized is not None:
        raise ConfigError(
            f"lqr-delay: designed on one latency, the env draws it from {list(randomized)}; "
            "give latency=STEPS"
        )
    latency = int(values.get("actuator_latency") or 0) + int(values.get("observation_delay") or 0)
    options: dict[str, Any] = {"latency": latency}
    if values.get("force_limit") is not None:
        options["force_limit"] = float(values["force_limit"])
    return options


_DESIGN_FIELDS = ("actuator_latency", "observation_delay", "force_limit", "randomize_latency")


def _design_fields(effects: Any) -> dict[str, Any]:
    """The effect fields a delay design reads, from an ``Effects``, a keyword mapping or ``None``."""
    if effects is None:
        return {}
    if isinstance(effects, Mapping):
        values = _design_fields(effects.get("effects"))
        values.update({k: effects[k] for k in _DESIGN_FIELDS if k in effects})
        return values
    return {k: getattr(effects, k, None) for k in _DESIGN_FIELDS}


def env_designed_options(name: str, effects: Any, given: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The options that policy ``name`` takes from an environment's effects, merged with ``given``.

    For the names of :data:`ENV_DESIGNED` (``lqr-delay``) without a ``latency`` in ``given``:
    :func:`delay_design_options` under ``given``; otherwise ``given`` alone. The command line and
    the study runner call it, so ``lqr-delay`` is designed on each plant's delay unless its
    options name one.
    """
    given = dict(given or {})
    if name not in ENV_DESIGNED or "latency" in given:
        return given
    return {**delay_design_options(effects), **given}
