"""Continuous-action learners (Stable-Baselines3 SAC and TD3) taught by a controller or a saved policy.

The learners are SB3's, trained and judged by :func:`cartpole_lab.agents.peers.train_sb3` (the
project's greedy protocol: deterministic actions in evaluation, evaluations every N env steps on
held-out episodes, best and last checkpoints). A teacher adds, as :class:`Teaching` says:

- **prefill** (``prefill_episodes``): the teacher's episodes (its transitions) in the replay buffer
  before the first own step;
- **a demonstration buffer** (``demo_buffer``, ``demo_fraction``): the prefill kept in a buffer of
  its own, a fixed share of every minibatch drawn from it (RLPD, Ball et al. 2023, samples half);
- **behaviour cloning** on the actor (``bc_weight``, ``bc_schedule``, ``bc_decay_steps``): TD3+BC's
  term (Fujimoto & Gu 2021), ``w(t) * mean|Q| * ||pi(s) - a_teacher||^2`` on a minibatch of the
  demonstrations, added to SB3's actor loss, its weight ``w`` decaying with the own env steps
  (to ``bc_floor``, where it stays);
- **pretraining** (``pretrain_steps``): gradient steps on the demonstrations before the first own
  step, charged nothing (they take no env step): the actor cloned (the squared error of its
  deterministic action to the teacher's), the critics fitted to the demonstrations' discounted
  returns (:func:`demonstration_returns`), the target networks copied from them;
- **guided starts** (Jump-Start RL, Uchendu et al. 2023; ``guided_*``): the teacher acts for the
  first ``h`` steps of each training episode, ``h`` shrinking linearly over episodes or by stages
  as the greedy evaluations reach a threshold (as DDQN's ``guided_steps``,
  :mod:`cartpole_lab.agents.assist`).

Every teacher step is charged: prefill steps count in ``env_steps`` (and the budget) before the
learner's first step, guided steps are env steps of the learner's episodes; both are
``teacher_steps`` in the records. :class:`TeacherAssist` is what ``train_sb3`` asks
(:class:`~cartpole_lab.agents.peers.TrainingAssist`); the SB3 subclasses it drives are in
:mod:`cartpole_lab.agents.taught_sb3`. Example::

    from cartpole_lab.agents.continuous import Teaching, train_continuous
    from cartpole_lab.agents.peers import save_sb3_model
    teaching = Teaching(teacher="lqr", prefill_episodes=2, demo_buffer=True, bc_weight=0.4)
    result = train_continuous("SAC", seed=0, env_id="balance-continuous", teaching=teaching,
                              budget_steps=2_000)
    save_sb3_model(result, "models/sac-lqr")   # cartpole-lab eval models/sac-lqr
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from pydantic import NonNegativeFloat, NonNegativeInt, PositiveInt, StrictBool
from pydantic.dataclasses import dataclass

from cartpole_lab.agents import peers
from cartpole_lab.agents.config import _PYDANTIC
from cartpole_lab.agents.prefill import TeacherEpisodes, collect_teacher_episodes
from cartpole_lab.agents.results import Callback
from cartpole_lab.agents.teachers import HC_TEACHER, make_teacher
from cartpole_lab.controllers.base import Policy
from cartpole_lab.envs.registration import resolve_env_id
from cartpole_lab.errors import ConfigError, PolicyMismatchError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.policies import fit_policy

CONTINUOUS_ALGOS = peers.CONTINUOUS_ONLY
"""The algorithms a teacher can teach here: SB3's ``SAC`` and ``TD3``."""

DEFAULT_ENV_ID = "cartpole_lab/BalanceContinuous-v0"


