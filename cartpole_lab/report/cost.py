"""What reaching the threshold costs each learner, and whether it keeps it: env steps and wall seconds.

Per method and variant (learners only): the seeds that reached the task's threshold, the
environment steps to the first greedy evaluation at the threshold (the teacher's steps charged; a
seed that never reached it counts as ``inf``), the wall seconds at that evaluation (its
``wall_seconds`` in ``evaluations.csv``: seconds since the trainer began, the same clock for DDQN,
hill climbing and the ``sb3`` peers), the total training wall seconds, whether it **stays** solved
(stability after the first solve and the last checkpoint's final return), and what the runs spent:
training env steps and the env steps of the selection (periodic greedy) evaluations, which a rig
pays for as well. :func:`what_to_use` turns the rows into the README's one sentence: ranked by the
steps over every seed, the fastest method that *stays solved* (:data:`STAYS_NOTE`), with a faster
one that does not stay named in the same line, or "no method stays solved" and the fastest.

Wall seconds depend on the machine and on what else ran beside a run; they are comparable within
one study run, not across machines.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import StudyAnalysis
from cartpole_lab.report.formatting import format_amount
from cartpole_lab.report.measures import SOLVE_TOLERANCE
from cartpole_lab.report.targets import training_seconds, wall_seconds_to_threshold

WALL_NOTE = (
    "Wall seconds depend on the machine (report.json's provenance names the one that built the "
    "report; each run's summary.json names its host) and on the parallel load while the study ran; "
    "DDQN seeds trained together as one ensemble share one clock (each seed's seconds are the "
    "ensemble's), and a teacher trained in the run (hill climbing) is charged in steps but trains "
    "before the learner's clock starts."
)

STAYS_STABILITY = 0.9
"""A seed *keeps* the threshold when it solved, its stability is at least this and its last
checkpoint's final return is at the threshold."""
STAYS_SHARE = 0.9
"""A method *stays solved* when at least this share of its seeds keep the threshold (9 of 10)."""
STAYS_NOTE = (
    f"stays solved: at least {STAYS_SHARE:.0%} of its seeds keep the threshold (each such seed solved, "
    f"with stability at least {STAYS_STABILITY:g} and its last checkpoint's final return at the "
    "threshold; a seed that failed or never solved does not keep it)"
)
"""What "stays solved" means in the cost table and the "what to use" sentence."""
STAYS_SHORT = (
    f"{STAYS_SHARE:.0%} of the seeds with stability >= {STAYS_STABILITY:g} and the last checkpoint at "
    "the threshold"
)
"""The same, short, for the sentence."""


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if x.size else math.nan


def _est(row: dict[str, Any], key: str, est: stats.Estimate) -> None:
    row[key], row[f"{key}_ci_low"], row[f"{key}_ci_high"] = est.value, est.low, est.high


def stays_solved(row: Mapping[str, Any], statistic: str = "iqm") -> bool | None:
    """Whether a cost row's method stays solved (:data:`STAYS_NOTE`); ``None``: not measured (an
    older digest without ``seeds_kept``, or a task without a threshold)."""
    kept, seeds = row.get("seeds_kept"), row.get("seeds")
    threshold = row.get("threshold", math.nan)
    if not isinstance(kept, int) or not isinstance(seeds, int) or not seeds:
        return None
    if not (isinstance(threshold, (int, float)) and math.isfinite(threshold)):
        return None
    return kept >= STAYS_SHARE * seeds - SOLVE_TOLERANCE


