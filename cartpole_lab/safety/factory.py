"""Build a safety filter from its declaration, for a plant or for an environment."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cartpole_lab.controllers.delay import delay_design_options
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.safety.barrier import BarrierSafetyFilter
from cartpole_lab.safety.base import SafetyFilter, start_corners
from cartpole_lab.safety.limits import SafetyConfig, SafetyLimits
from cartpole_lab.safety.monitor import PassThroughFilter
from cartpole_lab.safety.predictive import PredictiveSafetyFilter


def make_filter(
    config: SafetyConfig | Mapping[str, Any] | str,
    params: CartPoleParams | None = None,
    limits: SafetyLimits | None = None,
    latency: int | None = None,
    forces: Any = None,
    start: np.ndarray | None = None,
    disturbances: Any = (),
) -> SafetyFilter:
    """The filter ``config`` declares, on the plant ``params``.

    Parameters
    ----------
    config : SafetyConfig, mapping or str
        The declaration (a mapping of :class:`SafetyConfig` fields, or just ``"mpsf"`` / ``"cbf"`` /
        ``"none"``: a :class:`~cartpole_lab.safety.monitor.PassThroughFilter`).
    params : CartPoleParams, optional
        The model (CartPole-v1's by default).
    limits : SafetyLimits, optional
        The constraints; by default those of ``config`` over CartPole-v1's track (2.4 m), angle
        (12 degrees) and the plant's ``force_mag``.
    latency : int, optional
        Loop delay in steps; by default ``config.latency`` (0 when unset).
    forces : sequence of float, optional
        A discrete task's allowed forces.
    start : ndarray (M, 4), optional
        States the filter must be able to keep inside from (the task's start): a
        :class:`ConfigError` names one it cannot.
    disturbances : sequence of (str, float), optional
        The predictive filter's push bounds (``("pole", rad/s)``, ``("cart", N s)``), certified
        against unless ``config.pushes == "ignore"``.
    """
    cfg = SafetyConfig.coerce(config)
    p = params or CartPoleParams()
    if limits is None:
        limits = cfg.limits(2.4, 12 * 2 * np.pi / 360, p.force_mag)
    d = cfg.latency if cfg.latency is not None else int(latency or 0)
    flt: SafetyFilter
    if cfg.filter == "none":
        return PassThroughFilter(p, limits, d, forces)
    if cfg.filter == "mpsf":
        robust = disturbances if cfg.pushes == "auto" else ()
        flt = PredictiveSafetyFilter(
            p, limits, d, forces, cfg.horizon, cfg.backup, cfg.tighten, cfg.terminal_scale, robust
        )
    else:
        if cfg.backup not in ("auto", "lqr" if limits.theta_max is not None else "brake"):
            raise ConfigError(f"safety.backup: the cbf filter has no {cfg.backup!r} barrier for these limits")
        flt = BarrierSafetyFilter(p, limits, d, forces, cfg.gamma, cfg.tighten)
    if start is not None:
        flt.check_start(start)
    return flt


def filter_for_env(env: Any, config: SafetyConfig | Mapping[str, Any] | str) -> SafetyFilter:
    """The filter ``config`` declares for a cartpole_lab environment (single or vector).

    The unset constraints are the task's track and angle limits and the plant's force
    (``force_limit`` when set, else ``force_mag``); the latency is the effects' actuator latency
    plus observation delay; a discrete task's forces are its actions'. The task's start box must
    be certified (:class:`ConfigError` otherwise).
    """
    cfg = SafetyConfig.coerce(config)
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    task = getattr(base, "task", None)
    params = getattr(base, "base_params", None)
    if task is None or params is None:
        raise ConfigError(f"safety: needs a cartpole_lab environment, got {type(base).__name__}")
    effects: Any = getattr(base, "effects", None)
    try:
        latency = int(delay_design_options(effects)["latency"])
    except ValueError:  # a randomized latency: the filter predicts through the longest one
        latency = int(effects.randomize_latency.high) + int(effects.observation_delay)
    limit = None if effects is None else effects.force_limit
    force = params.force_mag if limit is None else limit
    force = min(float(force), float(params.force_mag))
    limits = cfg.limits(task.x_limit, task.theta_limit, force)
    forces = None if task.unit_forces is None else tuple(u * params.force_mag for u in task.unit_forces)
    return make_filter(
        cfg, params, limits, latency, forces, start_corners(task.start_angle), push_bounds(effects)
    )


def push_bounds(effects: Any) -> tuple[tuple[str, float], ...]:
    """The largest push of an environment's effects per target, ``(("pole", rad/s), ("cart", N s))``
    (random pushes' ``magnitude``, scheduled pushes' largest size; none: ``()``)."""
    sizes: dict[str, float] = {}
    if effects is None:
        return ()
    random = getattr(effects, "random_pushes", None)
    if random is not None and random.rate > 0:
        sizes[random.target] = float(random.magnitude)
    for push in getattr(effects, "pushes", ()) or ():
        sizes[push.target] = max(sizes.get(push.target, 0.0), abs(float(push.magnitude)))
    return tuple((target, size) for target, size in sorted(sizes.items()) if size > 0)