@dataclass(frozen=True, config=_PYDANTIC)
class Teaching:
    """How a teacher takes part in a SAC / TD3 run (every key off by default: a plain learner).

    Attributes
    ----------
    teacher : str or None
        Any :func:`cartpole_lab.load_policy` name (``lqr``, ``mpc``, ``energy-lqr``,
        ``lqr-delay``, ...) or saved model; it must act on the env's continuous forces.
    prefill_episodes : int
        Teacher episodes whose transitions go into the replay buffer before the first own step
        (their steps charged); also the demonstrations of ``demo_buffer`` and ``bc_weight``.
    prefill_horizon : int
        Cut each prefill episode at this many steps (a time-limit truncation; 0: the env's own
        limit): more, shorter demonstrations for the same charge, each from its own start.
    demo_buffer : bool
        Keep the prefill in a separate demonstration buffer instead, and draw ``demo_fraction``
        of every minibatch from it (RLPD's symmetric sampling at 0.5).
    demo_fraction : float
        The share of each minibatch drawn from the demonstration buffer (``round(share * batch)``).
    bc_weight : float
        Initial weight ``w0`` of the behaviour-cloning term of the actor loss (TD3+BC's
        ``1 / alpha``: 0.4 for its ``alpha = 2.5``); 0: none.
    bc_schedule : {"linear", "exponential"}
        ``w(t) = w0 * max(0, 1 - t / bc_decay_steps)`` or ``w0 * 0.5 ** (t / bc_decay_steps)``,
        ``t`` the learner's own env steps.
    bc_decay_steps : int
        Own env steps to 0 (linear) or the half-life (exponential).
    bc_floor : float
        The weight never drops below this (0: it decays to 0); at most ``bc_weight``.
    pretrain_steps : int
        Gradient steps on the demonstrations before the first own step (no env step: nothing
        charged but the prefill): each clones the actor (squared error of its deterministic
        action to the teacher's) and fits the critics to :func:`demonstration_returns`, both on
        a minibatch of ``batch_size`` demonstration rows; then the target networks are copied.
    guided_steps : int
        The teacher acts for the first ``h`` steps of each training episode, ``h`` starting here
        (0: no guided starts).
    guided_schedule : {"linear", "performance"}
        ``h`` shrinks linearly to 0 over ``guided_episodes`` episodes, or by ``guided_steps /
        guided_stages`` whenever a greedy evaluation reaches ``guided_threshold``.
    guided_episodes, guided_stages : int
    guided_threshold : float
        The greedy mean return that moves the ``"performance"`` curriculum on (475: balance's
        solved return; use 920 or so on swing-up).
    """

    teacher: str | None = None
    prefill_episodes: NonNegativeInt = 0
    prefill_horizon: NonNegativeInt = 0
    demo_buffer: StrictBool = False
    demo_fraction: NonNegativeFloat = 0.5
    bc_weight: NonNegativeFloat = 0.0
    bc_schedule: Literal["linear", "exponential"] = "linear"
    bc_decay_steps: PositiveInt = 5_000
    bc_floor: NonNegativeFloat = 0.0
    pretrain_steps: NonNegativeInt = 0
    guided_steps: NonNegativeInt = 0
    guided_schedule: Literal["linear", "performance"] = "performance"
    guided_episodes: PositiveInt = 20
    guided_stages: PositiveInt = 4
    guided_threshold: float = 475.0

    def __post_init__(self) -> None:
        if self.demo_fraction > 1.0:
            raise ConfigError(f"demo_fraction: expected a share in [0, 1], got {self.demo_fraction}")
        needs_teacher = [
            name
            for name, on in (
                ("prefill_episodes", self.prefill_episodes),
                ("demo_buffer", self.demo_buffer),
                ("bc_weight", self.bc_weight),
                ("pretrain_steps", self.pretrain_steps),
                ("guided_steps", self.guided_steps),
            )
            if on
        ]
        if needs_teacher and self.teacher is None:
            raise ConfigError(f"{needs_teacher[0]}: needs a teacher (teacher = a policy name or saved model)")
        for name, on in (
            ("demo_buffer", self.demo_buffer),
            ("bc_weight", self.bc_weight),
            ("pretrain_steps", self.pretrain_steps),
            ("prefill_horizon", self.prefill_horizon),
        ):
            if on and not self.prefill_episodes:
                raise ConfigError(f"{name}: needs prefill_episodes > 0 (the demonstrations are the prefill)")
        if self.bc_floor > self.bc_weight:
            raise ConfigError(f"bc_floor: expected at most bc_weight ({self.bc_weight}), got {self.bc_floor}")

    @property
    def uses_teacher(self) -> bool:
        """Whether any teacher feature is on."""
        return bool(self.prefill_episodes or self.guided_steps)

    def bc_weight_at(self, own_steps: int) -> float:
        """The behaviour-cloning weight after ``own_steps`` of the learner's own env steps."""
        if not self.bc_weight:
            return 0.0
        fraction = own_steps / self.bc_decay_steps
        if self.bc_schedule == "linear":
            weight = self.bc_weight * max(0.0, 1.0 - fraction)
        else:
            weight = self.bc_weight * 0.5**fraction
        return float(max(self.bc_floor, weight))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every key (:data:`LATER_KEYS` only where set: the records of runs
        made before they existed stay as they were)."""
        out = dataclasses.asdict(self)
        for name in LATER_KEYS:
            if out[name] == _DEFAULTS[name]:
                del out[name]
        return out

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        """The keys a study method or the CLI may set."""
        return tuple(f.name for f in dataclasses.fields(cls))


LATER_KEYS = ("prefill_horizon", "bc_floor", "pretrain_steps")
"""Teaching keys added after the first continuous study: recorded only where not at their default."""

_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Teaching)}


def demonstration_returns(demos: TeacherEpisodes, gamma: float) -> np.ndarray:
    """The discounted return-to-go of every demonstration step (the pretraining's critic target).

    ``G_t = r_t + gamma * G_{t+1}`` within each episode; an episode that ends by termination
    ends at 0, one cut by the time limit goes on at its last reward for ever (``r_T / (1 -
    gamma)``: the teacher holds its steady state, the pole up, past the limit).

    Returns
    -------
    numpy.ndarray
        ``(T,)`` float32, in the order of ``demos``' rows.
    """
    if not 0.0 <= gamma < 1.0:
        raise ConfigError(f"gamma: expected a discount in [0, 1), got {gamma}")
    returns = np.zeros(demos.steps, dtype=np.float64)
    end = 0
    for length in demos.lengths:
        start, end = end, end + int(length)
        last = end - 1
        tail = 0.0 if demos.terminated[last] else float(demos.rewards[last]) / (1.0 - gamma)
        for t in range(last, start - 1, -1):
            tail = float(demos.rewards[t]) + gamma * tail
            returns[t] = tail
    return returns.astype(np.float32)


def split_teaching(options: Mapping[str, Any]) -> tuple[dict[str, Any], Teaching, dict[str, Any]]:
    """A method's keys as (SB3 hyper-parameters, :class:`Teaching`, ``teacher_options``)."""
    names = Teaching.keys()
    teaching = Teaching(**{k: v for k, v in options.items() if k in names})
    teacher_options = dict(options.get("teacher_options") or {})
    hp = {k: v for k, v in options.items() if k not in names and k != "teacher_options"}
    return hp, teaching, teacher_options


class TeacherAssist:
    """The teacher's part in one SAC / TD3 run: what :func:`~cartpole_lab.agents.peers.train_sb3` asks.

    Parameters
    ----------
    teaching : Teaching
    teacher : Policy
        Already fitted to the env (:func:`cartpole_lab.policies.fit_policy`).
    env_id, env_kwargs : str, dict
        The training env (its reward is what the prefill stores).
    seed : int
        The run's seed (draws the prefill episodes' reset seed).
    """

    def __init__(
        self, teaching: Teaching, teacher: Policy, *, env_id: str, env_kwargs: Mapping[str, Any], seed: int
    ) -> None:
        self.teaching = teaching
        self.name = str(teaching.teacher)
        self.teacher = teacher
        self.seed = seed
        self.demos: TeacherEpisodes | None = None
        if teaching.prefill_episodes:
            reset_seed = int(np.random.default_rng(seed).integers(2**31 - 1))
            demo_kwargs = dict(env_kwargs)
            if teaching.prefill_horizon:
                demo_kwargs["max_episode_steps"] = teaching.prefill_horizon
            self.demos = collect_teacher_episodes(
                teacher, env_id, teaching.prefill_episodes, reset_seed, demo_kwargs
            )
        self.prefill_steps = self.demos.steps if self.demos is not None else 0
        self.guided = 0
        self.bc_log: list[tuple[int, float]] = []
        """``(own env steps, weight)`` of every actor update (the BC schedule as it ran)."""
        self.pretrain_losses: list[tuple[float, float]] = []
        """``(actor cloning loss, critic loss)`` of every pretraining step."""
        self._stage_horizon = float(teaching.guided_steps)
        self._episodes_done = 0
        self._copies: list[Policy] = []
        self._t = np.zeros(0, dtype=np.int64)
        self._h = np.zeros(0, dtype=np.int64)

    # ----- train_sb3's TrainingAssist -----
    def model_class(self, cls: type) -> type:
        """The taught subclass of ``cls`` (:mod:`cartpole_lab.agents.taught_sb3`)."""
        from cartpole_lab.agents.taught_sb3 import taught_class  # imports SB3 and torch

        return taught_class(cls)

    def model_kwargs(self) -> dict[str, Any]:
        """The demonstration-mixing replay buffer with ``demo_buffer``."""
        if not self.teaching.demo_buffer:
            return {}
        from cartpole_lab.agents.taught_sb3 import DemoMixReplayBuffer  # imports SB3 and torch

        return {"replay_buffer_class": DemoMixReplayBuffer}

    def setup(self, model: Any) -> None:
        """Fill the buffers, attach the BC term and the guide to the constructed model."""
        from cartpole_lab.agents.taught_sb3 import attach  # imports SB3 and torch

        n_envs = int(model.n_envs)
        self._copies = [copy.deepcopy(self.teacher) for _ in range(n_envs)]
        self._t = np.zeros(n_envs, dtype=np.int64)
        self._h = np.full(n_envs, self._next_horizon(), dtype=np.int64)
        for index in range(n_envs):
            self._reset_teacher(index)
        attach(model, self)

    def teacher_steps(self) -> int:
        """Prefill and guided steps so far."""
        return self.prefill_steps + self.guided

    def guided_horizon(self, env_index: int) -> int | None:
        """The guided horizon of env copy ``env_index``'s current episode (``None``: no guided starts)."""
        if not self.teaching.guided_steps:
            return None
        return int(self._h[env_index])

    def after_evaluation(self, mean_return: float) -> None:
        """The ``"performance"`` curriculum: a greedy mean of ``guided_threshold`` or more moves it on."""
        t = self.teaching
        if t.guided_steps and t.guided_schedule == "performance" and mean_return >= t.guided_threshold:
            self._stage_horizon = max(0.0, self._stage_horizon - t.guided_steps / t.guided_stages)

    def describe(self) -> dict[str, Any]:
        """The teaching and what it cost so far."""
        return {**self.teaching.to_dict(), "prefill_steps": self.prefill_steps}

    # ----- what the taught SB3 classes ask -----
    def bc_weight(self, own_steps: int) -> float:
        """The BC weight of an actor update at ``own_steps`` (logged in :attr:`bc_log`)."""
        weight = self.teaching.bc_weight_at(own_steps)
        self.bc_log.append((int(own_steps), weight))
        return weight

    def guide(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        buffer_action: np.ndarray,
        scale: Callable[[np.ndarray], np.ndarray],
        low: np.ndarray,
        high: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The step's actions with the teacher's where an episode is within its guided horizon.

        ``action`` is what the env gets, ``buffer_action`` what the replay buffer stores (scaled
        to [-1, 1] by ``scale``): both become the teacher's force there.
        """
        for i in np.flatnonzero(self._t < self._h):
            force = np.asarray(self._copies[i].act(obs[i]), dtype=np.float32).reshape(action[i].shape)
            force = np.clip(force, low, high)
            action[i] = force
            buffer_action[i] = scale(force)
            self.guided += 1
        return action, buffer_action

    def after_step(self, dones: np.ndarray) -> None:
        """Count the step; an ended episode starts the next with a new horizon."""
        self._t += 1
        for i in np.flatnonzero(dones):
            self._episodes_done += 1
            self._t[i] = 0
            self._h[i] = self._next_horizon()
            self._reset_teacher(int(i))

    def _next_horizon(self) -> int:
        t = self.teaching
        if not t.guided_steps:
            return 0
        if t.guided_schedule == "performance":
            return round(self._stage_horizon)
        return round(t.guided_steps * max(0.0, 1.0 - self._episodes_done / t.guided_episodes))

    def _reset_teacher(self, index: int) -> None:
        reset = getattr(self._copies[index], "reset", None)  # a stateful teacher starts afresh
        if reset is not None:
            reset(1)


def check_teacher_fits(teacher: Policy, name: str, env_id: str, env_kwargs: Mapping[str, Any]) -> Policy:
    """``teacher`` fitted to the env's actions, or one line naming both sides (exit 2).

    Raises
    ------
    PolicyMismatchError
        A teacher that cannot act on the env (a discrete model on a continuous env, another
        observation layout).
    """
    env = gym.make(env_id, **dict(env_kwargs))
    try:
        return fit_policy(teacher, env, name=f"teacher {name}")
    finally:
        env.close()


def make_continuous_teacher(
    name: str,
    *,
    seed: int,
    env_id: str,
    env_kwargs: Mapping[str, Any],
    options: Mapping[str, Any] | None = None,
    params: CartPoleParams | None = None,
) -> Policy:
    """The teacher called ``name`` (:func:`cartpole_lab.agents.teachers.make_teacher`), fitted to the env.

    Raises
    ------
    PolicyMismatchError
        ``hill-climbing`` (it trains a two-force policy) or a policy whose action kind does not
        fit the env's continuous forces.
    """
    if name == HC_TEACHER:
        raise PolicyMismatchError(
            f"teacher {HC_TEACHER} trains a discrete (two-force) policy; {env_id} has continuous "
            "(Box) actions: teach with lqr, mpc, energy-lqr, lqr-delay or a saved continuous policy"
        )
    made = make_teacher(name, seed=seed, env_id=env_id, env_kwargs=env_kwargs, options=options, params=params)
    return check_teacher_fits(made.policy, name, env_id, env_kwargs)


def teacher_assist(
    teaching: Teaching,
    algo: str,
    *,
    seed: int,
    env_id: str,
    env_kwargs: Mapping[str, Any],
    teacher_env_kwargs: Mapping[str, Any] | None = None,
    teacher: Policy | None = None,
    teacher_options: Mapping[str, Any] | None = None,
    params: CartPoleParams | None = None,
) -> TeacherAssist | None:
    """The :class:`TeacherAssist` of a run (``None`` for a plain one).

    ``teacher`` (already made, e.g. by a study's ``ctx.load_policy``) or ``teaching.teacher``
    made here, designed on ``params`` and the effects of ``teacher_env_kwargs`` (default
    ``env_kwargs``; give them without the shaping).

    Raises
    ------
    ConfigError
        Teaching asked of an algorithm that is not SAC or TD3.
    PolicyMismatchError
        A teacher that does not fit the env's actions.
    """
    if not teaching.uses_teacher:
        return None
    if algo not in CONTINUOUS_ALGOS:
        raise ConfigError(
            f"teacher: SB3 {algo} cannot be taught here (the teachers teach {', '.join(CONTINUOUS_ALGOS)})"
        )
    name = str(teaching.teacher)
    plain = dict(env_kwargs if teacher_env_kwargs is None else teacher_env_kwargs)
    if teacher is None:
        teacher = make_continuous_teacher(
            name, seed=seed, env_id=env_id, env_kwargs=plain, options=teacher_options, params=params
        )
    else:
        teacher = check_teacher_fits(teacher, name, env_id, plain)
    return TeacherAssist(teaching, teacher, env_id=env_id, env_kwargs=env_kwargs, seed=seed)


def train_continuous(
    algo: str,
    seed: int = 0,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: Mapping[str, Any] | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    teaching: Teaching | Mapping[str, Any] | None = None,
    teacher: Policy | None = None,
    teacher_options: Mapping[str, Any] | None = None,
    params: CartPoleParams | None = None,
    budget_steps: int = 30_000,
    eval_every_steps: int = peers.DEFAULT_EVAL_EVERY_STEPS,
    eval_episodes: int = 10,
    eval_seed: int = 2_000_000,
    max_episodes: int | None = None,
    eval_env_kwargs: Mapping[str, Any] | None = None,
    callback: Callback | None = None,
) -> peers.SB3TrainingResult:
    """Train SB3 ``SAC`` or ``TD3`` (or, untaught, any SB3 algorithm) with a teacher, charged.

    Parameters
    ----------
    algo : {"SAC", "TD3"}
    teaching : Teaching or dict, optional
        The teacher's part (default: none, a plain learner).
    teacher : Policy, optional
        The teacher itself (default: ``teaching.teacher`` by name, designed on ``params`` and
        on the env's effects, with ``teacher_options`` as its keyword arguments).
    budget_steps : int
        Env steps charged, the teacher's included (the prefill's come first).

    Other parameters are :func:`cartpole_lab.agents.peers.train_sb3`'s.

    Raises
    ------
    ConfigError
        A continuous learner on a discrete env (or the reverse), bad teaching keys.
    PolicyMismatchError
        A teacher whose action kind does not fit the env.
    """
    env_id = resolve_env_id(env_id)
    if not isinstance(teaching, Teaching):
        teaching = Teaching(**dict(teaching or {}))
    env_kwargs = dict(env_kwargs or {})
    assist = teacher_assist(
        teaching,
        algo,
        seed=seed,
        env_id=env_id,
        env_kwargs=env_kwargs,
        teacher_env_kwargs=eval_env_kwargs,
        teacher=teacher,
        teacher_options=teacher_options,
        params=params,
    )
    return peers.train_sb3(
        algo,
        seed=seed,
        env_id=env_id,
        env_kwargs=env_kwargs,
        hyperparams=hyperparams,
        budget_steps=budget_steps,
        eval_every_steps=eval_every_steps,
        eval_episodes=eval_episodes,
        eval_seed=eval_seed,
        max_episodes=max_episodes,
        eval_env_kwargs=eval_env_kwargs,
        callback=callback,
        assist=assist,
    )


__all__ = [
    "CONTINUOUS_ALGOS",
    "TeacherAssist",
    "Teaching",
    "check_teacher_fits",
    "demonstration_returns",
    "make_continuous_teacher",
    "split_teaching",
    "teacher_assist",
    "train_continuous",
]