def cost_rows(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """One row per trained method and variant.

    Columns: ``method``, ``variant``, ``role``, ``threshold``, ``seeds`` (complete and failed runs),
    ``solved``, ``steps_<st>`` (+ CI, every complete run, never solved: ``inf``), ``steps_max`` (the
    last seed to solve; ``inf`` when a seed did not), the same for ``wall_to_threshold``,
    ``training_seconds_<st>`` (+ CI), ``stability_<st>`` and ``final_last_<st>`` (+ CI),
    ``seeds_at_threshold_last``, ``seeds_kept`` (seeds that keep the threshold: :data:`STAYS_NOTE`),
    ``stays_solved``, ``train_env_steps_<st>`` and
    ``eval_env_steps_<st>`` (+ CI; per run: its training env steps, teacher included, and the env
    steps its selection evaluations spent), ``eval_env_steps_total`` (all runs together) and
    ``eval_env_steps_recorded`` (runs whose evaluation cost is known).
    """
    statistic = analysis.statistic
    rows: list[dict[str, Any]] = []
    for g in analysis.groups:
        if not g.trained:
            continue
        steps = np.asarray([m.greedy.steps for m in g.metrics], dtype=float)
        wall = np.asarray([wall_seconds_to_threshold(m) for m in g.metrics], dtype=float)
        train = np.asarray([training_seconds(m) for m in g.metrics], dtype=float)
        solved = np.isfinite(steps)
        threshold = g.task.threshold if g.task else math.nan
        n = len(g.metrics) + len(g.failed)
        row: dict[str, Any] = {
            "method": g.method,
            "variant": g.variant,
            "role": g.role,
            "threshold": threshold,
            "seeds": n,
            "solved": int(solved.sum()),
        }
        for key, x in (("steps", steps), ("wall_to_threshold", wall)):
            _est(row, f"{key}_{statistic}", stats.aggregate(x, statistic, seed=seed))
            row[f"{key}_max"] = _max(x) if solved.all() and not g.failed else math.inf
        _est(row, f"training_seconds_{statistic}", stats.aggregate(train, statistic, seed=seed))
        _est(row, f"stability_{statistic}", stats.aggregate(g.values("stability"), statistic, seed=seed))
        last = g.values("final_return")
        _est(row, f"final_last_{statistic}", stats.aggregate(last, statistic, seed=seed))
        at_last = last >= threshold - SOLVE_TOLERANCE
        row["seeds_at_threshold_last"] = int(np.sum(at_last))
        keeps = solved & (g.values("stability") >= STAYS_STABILITY - SOLVE_TOLERANCE) & at_last
        row["seeds_kept"] = int(np.sum(keeps))  # failed runs count in ``seeds``, never as kept
        row["stays_solved"] = stays_solved(row, statistic)
        _est(
            row,
            f"train_env_steps_{statistic}",
            stats.aggregate(g.values("train_env_steps"), statistic, seed=seed),
        )
        spent = g.values("eval_env_steps")
        _est(row, f"eval_env_steps_{statistic}", stats.aggregate(spent, statistic, seed=seed))
        known = spent[np.isfinite(spent)]
        row["eval_env_steps_total"] = (
            float(known.sum()) if known.size == spent.size and spent.size else math.nan
        )
        row["eval_env_steps_recorded"] = int(known.size)
        rows.append(row)
    return rows


def _keeping(r: Mapping[str, Any], statistic: str) -> str:
    label = statistic.upper()
    stab, last = r.get(f"stability_{statistic}", math.nan), r.get(f"final_last_{statistic}", math.nan)
    kept = r.get("seeds_kept")
    seeds = f"{kept}/{r['seeds']} seeds keep it; " if isinstance(kept, int) else ""
    return f"{seeds}stability {label} {stab:.2f}, last checkpoint {label} {last:.1f}"


def _reach(r: Mapping[str, Any], statistic: str) -> str:
    label = statistic.upper()
    last = "" if not math.isfinite(r["steps_max"]) else f", the last seed by {format_amount(r['steps_max'])}"
    return (
        f"{r['method']} ({label} {format_amount(r[f'steps_{statistic}'])} env steps over every seed, "
        f"{r['solved']}/{r['seeds']} solved{last})"
    )


def what_to_use(rows: Sequence[Mapping[str, Any]], statistic: str = "iqm") -> str:
    """One sentence from :func:`cost_rows`' rows of one variant, weighing reaching and keeping.

    Methods are ranked by the env steps to the threshold (teacher charged), the statistic over every
    seed (a seed that never solved counts as infinite), so a method is never preferred for solving
    every seed alone. The one recommended is the fastest that **stays solved**
    (:data:`STAYS_NOTE`); when a faster one does not stay, the same line names it with its keeping
    numbers; when none stays, the line says so and names the fastest with how many seeds keep the
    threshold. Wall seconds are ranked among the methods that stay solved only. ``""`` without rows.
    """
    if not rows:
        return ""
    label = statistic.upper()

    def key(name: str) -> Callable[[Mapping[str, Any]], float]:
        def k(r: Mapping[str, Any]) -> float:
            v = r.get(f"{name}_{statistic}", math.nan)
            return v if isinstance(v, (int, float)) and not math.isnan(v) else math.inf

        return k

    ranked = sorted(rows, key=lambda r: (key("steps")(r), -int(r.get("solved", 0)), str(r["method"])))
    fastest = ranked[0]
    if not math.isfinite(key("steps")(fastest)):
        best = max(rows, key=lambda r: r.get("solved", 0))
        return (
            f"What to use: no method reached the threshold on most of its seeds ({label} over every seed "
            f"not reached); the most seeds solved: {best['method']} ({best['solved']}/{best['seeds']})."
        )
    measured = [stays_solved(r, statistic) for r in ranked]
    if all(m is None for m in measured):
        return (
            "What to use: fewest env steps to the threshold (teacher charged): "
            f"{_reach(fastest, statistic)}; whether it stays solved is not measured."
        )
    keepers = [r for r, m in zip(ranked, measured, strict=True) if m]
    if not keepers:
        most = max(ranked, key=lambda r: (r.get("seeds_kept") or 0, -key("steps")(r)))
        text = (
            f"What to use: no method stays solved ({STAYS_SHORT}); the fastest to reach: "
            f"{_reach(fastest, statistic)}, {_keeping(fastest, statistic)}"
        )
        if most is not fastest and (most.get("seeds_kept") or 0) > (fastest.get("seeds_kept") or 0):
            text += f"; the most seeds keep it with {most['method']} ({_keeping(most, statistic)})"
        return text + "."
    choice = keepers[0]
    text = (
        f"What to use: {choice['method']}, the fewest env steps to the threshold (teacher charged) among the "
        f"methods that stay solved: {_reach(choice, statistic)}, {_keeping(choice, statistic)}"
    )
    if fastest is not choice:
        text += (
            f"; {fastest['method']} reaches it sooner but does not stay solved: "
            f"{_reach(fastest, statistic)}, {_keeping(fastest, statistic)}"
        )
    by_wall = min(keepers, key=key("wall_to_threshold"))
    wall = key("wall_to_threshold")(by_wall)
    if math.isfinite(wall):
        text += (
            "; fewest wall seconds among those that stay solved: "
            f"{by_wall['method']} ({label} {format_amount(wall, ' s')}"
            f"; machine-dependent)"
        )
    return text + "."
