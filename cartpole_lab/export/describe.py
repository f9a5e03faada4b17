"""The law of an exportable policy as plain data: gains, weights and adapters, with a hash.

:func:`describe_policy` reads a policy's own parameters (``K`` of an LQR, the gains of a PID, the
weights of a network) into a JSON-friendly ``dict``. Every export format is written from this
description (``--format json`` is the description itself), so the C code, the ONNX graph and the
JSON file carry the same numbers and the same ``hash``.

Exportable: :class:`~cartpole_lab.controllers.LQRController`,
:class:`~cartpole_lab.controllers.CascadedPIDController` and
:class:`~cartpole_lab.controllers.EnergySwingUpController` (through the continuous adapter, the
nearest-force discrete adapter or the sigma-delta modulator), and the trained
:class:`~cartpole_lab.agents.greedy.LinearPolicy` and
:class:`~cartpole_lab.agents.greedy.QNetworkPolicy`, and the deterministic actor of an SB3 SAC,
TD3 or PPO model on a continuous task (:mod:`cartpole_lab.export.actor`). The MPC (an
optimisation at every step) and the random policy have no explicit law and raise
:class:`ExportError`.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

from cartpole_lab.agents.greedy import LinearPolicy, QNetworkPolicy
from cartpole_lab.controllers.base import ContinuousForcePolicy, DiscreteForcePolicy, ForceController
from cartpole_lab.controllers.energy import EnergySwingUpController
from cartpole_lab.controllers.lqr import LQRController
from cartpole_lab.controllers.modulation import SigmaDeltaDiscretePolicy
from cartpole_lab.controllers.mpc import MPCController
from cartpole_lab.controllers.pid import CascadedPIDController
from cartpole_lab.export.actor import actor_law, actor_summary, is_sb3_policy
from cartpole_lab.export.errors import ExportError

FORMAT = "cartpole-lab-policy"
FORMAT_VERSION = 1
STATE_ORDER = ("x", "x_dot", "theta", "theta_dot")
UNITS = {
    "x": "m",
    "x_dot": "m/s",
    "theta": "rad (0 upright, positive leans towards +x)",
    "theta_dot": "rad/s",
    "force": "N (positive towards +x)",
}


DEFAULT_DT = 0.02
"""The environments' time step (CartPole-v1's), s: a network's ``dt`` when its source does not say."""


def training_dt(metadata: dict[str, Any]) -> float:
    """The time step a saved model was trained with, s: its ``env_kwargs`` ``params.dt`` or ``dt``,
    else the environments' default :data:`DEFAULT_DT`."""
    kwargs = metadata.get("env_kwargs") or {}
    params = kwargs.get("params")
    if isinstance(params, dict) and "dt" in params:
        return float(params["dt"])
    if "dt" in kwargs:
        return float(kwargs["dt"])
    return DEFAULT_DT


def _floats(a: Any) -> list[Any]:
    values: list[Any] = np.asarray(a, dtype=np.float64).tolist()
    return values


def _controller_law(controller: Any) -> dict[str, Any]:

    if isinstance(controller, EnergySwingUpController):
        return {
            "type": "energy-lqr",
            "force_mag": controller.params.force_mag,
            "energy_gain": controller.energy_gain,
            "swing_acceleration": controller.swing_acceleration,
            "max_acceleration": controller.max_acceleration,
            "position_gain": controller.position_gain,
            "velocity_gain": controller.velocity_gain,
            "catch_level": controller.catch_level,
            "release_level": controller.release_level,
            "energy_margin": controller.energy_margin,
            "lqr": _controller_law(controller.lqr),
            "model": controller.params.to_dict(),
        }
    if isinstance(controller, LQRController):
        return {
            "type": "lqr",
            "K": _floats(controller.K[0]),
            "P": _floats(controller.P),
            "force_mag": controller.params.force_mag,
            "discrete_design": bool(controller.discrete_design),
            "Q": _floats(controller.Q),
            "R": float(controller.R[0, 0]),
            "model": controller.params.to_dict(),
        }
    if isinstance(controller, CascadedPIDController):
        return {
            "type": "pid",
            **controller.gains,
            "x_ref": controller.x_ref,
            "max_lean": controller.max_lean,
            "integral_limit": controller.integral_limit,
            "dt": controller.params.dt,
            "force_mag": controller.params.force_mag,
        }
    if isinstance(controller, MPCController):
        raise ExportError(
            f"{controller.name}: not exportable: the MPC solves an optimisation at every step "
            "(no explicit law); export lqr, lqr-continuous, pid, energy-lqr or a saved model"
        )
    raise ExportError(f"{getattr(controller, 'name', type(controller).__name__)}: no explicit law to export")


