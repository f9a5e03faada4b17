"""Least-squares identification of the cart-pole's parameters from a logged trajectory.

The model is the project's own discrete step (:func:`cartpole_lab.model.parametric_step_function`,
the equations of :mod:`cartpole_lab.model.dynamics` with some parameters symbolic). The fit is by
multiple shooting over short segments: the log is cut into segments of ``segment`` steps, each
with its own initial state as a decision variable, and the model is simulated from it with the
logged forces. The residuals are the observations minus the simulated states, each channel
divided by its sensor noise. IPOPT minimises their sum of squares over the parameters and the
segments' initial states together.

The segments are not joined by continuity constraints: the open-loop cart-pole is unstable (a
pole at about +4 rad/s for CartPole-v1's constants), so one simulation across a long log would
amplify any parameter error, or any disturbance the model does not have, by ``exp(4 t)``. Short
segments bound that amplification, and free initial states absorb disturbances between them.

Continuation: the fit runs first on short segments (4, then 12 steps), where the problem is
nearly the one-step prediction error and has no local minima to speak of, and each stage starts
the next from its estimates; the last stage uses ``segment``. A large Coulomb friction (its sign
switching where the cart reverses) otherwise traps a fit that starts far off in a local minimum.

Noise: given, or estimated *independently of the model's fit*: from the successive differences
of the residuals within each segment (``sigma^2 = mean((r_{k+1} - r_k)^2) / 2``). White sensor
noise passes the differences; a model error (a missing delay, a friction the model lacks)
is correlated from step to step and mostly cancels in them, so it shows as a reduced
chi-square above 1 instead of being absorbed into the noise estimate. A fit whose chi-square
exceeds :data:`CHI2_LIMIT` does not explain the log to its own noise: its error bars are not
trustworthy (:attr:`IdentificationResult.trustworthy`).

Uncertainty is the Gauss-Newton covariance at the optimum, ``s^2 (J'J)^-1`` of the normalised
residuals' Jacobian ``J`` (the segments' states eliminated by the Schur complement), with
``s^2`` the reduced chi-square where it exceeds 1. A combination of parameters the data cannot
tell apart (a near-null direction of ``J'J``) is reported as not identifiable, with an infinite
standard error; so is a parameter that ends at a bound of the fit (its standard error assumes an
interior optimum).

Actuator: the logged ``force_applied_N`` drives the model wherever it differs from the command
(a simulated plant knows what it applied) unless ``force_source="command"``. Otherwise the model
is driven by the command through a dead time and a first-order actuator,
``u_k = u_{k-1} + (1 - exp(-dt / lag)) (gain c_{k-d} - u_{k-1})`` (``d`` whole steps of
``actuator_delay``, the motor lag of the loop's ``SimulatedPlant``, with a gain, starting at
rest), whose ``actuator_gain``, ``actuator_lag`` and ``actuator_delay`` can be fitted with the
rest. The delay is found by a scan over whole steps (a linear regression of the velocity
changes on the delayed command and the state, each delay's residual compared), so it is
identified to one step; the other parameters are then fitted at that delay. Where the applied
force is logged, the actuator's parameters are fitted to it from the command directly.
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

ACTUATOR_FIELDS: tuple[str, ...] = ("actuator_gain", "actuator_lag", "actuator_delay")
"""The actuator's parameters: gain (dimensionless), first-order time constant, s, dead time, s."""

FITTABLE: tuple[str, ...] = SYMBOLIC_FIELDS + ACTUATOR_FIELDS
"""Names :func:`identify` can fit."""

DEFAULT_FIT: tuple[str, ...] = ("cart_mass", "pole_mass", "pole_half_length")
"""What :func:`identify` fits unless told otherwise."""

CHANNELS: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")

CHI2_LIMIT = 1.5
"""Reduced chi-square above which a fit does not explain its log to the estimated noise."""

BUILDUP_HORIZON_S = 0.5
"""Segments up to this long (s) that fit worse than shorter ones show a model error.

Over longer segments a correct model with a large Coulomb friction can fit worse too: the
unstable pole amplifies the fitted initial state's error (``exp(4 t)``), the friction's sign
switches a step off more often, and the solver may stop in a poorer optimum; such a stage is
dropped without blaming the model."""

STAGE_SHIFT_LIMIT = 4.0
"""Standard errors an estimate may move between the continuation's last two stages."""

