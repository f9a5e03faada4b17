"""``cartpole-lab train sac|td3``: SB3's continuous-action learners, plain or taught, on the greedy protocol.

A budget of ``--max-env-steps`` environment steps (default 20,000, the rl-baselines3-zoo's
Pendulum-v1 budget; the teacher's steps included), a greedy evaluation every
``--eval-every-steps`` steps (1,000) on 10 selection episodes (seeds 1,000,000-1,000,009; never
``cartpole-lab eval``'s 0-99), the last checkpoint saved as the default and the best one beside it
(``--checkpoint best``), in the SB3 format (``cartpole-lab eval MODEL``). The env must have
continuous forces: ``--env balance-continuous`` (the default here) or ``swingup-continuous``, with
any effect flag (``--actuator-latency 5 --history-actions 6``).

``--prefill TEACHER`` (``lqr``, ``mpc``, ``energy-lqr``, ``lqr-delay``, a saved continuous
policy) puts ``--prefill-episodes`` (default 2) of its episodes in the replay buffer;
``--demo-buffer`` keeps them apart and draws ``--demo-fraction`` of every minibatch from them;
``--prefill-horizon N`` cuts each of them at N steps (more, shorter demonstrations for the same
charge); ``--bc-weight W`` adds TD3+BC's cloning term, decaying over ``--bc-decay-steps`` (to
``--bc-floor``); ``--pretrain-steps N`` clones the actor and fits the critics on the
demonstrations for N gradient steps before the first own step;
``--guided-steps H`` lets the teacher act for the first H steps of each episode (Jump-Start
RL, ``--guided-schedule``). SB3 hyper-parameters: ``--hyperparam KEY=VALUE`` (JSON values,
e.g. ``--hyperparam learning_starts=100 --hyperparam 'policy_kwargs={"net_arch": [64, 64]}'``),
over the zoo's Pendulum-v1 settings (:data:`cartpole_lab.agents.peers.ZOO_HYPERPARAMS`).
"""

from __future__ import annotations

import argparse
from typing import Any

from cartpole_lab.errors import ConfigError

CONTINUOUS_METHODS = {"sac": "SAC", "td3": "TD3"}
"""``train`` methods of this module and the SB3 algorithm each trains."""

DEFAULT_BUDGET = 20_000
DEFAULT_PREFILL_EPISODES = 2
DEFAULT_ENV = "balance-continuous"
DEFAULT_EVAL_EVERY_STEPS = 1000
SELECTION_SEED = 1_000_000
SELECTION_EPISODES = 10

TEACHING_FLAGS = ("bc_weight", "bc_schedule", "bc_decay_steps", "bc_floor", "prefill_horizon")
"""Teaching flags only ``sac`` / ``td3`` take."""

OWN_FLAGS = (*TEACHING_FLAGS, "hyperparam")
"""Flags only ``sac`` / ``td3`` take (the ddqn methods refuse them)."""

SHARED_FLAGS = (
    "max_env_steps",
    "eval_every_steps",
    "prefill_episodes",
    "demo_buffer",
    "demo_fraction",
    "guided_steps",
    "guided_schedule",
    "guided_episodes",
    "guided_stages",
    "guided_threshold",
    "pretrain_steps",
)
"""DDQN flags that mean the same here; every other DDQN hyper-parameter flag is refused."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``train sac|td3`` that DDQN does not have."""
    group = parser.add_argument_group("sac / td3 (continuous actions; docs/continuous.md)")
    group.add_argument(
        "--hyperparam",
        metavar="KEY=VALUE",
        action="append",
        default=argparse.SUPPRESS,
        help="an SB3 constructor argument (JSON value), over the zoo's Pendulum-v1 settings (repeatable)",
    )
    group.add_argument(
        "--bc-weight",
        type=float,
        default=argparse.SUPPRESS,
        help="initial weight of the behaviour-cloning term on the actor (TD3+BC: 0.4); needs --prefill",
    )
    group.add_argument(
        "--bc-schedule",
        choices=("linear", "exponential"),
        default=argparse.SUPPRESS,
        help="how the BC weight decays with the own env steps (linear)",
    )
    group.add_argument(
        "--bc-decay-steps",
        type=int,
        default=argparse.SUPPRESS,
        help="own env steps to 0 (linear) or the half-life (exponential) of the BC weight (5000)",
    )
    group.add_argument(
        "--bc-floor",
        type=float,
        default=argparse.SUPPRESS,
        help="the BC weight never decays below this (0)",
    )
    group.add_argument(
        "--prefill-horizon",
        type=int,
        default=argparse.SUPPRESS,
        help="cut each prefill episode at this many steps (0: the env's limit); needs --prefill",
    )


def refuse_for_ddqn(args: argparse.Namespace) -> None:
    """A sac / td3 flag given to another method: one line."""
    given = [name for name in OWN_FLAGS if name in vars(args)]
    if given:
        flag = "--" + given[0].replace("_", "-")
        raise ConfigError(f"{flag}: a flag of train sac / td3, not of train {args.method}")


def refuse_ddqn_flags(args: argparse.Namespace, ddqn_fields: set[str]) -> None:
    """A DDQN hyper-parameter flag given to sac / td3 (other than :data:`SHARED_FLAGS`): one line."""
    given = sorted(k for k in vars(args) if k in ddqn_fields and k not in SHARED_FLAGS)
    if given:
        flag = "--" + given[0].replace("_", "-")
        raise ConfigError(
            f"{flag}: a ddqn hyper-parameter; train {args.method} takes SB3's as --hyperparam KEY=VALUE"
        )


def teaching_of(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`~cartpole_lab.agents.continuous.Teaching` keys the flags give."""
    keys = vars(args)
    out: dict[str, Any] = {}
    if args.prefill is not None:
        out["teacher"] = args.prefill
        out["prefill_episodes"] = (
            DEFAULT_PREFILL_EPISODES if args.prefill_episodes is None else args.prefill_episodes
        )
    elif args.prefill_episodes:
        out["prefill_episodes"] = args.prefill_episodes  # Teaching says a teacher is missing
    for name in (*SHARED_FLAGS[3:], *TEACHING_FLAGS):
        if name in keys:
            out[name] = keys[name]
    return out
