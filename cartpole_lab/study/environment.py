"""The environment of a run, and the policy of a controller run, built from the run's resolved config.

A resolved env is a dict ``{"id", "params", "design_params", "options"}`` (see
:func:`cartpole_lab.study.expand.resolve_env`): the plant the run acts on, the model its
model-based parts are designed on, and the declared effects.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from cartpole_lab.controllers.delay import env_designed_options
from cartpole_lab.envs import register_envs
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.policies import action_kwargs_for, load_policy
from cartpole_lab.shaping import shaping_env_kwargs


def env_kwargs(env: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword arguments of ``gymnasium.make`` for a resolved env (``config["env"]`` or a condition).

    The effect options as given, plus ``params`` (``CartPoleParams`` fields as a dict) when the
    plant differs from CartPole-v1's constants (Gymnasium's own ``CartPole-v1`` cannot take
    other parameters).
    """
    kwargs = dict(env["options"])
    params = CartPoleParams.from_dict(env["params"])
    if params != CartPoleParams():
        if env["id"] == "CartPole-v1":
            raise ConfigError(
                "env CartPole-v1 has Gymnasium's fixed constants: use cartpole_lab/Balance-v0 "
                "for other physical parameters"
            )
        kwargs["params"] = params.to_dict()  # the envs take a dict too; it stays JSON-able (metadata)
    return kwargs


def design_params(env: Mapping[str, Any]) -> Any:
    """The :class:`CartPoleParams` that model-based designs (controllers, teachers) are built on."""
    return CartPoleParams.from_dict(env["design_params"])


def shaping_kwargs(shaping: Mapping[str, Any], gamma: float | None = None) -> dict[str, Any]:
    """``shaping=`` / ``shaping_options=`` of ``gymnasium.make`` for a variant's ``shaping`` table.

    The table is ``{name = NAME, option = value, ...}`` (see ``docs/shaping.md``); empty or
    ``name = "none"``: no shaping (``{}``). ``gamma`` (the learner's discount) is the shaping's
    discount unless the table sets one. Unknown names raise ``ValueError`` listing the known ones.
    """
    return shaping_env_kwargs(dict(shaping), gamma=gamma)


def make_env(env: Mapping[str, Any], **extra: Any) -> Any:
    """``gymnasium.make`` of a resolved env."""
    register_envs()  # idempotent: the cartpole_lab/ ids exist before gym.make looks them up
    return gym.make(env["id"], **env_kwargs(env), **extra)


def _action_kind(env: Mapping[str, Any]) -> tuple[str, tuple[float, ...] | None]:
    e = make_env(env)
    try:
        kwargs = action_kwargs_for(e)
    except ValueError:
        raise ConfigError(f"{env['id']} has {e.action_space} actions: give the method's 'forces'") from None
    finally:
        e.close()
    return kwargs["action"], kwargs.get("forces")


def make_controller(config: Mapping[str, Any]) -> Any:
    """The policy of a controller run: ``load_policy`` designed on the variant's design params."""
    action = config["action"]
    forces = tuple(config["forces"]) if config.get("forces") is not None else None
    if action == "auto":
        action, env_forces = _action_kind(config["env"])
        forces = forces if forces is not None else env_forces
    # lqr-delay: designed on the variant's delay unless its options name a latency
    options = env_designed_options(config["policy"], env_kwargs(config["env"]), config["options"])
    return load_policy(
        config["policy"],
        params=design_params(config["env"]),
        action=action,
        forces=forces,
        **options,
    )
