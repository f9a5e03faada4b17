"""The learning measures of a run, computed from its greedy evaluations (the judge of a learner).

A learner is judged the way RL practitioners judge it: by its *greedy* policy, evaluated
periodically during training on episodes that training never used (the study's selection
episodes), and at the end on other episodes again (the final 100). From the periodic greedy
evaluations of one run this module computes:

- **greedy sample efficiency**: environment steps until the first greedy evaluation whose mean
  return reaches the task's threshold, with the teacher's steps charged (``steps``) and without
  them (``own_steps``), and in training episodes (``episodes``); ``inf`` when never reached;
- **area under the greedy curve** over the study's step budget (one for every method and variant),
  normalised by the task's maximum return (1: at the maximum from step 0);
- **stability**: after the first solve, the fraction of later greedy evaluations still at or
  above the threshold (0 for a run that never solved); and the gap between the best evaluation
  and the last one;
- the **environment steps the selection evaluations spent** (what a rig pays for them).

The task's threshold and maximum return come from the environment's Gymnasium spec
(``reward_threshold``, ``max_episode_steps``), not from constants.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from cartpole_lab.envs.registration import register_envs
from cartpole_lab.report.loader import RunRecord

SOLVE_TOLERANCE = 1e-9
"""A mean return counts as reaching the threshold within this (means of integers divided by n)."""


@dataclass(frozen=True)
class Task:
    """What "solved" means on an environment, from its Gymnasium spec.

    Attributes
    ----------
    env_id : str
        The Gymnasium id.
    threshold : float
        ``spec.reward_threshold`` (475 for CartPole-v1 and the balance tasks; the swing-up task's
        own definition for swing-up); NaN when the environment defines none.
    horizon : int or None
        ``spec.max_episode_steps``.
    max_return : float
        The largest return an episode can have (the horizon: every task's reward is at most 1
        per step); NaN when the horizon is unknown.
    bang_bang : bool
        Two discrete actions (``{-F, +F}``): the control effort is then fixed by the episode's
        length and says nothing the return does not.
    """

    env_id: str
    threshold: float
    horizon: int | None
    max_return: float
    bang_bang: bool


@functools.lru_cache(maxsize=64)
def task_of(env_id: str) -> Task:
    """The :class:`Task` of a Gymnasium id (the project's environments are registered first)."""
    import gymnasium as gym

    register_envs()
    try:
        spec = gym.spec(env_id)
    except Exception:  # an id this installation does not know: nothing to measure against
        return Task(env_id, np.nan, None, np.nan, False)
    threshold = float(spec.reward_threshold) if spec.reward_threshold is not None else np.nan
    horizon = int(spec.max_episode_steps) if spec.max_episode_steps else None
    try:
        env = gym.make(env_id, disable_env_checker=True)
        space = env.action_space
        env.close()
        bang_bang = isinstance(space, gym.spaces.Discrete) and int(space.n) == 2
    except Exception:
        bang_bang = False
    return Task(env_id, threshold, horizon, float(horizon) if horizon else np.nan, bang_bang)


@dataclass(frozen=True)
class GreedyCurve:
    """The periodic greedy evaluations of one run, in the order they were made.

    ``steps`` counts every environment step, the teacher's included; ``own_steps`` only the
    learner's own; ``episodes`` the training episodes before the evaluation (0: after any prefill
    or pretraining, before the first own step).
    """

    steps: np.ndarray
    own_steps: np.ndarray
    episodes: np.ndarray
    mean_return: np.ndarray

    @property
    def size(self) -> int:
        """Number of evaluations."""
        return int(self.mean_return.size)


def greedy_curve(run: RunRecord) -> GreedyCurve:
    """The run's greedy evaluations; own steps from ``teacher_steps`` where it was recorded.

    Records without ``teacher_steps`` in ``evaluations.csv`` take it from ``episodes.csv`` at the
    evaluation's training episode (the teacher steps charged before training for episode 0).
    """
    ev = run.evaluations
    if not ev or "mean_return" not in ev:
        empty = np.zeros(0)
        return GreedyCurve(empty, empty, empty, empty)
    mean = np.asarray(ev["mean_return"], dtype=float)
    steps = np.asarray(ev.get("env_steps", np.full(mean.size, np.nan)), dtype=float)
    episodes = np.asarray(ev.get("train_episode", np.full(mean.size, np.nan)), dtype=float)
    teacher = np.asarray(ev.get("teacher_steps", np.full(mean.size, np.nan)), dtype=float)
    missing = np.isnan(teacher)
    if missing.any():
        teacher = teacher.copy()
        teacher[missing] = _teacher_steps_at(run, episodes[missing])
    own = steps - np.nan_to_num(teacher, nan=0.0)
    return GreedyCurve(steps, own, episodes, mean)


def _teacher_steps_at(run: RunRecord, episodes: np.ndarray) -> np.ndarray:
    """Teacher steps charged by the end of each training episode, from ``episodes.csv`` (0: none).

    For episode 0 (before training) the charge of the first episode is taken, which is exact for
    teachers paid up front (prefill, a trained teacher) and an upper bound for guided starts.
    """
    col = run.episodes.get("teacher_steps")
    ep = run.episodes.get("episode")
    if col is None or ep is None or not col.size:
        return np.zeros(episodes.size)
    col = np.nan_to_num(col, nan=0.0)
    j = np.searchsorted(ep, np.nan_to_num(episodes, nan=0.0), side="right") - 1
    return np.asarray(col[np.maximum(j, 0)])


def first_solve(curve: GreedyCurve, threshold: float) -> int | None:
    """Index of the first evaluation whose mean return reaches ``threshold`` (``None``: never)."""
    if not np.isfinite(threshold) or not curve.size:
        return None
    hits = np.flatnonzero(curve.mean_return >= threshold - SOLVE_TOLERANCE)
    return int(hits[0]) if hits.size else None


@dataclass(frozen=True)
class SampleEfficiency:
    """Greedy sample efficiency of one run (``inf``: never solved; NaN: no greedy evaluations)."""

    steps: float
    own_steps: float
    episodes: float


def sample_efficiency(curve: GreedyCurve, threshold: float) -> SampleEfficiency:
    """Steps (teacher charged), own steps and training episodes at the first greedy solve."""
    if not curve.size or not np.isfinite(threshold):
        return SampleEfficiency(np.nan, np.nan, np.nan)
    i = first_solve(curve, threshold)
    if i is None:
        return SampleEfficiency(np.inf, np.inf, np.inf)
    return SampleEfficiency(float(curve.steps[i]), float(curve.own_steps[i]), float(curve.episodes[i]))


def stability(curve: GreedyCurve, threshold: float, final_return: float = np.nan) -> float:
    """Fraction of the evaluations after the first solve that are still at or above the threshold.

    An unsolved seed counts as the worst: 0 for a run that never solved (or has no evaluations
    while the task has a threshold). A run whose first solve is its last periodic evaluation has
    no later one; the policy it ended with was evaluated once more, on the final episodes:
    ``final_return`` (the last checkpoint's final mean) decides, 1 at or above the threshold and 0
    below. NaN only when that is not known either (or the task has no threshold).
    """
    if not np.isfinite(threshold):
        return np.nan
    i = first_solve(curve, threshold)
    if i is None:
        return 0.0
    if i + 1 >= curve.size:
        if not np.isfinite(final_return):
            return np.nan
        return float(final_return >= threshold - SOLVE_TOLERANCE)
    later = curve.mean_return[i + 1 :]
    return float(np.mean(later >= threshold - SOLVE_TOLERANCE))


def best_last_gap(curve: GreedyCurve) -> float:
    """Best greedy evaluation's mean return minus the last one's (0: ended at its best)."""
    if not curve.size:
        return np.nan
    return float(curve.mean_return.max() - curve.mean_return[-1])


def teacher_cost(curve: GreedyCurve) -> float:
    """Teacher steps charged before the learner's first own step: those of its first evaluation
    (episode 0, after any prefill, pretraining or trained teacher; 0 without a teacher)."""
    if not curve.size:
        return np.nan
    return float(np.nan_to_num(curve.steps[0] - curve.own_steps[0], nan=0.0))


def normalised_auc(curve: GreedyCurve, budget: float, max_return: float) -> float:
    """Area under the greedy curve over ``[0, budget]`` environment steps, divided by ``budget * max_return``.

    The curve is a step function: the return of the latest evaluation holds until the next one
    (0 before the first, e.g. while a teacher's charged steps are spent). Teacher steps count. A
    run whose evaluations end before ``budget`` (it stopped training: a smaller budget, hill
    climbing's episodes, a stopping rule) keeps its final policy: its last evaluation holds until
    ``budget``. A run whose first evaluation comes after ``budget`` has area 0 here (the curve is 0
    before it); the report gives such a run no area instead (:func:`auc_status`: e.g. a teacher
    that costs more than the budget), never a zero. NaN when the task has no maximum return.
    """
    if not curve.size or not (np.isfinite(budget) and budget > 0 and np.isfinite(max_return)):
        return np.nan
    edges = np.clip(np.r_[curve.steps, max(budget, float(curve.steps[-1]))], 0.0, budget)
    widths = np.diff(edges)
    area = float(np.sum(curve.mean_return * np.maximum(widths, 0.0)))
    return area / (budget * max_return)


def auc_status(curve: GreedyCurve, budget: float) -> str:
    """Why a run has no area over ``budget`` in the report (``""`` when it has one).

    ``teacher cost 2,000 > budget 900`` when the teacher's charged steps alone exceed the budget;
    ``first greedy evaluation at 1,200 > budget 900`` when the first evaluation comes after it for
    another reason; ``no greedy evaluations`` / ``no budget``.
    """
    if not curve.size:
        return "no greedy evaluations"
    if not (np.isfinite(budget) and budget > 0):
        return "no budget"
    cost = teacher_cost(curve)
    if cost > budget:
        return f"teacher cost {cost:,.0f} > budget {budget:,.0f}"
    if curve.steps[0] > budget:
        return f"first greedy evaluation at {curve.steps[0]:,.0f} > budget {budget:,.0f}"
    return ""


def evaluation_env_steps(run: RunRecord) -> float:
    """Environment steps the run's periodic (selection) greedy evaluations spent, all together.

    Per evaluation: its ``eval_env_steps`` where recorded (positive), else ``mean_length *
    episodes`` (older records); NaN ("not recorded") when an evaluation has neither, or the run
    has no evaluations.
    """
    ev = run.evaluations
    n = int(np.asarray(ev.get("mean_return", np.zeros(0))).size)
    if not n:
        return np.nan
    nan = np.full(n, np.nan)
    spent = np.asarray(ev.get("eval_env_steps", nan), dtype=float)
    spent = np.where(spent > 0, spent, np.nan)
    estimate = np.asarray(ev.get("mean_length", nan), dtype=float) * np.asarray(
        ev.get("episodes", nan), float
    )
    spent = np.where(np.isnan(spent), estimate, spent)
    return float(spent.sum()) if np.isfinite(spent).all() else np.nan


def curve_on_grid(curve: GreedyCurve, grid: np.ndarray, own: bool = False) -> np.ndarray:
    """The greedy step function sampled at ``grid`` (NaN before the first and after the last evaluation)."""
    x = curve.own_steps if own else curve.steps
    out = np.full(grid.size, np.nan)
    if not curve.size:
        return out
    idx = np.searchsorted(x, grid, side="right") - 1
    inside = (idx >= 0) & (grid <= x[-1])
    out[inside] = curve.mean_return[idx[inside]]
    return out


def share_at_max(run: RunRecord, max_return: float) -> float:
    """Fraction of the final-evaluation episodes (last checkpoint) that reached the maximum return."""
    own = run.final.get("variant") or {}
    returns = own.get("return")
    if returns is None or not returns.size or not np.isfinite(max_return):
        return np.nan
    return float(np.mean(returns >= max_return - SOLVE_TOLERANCE))


def mean_abs_force(run: RunRecord) -> float:
    """Mean |F| per step (N) of the final evaluation on the run's own environment.

    From the harness' per-episode ``control_effort`` (``sum |F| dt``, N s) and ``length``.
    """
    own = run.final.get("variant") or {}
    effort, length = own.get("control_effort"), own.get("length")
    if effort is None or length is None or not effort.size:
        return np.nan
    seconds = np.maximum(length, 1.0) * run.dt
    return float(np.nanmean(effort / seconds))
