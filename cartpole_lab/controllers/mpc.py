"""Nonlinear model-predictive control with CasADi: IPOPT, or real-time iterations (SQP-RTI).

At every step the controller solves, from the observed state ``s_0``,

    min  sum_{k<H} z_k' Q z_k + R u_k^2  +  z_H' P z_H
    s.t. s_{k+1} = step(s_k, u_k)          (the model's discrete step, multiple shooting)
         |u_k| <= force_limit,  |x_k| <= track_limit  (k >= 1)

and applies ``u_0``. ``step`` is :func:`cartpole_lab.model.step_function` (the same equations
and integrator as the simulation); ``P`` is the discrete LQR's Riccati solution, so the finite
horizon approximates the infinite one near upright. ``z`` is the state with the angle either as
is (``angle_cost="quadratic"``, for balance) or replaced by ``2 sin(theta / 2)``
(``angle_cost="cosine"``: its square ``2 (1 - cos theta)`` is periodic, for swing-up).

Each episode keeps its last solution; the next solve starts from it shifted by one step (warm
start). Two solvers:

- ``solver="ipopt"``: the problem is built once with ``Opti`` and compiled into a
  ``casadi.Function`` (``Opti.to_function``) that IPOPT solves to convergence at every step.
- ``solver="sqp-rti"``: a real-time iteration (Diehl's RTI, as in acados): one Gauss-Newton SQP
  step per control step from the shifted plan. The model is linearized along the plan, the
  states are eliminated (condensing: the predicted states are affine in the force corrections),
  and the dense QP over the ``H`` force corrections, with the force and track bounds as box and
  linear constraints, is solved by a QP solver that ships in the CasADi wheel (DAQP by
  default; qpOASES or qrqp). The linearization, the condensing, the QP and the rollout of the new
  forces through the model form one ``casadi.Function``: one call per step. A cold start (the
  first step of an episode) runs ``cold_iterations`` of these steps.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import casadi
import numpy as np

from cartpole_lab.controllers.base import ForceController, wrap_angle
from cartpole_lab.controllers.lqr import DEFAULT_Q, DEFAULT_R, LQRController
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.model.symbolic import step_function

ANGLE_COSTS = ("quadratic", "cosine")
SOLVERS = ("ipopt", "sqp-rti")
"""Solvers of :class:`MPCController`: IPOPT to convergence, or one SQP real-time iteration per step."""
QP_SOLVERS = ("daqp", "qpoases", "qrqp")
"""Dense QP solvers (shipped in the CasADi wheel) that the real-time iteration can use."""
"""How the MPC's cost measures the angle (see :class:`MPCController`)."""

MPC_SWINGUP_OPTIONS: dict[str, Any] = {
    "horizon": 60,
    "angle_cost": "cosine",
    "track_limit": 3.0,
    "q": (1.0, 0.1, 10.0, 0.1),
    "r": 0.01,
}
"""Options of the registered ``"mpc-swingup"``: a 1.2 s horizon at ``dt = 0.02`` reaches upright
from hanging in one plan with 10 N."""


DEFERRED_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM") if hasattr(signal, name))
"""Signals whose Python handlers wait for the end of a CasADi solve: CasADi's interrupt check
runs the handler inside the solve and then discards the exception it raises (Ctrl-C and
SIGTERM would be lost)."""


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Run the Python handlers of :data:`DEFERRED_SIGNALS` after the block (one solve, milliseconds).

    Meanwhile a signal is only recorded; when the block ends the handlers are restored and the
    one of the first recorded signal is called, in Python code, where the ``KeyboardInterrupt``
    it raises propagates. Blocking the signal would not do: another thread (a BLAS pool) takes
    it and the solve's check still runs the handler. Outside the main thread (where handlers
    cannot be set) a no-op; default and ignored dispositions are left as they are.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def record(signum: int, frame: object) -> None:
        caught.append(signum)

    previous: dict[int, Callable[[int, Any], Any]] = {}
    for sig in DEFERRED_SIGNALS:
        handler = signal.getsignal(sig)
        if callable(handler):
            previous[sig] = handler
            signal.signal(sig, record)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if caught:
            previous[caught[0]](caught[0], None)


def _call(function: Callable[..., Any], *args: Any) -> tuple[np.ndarray, np.ndarray]:
    """The plan ``(states, forces)`` of ``function(*args)`` as arrays, under :func:`deferred_signals`:
    a signal interrupts the solve and the conversion of CasADi's matrices (a handler raising inside
    ``DM.__array__`` would be a ``SystemError``) only once they are done."""
    with deferred_signals():
        xs, us = function(*args)
        return np.asarray(xs, dtype=np.float64), np.asarray(us, dtype=np.float64)


