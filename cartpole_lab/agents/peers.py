"""Stable-Baselines3 peers, trained and judged by the same protocol as this project's agents.

:func:`train_sb3` trains SB3's ``DQN``, ``PPO`` or ``A2C`` (or sb3-contrib's ``QRDQN``), and the
continuous-action learners ``SAC`` and ``TD3`` (taught ones: :mod:`cartpole_lab.agents.continuous`), on any
environment of the project (``gymnasium.make(env_id, **env_kwargs)``; ``n_envs`` copies in a
``DummyVecEnv``), with rl-baselines3-zoo's CartPole-v1 hyper-parameters as defaults
(:data:`ZOO_HYPERPARAMS`). Like :func:`cartpole_lab.agents.train_ddqn` it records every training
episode (on the original reward) and a greedy evaluation (:func:`cartpole_lab.evaluate` of the
deterministic policy) at step 0 and every ``eval_every_steps`` environment steps (counted over all
``n_envs`` copies), keeps the best evaluation's weights, and returns a :class:`TrainingResult`::

    from cartpole_lab.agents.peers import train_sb3, save_sb3_model
    result = train_sb3("PPO", seed=0, budget_steps=50_000)
    save_sb3_model(result, "models/ppo-seed0")   # load_policy("models/ppo-seed0", checkpoint="best")

Needs the optional extra ``peers`` (``pip install -c constraints.txt -e ".[peers]"``); importing
this module does not import SB3 (:func:`missing_packages` says what is absent).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import importlib.util
import inspect
import json
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from cartpole_lab._version import __version__
from cartpole_lab.agents.results import (
    Callback,
    EpisodeRecord,
    EvaluationRecord,
    TrainingResult,
    keeps_best,
)
from cartpole_lab.controllers.base import Policy, PolicyInterface
from cartpole_lab.envs.registration import register_envs
from cartpole_lab.errors import ConfigError, PolicyLoadError
from cartpole_lab.evaluation import evaluate
from cartpole_lab.policies import env_interface
from cartpole_lab.safety.measures import VIOLATION_KINDS
from cartpole_lab.safety.wrappers import safety_filter_name

ALGOS: dict[str, tuple[str, str]] = {
    "DQN": ("stable_baselines3", "stable-baselines3"),
    "PPO": ("stable_baselines3", "stable-baselines3"),
    "A2C": ("stable_baselines3", "stable-baselines3"),
    "SAC": ("stable_baselines3", "stable-baselines3"),
    "TD3": ("stable_baselines3", "stable-baselines3"),
    "QRDQN": ("sb3_contrib", "sb3-contrib"),
}
"""Algorithm -> (module it is imported from, the PyPI package that provides it)."""

DISCRETE_ONLY = ("DQN", "QRDQN")
"""Algorithms that act only with a discrete (``Discrete``) action space."""

CONTINUOUS_ONLY = ("SAC", "TD3")
"""Algorithms that act only with a continuous (``Box``) action space; PPO and A2C take either."""

INSTALL = 'pip install -c constraints.txt -e ".[peers]"'
"""The command that installs the optional ``peers`` extra (SB3 and sb3-contrib)."""

METHOD = "sb3"
"""``metadata["method"]`` of a saved SB3 model (what :func:`cartpole_lab.load_policy` dispatches on)."""

DEFAULT_EVAL_EVERY_STEPS = 1000

_DQN_ZOO: dict[str, Any] = {
    "learning_rate": 2.3e-3,
    "batch_size": 64,
    "buffer_size": 100_000,
    "learning_starts": 1000,
    "gamma": 0.99,
    "target_update_interval": 10,
    "train_freq": 256,
    "gradient_steps": 128,
    "exploration_fraction": 0.16,
    "exploration_final_eps": 0.04,
    "policy_kwargs": {"net_arch": [256, 256]},
}

ZOO_HYPERPARAMS: dict[str, dict[str, Any]] = {
    "DQN": {"n_envs": 1, **_DQN_ZOO},
    "QRDQN": {"n_envs": 1, **_DQN_ZOO, "policy_kwargs": {"net_arch": [256, 256], "n_quantiles": 10}},
    "PPO": {
        "n_envs": 8,
        "n_steps": 32,
        "batch_size": 256,
        "gae_lambda": 0.8,
        "gamma": 0.98,
        "n_epochs": 20,
        "ent_coef": 0.0,
        "learning_rate": "lin_0.001",
        "clip_range": "lin_0.2",
    },
    "A2C": {"n_envs": 8, "ent_coef": 0.0},
    # the zoo's Pendulum-v1 (its swing-up with a continuous torque); buffer_size below SB3's 1e6
    # but above every budget here, so it never fills (the same training, less memory)
    "SAC": {"n_envs": 1, "learning_rate": 1e-3, "buffer_size": 200_000},
    "TD3": {
        "n_envs": 1,
        "learning_rate": 1e-3,
        "gamma": 0.98,
        "buffer_size": 200_000,
        "learning_starts": 10_000,
        "action_noise": 0.1,
        "train_freq": 1,
        "gradient_steps": 1,
        "policy_kwargs": {"net_arch": [400, 300]},
    },
}
"""rl-baselines3-zoo's hyper-parameters (``hyperparams/<algo>.yml``) per algorithm: CartPole-v1's
for the discrete-capable ones, Pendulum-v1's for SAC and TD3.