def describe_policy(policy: Any, source: dict[str, Any] | None = None) -> dict[str, Any]:
    """The exportable description of ``policy`` (JSON-friendly), with its ``hash``.

    Parameters
    ----------
    policy : Policy or ForceController
        What :func:`cartpole_lab.load_policy` returns (a bare force controller is exported with
        the continuous adapter).
    source : dict, optional
        Where the policy came from (name, saved-model path, metadata); copied into the
        description and the C header.

    Returns
    -------
    dict
        ``output`` (``"force"`` or ``"action"``), ``law`` (the parameters), ``adapter`` (how a
        force becomes an action, or ``None``), ``stateful``, ``n_actions``, ``dt`` (the period,
        s, the law was designed for or the network trained at), units, state order and
        ``hash`` (SHA-256 of the canonical JSON of everything else).

    Raises
    ------
    ExportError
        The policy has no explicit law (MPC, random) or an unknown type.
    """
    adapter: dict[str, Any] | None = None
    if isinstance(policy, LinearPolicy):
        law: dict[str, Any] = {"type": "linear", "W": _floats(policy.weights)}
        n_actions: int | None = policy.weights.shape[1]
    elif isinstance(policy, QNetworkPolicy):
        ws = policy.weights
        layers = [{"W": _floats(ws[i]), "b": _floats(ws[i + 1])} for i in range(0, len(ws), 2)]
        law = {"type": "mlp", "activation": "relu", "sizes": list(policy.sizes), "layers": layers}
        n_actions = policy.sizes[-1]
    elif isinstance(policy, (DiscreteForcePolicy, ContinuousForcePolicy, ForceController)):
        controller = policy if isinstance(policy, ForceController) else policy.controller
        law = _controller_law(controller)
        n_actions = None
        if isinstance(policy, DiscreteForcePolicy):
            kind = "sigma-delta" if isinstance(policy, SigmaDeltaDiscretePolicy) else "nearest"
            adapter = {"kind": kind, "forces": _floats(policy.forces)}
            n_actions = len(policy.forces)
    elif is_sb3_policy(policy):  # SAC, TD3, PPO on a continuous task: the deterministic actor
        law = actor_law(policy)
        n_actions = None
    else:
        name = getattr(policy, "name", type(policy).__name__)
        raise ExportError(
            f"{name}: not exportable (explicit laws only: lqr, lqr-continuous, pid, energy-lqr and their "
            "discrete adapters, hill-climbing and DDQN models, SB3 SAC, TD3 and PPO on a continuous task)"
        )
    if "model" in law:
        dt = float(law["model"]["dt"])
    elif "dt" in law:
        dt = float(law["dt"])
    else:  # a network: the rate it was trained at (its source's metadata), else the envs' default
        dt = float((source or {}).get("dt", DEFAULT_DT))
    stateful = law["type"] in ("pid", "energy-lqr") or (
        adapter is not None and adapter["kind"] == "sigma-delta"
    )
    desc: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "name": str((source or {}).get("name", getattr(policy, "name", law["type"]))),
        "source": dict(source or {}),
        "output": "force" if n_actions is None else "action",
        "n_actions": n_actions,
        "stateful": stateful,
        "dt": dt,
        "state_order": list(STATE_ORDER),
        "units": dict(UNITS),
        "adapter": adapter,
        "law": law,
    }
    desc["hash"] = description_hash(desc)
    return desc


def description_hash(desc: dict[str, Any]) -> str:
    """SHA-256 (hex) of the canonical JSON of ``desc`` without its ``hash`` key."""
    body = {k: v for k, v in desc.items() if k != "hash"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def parameter_summary(desc: dict[str, Any]) -> list[str]:
    """Short human-readable lines naming the law's parameters (for the C header)."""
    law = desc["law"]
    kind = law["type"]
    fmt = ", ".join
    if kind == "lqr":
        lines = [f"F = clip(-K s, +-{law['force_mag']:g} N), K = [{fmt(f'{k:.6g}' for k in law['K'])}]"]
        q = np.diag(np.asarray(law["Q"]))
        lines.append(
            f"designed {'discrete' if law['discrete_design'] else 'continuous'}-time, "
            f"Q = diag({fmt(f'{v:g}' for v in q)}), R = {law['R']:g}"
        )
    elif kind == "pid":
        gains = fmt(f"{k} {law[k]:g}" for k in ("kp", "ki", "kd", "kp_x", "ki_x", "kd_x"))
        lines = [
            f"cascaded PID: {gains}",
            f"x_ref {law['x_ref']:g} m, max_lean {law['max_lean']:g} rad, "
            f"integral_limit {law['integral_limit']:g}, dt {law['dt']:g} s, "
            f"force limit {law['force_mag']:g} N",
        ]
    elif kind == "energy-lqr":
        names = (
            "energy_gain",
            "swing_acceleration",
            "max_acceleration",
            "position_gain",
            "velocity_gain",
            "energy_margin",
            "catch_level",
            "release_level",
        )
        lines = [
            "energy swing-up, LQR catch with hysteresis on V = s'Ps:",
            fmt(f"{k} {law[k]:g}" for k in names),
            f"LQR K = [{fmt(f'{k:.6g}' for k in law['lqr']['K'])}], force limit {law['force_mag']:g} N",
        ]
    elif kind == "linear":
        lines = [f"action = argmax(obs @ W), W {len(law['W'])}x{len(law['W'][0])}"]
    elif kind == "actor":
        lines = actor_summary(law)
    else:
        lines = [f"ReLU MLP {'-'.join(map(str, law['sizes']))}, action = argmax Q(obs, .)"]
    if desc["adapter"] is not None:
        forces = fmt(f"{f:g}" for f in desc["adapter"]["forces"])
        lines.append(
            f"discrete adapter: {desc['adapter']['kind']}, action i applies forces[i] = [{forces}] N"
        )
    model = law.get("model")
    if model:
        lines.append("design model: " + fmt(f"{k} {v}" for k, v in model.items()))
    return lines
