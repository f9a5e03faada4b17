"""Least-squares identification of the cart-pole's parameters from a logged trajectory.

The model is the project's own discrete step (:func:`cartpole_lab.model.parametric_step_function`,
the equations of :mod:`cartpole_lab.model.dynamics` with some parameters symbolic). The fit is by
multiple shooting over short segments: the log is cut into segments of ``segment`` steps, each
with its own initial state as a decision variable, and the model is simulated from it with the
logged forces. The residuals are the observations minus the simulated states, each channel
divided by its sensor noise (given, or estimated from a first fit's residuals). IPOPT minimises
their sum of squares over the parameters and the segments' initial states together.

The segments are not joined by continuity constraints: the open-loop cart-pole is unstable (a
pole at about +4 rad/s for CartPole-v1's constants), so one simulation across a long log would
amplify any parameter error, or any disturbance the model does not have, by ``exp(4 t)``. Short
segments bound that amplification, and free initial states absorb disturbances between them.

Uncertainty is the Gauss-Newton covariance at the optimum, ``s^2 (J'J)^-1`` of the normalised
residuals' Jacobian ``J`` (the segments' states eliminated by the Schur complement), with
``s^2`` the residuals' reduced chi-square. A combination of parameters the data cannot tell apart
(a near-null direction of ``J'J``) is reported as not identifiable, with an infinite standard
error, instead of a value.

Actuator: the logged ``force_applied_N`` drives the model wherever it differs from the command
(a simulated plant knows what it applied). Otherwise the model is driven by the command through a
first-order actuator ``u_k = u_{k-1} + (1 - exp(-dt / lag)) (gain c_k - u_{k-1})`` (the motor
lag of the loop's ``SimulatedPlant``, with a gain, starting at rest), whose ``actuator_gain`` and
``actuator_lag`` can be fitted with the rest. Where the applied force is logged, they are fitted
to it from the command directly.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi
import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.model.symbolic import SYMBOLIC_FIELDS, parametric_step_function
from cartpole_lab.sysid.log import TrajectoryLog

logger = logging.getLogger(__name__)

ACTUATOR_FIELDS: tuple[str, ...] = ("actuator_gain", "actuator_lag")
"""The actuator's parameters: gain (dimensionless) and first-order time constant, s."""

FITTABLE: tuple[str, ...] = SYMBOLIC_FIELDS + ACTUATOR_FIELDS
"""Names :func:`identify` can fit."""

DEFAULT_FIT: tuple[str, ...] = ("cart_mass", "pole_mass", "pole_half_length")
"""What :func:`identify` fits unless told otherwise."""

CHANNELS: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")

_POSITIVE = {"gravity", "cart_mass", "pole_mass", "pole_half_length", "actuator_gain"}
_DEFAULT_SCALE = {"cart_friction": 0.01, "pole_friction": 0.01, "actuator_lag": 0.02}
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")
"""IPOPT's statuses that mean the fit is at its optimum (the last: warm-started at it already)."""
_REWEIGHTINGS = 4  # at most this many fits to estimate the noise, before the final one
_NULL_TOL = 1e-5  # singular value of the normalised Jacobian (relative) below which a direction is null