``n_envs`` is the number of environment copies (all their steps count against the budget);
``"lin_X"`` is the zoo's linear schedule from ``X`` to 0 over the training budget;
``action_noise`` a number is the zoo's ``noise_type: normal`` with that ``noise_std`` (of the
action range scaled to [-1, 1]). The zoo trains for 5e4 (DQN, QR-DQN), 1e5 (PPO), 5e5 (A2C) and
2e4 (SAC, TD3 on Pendulum-v1) steps; the budget is :func:`train_sb3`'s."""

RESERVED = ("policy", "env", "seed", "verbose", "tensorboard_log", "_init_setup_model")
"""Constructor arguments :func:`train_sb3` sets itself (never hyper-parameters)."""

SCHEDULES = ("learning_rate", "clip_range", "clip_range_vf")
"""Hyper-parameters that accept the zoo's ``"lin_X"`` schedules."""


def missing_packages(algo: str) -> list[str]:
    """PyPI packages needed for ``algo`` that are not installed (empty when it can run)."""
    if algo not in ALGOS:
        raise ConfigError(f"unknown SB3 algorithm {algo!r} (known: {', '.join(ALGOS)})")
    needed = {"stable_baselines3": "stable-baselines3", ALGOS[algo][0]: ALGOS[algo][1]}
    return [package for module, package in needed.items() if not _installed(module)]


def _installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def algorithm_class(algo: str) -> type:
    """The SB3 class of ``algo`` (``ImportError`` naming the install command when missing)."""
    missing = missing_packages(algo)
    if missing:
        raise ImportError(f"SB3 {algo} needs {' and '.join(missing)}: {INSTALL}")
    module = importlib.import_module(ALGOS[algo][0])
    cls: type = getattr(module, algo)
    return cls


def known_hyperparams(algo: str) -> list[str]:
    """Keys a hyper-parameter table of ``algo`` may hold: the class's constructor arguments
    (less :data:`RESERVED`) and ``n_envs``."""
    params = inspect.signature(algorithm_class(algo)).parameters
    return sorted({*(p for p in params if p != "self" and p not in RESERVED), "n_envs"})


def default_hyperparam(algo: str, key: str) -> Any:
    """SB3's own default of a constructor argument of ``algo`` (``None`` when it has none)."""
    parameter = inspect.signature(algorithm_class(algo)).parameters.get(key)
    if parameter is None or parameter.default is inspect.Parameter.empty:
        return None
    return parameter.default


