"""``load_policy``: one entry point for every controller and every trained agent.

Controllers are known by name (``"lqr"``, …); trained agents by the path of their saved model
(a directory or file under ``models/`` with a ``metadata.json`` sidecar). Both registries are
static tables of entry points (:data:`BUILTIN_POLICIES`, :data:`BUILTIN_MODEL_LOADERS`) resolved
when a name is loaded; plugins add names with :func:`register_policy` and saved-model formats
with :func:`register_model_loader`.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cartpole_lab.controllers.base import (
    STATE_OBSERVATION,
    TRIG_OBSERVATION,
    ContinuousForcePolicy,
    DiscreteForcePolicy,
    ForceController,
    Policy,
    PolicyInterface,
)
from cartpole_lab.entry_points import resolve
from cartpole_lab.envs.history import HistoryPolicy, history_layout
from cartpole_lab.errors import ConfigError, PolicyLoadError, PolicyMismatchError, UnknownPolicyError
from cartpole_lab.inputs import InputFileError, read_text
from cartpole_lab.model.params import CartPoleParams

ACTION_KINDS = ("discrete", "continuous")


@dataclass(frozen=True)
class PolicyEntry:
    """A named policy: its factory (a callable or a ``module:attribute`` entry point), a one-line
    description, and the keyword arguments the name fixes."""

    name: str
    description: str
    factory: Callable[..., ForceController | Policy] | str
    defaults: Mapping[str, Any] = field(default_factory=dict)

    def make(self, **kwargs: Any) -> ForceController | Policy:
        """Call the factory (resolving its entry point) with the name's defaults and ``kwargs``."""
        factory = resolve(self.factory) if isinstance(self.factory, str) else self.factory
        return factory(**{**self.defaults, **kwargs})


BUILTIN_POLICIES: dict[str, PolicyEntry] = {
    entry.name: entry
    for entry in (
        PolicyEntry(
            "lqr",
            "discrete-time LQR on the exact linearization, Q=diag(1,1,10,1), R=0.1",
            "cartpole_lab.controllers.lqr:LQRController",
        ),
        PolicyEntry(
            "lqr-continuous",
            "continuous-time LQR (control.lqr), Q=diag(1,1,10,1), R=0.1",
            "cartpole_lab.controllers.lqr:LQRController",
            {"discrete": False},
        ),
        PolicyEntry(
            "lqr-delay",
            "LQR on the delay-augmented model (state + pending commands), latency=STEPS (eval: the env's)",
            "cartpole_lab.controllers.delay:DelayLQRController",
        ),
        PolicyEntry(
            "energy-lqr",
            "Åström–Furuta energy swing-up through the exact inverse dynamics, LQR catch with "
            "hysteresis on s'Ps",
            "cartpole_lab.controllers.energy:EnergySwingUpController",
        ),
        PolicyEntry(
            "mpc",
            "nonlinear MPC (CasADi Opti + IPOPT), horizon 30 steps, track |x| <= 2.4 m, balance",
            "cartpole_lab.controllers.mpc:MPCController",
        ),
        PolicyEntry(
            "mpc-swingup",
            "nonlinear MPC with a periodic angle cost, horizon 60 steps, track |x| <= 3 m: swings "
            "up and balances",
            "cartpole_lab.policies_builtin:mpc_swingup",
        ),
        PolicyEntry(
            "mpc-rti",
            "nonlinear MPC as `mpc`, solved by one SQP real-time iteration per step (condensed QP, DAQP)",
            "cartpole_lab.controllers.mpc:MPCController",
            {"solver": "sqp-rti"},
        ),
        PolicyEntry(
            "mpc-swingup-rti",
            "`mpc-swingup` solved by one SQP real-time iteration per step (condensed QP, DAQP)",
            "cartpole_lab.policies_builtin:mpc_swingup",
            {"solver": "sqp-rti"},
        ),
        PolicyEntry(
            "pid",
            "cascaded PID: angle PID inside a cart-position PD loop (documented gains)",
            "cartpole_lab.controllers.pid:CascadedPIDController",
        ),
        PolicyEntry(
            "random",
            "uniformly random discrete actions, seeded (seed=0 by default)",
            "cartpole_lab.policies_builtin:random_policy",
        ),
    )
}
"""The named controllers and baselines (entry points resolved when a name is loaded)."""