FORCE_SOURCES: tuple[str, ...] = ("auto", "applied", "command")
"""What drives the model: the logged applied force where it carries information, or either one."""

_POSITIVE = {"gravity", "cart_mass", "pole_mass", "pole_half_length", "actuator_gain"}
_DEFAULT_SCALE = {"cart_friction": 0.01, "pole_friction": 0.01, "actuator_lag": 0.02}
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")
"""IPOPT's statuses that mean the fit is at its optimum (the last: warm-started at it already)."""
_REWEIGHTINGS = 4  # at most this many fits to estimate the noise, before the final one
_NULL_TOL = 1e-5  # singular value of the normalised Jacobian (relative) below which a direction is null
_CONTINUATION = (4, 12, 25)  # segment lengths of the stages before the last
_MAX_ITER = 200  # IPOPT iterations per solve
_ROBUST = 3.0  # residuals (in noise standard deviations) beyond which the loss grows linearly
_TRIM = 0.95  # the fraction of normalised squared residuals the trimmed chi-square keeps
_DELAY_F_MIN = 25.0  # F statistic by which the best delay must beat the runner-up to be identifiable


def actuator_response(
    command: Sequence[Any], gain: Any, lag: Any, dt: float, delay_steps: int = 0
) -> list[Any]:
    """Forces of the dead-time and first-order actuator for ``command`` (floats or CasADi symbols).

    ``u_k = u_{k-1} + (1 - exp(-dt / lag)) * (gain * c_{k-d} - u_{k-1})`` with ``u_{-1} = 0`` and
    ``c_j = 0`` for ``j < 0`` (at rest before the log): the step response of
    ``lag * du/dt = gain * c(t - d dt) - u`` over one step, exact pass-through at ``lag = 0``.
    """
    if isinstance(lag, (int, float)):
        alpha: Any = 1.0 if lag == 0 else -math.expm1(-dt / lag)
    else:
        alpha = 1.0 - casadi.exp(-dt / lag)
    delayed = [0.0] * min(delay_steps, len(command)) + list(command[: max(len(command) - delay_steps, 0)])
    out: list[Any] = []
    u: Any = 0.0
    for c in delayed:
        u = u + alpha * (gain * c - u)
        out.append(u)
    return out


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted parameter.

    Attributes
    ----------
    name : str
        Field of :class:`CartPoleParams`, or ``actuator_gain`` / ``actuator_lag`` /
        ``actuator_delay``.
    value : float
        The estimate.
    std : float
        Its standard error (``inf`` where not identifiable; half a step for the delay).
    initial : float
        The starting value of the fit.
    identifiable : bool
        False where the data cannot determine it: it lies in a near-null direction of the
        information matrix, its standard error exceeds its scale (its nominal magnitude), or it
        ended at a bound of the fit.
    at_bound : bool
        Whether the estimate ended at a bound of the fit (a mass or length at 1/1000 of its
        start, a friction or lag at zero, the delay at the end of its scan).
    """

    name: str
    value: float
    std: float
    initial: float
    identifiable: bool
    at_bound: bool = False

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
            "at_bound": self.at_bound,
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
    chi2_trimmed : float
        The same of the smallest 95 % of the squared residuals, normalised to 1 for Gaussian
        noise: rare outliers (a Coulomb friction's sign a step off) do not count, a systematic
        model error does. :attr:`model_adequate` compares it with :data:`CHI2_LIMIT`.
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
        Steps per shooting segment (of the last stage).
    converged : bool
        Whether IPOPT reported success on every fit of the last stage.
    noise_estimated : bool
        Whether ``noise_std`` was estimated (from the residuals' successive differences).
    delay_profile : dict of int to float
        Where the delay was scanned: each whole-step delay's residual sum of squares, relative
        to the best's (1 at the estimate).
    stages : list of dict
        The continuation's stages: segment length, chi-square, estimates.
    stage_shifts : dict of str to float
        How far each estimate moved between the last two kept stages, in their standard errors:
        beyond :data:`STAGE_SHIFT_LIMIT` the estimate depends on the segment length more than
        its error bar allows (not trustworthy).
    """

    estimates: dict[str, ParameterEstimate]
    base: CartPoleParams
    covariance: np.ndarray
    noise_std: np.ndarray
    residual_rms: np.ndarray
    residuals: np.ndarray = field(repr=False)
    chi2_dof: float
    chi2_trimmed: float
    null_directions: list[dict[str, float]]
    force_source: str
    actuator_rms: float | None
    n_samples: int
    segment: int
    converged: bool
    noise_estimated: bool = True
    delay_profile: dict[int, float] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)
    stage_shifts: dict[str, float] = field(default_factory=dict)

    @property
    def identifiable(self) -> bool:
        """Whether every fitted parameter is identifiable."""
        return all(e.identifiable for e in self.estimates.values())

    @property
    def model_adequate(self) -> bool:
        """Whether the model explains the log to its noise (``chi2_trimmed <= CHI2_LIMIT``)."""
        return bool(self.chi2_trimmed <= CHI2_LIMIT)

    @property
    def problems(self) -> list[str]:
        """Why the fit's error bars cannot be trusted, one sentence each (empty when they can)."""
        out = []
        if not self.converged:
            out.append("the solver did not report convergence")
        for e in self.estimates.values():
            if e.at_bound:
                out.append(f"{e.name} ended at a bound of the fit ({e.value:.6g})")
            elif not e.identifiable:
                out.append(f"{e.name} is not identifiable from this log")
        for st in self.stages:
            if (
                st.get("worse")
                and st["chi2_trimmed"] > CHI2_LIMIT
                and st["segment"] * self.base.dt <= BUILDUP_HORIZON_S
            ):
                out.append(
                    f"the model fits segments of {st['segment']} steps worse than shorter ones (trimmed "
                    f"chi²/dof {st['chi2_trimmed']:.3g}): an error that builds up over time, such as a "
                    "missing friction, delay or lag"
                )
        for name, shift in self.stage_shifts.items():
            if shift > STAGE_SHIFT_LIMIT:
                out.append(
                    f"{name} moved by {shift:.1f} standard errors between the last two segment lengths: "
                    "its error bar does not hold"
                )
        if not self.model_adequate:
            out.append(
                f"the model does not explain the log to its noise "
                f"(trimmed chi²/dof {self.chi2_trimmed:.3g} > "
                f"{CHI2_LIMIT:g}): a delay, friction or lag missing from the fit, or the noise "
                "estimate is off; the error bars are not trustworthy"
            )
        return out

    @property
    def trustworthy(self) -> bool:
        """Converged, every parameter identifiable and inside its bounds, chi-square consistent."""
        return not self.problems

    def to_params(self) -> CartPoleParams:
        """:class:`CartPoleParams` with the fitted physical fields replaced by their estimates."""
        changes = {n: e.value for n, e in self.estimates.items() if n in SYMBOLIC_FIELDS}
        return self.base.replace(**changes)

    def actuator(self) -> dict[str, float]:
        """The actuator's gain, lag and delay (the fitted values, or the fixed ones)."""
        out = {"actuator_gain": 1.0, "actuator_lag": 0.0, "actuator_delay": 0.0}
        out.update(self._fixed_actuator)
        out.update({n: e.value for n, e in self.estimates.items() if n in ACTUATOR_FIELDS})
        return out

    @property
    def _fixed_actuator(self) -> dict[str, float]:
        return dict(self.stages[-1].get("fixed_actuator", {})) if self.stages else {}

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for JSON: estimates, identified parameters, residual statistics."""
        return {
            "estimates": {n: e.to_dict() for n, e in self.estimates.items()},
            "params": self.to_params().to_dict(),
            "actuator": self.actuator(),
            "identifiable": self.identifiable,
            "trustworthy": self.trustworthy,
            "problems": self.problems,
            "null_directions": self.null_directions,
            "residuals": {
                "rms": dict(zip(CHANNELS, map(float, self.residual_rms), strict=True)),
                "noise_std": dict(zip(CHANNELS, map(float, self.noise_std), strict=True)),
                "noise_estimated": self.noise_estimated,
                "chi2_dof": self.chi2_dof,
                "chi2_trimmed": self.chi2_trimmed,
                "chi2_limit": CHI2_LIMIT,
                "actuator_rms_N": self.actuator_rms,
            },
            "delay_profile": {str(k): v for k, v in self.delay_profile.items()},
            "stages": [
                {
                    **{k: v for k, v in s.items() if k not in ("fixed_actuator", "std")},
                    "std": {n: (v if math.isfinite(v) else None) for n, v in s.get("std", {}).items()},
                }
                for s in self.stages
            ],
            "stage_shifts": self.stage_shifts,
            "force_source": self.force_source,
            "n_samples": self.n_samples,
            "segment": self.segment,
            "dt": self.base.dt,
            "converged": self.converged,
        }


def _least_squares(
    residual: casadi.SX,
    w: casadi.SX,
    weights: casadi.SX,
    n_params: int,
    prior: float,
    robust: float | None = None,
) -> casadi.Function:
    """IPOPT on ``0.5 |residual|^2`` plus a weak pull of the first ``n_params`` variables to 0.

    ``weights`` is a parameter of the problem (the inverse noise), so one solver serves every
    pass of a stage. With ``robust = c`` the squares become the pseudo-Huber loss
    ``c^2 (sqrt(1 + (r / c)^2) - 1)``: quadratic within ``c`` noise standard deviations, linear
    beyond, so a rare large residual does not pull the fit.
    """
    if robust is None:
        data = 0.5 * casadi.sumsqr(residual)
    else:
        data = robust**2 * casadi.sum1(casadi.sqrt(1.0 + (residual / robust) ** 2) - 1.0)
    objective = data + 0.5 * prior**2 * casadi.sumsqr(w[:n_params])
    return casadi.nlpsol(
        "sysid",
        "ipopt",
        {"x": w, "p": weights, "f": objective},
        {
            "print_time": False,
            "show_eval_warnings": False,
            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": _MAX_ITER, "tol": 1e-8},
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
    actuator_delay: float = 0.0,
    segment: int = 50,
    noise_std: Sequence[float] | None = None,
    dt: float | None = None,
    max_delay: float = 0.2,
    continuation: bool = True,
    force_source: str = "auto",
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
    actuator_gain, actuator_lag, actuator_delay : float
        Starting (or fixed) values of the actuator's gain, time constant (s) and dead time (s,
        rounded to whole steps).
    segment : int
        Steps per shooting segment of the last stage (>= 2).
    noise_std : sequence of 4 floats, optional
        Sensor noise per channel; estimated from the residuals' successive differences when
        omitted.
    dt : float, optional
        Control period, s; the median spacing of the log's timestamps by default.
    max_delay : float
        Longest dead time the scan tries, s (where ``actuator_delay`` is fitted).
    continuation : bool
        Fit on short segments first (4, then 12 steps), each stage starting the next.
    force_source : str
        ``"auto"`` (the applied force where the log carries one of its own), ``"applied"`` or
        ``"command"`` (as a serial rig logs: the command through the actuator model).

    Returns
    -------
    IdentificationResult
    """
    names = list(fit)
    unknown = [n for n in names if n not in FITTABLE]
    if unknown:
        raise ConfigError(
            f"--fit: unknown parameter(s) {', '.join(unknown)}; fittable: {', '.join(FITTABLE)}"
        )
    if not names or len(set(names)) != len(names):
        raise ConfigError(f"--fit: expected distinct parameter names, got {names!r}")
    if isinstance(segment, bool) or not isinstance(segment, int) or segment < 2:
        raise ConfigError(f"segment: expected an integer >= 2, got {segment!r}")
    if len(log) < 2 * segment:
        raise ConfigError(f"log: {len(log)} rows, fewer than two segments of {segment} steps")
    for label, value in (("actuator_lag", actuator_lag), ("actuator_delay", actuator_delay)):
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{label}: expected a non-negative number of seconds, got {value!r}")
    if not (math.isfinite(actuator_gain) and actuator_gain > 0):
        raise ConfigError(f"actuator_gain: expected a positive number, got {actuator_gain!r}")
    if not (math.isfinite(max_delay) and max_delay > 0):
        raise ConfigError(f"max_delay: expected a positive number of seconds, got {max_delay!r}")
    if force_source not in FORCE_SOURCES:
        raise ConfigError(f"force_source: expected one of {', '.join(FORCE_SOURCES)}, got {force_source!r}")
    step_dt = log.dt if dt is None else float(dt)
    if not (math.isfinite(step_dt) and step_dt > 0):
        raise ConfigError(f"dt: expected a positive number of seconds, got {step_dt!r}")
    base = (initial or CartPoleParams()).replace(dt=step_dt)
    given_noise = None if noise_std is None else np.asarray(noise_std, dtype=np.float64)
    if given_noise is not None and (
        given_noise.shape != (4,) or not np.all(np.isfinite(given_noise)) or np.any(given_noise <= 0)
    ):
        raise ConfigError(f"noise_std (--noise): expected 4 positive finite numbers, got {noise_std!r}")
    source = (
        "applied"
        if force_source == "applied" or (force_source == "auto" and log.applied_logged)
        else "command"
    )
    _check_excitation(log, names, source)

    start = {
        **base.to_dict(),
        "actuator_gain": float(actuator_gain),
        "actuator_lag": float(actuator_lag),
        "actuator_delay": float(actuator_delay),
    }
    delay_steps = round(actuator_delay / step_dt)
    max_steps = max(1, min(round(max_delay / step_dt), len(log) // 4))
    profile: dict[int, float] = {}
    if "actuator_delay" in names:
        if source == "applied":
            others: list[str] = [n for n in ("actuator_gain", "actuator_lag") if n in names]
            profile = _scan_delay_applied(log, others, start, step_dt, max_steps)
        else:
            profile = delay_scan(log.obs, log.force_cmd, max_steps)
        delay_steps = min(profile, key=profile.__getitem__)
    cont = [n for n in names if n != "actuator_delay"]
    stages: list[dict[str, Any]] = []
    if not cont:  # only the delay: its scan is the whole fit
        raise ConfigError("fit: actuator_delay needs at least one other parameter to fit with it")
    segments = [s for s in _CONTINUATION if continuation and s < segment and len(log) >= 2 * s] + [segment]
    current = dict(start)
    stage: _Stage | None = None
    for seg in segments:
        trial = _fit_stage(
            log,
            cont,
            start,
            current,
            seg,
            given_noise,
            delay_steps,
            source,
            base,
            None if stage is None else stage.noise,
        )
        # a longer segment is kept only while the model holds over it: a stage that fits worse
        # than the one before (or fails) ends the continuation at the one before
        worse = stage is not None and trial.chi2_trimmed > max(
            1.25 * stage.chi2_trimmed, stage.chi2_trimmed + 0.25
        )
        rejected = stage is not None and (not trial.converged or worse)
        stages.append(
            {
                "segment": seg,
                "chi2_dof": trial.chi2,
                "chi2_trimmed": trial.chi2_trimmed,
                "converged": trial.converged,
                "kept": not rejected,
                "worse": bool(worse and trial.converged),
                "estimates": {n: trial.values[n] for n in cont},
                "std": {n: trial.estimates[n].std for n in cont},
                "fixed_actuator": {
                    "actuator_delay": delay_steps * step_dt,
                    **{n: start[n] for n in ("actuator_gain", "actuator_lag") if n not in names},
                },
            }
        )
        logger.info("sysid stage: segment %d, chi2/dof %.3f, %s", seg, trial.chi2, trial.values)
        if rejected:
            break
        stage = trial
        current.update(stage.values)
    assert stage is not None
    estimates = dict(stage.estimates)
    if "actuator_delay" in names:
        best = profile[delay_steps]
        rivals = sorted(v for d, v in profile.items() if d != delay_steps)
        dof = max(stage.n_delay_rows - 8, 1)
        f_stat = (rivals[0] - best) / (best / dof) if rivals and best > 0 else float("inf")
        at_bound = delay_steps == max_steps
        ok = bool(f_stat > _DELAY_F_MIN) and not at_bound
        estimates["actuator_delay"] = ParameterEstimate(
            name="actuator_delay",
            value=delay_steps * step_dt,
            std=0.5 * step_dt if ok else float("inf"),
            initial=float(actuator_delay),
            identifiable=ok,
            at_bound=at_bound,
        )
    ordered = {n: estimates[n] for n in names}
    p_cov = np.full((len(names), len(names)), np.inf)
    for a, na in enumerate(names):
        for b, nb in enumerate(names):
            if na in stage.cov_names and nb in stage.cov_names:
                p_cov[a, b] = stage.cov[stage.cov_names.index(na), stage.cov_names.index(nb)]
    if "actuator_delay" in names and ordered["actuator_delay"].identifiable:
        i = names.index("actuator_delay")
        p_cov[i, :] = p_cov[:, i] = 0.0
        p_cov[i, i] = ordered["actuator_delay"].std ** 2
    for i, na in enumerate(names):
        if not np.isfinite(ordered[na].std):
            p_cov[i, :] = p_cov[:, i] = np.inf
    return IdentificationResult(
        estimates=ordered,
        base=base,
        covariance=p_cov,
        noise_std=stage.noise,
        residual_rms=np.sqrt(np.mean(stage.residuals**2, axis=0)),
        residuals=stage.residuals,
        chi2_dof=stage.chi2,
        chi2_trimmed=stage.chi2_trimmed,
        null_directions=stage.null_report,
        force_source=source,
        actuator_rms=stage.actuator_rms,
        n_samples=len(log),
        segment=segment,
        converged=stage.converged,
        noise_estimated=given_noise is None,
        delay_profile={
            d: (v / profile[delay_steps] if profile[delay_steps] > 0 else 1.0) for d, v in profile.items()
        },
        stages=stages,
        stage_shifts=_stage_shifts(stages, ordered),
    )


def _stage_shifts(stages: list[dict[str, Any]], estimates: dict[str, ParameterEstimate]) -> dict[str, float]:
    """Each estimate's move between the last two kept stages, in the two stages' standard errors.

    The move is divided by ``sqrt(std_before^2 + std_last^2)`` (the stages fit the same data, so
    this is generous where their errors are correlated).
    """
    kept = [st for st in stages if st.get("kept", True)]
    if len(kept) < 2:
        return {}
    before, last = kept[-2], kept[-1]
    out = {}
    for name in estimates:
        if name not in before["estimates"] or name not in last["estimates"]:
            continue
        spread = math.hypot(before["std"][name], last["std"][name])
        if math.isfinite(spread) and spread > 0:
            out[name] = float(abs(last["estimates"][name] - before["estimates"][name]) / spread)
    return out


def _check_excitation(log: TrajectoryLog, names: list[str], source: str) -> None:
    """Refuse a log whose force never changes or whose state never moves, naming what is lost."""
    force = log.force_applied if source == "applied" else log.force_cmd
    which = ", ".join(names)
    if float(np.ptp(force)) <= 1e-9 * max(1.0, float(np.max(np.abs(force)))):
        column = "force_applied_N" if source == "applied" else "force_cmd_N"
        raise ConfigError(
            f"log: {column} never changes (no excitation): cannot identify {which}; "
            "excite the loop (cartpole-lab loop --excite prbs:4:3)"
        )
    if float(np.max(np.ptp(log.obs, axis=0))) == 0.0:
        raise ConfigError(f"log: the state never changes (no motion): cannot identify {which}")


def delay_scan(obs: np.ndarray, command: np.ndarray, max_steps: int) -> dict[int, float]:
    """Residual sum of squares of a linear model of the velocity changes, per whole-step delay.

    ``v_{k+1} - v_k`` of the cart and the pole, each normalised, regressed on the command of
    ``d`` steps before and the state terms of the model's equations (``sin theta``,
    ``theta_dot^2 sin theta``, the Coulomb sign, the velocities, a constant). The rows are the
    same for every delay, so their residuals compare directly. The delay of the smallest is
    the estimate (:func:`identify` with ``actuator_delay`` in ``fit``).
    """
    k = np.arange(max_steps, len(obs) - 1)
    dv = obs[k + 1][:, [1, 3]] - obs[k][:, [1, 3]]
    dv = dv / np.maximum(np.std(dv, axis=0), 1e-12)
    x_dot, theta, theta_dot = obs[k, 1], obs[k, 2], obs[k, 3]
    states = [
        np.sin(theta),
        theta_dot**2 * np.sin(theta),
        np.sign(x_dot),
        x_dot,
        theta_dot,
        np.ones(len(k)),
    ]
    out = {}
    for d in range(max_steps + 1):
        u = command[k - d]
        design = np.column_stack([u, u * (np.cos(theta) - 1.0), *states])
        coef, *_ = np.linalg.lstsq(design, dv, rcond=None)
        out[d] = float(np.sum((dv - design @ coef) ** 2))
    return out


def _scan_delay_applied(
    log: TrajectoryLog, others: list[str], start: dict[str, float], dt: float, max_steps: int
) -> dict[int, float]:
    """The actuator fit's residual sum of squares against the logged applied force, per delay."""
    out = {}
    for d in range(max_steps + 1):
        if others:
            _, rms, _ = _fit_actuator(log, others, start, dt, d)
        else:
            model = actuator_response(
                list(log.force_cmd), start["actuator_gain"], start["actuator_lag"], dt, d
            )
            rms = float(np.sqrt(np.mean((log.force_applied - np.asarray(model)) ** 2)))
        out[d] = rms**2 * len(log)
    return out


@dataclass
class _Stage:
    """One stage's fit (the last stage's is the result)."""

    values: dict[str, float]
    estimates: dict[str, ParameterEstimate]
    cov: np.ndarray
    cov_names: list[str]
    noise: np.ndarray
    residuals: np.ndarray
    chi2: float
    chi2_trimmed: float
    null_report: list[dict[str, float]]
    actuator_rms: float | None
    converged: bool
    n_delay_rows: int


def _trimmed_chi2(z: np.ndarray, dof_fraction: float) -> float:
    """Reduced chi-square of the smallest :data:`_TRIM` of the squared normalised residuals.

    Normalised by its value for Gaussian residuals (the mean of ``z^2`` below the normal's
    ``_TRIM`` quantile of ``z^2`` is ``P(chi2_3 < q) / _TRIM``) and by the fraction of degrees
    of freedom left after the fit, so it is near 1 for white noise with a few outliers and
    large for a model that misses a systematic effect.
    """
    from scipy import stats

    sq = np.sort((z**2).ravel())
    keep = sq[: max(1, int(_TRIM * sq.size))]
    q = float(stats.chi2.ppf(_TRIM, 1))
    expected = float(stats.chi2.cdf(q, 3)) / _TRIM
    return float(np.mean(keep) / (expected * dof_fraction))


def _difference_noise(res: np.ndarray, seg_starts: list[int]) -> np.ndarray:
    """Per-channel noise from the residuals' successive differences within each segment.

    White noise of standard deviation ``s`` has differences of standard deviation ``s sqrt(2)``;
    a model error, correlated from one step to the next, mostly cancels in them. The scale is
    robust (1.4826 times the median absolute deviation), so the rare step where the simulated
    and the true velocity cross zero a step apart (the Coulomb friction's sign differs for one
    step) does not inflate it.
    """
    keep = np.ones(len(res) - 1, dtype=bool)
    keep[np.asarray(seg_starts[1:], dtype=np.int64) - 1] = False
    diffs = np.diff(res, axis=0)[keep]
    mad = np.median(np.abs(diffs - np.median(diffs, axis=0)), axis=0)
    return np.asarray(np.maximum(1.4826 * mad / math.sqrt(2.0), 1e-12), dtype=np.float64)


def _fit_stage(
    log: TrajectoryLog,
    names: list[str],
    start: dict[str, float],
    current: dict[str, float],
    segment: int,
    given_noise: np.ndarray | None,
    delay_steps: int,
    source: str,
    base: CartPoleParams,
    noise_start: np.ndarray | None = None,
) -> _Stage:
    """One multiple-shooting fit of ``names`` on segments of ``segment`` steps, from ``current``.

    ``start`` fixes the parameters' scales, bounds and the weak prior (its values); ``current``
    is where the solver starts (the previous stage's estimates).
    """
    step_dt = base.dt
    theta0 = np.array([start[n] for n in names], dtype=np.float64)
    if "actuator_lag" in names:  # at lag 0 the step's response is flat in the lag: start at dt
        theta0[names.index("actuator_lag")] = max(theta0[names.index("actuator_lag")], step_dt)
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
    warm = np.array(
        [
            current[n] if n in current and not (n == "actuator_lag" and current[n] == 0) else t
            for n, t in zip(names, theta0, strict=True)
        ]
    )
    zlb = (lower - theta0) / scale
    phys = [n for n in names if n in SYMBOLIC_FIELDS]
    act = [n for n in names if n in ACTUATOR_FIELDS]
    act_ok = True

    actuator_rms = None
    act_est: dict[str, tuple[float, float]] = {}
    fixed_act = {n: current[n] for n in ("actuator_gain", "actuator_lag")}
    if source == "applied":
        forces: Any = list(log.force_applied)
        if act:
            act_est, actuator_rms, act_ok = _fit_actuator(log, act, start, step_dt, delay_steps)
    model_names = phys + ([] if source == "applied" else act)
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
    if source == "command":
        forces = actuator_response(
            list(log.force_cmd),
            values.get("actuator_gain", fixed_act["actuator_gain"]),
            values.get("actuator_lag", fixed_act["actuator_lag"]),
            step_dt,
            delay_steps,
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
    # prior: 100 scales wide; robust beyond 3 noise standard deviations
    solver = _least_squares(residual, w, inv_noise, n_p, prior=1e-2, robust=_ROBUST)
    z_warm = (warm[idx] - theta0[idx]) / scale[idx]
    w0 = np.concatenate([z_warm, obs[seg_starts].ravel()])
    lbw = np.concatenate([zlb[idx], np.full(4 * n_seg, -np.inf)])
    ubw = np.full_like(lbw, np.inf)

    # noise: given, or estimated from the residuals' successive differences (independent of the
    # model's error), re-weighting until it settles; the first fit weights by the observations'
    noise = given_noise
    if noise is None:
        noise = (
            noise_start if noise_start is not None else np.maximum(np.std(np.diff(obs, axis=0), axis=0), 1e-9)
        )
        for _ in range(_REWEIGHTINGS):
            w0, _ = _solve(solver, w0, lbw, ubw, 1.0 / noise)  # only the last fit's status counts
            new = _difference_noise(obs - np.asarray(pred_fn(w0)), seg_starts)
            done = bool(np.all(np.abs(new / noise - 1.0) < 0.05))
            noise = new
            if done:
                break
    w_hat, ok = _solve(solver, w0, lbw, ubw, 1.0 / noise)
    converged = bool(ok and act_ok)
    residuals = obs - np.asarray(pred_fn(w_hat))

    # Gauss-Newton covariance, the segments' states eliminated (Schur complement)
    jac = casadi.Function("residual_jacobian", [w, inv_noise], [casadi.jacobian(residual, w)])
    j_all = np.asarray(jac(w_hat, 1.0 / noise).full())
    dof = max(j_all.shape[0] - j_all.shape[1], 1)
    chi2 = float(np.sum((residuals / noise) ** 2)) / dof
    trimmed = _trimmed_chi2(residuals / noise, dof / residuals.size)
    s2 = max(trimmed, 1.0)  # an inadequate model widens the error bars; a chi2 below 1 does not narrow them
    cov_z, null_dirs = _schur_covariance(j_all, n_p, n_seg)
    cov = np.full((len(names), len(names)), np.inf)
    for a in range(n_p):
        for b in range(n_p):
            ia, ib = idx[a], idx[b]
            cov[ia, ib] = cov_z[a, b] * s2 * scale[ia] * scale[ib]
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
    estimates: dict[str, ParameterEstimate] = {}
    out_values: dict[str, float] = {}
    for i, name in enumerate(names):
        at_bound = False
        if name in act_est:
            value, std = act_est[name]
            cov[i, :] = cov[:, i] = 0.0
            cov[i, i] = std**2
            at_bound = value - lower[i] <= 1e-4 * scale[i]
        elif name in model_names:
            value = float(theta0[i] + scale[i] * w_hat[model_names.index(name)])
            std = float(np.sqrt(cov[i, i])) if null_weight[i] <= 0.05 else float("inf")
            at_bound = value - lower[i] <= 1e-4 * scale[i]
        else:  # an actuator parameter asked for where nothing determines it
            value, std = float(theta0[i]), float("inf")
        if not np.isfinite(std) or at_bound:
            cov[i, :] = cov[:, i] = np.inf
        out_values[name] = value
        estimates[name] = ParameterEstimate(
            name=name,
            value=value,
            std=std,
            initial=float(start[name]),
            identifiable=bool(std < scale[i]) and not at_bound,
            at_bound=bool(at_bound),
        )
    return _Stage(
        values=out_values,
        estimates=estimates,
        cov=cov,
        cov_names=list(names),
        noise=np.asarray(noise, dtype=np.float64),
        residuals=residuals,
        chi2=chi2,
        chi2_trimmed=trimmed,
        null_report=null_report,
        actuator_rms=actuator_rms,
        converged=converged,
        n_delay_rows=2 * n,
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
    log: TrajectoryLog, act: list[str], start: dict[str, float], dt: float, delay_steps: int = 0
) -> tuple[dict[str, tuple[float, float]], float, bool]:
    """Fit the actuator's gain and lag to the logged applied force; ``(estimates, rms, ok)``."""
    act = [n for n in act if n != "actuator_delay"]
    if not act:  # the delay alone: nothing continuous to fit
        model = actuator_response(
            list(log.force_cmd), start["actuator_gain"], start["actuator_lag"], dt, delay_steps
        )
        return {}, float(np.sqrt(np.mean((log.force_applied - np.asarray(model)) ** 2))), True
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
        delay_steps,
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