def resolve_hyperparams(algo: str, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The zoo's hyper-parameters of ``algo`` with ``overrides`` applied, checked.

    Raises
    ------
    ValueError
        A key the algorithm does not take (the message lists the known ones), a bad ``n_envs``
        or a string that is not a ``"lin_X"`` schedule of a schedulable key.
    """
    overrides = dict(overrides or {})
    known = known_hyperparams(algo)
    unknown = sorted(k for k in overrides if k not in known)
    if unknown:
        reserved = [k for k in unknown if k in RESERVED]
        why = f" ({', '.join(reserved)}: set by the trainer)" if reserved else ""
        raise ConfigError(
            f"{unknown[0]}: unknown hyper-parameter of SB3 {algo}{why} (known: {', '.join(known)})"
        )
    hp = {**copy.deepcopy(ZOO_HYPERPARAMS[algo]), **overrides}
    n_envs = hp.get("n_envs", 1)
    if not isinstance(n_envs, int) or isinstance(n_envs, bool) or n_envs < 1:
        raise ConfigError(f"n_envs: expected a positive integer, got {n_envs!r}")
    for key, value in hp.items():
        if isinstance(value, str) and key in SCHEDULES:
            _schedule(key, value)
    noise = hp.get("action_noise")
    if noise is not None and (isinstance(noise, bool) or not isinstance(noise, int | float) or noise < 0):
        raise ConfigError(f"action_noise: expected the std of a normal noise (a number >= 0), got {noise!r}")
    return hp


def check_action_kind(algo: str, env: Any, env_id: str) -> None:
    """Refuse an algorithm that cannot act on ``env``'s action space (one line naming both sides).

    Raises
    ------
    ConfigError
        ``SAC`` / ``TD3`` on a discrete env, ``DQN`` / ``QRDQN`` on a continuous one.
    """
    import gymnasium as gym

    space = env.action_space
    if algo in CONTINUOUS_ONLY and not isinstance(space, gym.spaces.Box):
        raise ConfigError(
            f"SB3 {algo} is a continuous-action learner; {env_id} has {space} actions "
            "(train it on balance-continuous or swingup-continuous)"
        )
    if algo in DISCRETE_ONLY and not isinstance(space, gym.spaces.Discrete):
        raise ConfigError(
            f"SB3 {algo} is a discrete-action learner; {env_id} has {space} actions "
            "(train it on balance or swingup)"
        )


@dataclass(frozen=True)
class LinearSchedule:
    """The zoo's ``lin_X``: ``X * progress_remaining`` (``X`` at the start, 0 at the end of the budget)."""

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial


def _schedule(key: str, value: str) -> LinearSchedule:
    try:
        if not value.startswith("lin_"):
            raise ValueError
        return LinearSchedule(float(value[4:]))
    except ValueError:
        raise ConfigError(f'{key}: expected a number or a schedule "lin_X", got {value!r}') from None


def _constructor_kwargs(hp: Mapping[str, Any], action_dim: int = 1) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in hp.items():
        if key == "n_envs":
            continue
        if key == "action_noise" and value is not None:  # the zoo's noise_type: normal, noise_std: value
            from stable_baselines3.common.noise import NormalActionNoise

            out[key] = NormalActionNoise(np.zeros(action_dim), float(value) * np.ones(action_dim))
            continue
        # a copy: SB3 adds entries (e.g. the optimizer's class) to the dicts it is given
        scheduled = isinstance(value, str) and key in SCHEDULES
        out[key] = _schedule(key, value) if scheduled else copy.deepcopy(value)
    return out


class SB3Policy:
    """The deterministic (greedy) action of an SB3 policy network, as a cartpole_lab :class:`Policy`.

    Parameters
    ----------
    net : stable_baselines3.common.policies.BasePolicy
        ``model.policy`` (or a copy of it with other weights).
    algo : str
        The algorithm's name (shown by ``name``).
    """

    def __init__(self, net: Any, algo: str) -> None:
        self.net = net
        self.name = f"sb3-{algo.lower()}"
        self.source: str | None = None
        self.interface: PolicyInterface | None = None  # a loaded model's: its training env's

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions for observations ``(N, obs_dim)``."""
        actions: np.ndarray = self.net.predict(np.asarray(obs, dtype=np.float32), deterministic=True)[0]
        return actions

    def act(self, obs: np.ndarray) -> Any:
        """Action for one observation."""
        action = self.act_batch(np.asarray(obs)[None])[0]
        return int(action) if np.ndim(action) == 0 else action

    def greedy_shape(self) -> tuple[int, int] | None:
        """``(observation size, number of actions)`` of a discrete policy (what ``fit_policy`` checks)."""
        n = getattr(self.net.action_space, "n", None)
        if n is None:
            return None
        return int(np.prod(self.net.observation_space.shape)), int(n)


class TrainingAssist(Protocol):
    """What a teacher adds to an SB3 run, asked by :func:`train_sb3` at fixed points
    (:class:`cartpole_lab.agents.continuous.TeacherAssist` is the one this project has)."""

    name: str
    """The teacher's name (``TrainingResult.teacher``)."""
    prefill_steps: int
    """Teacher steps spent before the learner's first own step (charged: they count in ``env_steps``)."""

    def model_class(self, cls: type) -> type:
        """The algorithm class to train (``cls`` or a taught subclass of it)."""
        ...

    def model_kwargs(self) -> dict[str, Any]:
        """Constructor arguments the teaching adds (e.g. a replay-buffer class)."""
        ...

    def setup(self, model: Any) -> None:
        """Prepare the constructed model (prefill its replay buffer, attach the teacher)."""
        ...

    def teacher_steps(self) -> int:
        """Steps in which the teacher acted so far, ``prefill_steps`` included."""
        ...

    def guided_horizon(self, env_index: int) -> int | None:
        """The guided horizon of env copy ``env_index``'s current episode (``None``: no guided start)."""
        ...

    def after_evaluation(self, mean_return: float) -> None:
        """A greedy evaluation scored ``mean_return`` (a curriculum may move on)."""
        ...

    def describe(self) -> dict[str, Any]:
        """The teaching's settings, JSON-able (saved in the run's config)."""
        ...


def mean_abs_force(result: Any, dt: float) -> float | None:
    """Mean ``|F|`` per step (N) over the episodes of an evaluation (``control_effort / (length dt)``),
    as the report's effort column computes it from ``final.csv``; ``None`` when the harness had no force."""
    effort = getattr(result, "control_effort", None)
    if effort is None or not np.isfinite(effort).all():
        return None
    seconds = np.maximum(result.lengths, 1) * dt
    return float(np.mean(effort / seconds))


def _env_dt(env: Any) -> float | None:
    """The control period of a cartpole_lab env (``params.dt``), or Gymnasium's ``tau``; ``None``."""
    inner = env.unwrapped
    params = getattr(inner, "params", None)
    dt = getattr(params, "dt", None) if params is not None else getattr(inner, "tau", None)
    return float(dt) if dt is not None else None


@dataclass
class SB3TrainingResult(TrainingResult):
    """A :class:`TrainingResult` of :func:`train_sb3`, with the SB3 model.

    Attributes
    ----------
    model : stable_baselines3 algorithm
        The trained model (its weights are :attr:`policy`'s).
    best_state : dict or None
        A copy of the policy's ``state_dict`` at the best greedy evaluation.
    """

    model: Any = None
    best_state: dict[str, Any] | None = None


SAFETY_INFO_KEYS = ("safety_intervened", *(f"safety_{k}_violation" for k in VIOLATION_KINDS))
"""The step ``info`` flags of a safety wrapper an SB3 run's episode records count."""


def _make_vec_env(env_id: str, env_kwargs: Mapping[str, Any], n_envs: int) -> Any:
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    register_envs()
    kwargs = dict(env_kwargs)
    return DummyVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(n_envs)])