BUILTIN_MODEL_LOADERS: dict[str, str] = {
    "ddqn": "cartpole_lab.agents.io:load_ddqn",
    "hill-climbing": "cartpole_lab.agents.io:load_linear",
    "sb3": "cartpole_lab.agents.peers:load_sb3",
}
"""Saved-model loaders by ``metadata["method"]``: ``loader(path, **kwargs) -> Policy``."""

_REGISTRY: dict[str, PolicyEntry] = {}
_MODEL_LOADERS: dict[str, Callable[..., Policy] | str] = {}


def register_policy(name: str, description: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator registering ``factory(params=..., **kwargs)`` under ``name`` (a plugin's names).

    The factory returns a :class:`ForceController` (adapted to the requested action kind by
    :func:`load_policy`) or a ready :class:`Policy`. A plugin's name shadows a built-in one.
    """

    def decorate(factory: Callable[..., Any]) -> Callable[..., Any]:
        _REGISTRY[name] = PolicyEntry(name, description, factory)
        return factory

    return decorate


def register_model_loader(method: str, loader: Callable[..., Policy] | str) -> None:
    """Register ``loader(path, **kwargs) -> Policy`` (or its entry point) for saved models whose
    metadata says ``method``."""
    _MODEL_LOADERS[method] = loader


POLICY_GROUP = "cartpole_lab.policies"
"""The ``importlib.metadata`` entry-point group where installed packages declare named policies
(``name = "package.module:factory"``; the factory is called as a registered one)."""


def _installed_policies() -> dict[str, PolicyEntry]:
    return {
        ep.name: PolicyEntry(ep.name, f"from an installed package ({ep.value})", ep.value)
        for ep in importlib.metadata.entry_points(group=POLICY_GROUP)
    }


def _entries() -> dict[str, PolicyEntry]:
    return {**_installed_policies(), **BUILTIN_POLICIES, **_REGISTRY}


def known_policies() -> dict[str, str]:
    """Registered policy names and their descriptions."""
    return {name: entry.description for name, entry in sorted(_entries().items())}


def load_policy(
    name_or_path: str | Path,
    *,
    params: CartPoleParams | None = None,
    action: str = "discrete",
    forces: tuple[float, ...] | None = None,
    **kwargs: Any,
) -> Policy:
    """Return the policy called ``name_or_path``.

    Parameters
    ----------
    name_or_path : str or Path
        A registered name (see :func:`known_policies`) or the path of a saved model.
    params : CartPoleParams, optional
        The model a controller is designed on (CartPole-v1's by default).
    action : {"discrete", "continuous"}
        The task's action kind: ``"discrete"`` gives indices into ``forces`` (default the
        balance task's ``{0: -F, 1: +F}``), ``"continuous"`` gives the force in newtons.
    forces : tuple of float, optional
        The discrete task's allowed forces (e.g. ``(-F, 0, F)`` for swing-up).
    **kwargs
        Passed to the controller's factory (e.g. ``q=``, ``r=`` for LQR).

    Raises
    ------
    UnknownPolicyError
        The name is not registered and no saved model exists at that path; the message lists the
        known names.
    PolicyLoadError
        A saved model exists but cannot be loaded.
    """
    if action not in ACTION_KINDS:
        raise ConfigError(f"action: expected one of {', '.join(ACTION_KINDS)}, got {action!r}")
    key = str(name_or_path)
    entries = _entries()
    if key in entries:
        made = entries[key].make(params=params, **kwargs)
        if isinstance(made, ForceController):
            return made.discrete(forces) if action == "discrete" else made.continuous()
        return made
    path = Path(key)
    if path.exists():
        policy = _load_saved(path, params=params, **kwargs)
        interface = policy_interface(policy)
        if interface is not None and (action != "discrete" or forces is not None):
            n = len(forces) if forces is not None else None
            wanted = PolicyInterface(None, action, tuple(forces) if forces is not None else None, n)
            if interface.mismatch(wanted):
                raise PolicyMismatchError(
                    f"{key} was trained on {interface.describe()}; asked for {wanted.describe()}"
                )
        return policy
    known = ", ".join(known_policies())
    raise UnknownPolicyError(
        f"unknown policy {key!r}: not a registered name ({known}) and no saved model at that path"
    )


def action_kwargs_for(env: Any) -> dict[str, Any]:
    """The ``load_policy`` keywords (``action``, ``forces``) that ``env``'s action space needs.

    ``Box``: ``action="continuous"`` (the force in N); ``Discrete(2)``: the balance task's
    ``{0: -F, 1: +F}`` (the default adapter); another ``Discrete(n)`` of a cartpole_lab task: its
    allowed forces (``(-F, 0, +F)`` for swing-up). ``env`` may be wrapped or a vector env's
    sub-env; a ``Discrete(n > 2)`` space of an env that does not declare its forces raises
    ``ValueError``.
    """
    space = getattr(env, "single_action_space", None) or env.action_space
    if isinstance(space, gym.spaces.Box):
        return {"action": "continuous"}
    if isinstance(space, gym.spaces.Discrete) and space.n == 2:
        return {"action": "discrete"}
    inner = getattr(env, "unwrapped", env)
    task = getattr(inner, "task", None)
    if not isinstance(space, gym.spaces.Discrete) or task is None or task.unit_forces is None:
        name = getattr(getattr(env, "spec", None), "id", type(inner).__name__)
        raise PolicyMismatchError(f"{name}: no force adapter for the action space {space}")
    force_mag = inner.base_params.force_mag
    return {"action": "discrete", "forces": tuple(float(u * force_mag) for u in task.unit_forces)}


def _single_env(env: Any) -> Any:
    """The env itself, or the first sub-env of a Gymnasium vector env that has no task of its own."""
    inner = getattr(env, "unwrapped", env)
    if hasattr(inner, "task") or not hasattr(inner, "envs"):
        return env
    return inner.envs[0]


def _env_label(env: Any) -> str:
    spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", env), "spec", None)
    return getattr(spec, "id", None) or type(getattr(env, "unwrapped", env)).__name__


def env_interface(env: Any) -> PolicyInterface:
    """What ``env`` (a Gymnasium env or vector env, wrapped or not) gives and takes.

    The observation layout of a cartpole_lab env comes from its task (``observation="trig"``:
    :data:`TRIG_OBSERVATION`, else :data:`STATE_OBSERVATION`, followed by the history entries
    of :func:`~cartpole_lab.envs.history.history_layout` when the env has ``history_actions`` /
    ``history_observations``); another env with a ``(4,)``
    observation is taken to follow CartPole's ``[x, x_dot, theta, theta_dot]``; any other shape
    gets generic names ``obs[i]``. Discrete forces come from the task's ``unit_forces`` or a
    ``force_mag`` attribute (CartPole-v1's ``{0: -F, 1: +F}``).
    """
    single = _single_env(env)
    inner = getattr(single, "unwrapped", single)
    obs_space = getattr(env, "single_observation_space", None) or env.observation_space
    act_space = getattr(env, "single_action_space", None) or env.action_space
    task = getattr(inner, "task", None)
    shape = tuple(getattr(obs_space, "shape", None) or ())
    observation: tuple[str, ...]
    if task is not None:
        observation = TRIG_OBSERVATION if task.observation == "trig" else STATE_OBSERVATION
        effects = getattr(inner, "effects", None)
        k, past = getattr(effects, "history_actions", 0), getattr(effects, "history_observations", 0)
        if k or past:  # the history observation (cartpole_lab.envs.history)
            observation = history_layout(observation, k, past)
    elif shape == (4,):
        observation = STATE_OBSERVATION
    else:
        observation = tuple(f"obs[{i}]" for i in range(int(np.prod(shape)) if shape else 0))
    if isinstance(act_space, gym.spaces.Box):
        low, high = float(np.min(act_space.low)), float(np.max(act_space.high))
        return PolicyInterface(observation, "continuous", force_range=(low, high))
    if isinstance(act_space, gym.spaces.Discrete):
        n = int(act_space.n)
        forces = None
        base = getattr(inner, "base_params", None)
        if task is not None and task.unit_forces is not None and base is not None:
            forces = tuple(float(u * base.force_mag) for u in task.unit_forces)
        elif n == 2 and getattr(inner, "force_mag", None) is not None:
            f = float(inner.force_mag)
            forces = (-f, f)
        return PolicyInterface(observation, "discrete", forces, n)
    return PolicyInterface(observation, f"unsupported ({act_space})")


def policy_interface(policy: Any) -> PolicyInterface | None:
    """What ``policy`` consumes and produces: its ``interface`` attribute (controllers' adapters,
    loaded models) or, for in-memory greedy policies, what their weights' shapes say; ``None``
    when unknown (then nothing is checked). Greedy policies of :mod:`cartpole_lab.agents.greedy`
    tell their shapes by ``greedy_shape()`` (so this module need not import the agents).

    A :class:`~cartpole_lab.envs.history.HistoryPolicy` (a model trained on a history
    observation) is described by what it acts on without the history: its inner policy's
    actions with the plain observation (it also takes the full history observation: see
    :func:`history_interfaces`).
    """
    if isinstance(policy, HistoryPolicy):
        shapes = history_interfaces(policy)
        return shapes[0] if shapes else None
    declared = getattr(policy, "interface", None)
    if isinstance(declared, PolicyInterface):
        return declared
    shape = getattr(policy, "greedy_shape", None)
    if not callable(shape):
        return None
    shapes = shape()
    if shapes is None:  # a continuous-action greedy policy (SB3 PPO on a continuous task)
        return None
    inputs, actions = shapes
    return PolicyInterface(_layout_of(int(inputs)), "discrete", None, int(actions))


def history_interfaces(policy: HistoryPolicy) -> tuple[PolicyInterface, ...]:
    """The two interfaces a history policy acts with: the plain observation (it builds the
    history itself) and the full history observation it was trained on; ``()`` when its inner
    policy declares nothing."""
    inner = policy_interface(policy.policy)
    if inner is None:
        return ()
    full = inner.observation
    if full is None or len(full) != policy.width:
        full = _layout_of(policy.width)
    plain = full[: policy.base_dim]
    if _generic(plain) and policy.base_dim == len(STATE_OBSERVATION):
        plain = STATE_OBSERVATION
    return (
        dataclasses.replace(inner, observation=tuple(plain)),
        dataclasses.replace(inner, observation=tuple(full)),
    )


def _generic(names: tuple[str, ...]) -> bool:
    return all(n.startswith("obs[") for n in names)


def _layout_of(n: int) -> tuple[str, ...]:
    if n == len(STATE_OBSERVATION):
        return STATE_OBSERVATION
    if n == len(TRIG_OBSERVATION):
        return TRIG_OBSERVATION
    return tuple(f"obs[{i}]" for i in range(n))


def fit_policy(policy: Policy, env: Any, name: str | None = None) -> Policy:
    """``policy`` ready to act on ``env``, or :class:`PolicyMismatchError` naming both sides.

    A force controller's adapter (``load_policy("lqr")``) adapts itself: it is re-made with the
    adapter that ``env``'s action space needs (:func:`action_kwargs_for`). Any other policy (a
    trained model) must already fit: same observation layout, same action kind, as many actions
    pushing the same ways. Policies that declare nothing are passed through.

    Parameters
    ----------
    policy : Policy
        The policy.
    env : gymnasium.Env or gymnasium.vector.VectorEnv
        The environment it is to act on.
    name : str, optional
        How to call the policy in the message (default: its ``source`` or ``name``).
    """
    target = env_interface(env)
    # a history policy's source is its inner policy's (the loaded model)
    source = getattr(policy, "source", None) or getattr(getattr(policy, "policy", None), "source", None)
    label = name or source or getattr(policy, "name", type(policy).__name__)
    if isinstance(policy, DiscreteForcePolicy | ContinuousForcePolicy):
        if tuple(target.observation or ())[: len(STATE_OBSERVATION)] != STATE_OBSERVATION:
            raise PolicyMismatchError(
                f"{label} is a controller of observation [{', '.join(STATE_OBSERVATION)}]; "
                f"{_env_label(env)} has {target.describe()}"
            )
        # controllers read the state, the first entries of the observation (state_columns)
        if policy.interface.mismatch(dataclasses.replace(target, observation=STATE_OBSERVATION)) is None:
            return policy
        try:
            kwargs = action_kwargs_for(_single_env(env))
        except PolicyMismatchError as exc:
            raise PolicyMismatchError(f"{label}: {exc}") from None
        controller = policy.controller
        return (
            controller.continuous()
            if kwargs["action"] == "continuous"
            else controller.discrete(kwargs.get("forces"))
        )
    verb = "was trained on" if source else "acts with"
    if isinstance(policy, HistoryPolicy):
        shapes = history_interfaces(policy)
        if shapes and all(shape.mismatch(target) is not None for shape in shapes):
            plain, full = shapes
            raise PolicyMismatchError(
                f"{label} {verb} {full.describe()} (history_actions={policy.k}, "
                f"history_observations={policy.past}; or, building the history itself, "
                f"observation [{', '.join(plain.observation or ())}]); "
                f"{_env_label(env)} has {target.describe()}"
            )
        return policy
    interface = policy_interface(policy)
    if interface is not None and interface.mismatch(target) is not None:
        raise PolicyMismatchError(
            f"{label} {verb} {interface.describe()}; {_env_label(env)} has {target.describe()}"
        )
    return policy


def policy_for_env(name_or_policy: str | Path | Policy, env: Any, **kwargs: Any) -> Policy:
    """Load (by name or path) or take a policy, adapted to ``env`` (see :func:`fit_policy`).

    The one helper that ``evaluate``, the study runner, ``compare`` and the CLI use. Controllers
    are designed on ``params`` (keyword) or on the env's own parameters.
    """
    if isinstance(name_or_policy, str | Path):
        single = _single_env(env)
        params = kwargs.pop("params", None) or getattr(
            getattr(single, "unwrapped", single), "base_params", None
        )
        try:
            adapter = action_kwargs_for(single)
        except PolicyMismatchError:
            adapter = {}
        key = str(name_or_policy)
        if key in _entries():
            policy = load_policy(key, params=params, **adapter, **kwargs)
        else:
            policy = load_policy(key, params=params, **kwargs)
        return fit_policy(policy, env, name=key)
    return fit_policy(name_or_policy, env)


def _load_saved(path: Path, **kwargs: Any) -> Policy:
    meta_path = path / "metadata.json" if path.is_dir() else path.with_suffix(".json")
    if not meta_path.exists():
        raise PolicyLoadError(f"{path}: no metadata sidecar ({meta_path.name}) next to the model")
    try:
        meta = json.loads(read_text(meta_path, 16 * 2**20))
    except InputFileError as exc:
        raise PolicyLoadError(str(exc)) from None
    except (OSError, json.JSONDecodeError, RecursionError) as exc:
        raise PolicyLoadError(f"{meta_path}: unreadable metadata ({exc})") from exc
    method = meta.get("method") if isinstance(meta, dict) else None
    loaders = {**BUILTIN_MODEL_LOADERS, **_MODEL_LOADERS}
    if method not in loaders:
        known = ", ".join(sorted(loaders))
        raise PolicyLoadError(
            f"{meta_path}: unknown method {method!r} in metadata (loadable methods: {known})"
        )
    loader = loaders[method]
    return (resolve(loader) if isinstance(loader, str) else loader)(path, **kwargs)
