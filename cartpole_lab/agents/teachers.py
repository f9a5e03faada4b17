"""Teachers of the hybrid agents: a named policy, or a hill-climbing policy trained first.

:func:`make_teacher` is the one way both the CLI (``cartpole-lab train ddqn-hc``,
``--prefill TEACHER --teacher-option KEY=VALUE``) and a study's ``ddqn`` method (``teacher``,
``teacher_options``) get the policy whose episodes prefill DDQN's replay memory (or that guides
its first steps). A trained teacher's environment steps are charged to the learner.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cartpole_lab.agents.config import HillClimbingConfig
from cartpole_lab.agents.hill_climbing import train_hill_climbing
from cartpole_lab.agents.results import Callback
from cartpole_lab.controllers.base import Policy
from cartpole_lab.controllers.delay import env_designed_options
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.policies import load_policy

HC_TEACHER = "hill-climbing"
"""The teacher name that means: train a hill-climbing policy first, from the learner's seed."""


@dataclass(frozen=True)
class Teacher:
    """A ready teacher.

    Attributes
    ----------
    name : str
        ``"hill-climbing"`` or the ``load_policy`` name / saved-model path.
    policy : Policy
        The teacher's policy (greedy).
    env_steps : int
        Environment steps spent making it (to charge to the learner; 0 for a named policy).
    training : dict or None
        How a trained teacher was trained (its config, episodes, steps, solve), JSON-able;
        ``None`` for a named policy.
    """

    name: str
    policy: Policy
    env_steps: int = 0
    training: dict[str, Any] | None = None


def make_teacher(
    name: str,
    *,
    seed: int,
    env_id: str,
    env_kwargs: Mapping[str, Any] | None = None,
    options: Mapping[str, Any] | None = None,
    params: CartPoleParams | None = None,
    callback: Callback | None = None,
) -> Teacher:
    """The teacher called ``name``.

    Parameters
    ----------
    name : str
        ``"hill-climbing"`` (trained here, on ``env_id`` with ``env_kwargs``, from ``seed``; the
        learner should pass its environment without reward shaping: hill climbing judges on
        the original return) or any :func:`cartpole_lab.load_policy` name or saved model.
    seed : int
        The learner's seed (a trained teacher's own).
    env_id, env_kwargs
        The environment a trained teacher learns on; its effects also design a named controller
        that needs them (``lqr-delay``: on the env's delay, unless ``options`` name a
        ``latency``).
    options : dict, optional
        ``HillClimbingConfig`` keys for ``"hill-climbing"`` (it is not evaluated:
        ``eval_every = 0``, ``final_eval = False``), else the policy's keyword arguments.
    params : CartPoleParams, optional
        The model a named controller is designed on.
    callback : callable, optional
        ``callback(seed, record)`` of the teacher's training (e.g. a progress bar).

    Raises
    ------
    ValueError
        A bad option (``pydantic.ValidationError`` naming it for ``"hill-climbing"``).
    """
    options = dict(options or {})
    if name != HC_TEACHER:
        designed = env_designed_options(name, env_kwargs, options)  # lqr-delay: the env's delay
        return Teacher(name, load_policy(name, params=params, **designed))
    config = HillClimbingConfig.from_dict({**options, "eval_every": 0, "final_eval": False})
    result = train_hill_climbing(
        config, seed=seed, env_id=env_id, env_kwargs=dict(env_kwargs or {}), callback=callback
    )
    training = {
        "method": HC_TEACHER,
        "config": result.config,
        "episodes": len(result.episodes),
        "env_steps": result.env_steps,
        "solved_at_episode": result.solved_at_episode,
    }
    return Teacher(name, result.policy, result.env_steps, training)