def train_sb3(
    algo: str,
    seed: int = 0,
    env_id: str = "CartPole-v1",
    env_kwargs: Mapping[str, Any] | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    budget_steps: int = 50_000,
    eval_every_steps: int = DEFAULT_EVAL_EVERY_STEPS,
    eval_episodes: int = 10,
    eval_seed: int = 2_000_000,
    max_episodes: int | None = None,
    eval_env_kwargs: Mapping[str, Any] | None = None,
    callback: Callback | None = None,
    assist: TrainingAssist | None = None,
) -> SB3TrainingResult:
    """Train an SB3 algorithm for ``budget_steps`` environment steps with greedy evaluations.

    Parameters
    ----------
    algo : {"DQN", "PPO", "A2C", "QRDQN", "SAC", "TD3"}
    seed : int
        SB3's ``seed`` (networks, exploration, the environments' resets: ``seed + i`` for copy i).
    env_id, env_kwargs : str, dict
        The training environment (``gymnasium.make``), e.g. with a shaping.
    hyperparams : dict, optional
        Replace the zoo's values (:data:`ZOO_HYPERPARAMS`); constructor arguments and ``n_envs``.
    budget_steps : int
        Environment steps over all ``n_envs`` copies; training stops at the first (vector) step
        that reaches it: exactly there when it is a multiple of ``n_envs``.
    eval_every_steps, eval_episodes, eval_seed : int
        A greedy evaluation of ``eval_episodes`` episodes (episode i reset with ``eval_seed + i``)
        before the first step and whenever another ``eval_every_steps`` steps have passed; 0: none.
        On a continuous action space also one at the end of training (the last checkpoint judged).
    max_episodes : int, optional
        Also stop after this many completed training episodes.
    eval_env_kwargs : dict, optional
        Keyword arguments of the evaluation env (default ``env_kwargs``; give them without the
        shaping so that evaluations score the original reward either way).
    callback : callable, optional
        ``callback(seed, record)`` for every episode and evaluation record as it is made.
    assist : TrainingAssist, optional
        A teacher's part (:func:`cartpole_lab.agents.continuous.train_continuous` makes it): its
        prefill steps are charged first (``env_steps`` starts there and the budget includes them),
        its guided steps are counted as ``teacher_steps``.

    Returns
    -------
    SB3TrainingResult
        Episodes (returns on ``info["original_reward"]`` where a shaping provides it), evaluations
        (``teacher_steps``: the assist's, else 0; on a continuous action space also the greedy
        episodes' ``mean_abs_force``), the last and best greedy policies, wall seconds.

    Raises
    ------
    ConfigError
        A bad budget, schedule or hyper-parameter, or an algorithm that cannot act on the env
        (:func:`check_action_kind`).
    """
    import gymnasium as gym
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    if budget_steps <= 0:
        raise ConfigError(f"budget_steps: expected a positive number, got {budget_steps}")
    if eval_every_steps < 0:
        raise ConfigError(f"eval_every_steps: expected 0 or more, got {eval_every_steps}")
    cls = algorithm_class(algo)
    hp = resolve_hyperparams(algo, hyperparams)
    env_kwargs = dict(env_kwargs or {})
    eval_kwargs = dict(env_kwargs if eval_env_kwargs is None else eval_env_kwargs)
    n_envs = int(hp["n_envs"])
    offset = assist.prefill_steps if assist is not None else 0  # charged before the first own step
    if offset >= budget_steps:
        raise ConfigError(
            f"budget_steps: the teacher's prefill takes {offset} steps of the {budget_steps}: "
            "none left to train"
        )
    episodes: list[EpisodeRecord] = []
    evaluations: list[EvaluationRecord] = []
    best: dict[str, Any] = {"record": None, "state": None}
    started = time.monotonic()
    effort_dt: float | None = None  # set on a continuous action space: evaluations record mean |F|

    def teacher_steps() -> int:
        return assist.teacher_steps() if assist is not None else 0

    def greedy_evaluation(model: Any, steps: int) -> None:
        greedy = SB3Policy(model.policy, algo)
        res = evaluate(greedy, env_id, episodes=eval_episodes, seed=eval_seed, **eval_kwargs)
        record = EvaluationRecord.of(
            res,
            episode=len(episodes),
            env_steps=int(steps),
            teacher_steps=teacher_steps(),
            wall_seconds=time.monotonic() - started,
        )
        if effort_dt is not None:
            record = dataclasses.replace(record, mean_abs_force=mean_abs_force(res, effort_dt))
        evaluations.append(record)
        if assist is not None:
            assist.after_evaluation(record.mean_return)
        if keeps_best(record, best["record"]):
            best["record"] = record
            best["state"] = {k: v.detach().clone() for k, v in model.policy.state_dict().items()}
        if callback is not None:
            callback(seed, record)

    class Recorder(BaseCallback):
        def _on_training_start(self) -> None:
            self.returns = np.zeros(n_envs)
            self.lengths = np.zeros(n_envs, dtype=np.int64)
            # behind a safety wrapper: per copy, the steps changed and the violations (track, angle, force)
            self.safety = safety_filter_name(getattr(self.training_env, "envs", [None])[0])
            self.safety_counts = np.zeros((n_envs, 1 + len(VIOLATION_KINDS)), dtype=np.int64)
            self.next_eval = offset
            self._maybe_evaluate(offset)

        def _maybe_evaluate(self, steps: int) -> None:
            if eval_every_steps and steps >= self.next_eval:
                greedy_evaluation(self.model, steps)
                self.next_eval = (steps // eval_every_steps + 1) * eval_every_steps

        def _safety_fields(self, i: int) -> dict[str, int]:
            """Copy ``i``'s episode safety counts for its record (none without a safety wrapper)."""
            if self.safety is None:
                return {}
            counts = [int(c) for c in self.safety_counts[i]]
            self.safety_counts[i] = 0
            fields = {f"{kind}_violations": c for kind, c in zip(VIOLATION_KINDS, counts[1:], strict=True)}
            if self.safety != "none":
                fields["interventions"] = counts[0]
            return fields

        def _on_step(self) -> bool:
            rewards, dones, infos = self.locals["rewards"], self.locals["dones"], self.locals["infos"]
            steps = offset + int(self.num_timesteps)
            for i in range(n_envs):
                self.returns[i] += float(infos[i].get("original_reward", rewards[i]))
                self.lengths[i] += 1
                if self.safety is not None:
                    self.safety_counts[i] += [bool(infos[i].get(key)) for key in SAFETY_INFO_KEYS]
                if dones[i]:
                    truncated = bool(infos[i].get("TimeLimit.truncated", False))
                    record = EpisodeRecord(
                        episode=len(episodes) + 1,
                        env_steps=steps,
                        teacher_steps=teacher_steps(),
                        episode_return=float(self.returns[i]),
                        length=int(self.lengths[i]),
                        terminated=not truncated,
                        truncated=truncated,
                        epsilon=getattr(self.model, "exploration_rate", None),
                        mean_loss=None,
                        wall_seconds=time.monotonic() - started,
                        guided_horizon=assist.guided_horizon(i) if assist is not None else None,
                        **self._safety_fields(i),
                    )
                    episodes.append(record)
                    if callback is not None:
                        callback(seed, record)
                    self.returns[i], self.lengths[i] = 0.0, 0
            self._maybe_evaluate(steps)
            if steps >= budget_steps:
                return False
            return max_episodes is None or len(episodes) < max_episodes

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = _make_vec_env(env_id, env_kwargs, n_envs)
        check_action_kind(algo, env.envs[0], env_id)
        space = env.action_space
        if isinstance(space, gym.spaces.Box):
            effort_dt = _env_dt(env.envs[0])
        device = "cuda" if torch.cuda.is_available() else "cpu"
        kwargs = {"device": device, **_constructor_kwargs(hp, int(np.prod(space.shape or (1,))))}
        if assist is not None:
            cls = assist.model_class(cls)
            kwargs.update(assist.model_kwargs())
        model = cls("MlpPolicy", env, seed=seed, verbose=0, **kwargs)
        if assist is not None:
            assist.setup(model)
        model.learn(total_timesteps=budget_steps - offset, callback=Recorder())
        env.close()
        end = offset + int(model.num_timesteps)
        if effort_dt is not None and eval_every_steps and evaluations[-1].env_steps != end:
            greedy_evaluation(model, end)  # continuous actions: the last checkpoint judged too
    finally:
        torch.set_num_threads(threads)
    wall = time.monotonic() - started
    best_policy = None
    if best["state"] is not None:
        net = copy.deepcopy(model.policy)
        net.load_state_dict(best["state"])
        best_policy = SB3Policy(net, algo)
    config = {
        "algo": algo,
        "hyperparams": hp,
        "budget_steps": budget_steps,
        "eval_every_steps": eval_every_steps,
        "eval_episodes": eval_episodes,
        "eval_seed": eval_seed,
        "max_episodes": max_episodes,
        "device": device,
    }
    if assist is not None:
        config["teaching"] = assist.describe()
    return SB3TrainingResult(
        method=f"sb3-{algo.lower()}",
        seed=seed,
        config=config,
        env_id=env_id,
        env_kwargs=env_kwargs,
        policy=SB3Policy(model.policy, algo),
        episodes=episodes,
        evaluations=evaluations,
        best_policy=best_policy,
        best_evaluation=best["record"],
        teacher=assist.name if assist is not None else None,
        wall_seconds=wall,
        model=model,
        best_state=best["state"],
    )


# --- saving and loading ----------------------------------------------------------------------------

LAST_FILE = "model.safetensors"
BEST_FILE = "best.safetensors"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _save_state(state: Mapping[str, Any], path: Path) -> None:
    from safetensors.torch import save_file

    save_file({k: v.detach().cpu().contiguous() for k, v in state.items()}, str(path))


def save_sb3_model(result: SB3TrainingResult, path: str | Path, extra: dict[str, Any] | None = None) -> Path:
    """Save an SB3 result into directory ``path``: the policy's weights (safetensors, no pickle),
    the best checkpoint's, ``metadata.json`` (``method = "sb3"``, algorithm, hyper-parameters,
    environment, summary) and ``records.jsonl``; :func:`load_sb3` reads it back."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    _save_state(result.model.policy.state_dict(), out / LAST_FILE)
    best = None
    if result.best_state is not None:
        _save_state(result.best_state, out / BEST_FILE)
        evaluation = result.best_evaluation.to_dict() if result.best_evaluation is not None else None
        best = {"file": BEST_FILE, "sha256": _sha256(out / BEST_FILE), "evaluation": evaluation}
    elif (out / BEST_FILE).exists():
        (out / BEST_FILE).unlink()
    meta = {
        "method": METHOD,
        "algo": result.config["algo"],
        "hyperparams": result.config["hyperparams"],
        "file": LAST_FILE,
        "sha256": _sha256(out / LAST_FILE),
        "best": best,
        "seed": result.seed,
        "env_id": result.env_id,
        "env_kwargs": result.env_kwargs,
        "config": result.config,
        "summary": result.summary(),
        "package_version": __version__,
        **(extra or {}),
    }
    (out / "metadata.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    (out / "records.jsonl").write_text("".join(json.dumps(r) + "\n" for r in result.records()))
    return out


def load_sb3(path: str | Path, checkpoint: str = "last", **kwargs: Any) -> Policy:
    """Load a model saved by :func:`save_sb3_model` as an :class:`SB3Policy` (``checkpoint``:
    ``"last"`` or ``"best"``); what ``load_policy(path)`` calls for ``method = "sb3"``."""
    from safetensors.torch import load_file

    path = Path(path)
    try:
        meta = json.loads((path / "metadata.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise PolicyLoadError(f"{path}: unreadable metadata ({exc})") from exc
    if checkpoint not in ("last", "best"):
        raise PolicyLoadError(f"checkpoint: expected 'last' or 'best', got {checkpoint!r}")
    entry = {"file": meta["file"], "sha256": meta["sha256"]} if checkpoint == "last" else meta.get("best")
    if not entry:
        raise PolicyLoadError(f"{path}: no best checkpoint was saved")
    file = path / entry["file"]
    if not file.is_file() or _sha256(file) != entry["sha256"]:
        raise PolicyLoadError(f"{file}: missing or does not match its SHA-256 in metadata.json")
    algo = meta["algo"]
    hp = dict(meta["hyperparams"])
    hp.pop("n_envs", None)
    try:
        cls = algorithm_class(algo)
    except ImportError as exc:
        raise PolicyLoadError(str(exc)) from None
    env = _make_vec_env(meta["env_id"], meta["env_kwargs"], 1)
    hp["buffer_size"] = 1 if "buffer_size" in hp else None  # no replay memory is needed to act
    hp["action_noise"] = None  # exploration only
    hp = {k: v for k, v in hp.items() if v is not None}
    with warnings.catch_warnings():  # e.g. PPO's batch size against one env's rollout: irrelevant to acting
        warnings.simplefilter("ignore")
        model = cls("MlpPolicy", env, seed=0, verbose=0, device="cpu", **_constructor_kwargs(hp))
    interface = env_interface(env.envs[0])  # what it was trained on, for the fit check
    env.close()
    model.policy.load_state_dict(load_file(str(file)))
    policy = SB3Policy(model.policy, algo)
    policy.source, policy.interface = str(path), interface
    return policy


__all__ = [
    "ALGOS",
    "CONTINUOUS_ONLY",
    "DISCRETE_ONLY",
    "INSTALL",
    "ZOO_HYPERPARAMS",
    "LinearSchedule",
    "SB3Policy",
    "SB3TrainingResult",
    "TrainingAssist",
    "algorithm_class",
    "check_action_kind",
    "default_hyperparam",
    "known_hyperparams",
    "load_sb3",
    "mean_abs_force",
    "missing_packages",
    "resolve_hyperparams",
    "save_sb3_model",
    "train_sb3",
]