class MPCController(ForceController):
    """Nonlinear MPC over the model's discrete step, solved at every step (IPOPT or SQP-RTI).

    Parameters
    ----------
    params : CartPoleParams, optional
        The model the controller predicts with.
    horizon : int
        Prediction horizon ``H``, steps of ``params.dt``.
    q : sequence of 4 floats
        Stage weights ``diag(Q)`` on ``[x, x_dot, angle, theta_dot]``.
    r : float
        Force weight ``R``.
    terminal_weight : float
        Multiplier of the LQR cost-to-go ``P`` in the terminal cost (0 disables it).
    force_limit : float, optional
        Force bound, N; ``params.force_mag`` by default.
    track_limit : float
        Bound on ``|x|`` of the predicted states, m.
    angle_cost : {"quadratic", "cosine"}
        ``theta`` itself, or ``2 sin(theta / 2)`` (periodic, for swing-up), in the cost.
    max_iter : int
        IPOPT iteration limit per solve.
    tol : float
        IPOPT convergence tolerance.
    solver : {"ipopt", "sqp-rti"}
        IPOPT to convergence at every step, or one real-time SQP iteration per step.
    qp_solver : {"daqp", "qpoases", "qrqp"}
        QP solver of the real-time iteration.
    cold_iterations : int
        SQP iterations of the real-time solver on an episode's first step (no plan to shift yet).

    Attributes
    ----------
    last_solution : tuple of ndarray or None
        ``(states (N, 4, H+1), forces (N, H))`` planned at the last call.
    """

    name = "mpc"

    def __init__(
        self,
        params: CartPoleParams | None = None,
        *,
        horizon: int = 30,
        q: Any = DEFAULT_Q,
        r: float = DEFAULT_R,
        terminal_weight: float = 1.0,
        force_limit: float | None = None,
        track_limit: float = 2.4,
        angle_cost: str = "quadratic",
        max_iter: int = 100,
        tol: float = 1e-6,
        solver: str = "ipopt",
        qp_solver: str = "daqp",
        cold_iterations: int = 20,
    ) -> None:
        super().__init__(params)
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ConfigError(f"horizon: expected a positive integer, got {horizon!r}")
        if angle_cost not in ANGLE_COSTS:
            raise ConfigError(f"angle_cost: expected one of {', '.join(ANGLE_COSTS)}, got {angle_cost!r}")
        q_arr = np.asarray(q, dtype=float)
        if q_arr.shape != (4,) or np.any(q_arr < 0):
            raise ConfigError(f"q: expected 4 non-negative weights, got {q!r}")
        if not (np.isfinite(r) and r > 0):
            raise ConfigError(f"r: expected a positive number, got {r!r}")
        if not (np.isfinite(terminal_weight) and terminal_weight >= 0):
            raise ConfigError(f"terminal_weight: expected a non-negative number, got {terminal_weight!r}")
        limit = self.params.force_mag if force_limit is None else float(force_limit)
        if not (np.isfinite(limit) and 0 < limit <= self.params.force_mag):
            raise ConfigError(
                f"force_limit: expected a number in (0, force_mag={self.params.force_mag:g}], "
                f"got {force_limit!r}"
            )
        if not (np.isfinite(track_limit) and track_limit > 0):
            raise ConfigError(f"track_limit: expected a positive number, got {track_limit!r}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise ConfigError(f"max_iter: expected a positive integer, got {max_iter!r}")
        if solver not in SOLVERS:
            raise ConfigError(f"solver: expected one of {', '.join(SOLVERS)}, got {solver!r}")
        if qp_solver not in QP_SOLVERS:
            raise ConfigError(f"qp_solver: expected one of {', '.join(QP_SOLVERS)}, got {qp_solver!r}")
        if isinstance(cold_iterations, bool) or not isinstance(cold_iterations, int) or cold_iterations < 1:
            raise ConfigError(f"cold_iterations: expected a positive integer, got {cold_iterations!r}")
        self.horizon = horizon
        self.q = q_arr
        self.r = float(r)
        self.terminal_weight = float(terminal_weight)
        self.force_limit = limit
        self.track_limit = float(track_limit)
        self.angle_cost = angle_cost
        self.max_iter = max_iter
        self.tol = float(tol)
        self.solver = solver
        self.qp_solver = qp_solver
        self.cold_iterations = cold_iterations
        self.terminal_P = LQRController(self.params, q=q_arr, r=r).P * self.terminal_weight
        self._solve = self._build() if solver == "ipopt" else self._build_rti()
        self.last_solution: tuple[np.ndarray, np.ndarray] | None = None
        self._guess_x = np.zeros((1, 4, horizon + 1))
        self._guess_u = np.zeros((1, horizon))
        self._warm = np.zeros(1, dtype=bool)

    def _cost_state(self, s: Any) -> Any:
        if self.angle_cost == "quadratic":
            return s
        return casadi.vertcat(s[0], s[1], 2.0 * casadi.sin(s[2] / 2.0), s[3])

    def _build(self) -> casadi.Function:
        h = self.horizon
        f = step_function(self.params)
        opti = casadi.Opti()
        xs = opti.variable(4, h + 1)
        us = opti.variable(1, h)
        s0 = opti.parameter(4)
        q = casadi.diag(casadi.DM(self.q))
        cost = 0
        opti.subject_to(xs[:, 0] == s0)
        for k in range(h):
            z = self._cost_state(xs[:, k])
            cost += casadi.bilin(q, z, z) + self.r * us[0, k] ** 2
            opti.subject_to(xs[:, k + 1] == f(xs[:, k], us[0, k]))
        z_end = self._cost_state(xs[:, h])
        cost += casadi.bilin(casadi.DM(self.terminal_P), z_end, z_end)
        opti.minimize(cost)
        opti.subject_to(opti.bounded(-self.force_limit, us, self.force_limit))
        opti.subject_to(opti.bounded(-self.track_limit, xs[0, 1:], self.track_limit))
        opti.solver(
            "ipopt",
            {"expand": True, "print_time": False, "error_on_fail": False},
            {"print_level": 0, "sb": "yes", "max_iter": self.max_iter, "tol": self.tol},
        )
        return opti.to_function("cartpole_mpc", [s0, xs, us], [xs, us])

    def _build_rti(self) -> casadi.Function:
        h = self.horizon
        f = step_function(self.params)
        sx, su = casadi.SX.sym("s", 4), casadi.SX.sym("u")
        nxt = f(sx, su)
        z = self._cost_state(sx)
        # the model's step, its Jacobians, and the cost's state map with its Jacobian
        lin = casadi.Function("lin", [sx, su], [nxt, casadi.jacobian(nxt, sx), casadi.jacobian(nxt, su)])
        zf = casadi.Function("zf", [sx], [z, casadi.jacobian(z, sx)])
        sqrt_q = np.sqrt(self.q)
        # terminal cost z' P z = |L' z|^2 (P is positive definite; a zero weight leaves no term)
        chol = np.linalg.cholesky(self.terminal_P).T if self.terminal_weight > 0 else np.zeros((0, 4))

        s0 = casadi.SX.sym("s0", 4)
        xb = casadi.SX.sym("X", 4, h + 1)
        ub = casadi.SX.sym("U", 1, h)
        # predicted state deviation dx_k = gam_mat_k du + gam_k (condensing, with the plan's gaps)
        gam = s0 - xb[:, 0]
        gam_mat = casadi.SX(4, h)
        rows, rhs, track_rows, track_val = [], [], [], []
        for k in range(h):
            zk, jk = zf(xb[:, k])
            rows.append(sqrt_q[:, None] * casadi.mtimes(jk, gam_mat))
            rhs.append(sqrt_q * (zk + casadi.mtimes(jk, gam)))
            unit = casadi.SX(1, h)
            unit[0, k] = np.sqrt(self.r)
            rows.append(unit)
            rhs.append(np.sqrt(self.r) * ub[0, k])
            fk, ak, bk = lin(xb[:, k], ub[0, k])
            gam_mat = casadi.mtimes(ak, gam_mat)
            gam_mat[:, k] += bk
            gam = casadi.mtimes(ak, gam) + fk - xb[:, k + 1]
            track_rows.append(gam_mat[0, :])
            track_val.append(xb[0, k + 1] + gam[0])
        zh, jh = zf(xb[:, h])
        rows.append(casadi.mtimes(chol, casadi.mtimes(jh, gam_mat)))
        rhs.append(casadi.mtimes(chol, zh + casadi.mtimes(jh, gam)))
        m = casadi.vertcat(*rows)
        r0 = casadi.vertcat(*rhs)
        a = casadi.vertcat(*track_rows)
        c = casadi.vertcat(*track_val)
        lim, track = self.force_limit, self.track_limit
        # the condensed least-squares rows (SX); their products M'M and M'r are left to the MX
        # graph, whose sparse numeric products cost far fewer operations than symbolic ones
        qp_rows = casadi.Function(
            "qp_rows", [s0, xb, ub], [m, r0, a, -track - c, track - c, -lim - ub.T, lim - ub.T]
        )
        u_sym = casadi.SX.sym("u", 1, h)
        rolled = [s0]
        for k in range(h):
            rolled.append(f(rolled[-1], u_sym[0, k]))
        rollout = casadi.Function("rollout", [s0, u_sym], [casadi.horzcat(*rolled)])
        options: dict[str, Any] = {"error_on_fail": False}
        if self.qp_solver == "qpoases":
            options["printLevel"] = "none"
        elif self.qp_solver == "qrqp":
            options.update(print_iter=False, print_header=False, print_info=False)
        dense = casadi.Sparsity.dense(h, h)
        qp = casadi.conic("cartpole_mpc_qp", self.qp_solver, {"h": dense, "a": dense}, options)

        s0m = casadi.MX.sym("s0", 4)
        xm = casadi.MX.sym("X", 4, h + 1)
        um = casadi.MX.sym("U", 1, h)
        mm, rr, aa, lba, uba, lbx, ubx = qp_rows(s0m, xm, um)
        du = qp(
            h=casadi.mtimes(mm.T, mm), g=casadi.mtimes(mm.T, rr), a=aa, lba=lba, uba=uba, lbx=lbx, ubx=ubx
        )["x"]
        # clip: the QP's box is exact, but an unsolved QP must not push the plan out of bounds
        u_new = casadi.fmin(casadi.fmax(um + du.T, -lim), lim)
        # the new plan: the corrected forces rolled out through the model from the observed state
        return casadi.Function("cartpole_mpc_rti", [s0m, xm, um], [rollout(s0m, u_new), u_new])

    def reset(self, n: int = 1) -> None:
        """Start ``n`` episodes: forget the warm starts."""
        self._guess_x = np.zeros((int(n), 4, self.horizon + 1))
        self._guess_u = np.zeros((int(n), self.horizon))
        self._warm = np.zeros(int(n), dtype=bool)
        self.last_solution = None

    def plan(self, obs: np.ndarray, episode: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Solve from one observation ``(4,)``; returns ``(states (4, H+1), forces (H,))``.

        Uses and updates the warm start of ``episode``.
        """
        s = np.array(obs, dtype=np.float64)
        s[2] = float(wrap_angle(s[2]))
        if self._warm[episode]:
            guess_x = self._guess_x[episode]
            # the previous plan continues from the angle it had: shift it to the observed branch
            guess_x[2] += s[2] - guess_x[2, 0]
            guess_u = self._guess_u[episode]
        else:
            guess_x = np.repeat(s[:, None], self.horizon + 1, axis=1)
            guess_u = np.zeros(self.horizon)
        xs, us = _call(self._solve, s, guess_x, guess_u[None, :])
        if self.solver == "sqp-rti" and not self._warm[episode]:
            for _ in range(self.cold_iterations - 1):
                xs, us = _call(self._solve, s, xs, us)
        xs = np.asarray(xs, dtype=np.float64)
        us = np.asarray(us, dtype=np.float64).reshape(self.horizon)
        self._guess_x[episode, :, :-1] = xs[:, 1:]
        self._guess_x[episode, :, -1] = xs[:, -1]
        self._guess_u[episode, :-1] = us[1:]
        self._guess_u[episode, -1] = us[-1]
        self._warm[episode] = True
        return xs, us

    def force_batch(self, obs: np.ndarray) -> np.ndarray:
        """Forces, N, of shape ``(N,)``: the first planned force of each episode's solve."""
        s = np.asarray(obs, dtype=np.float64)
        if self._warm.shape != (len(s),):
            self.reset(len(s))
        out = np.empty(len(s))
        plans_x = np.empty((len(s), 4, self.horizon + 1))
        plans_u = np.empty((len(s), self.horizon))
        for i in range(len(s)):
            plans_x[i], plans_u[i] = self.plan(s[i], i)
            out[i] = plans_u[i, 0]
        self.last_solution = (plans_x, plans_u)
        return np.clip(out, -self.force_limit, self.force_limit)