def actuator_response(command: Sequence[Any], gain: Any, lag: Any, dt: float) -> list[Any]:
    """Forces of the first-order actuator for the commands ``command`` (floats or CasADi symbols).

    ``u_k = u_{k-1} + (1 - exp(-dt / lag)) * (gain * c_k - u_{k-1})`` with ``u_{-1} = 0``: the
    step response of ``lag * du/dt = gain * c - u`` over one step, exact pass-through at
    ``lag = 0``.
    """
    if isinstance(lag, (int, float)):
        alpha: Any = 1.0 if lag == 0 else -math.expm1(-dt / lag)
    else:
        alpha = 1.0 - casadi.exp(-dt / lag)
    out: list[Any] = []
    u: Any = 0.0
    for c in command:
        u = u + alpha * (gain * c - u)
        out.append(u)
    return out


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted parameter.

    Attributes
    ----------
    name : str
        Field of :class:`CartPoleParams`, or ``actuator_gain`` / ``actuator_lag``.
    value : float
        The estimate.
    std : float
        Its standard error (``inf`` where not identifiable).
    initial : float
        The starting value of the fit.
    identifiable : bool
        False where the data cannot determine it: it lies in a near-null direction of the
        information matrix, or its standard error exceeds its scale (its nominal magnitude).
    """

    name: str
    value: float
    std: float
    initial: float
    identifiable: bool

    @property
    def rel_std(self) -> float:
        """Standard error relative to the estimate's magnitude."""
        return float(self.std / abs(self.value)) if self.value != 0 else float("inf")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for JSON (``std`` as ``None`` where infinite)."""
        return {
            "value": self.value,
            "std": self.std if np.isfinite(self.std) else None,
            "rel_std": self.rel_std if np.isfinite(self.rel_std) else None,
            "initial": self.initial,
            "identifiable": self.identifiable,
        }


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`identify` found.

    Attributes
    ----------
    estimates : dict of str to ParameterEstimate
        The fitted parameters, in the order asked.
    base : CartPoleParams
        The fixed parameters (and the fit's starting values), with the log's ``dt``.
    covariance : ndarray (p, p)
        Covariance of the estimates (``inf`` in rows and columns of unidentifiable ones).
    noise_std : ndarray (4,)
        Per-channel sensor noise the residuals were divided by (given or estimated).
    residual_rms : ndarray (4,)
        Root mean square of the state residuals per channel, SI units.
    residuals : ndarray (N, 4)
        Observation minus model, per step and channel.
    chi2_dof : float
        Sum of squared normalised residuals over the degrees of freedom.
    null_directions : list of dict
        Combinations of parameters the data cannot tell apart, one dict per near-null direction:
        the weights of a unit vector of relative changes of the estimates along which the fit
        does not change.
    force_source : str
        ``"applied"`` (the logged applied force drove the model) or ``"command"`` (the command,
        through the actuator model).
    actuator_rms : float or None
        RMS of the actuator fit's residuals, N, where it was fitted to a logged applied force.
    n_samples : int
        Observations used.
    segment : int
        Steps per shooting segment.
    converged : bool
        Whether IPOPT reported success on every fit.
    """

    estimates: dict[str, ParameterEstimate]
    base: CartPoleParams
    covariance: np.ndarray
    noise_std: np.ndarray
    residual_rms: np.ndarray
    residuals: np.ndarray = field(repr=False)
    chi2_dof: float
    null_directions: list[dict[str, float]]
    force_source: str
    actuator_rms: float | None
    n_samples: int
    segment: int
    converged: bool

    @property
    def identifiable(self) -> bool:
        """Whether every fitted parameter is identifiable."""
        return all(e.identifiable for e in self.estimates.values())

    def to_params(self) -> CartPoleParams:
        """:class:`CartPoleParams` with the fitted physical fields replaced by their estimates."""
        changes = {n: e.value for n, e in self.estimates.items() if n in SYMBOLIC_FIELDS}
        return self.base.replace(**changes)

    def actuator(self) -> dict[str, float]:
        """The actuator's gain and lag (the fitted values, or the fixed ones)."""
        out = {"actuator_gain": 1.0, "actuator_lag": 0.0}
        out.update({n: e.value for n, e in self.estimates.items() if n in ACTUATOR_FIELDS})
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for JSON: estimates, identified parameters, residual statistics."""
        return {
            "estimates": {n: e.to_dict() for n, e in self.estimates.items()},
            "params": self.to_params().to_dict(),
            "actuator": self.actuator(),
            "identifiable": self.identifiable,
            "null_directions": self.null_directions,
            "residuals": {
                "rms": dict(zip(CHANNELS, map(float, self.residual_rms), strict=True)),
                "noise_std": dict(zip(CHANNELS, map(float, self.noise_std), strict=True)),
                "chi2_dof": self.chi2_dof,
                "actuator_rms_N": self.actuator_rms,
            },
            "force_source": self.force_source,
            "n_samples": self.n_samples,
            "segment": self.segment,
            "dt": self.base.dt,
            "converged": self.converged,
        }


def _least_squares(
    residual: casadi.SX, w: casadi.SX, weights: casadi.SX, n_params: int, prior: float
) -> casadi.Function:
    """IPOPT on ``0.5 |residual|^2`` plus a weak pull of the first ``n_params`` variables to 0.

    ``weights`` is a parameter of the problem (the inverse noise), so one solver serves both
    passes of :func:`identify`.
    """
    objective = 0.5 * casadi.sumsqr(residual) + 0.5 * prior**2 * casadi.sumsqr(w[:n_params])
    return casadi.nlpsol(
        "sysid",
        "ipopt",
        {"x": w, "p": weights, "f": objective},
        {
            "print_time": False,
            "show_eval_warnings": False,
            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": 200, "tol": 1e-8},
        },
    )


def _solve(
    solver: casadi.Function, w0: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, p: Any
) -> tuple[np.ndarray, bool]:
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, p=p)
    status = solver.stats()["return_status"]
    return np.asarray(sol["x"], dtype=np.float64).ravel(), status in _CONVERGED


def identify(
    log: TrajectoryLog,
    fit: Sequence[str] = DEFAULT_FIT,
    *,
    initial: CartPoleParams | None = None,
    actuator_gain: float = 1.0,
    actuator_lag: float = 0.0,
    segment: int = 50,
    noise_std: Sequence[float] | None = None,
    dt: float | None = None,
) -> IdentificationResult:
    """Fit parameters of the model to a logged trajectory by multiple-shooting least squares.

    Parameters
    ----------
    log : TrajectoryLog
        The run (see :func:`cartpole_lab.sysid.read_log`).
    fit : sequence of str
        Names to fit, of :data:`FITTABLE`.
    initial : CartPoleParams, optional
        Starting values of the fitted fields and values of the others (CartPole-v1's by
        default); its ``dt`` is replaced by the log's.
    actuator_gain, actuator_lag : float
        Starting (or fixed) values of the actuator's gain and time constant, s.
    segment : int
        Steps per shooting segment (>= 2).
    noise_std : sequence of 4 floats, optional
        Sensor noise per channel; estimated from a first fit's residuals when omitted.
    dt : float, optional
        Control period, s; the median spacing of the log's timestamps by default.

    Returns
    -------
    IdentificationResult
    """
    names = list(fit)
    unknown = [n for n in names if n not in FITTABLE]
    if unknown:
        raise ConfigError(f"fit: unknown parameter(s) {', '.join(unknown)}; fittable: {', '.join(FITTABLE)}")
    if not names or len(set(names)) != len(names):
        raise ConfigError(f"fit: expected distinct parameter names, got {names!r}")
    if isinstance(segment, bool) or not isinstance(segment, int) or segment < 2:
        raise ConfigError(f"segment: expected an integer >= 2, got {segment!r}")
    if len(log) < 2 * segment:
        raise ConfigError(f"log: {len(log)} rows, fewer than two segments of {segment} steps")
    if not (actuator_gain > 0 and actuator_lag >= 0):
        raise ConfigError("actuator_gain must be positive and actuator_lag non-negative")
    step_dt = log.dt if dt is None else float(dt)
    base = (initial or CartPoleParams()).replace(dt=step_dt)
    given_noise = None if noise_std is None else np.asarray(noise_std, dtype=np.float64)
    if given_noise is not None and (given_noise.shape != (4,) or np.any(given_noise <= 0)):
        raise ConfigError(f"noise_std: expected 4 positive numbers, got {noise_std!r}")

    start = {**base.to_dict(), "actuator_gain": float(actuator_gain), "actuator_lag": float(actuator_lag)}
    if "actuator_lag" in names:  # at lag 0 the step's response is flat in the lag: start at dt
        start["actuator_lag"] = max(start["actuator_lag"], step_dt)
    theta0 = np.array([start[n] for n in names], dtype=np.float64)
    scale = np.array(
        [abs(v) if v != 0 else _DEFAULT_SCALE.get(n, 1.0) for n, v in zip(names, theta0, strict=True)]
    )
    if "actuator_lag" in names:
        scale[names.index("actuator_lag")] = max(scale[names.index("actuator_lag")], step_dt)
    lower = np.array(
        [
            (1e-3 * v if n in _POSITIVE else 1e-4 * step_dt if n == "actuator_lag" else 0.0)
            for n, v in zip(names, theta0, strict=True)
        ]
    )
    zlb = (lower - theta0) / scale
    phys = [n for n in names if n in SYMBOLIC_FIELDS]
    act = [n for n in names if n in ACTUATOR_FIELDS]
    converged = True

    # actuator: fitted to the logged applied force, or part of the model driven by the command
    actuator_rms = None
    act_est: dict[str, tuple[float, float]] = {}
    if log.applied_logged:
        force_source = "applied"
        forces: Any = list(log.force_applied)
        if act:
            act_est, actuator_rms, ok = _fit_actuator(log, act, start, step_dt)
            converged &= ok
    else:
        force_source = "command"

    # the state fit: w = [z (scaled model parameters), segment initial states]
    model_names = phys + ([] if force_source == "applied" else act)
    idx = [names.index(n) for n in model_names]
    n_p = len(model_names)
    obs = log.obs
    n = len(log)
    seg_starts = list(range(0, n - segment // 2, segment))
    n_seg = len(seg_starts)
    w = casadi.SX.sym("w", n_p + 4 * n_seg)
    theta = [theta0[i] + scale[i] * w[j] for j, i in enumerate(idx)]
    values = dict(zip(model_names, theta, strict=True))
    step_fn = parametric_step_function(base, phys)
    theta_phys = casadi.vertcat(*[values[nm] for nm in phys]) if phys else casadi.DM.zeros(0, 1)
    if force_source == "command":
        forces = actuator_response(
            list(log.force_cmd),
            values.get("actuator_gain", start["actuator_gain"]),
            values.get("actuator_lag", start["actuator_lag"]),
            step_dt,
        )
    preds = []
    for j, k0 in enumerate(seg_starts):
        k1 = seg_starts[j + 1] if j + 1 < n_seg else n
        s = w[n_p + 4 * j : n_p + 4 * j + 4]
        for k in range(k0, k1):
            preds.append(s)
            if k + 1 < k1:
                s = step_fn(s, forces[k], theta_phys)
    pred = casadi.horzcat(*preds).T  # (n, 4)
    pred_fn = casadi.Function("pred", [w], [pred])
    inv_noise = casadi.SX.sym("inv_noise", 4)
    residual = casadi.vec((casadi.DM(obs) - pred) * casadi.repmat(inv_noise.T, n, 1))
    solver = _least_squares(residual, w, inv_noise, n_p, prior=1e-2)  # prior: 100 scales wide
    w0 = np.concatenate([np.zeros(n_p), obs[seg_starts].ravel()])
    lbw = np.concatenate([zlb[idx], np.full(4 * n_seg, -np.inf)])
    ubw = np.full_like(lbw, np.inf)

    # noise: given, or estimated by re-weighting: a first fit weights each channel by its
    # step-to-step spread, each next one by the previous fit's residuals, until they agree
    noise = given_noise
    if noise is None:
        noise = np.maximum(np.std(np.diff(obs, axis=0), axis=0), 1e-9)
        for _ in range(_REWEIGHTINGS):
            w0, ok = _solve(solver, w0, lbw, ubw, 1.0 / noise)
            converged &= ok
            res = obs - np.asarray(pred_fn(w0))
            # each segment's initial state takes one degree of freedom from every channel
            new = np.maximum(np.sqrt(np.sum(res**2, axis=0) / max(n - n_seg - n_p, 1)), 1e-12)
            done = bool(np.all(np.abs(new / noise - 1.0) < 0.05))
            noise = new
            if done:
                break
    w_hat, ok = _solve(solver, w0, lbw, ubw, 1.0 / noise)
    converged &= ok
    residuals = obs - np.asarray(pred_fn(w_hat))

    # Gauss-Newton covariance, the segments' states eliminated (Schur complement)
    jac = casadi.Function("residual_jacobian", [w, inv_noise], [casadi.jacobian(residual, w)])
    j_all = np.asarray(jac(w_hat, 1.0 / noise).full())
    dof = max(j_all.shape[0] - j_all.shape[1], 1)
    s2 = float(np.sum((residuals / noise) ** 2)) / dof
    cov_z, null_dirs = _schur_covariance(j_all, n_p, n_seg)
    estimates: dict[str, ParameterEstimate] = {}
    p_cov = np.full((len(names), len(names)), np.inf)
    for a, na in enumerate(model_names):
        for b, nb in enumerate(model_names):
            ia, ib = names.index(na), names.index(nb)
            p_cov[ia, ib] = cov_z[a, b] * s2 * scale[ia] * scale[ib]
    null_weight = np.zeros(len(names))
    null_report = []
    z_hat = w_hat[:n_p]
    for vec in null_dirs:
        # as relative changes of the estimates: d(theta_i) / |theta_i|
        estimate = np.abs(theta0[idx] + scale[idx] * z_hat)
        rel = vec * scale[idx] / np.where(estimate > 0, estimate, scale[idx])
        rel /= np.linalg.norm(rel)
        combo = {}
        for a, na in enumerate(model_names):
            null_weight[names.index(na)] = max(null_weight[names.index(na)], abs(rel[a]))
            if abs(rel[a]) > 0.05:
                combo[na] = float(rel[a])
        null_report.append(combo)
    for i, name in enumerate(names):
        if name in act_est:
            value, std = act_est[name]
            p_cov[i, i] = std**2
        elif name in model_names:
            value = float(theta0[i] + scale[i] * w_hat[model_names.index(name)])
            std = float(np.sqrt(p_cov[i, i])) if null_weight[i] <= 0.05 else float("inf")
        else:  # an actuator parameter asked for where nothing determines it
            value, std = float(theta0[i]), float("inf")
        if not np.isfinite(std):
            p_cov[i, :] = p_cov[:, i] = np.inf
        estimates[name] = ParameterEstimate(
            name=name, value=value, std=std, initial=float(theta0[i]), identifiable=bool(std < scale[i])
        )
    logger.info("sysid: %d samples, %d segments, chi2/dof %.3f", n, n_seg, s2)
    return IdentificationResult(
        estimates=estimates,
        base=base,
        covariance=p_cov,
        noise_std=np.asarray(noise, dtype=np.float64),
        residual_rms=np.sqrt(np.mean(residuals**2, axis=0)),
        residuals=residuals,
        chi2_dof=s2,
        null_directions=null_report,
        force_source=force_source,
        actuator_rms=actuator_rms,
        n_samples=n,
        segment=segment,
        converged=converged,
    )


def _schur_covariance(j: np.ndarray, n_p: int, n_seg: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """``(J'J)^-1`` of the first ``n_p`` variables, the block-diagonal segment states eliminated.

    Each segment's parameter columns are projected off its state columns (by QR, without forming
    ``J'J``, for accuracy), the result's columns normalised and decomposed by SVD. Returns the
    (pseudo-)inverse of the reduced information matrix and its near-null directions (unit vectors
    of the first ``n_p`` variables).
    """
    jp = j[:, :n_p].copy()
    for seg in range(n_seg):
        js = j[:, n_p + 4 * seg : n_p + 4 * seg + 4]
        rows = np.flatnonzero(np.any(js != 0, axis=1))
        q, _ = np.linalg.qr(js[rows])
        jp[rows] -= q @ (q.T @ jp[rows])
    d = np.linalg.norm(jp, axis=0)
    d_safe = np.where(d > 0, d, 1.0)
    _, sv, vt = np.linalg.svd(jp / d_safe, full_matrices=False)
    keep = sv > _NULL_TOL * max(sv.max(), 1e-300)
    null = []
    for k in np.flatnonzero(~keep):
        v = vt[k] / d_safe  # back from the normalised columns
        null.append(v / np.linalg.norm(v))
    null += [np.eye(n_p)[i] for i in range(n_p) if d[i] == 0]
    inv_norm = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    return inv_norm / np.outer(d_safe, d_safe), null


def _fit_actuator(
    log: TrajectoryLog, act: list[str], start: dict[str, float], dt: float
) -> tuple[dict[str, tuple[float, float]], float, bool]:
    """Fit the actuator's gain and lag to the logged applied force; ``(estimates, rms, ok)``."""
    z = casadi.SX.sym("z", len(act))
    scale = {
        "actuator_gain": max(start["actuator_gain"], 1e-3),
        "actuator_lag": max(start["actuator_lag"], dt),
    }
    vals = {n: start[n] + scale[n] * z[i] for i, n in enumerate(act)}
    model = actuator_response(
        list(log.force_cmd),
        vals.get("actuator_gain", start["actuator_gain"]),
        vals.get("actuator_lag", start["actuator_lag"]),
        dt,
    )
    r = casadi.DM(log.force_applied) - casadi.vertcat(*model)
    lb = np.array(
        [
            (1e-3 - start[n]) / scale[n] if n == "actuator_gain" else (1e-4 * dt - start[n]) / scale[n]
            for n in act
        ]
    )
    solver = _least_squares(r, z, casadi.SX.sym("unused", 0), len(act), prior=1e-6)
    z_hat, ok = _solve(solver, np.zeros(len(act)), lb, np.full(len(act), np.inf), casadi.DM.zeros(0, 1))
    res_fn = casadi.Function("actuator_residual", [z], [r, casadi.jacobian(r, z)])
    res, jac = (np.asarray(v.full()) for v in res_fn(z_hat))
    res = res.ravel()
    s2 = float(res @ res) / max(len(res) - len(act), 1)
    cov = np.linalg.pinv(jac.T @ jac) * s2
    out = {
        n: (float(start[n] + scale[n] * z_hat[i]), float(np.sqrt(cov[i, i]) * scale[n]))
        for i, n in enumerate(act)
    }
    return out, float(np.sqrt(np.mean(res**2))), ok
