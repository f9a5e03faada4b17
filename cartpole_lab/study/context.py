"""What a trainer sees of one run: :class:`RunContext`; what it returns: :class:`TrainedAgent`.

The :class:`Trainer` protocol (``trainer(ctx) -> TrainedAgent``) is the contract between the
runner and any training method (the built-in ones in :mod:`cartpole_lab.study.agent_trainers`,
or a plugin's ``package.module:callable``). The context records the run's training episodes and
greedy evaluations and writes them into the run's directory.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from cartpole_lab.controllers.delay import env_designed_options
from cartpole_lab.errors import TrainingDiverged
from cartpole_lab.evaluation import evaluate
from cartpole_lab.policies import load_policy
from cartpole_lab.study import store
from cartpole_lab.study.environment import design_params, env_kwargs, make_env, shaping_kwargs

ProgressFn = Callable[[dict[str, Any]], None]
"""Receives progress events (plain dicts) from a running run; must not block."""


PROGRESS_INTERVAL_S = 0.2
"""Smallest interval between two ``episode`` progress events of one run."""


@dataclass
class TrainedAgent:
    """What a trainer returns.

    Attributes
    ----------
    policy : Policy
        The greedy policy at the end of training (the last checkpoint), evaluated by the runner.
    info : dict
        JSON-able facts about the training for ``summary.json`` (``teacher_steps``,
        ``gradient_steps``, ...). The model itself is saved by the trainer into ``ctx.model_dir``.
    """

    policy: Any
    info: dict[str, Any] = field(default_factory=dict)
    best_policy: Any = None
    """The best checkpoint (selected on the periodic greedy evaluations), if the trainer kept one;
    the runner scores it on the same final episodes as ``policy`` (``checkpoint = "best"`` rows)."""


@runtime_checkable
class Trainer(Protocol):
    """A training method: ``trainer(ctx) -> TrainedAgent``.

    Contract: randomness only from ``ctx.seed``; one ``ctx.log_episode(...)`` per training
    episode (teacher/prefill episodes included or not, but their steps counted in ``env_steps``);
    ``ctx.evaluate(policy, episode, env_steps)`` whenever ``ctx.evaluation_due(episode)``; stop after
    ``ctx.episodes`` episodes or ``ctx.max_env_steps`` steps; save the model under
    ``ctx.model_dir``; never print.
    """

    def __call__(self, ctx: RunContext) -> TrainedAgent: ...


def selection_seed(evaluation: Mapping[str, Any]) -> int:
    """First episode seed of a run's periodic greedy evaluations (disjoint from the final ones).

    Records written before the protocol had ``selection_seed`` used the final evaluation's seed.
    """
    return int(evaluation.get("selection_seed", evaluation["seed"]))


class RunContext:
    """Everything a trainer needs for one run, and where it reports.

    Attributes
    ----------
    run_id, config : str, dict
        The run and its resolved config (see ``docs/studies.md``).
    seed : int
        The run's seed: the only source of randomness.
    options : dict
        The method's hyper-parameters as written in the study.
    episodes, max_env_steps : int, int or None
        The training budget.
    env : dict
        The resolved environment (``id``, ``params``, ``design_params``, ``options``).
    shaping : dict
        Reward-shaping options for training (metrics stay on the original reward).
    model_dir : Path
        Where to save the trained model.
    """

    def __init__(self, config: Mapping[str, Any], run_dir: Path, progress: ProgressFn | None = None) -> None:
        self.config = dict(config)
        self.run_id: str = config["run_id"]
        self.seed: int = config["seed"]
        self.options: dict[str, Any] = dict(config["options"])
        self.episodes: int = config["training"]["episodes"]
        self.max_env_steps: int | None = config["training"].get("max_env_steps")
        self.env: dict[str, Any] = config["env"]
        self.shaping: dict[str, Any] = dict(config.get("shaping", {}))
        self.run_dir = run_dir
        self.model_dir = run_dir / store.MODEL_DIR
        self.model_dir.mkdir(parents=True, exist_ok=True)
        self.episode_rows: list[dict[str, Any]] = []
        self.evaluation_rows: list[dict[str, Any]] = []
        self.evaluation_seconds = 0.0
        self.started = time.perf_counter()
        """When the context was made (the clock of :meth:`evaluate`'s ``wall_seconds``)."""
        self.raise_on_nonfinite = True
        self.nonfinite: str | None = None
        self._progress = progress
        self._last_event = 0.0
        self._eval_index = 0

    # environment helpers
    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``gymnasium.make`` for the training environment (no shaping)."""
        return env_kwargs(self.env)

    def shaped_env_kwargs(self, gamma: float | None = None) -> dict[str, Any]:
        """:meth:`env_kwargs` plus the variant's shaping (``shaping=``, ``shaping_options=``).

        ``gamma`` is the learner's discount (the shaping's, unless the variant sets one).
        """
        return {**env_kwargs(self.env), **shaping_kwargs(self.shaping, gamma)}

    def make_env(self, **extra: Any) -> Any:
        """The training environment (``gymnasium.make``; the trainer applies ``shaping``)."""
        return make_env(self.env, **extra)

    def design_params(self) -> Any:
        """The model teachers and model-based parts are designed on (``CartPoleParams``)."""
        return design_params(self.env)

    def load_policy(self, name: str, **kwargs: Any) -> Any:
        """A teacher or other named policy, designed on :meth:`design_params` (``lqr-delay``: on
        the variant's delay unless ``kwargs`` name a ``latency``)."""
        options = env_designed_options(name, self.env_kwargs(), kwargs)
        return load_policy(name, params=self.design_params(), **options)

    # records
    def log_episode(
        self,
        episode: int,
        env_steps: int,
        return_: float,
        length: int,
        terminated: bool,
        truncated: bool,
        **extra: Any,
    ) -> None:
        """Record one training episode (``return_`` on the original reward).

        ``episode`` counts from 1; ``env_steps`` is cumulative and includes teacher steps. Extra
        keys (``epsilon``, ``loss`` (mean of the episode), ``wall_seconds`` (since training
        began), ``teacher_steps``, ...) become columns.

        Raises
        ------
        TrainingDiverged
            ``loss`` or ``return_`` is NaN or infinite: the run fails with this error. (With
            ``raise_on_nonfinite = False``, e.g. inside an ensemble's callback, it is only noted
            in ``nonfinite`` and the trainer adapter fails the run at the end.)
        """
        row = {
            "episode": int(episode),
            "env_steps": int(env_steps),
            "return": float(return_),
            "length": int(length),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            **extra,
        }
        self.episode_rows.append(row)
        loss = extra.get("loss")
        for key, value in (("loss", loss), ("return", return_)):
            if value is not None and not math.isfinite(float(value)) and self.nonfinite is None:
                self.nonfinite = f"episode {episode}: {key} is {float(value)}"
                if self.raise_on_nonfinite:
                    raise TrainingDiverged(self.nonfinite)
        now = time.monotonic()
        if self._progress and (now - self._last_event >= PROGRESS_INTERVAL_S or episode >= self.episodes):
            self._last_event = now
            self._progress(
                {
                    "type": "episode",
                    "run_id": self.run_id,
                    "episode": int(episode),
                    "episodes": self.episodes,
                    "return": float(return_),
                }
            )

    def evaluation_due(self, episode: int) -> bool:
        """Whether a greedy evaluation is due after training episode ``episode`` (every K)."""
        return episode > 0 and episode % self.config["evaluation"]["every"] == 0

    def evaluate(self, policy: Any, episode: int, env_steps: int) -> Any:
        """Greedy evaluation of ``policy`` over M episodes (the protocol's), recorded; returns the result."""
        ev = self.config["evaluation"]
        result = evaluate(
            policy, self.env["id"], episodes=ev["episodes"], seed=selection_seed(ev), **self.env_kwargs()
        )
        self.evaluation_seconds += result.wall_seconds
        summary = result.summary()
        self.record_evaluation(
            episode,
            env_steps,
            **{
                k: summary[k]
                for k in (
                    "episodes",
                    "seed",
                    "mean_return",
                    "std_return",
                    "min_return",
                    "max_return",
                    "mean_length",
                )
            },
            wall_seconds=time.perf_counter() - self.started,  # since training began, as the agents'
            eval_env_steps=result.steps,
        )
        return result

    def record_evaluation(self, episode: int, env_steps: int, mean_return: float, **stats: Any) -> None:
        """Record a greedy evaluation made by the trainer itself (``evaluate`` calls this too).

        ``stats``: ``episodes``, ``seed``, ``std_return``, ``min_return``, ``max_return``,
        ``mean_length``, ``wall_seconds``, ``eval_env_steps`` where known, and any other keys (extra columns).
        """
        self.evaluation_rows.append(
            {
                "eval_index": self._eval_index,
                "train_episode": int(episode),
                "env_steps": int(env_steps),
                "mean_return": float(mean_return),
                **stats,
            }
        )
        self._eval_index += 1
        if self._progress:
            self._progress(
                {
                    "type": "evaluation",
                    "run_id": self.run_id,
                    "episode": int(episode),
                    "mean_return": float(mean_return),
                }
            )

    def write_partial(self) -> None:
        """Write the episodes and evaluations recorded so far (a failed run keeps them for diagnosis)."""
        write_run_files(self.run_dir, self.episode_rows, self.evaluation_rows, [])


def write_run_files(run_dir: Path, episodes: list[Any], evaluations: list[Any], final: list[Any]) -> None:
    """Write a run's ``episodes.csv``, ``evaluations.csv`` and ``final.csv`` (atomically, each)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    store.atomic_write_bytes(run_dir / store.EPISODES, store.csv_bytes(episodes, store.EPISODE_COLUMNS))
    store.atomic_write_bytes(
        run_dir / store.EVALUATIONS, store.csv_bytes(evaluations, store.EVALUATION_COLUMNS)
    )
    store.atomic_write_bytes(run_dir / store.FINAL, store.csv_bytes(final, store.FINAL_COLUMNS))
