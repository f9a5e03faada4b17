"""The report's tables: lists of flat dicts (one per row) computed from a :class:`StudyAnalysis`.

Each table is written as ``tables/<name>.csv`` at full precision and shown in ``index.md``; the
statistic across seeds and its 95% bootstrap interval come from :mod:`.stats`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import Group, StudyAnalysis, metric_values


def _est_cols(prefix: str, est: stats.Estimate) -> dict[str, float]:
    return {prefix: est.value, f"{prefix}_ci_low": est.low, f"{prefix}_ci_high": est.high}


def runs_table(analysis: StudyAnalysis) -> list[dict[str, Any]]:
    """One row per run (failed and incomplete ones included)."""
    measured = {m.run.run_id: m for g in analysis.groups for m in g.metrics}
    rows = []
    for run in analysis.records.runs:
        m = measured.get(run.run_id)
        row: dict[str, Any] = {
            "run_id": run.run_id,
            "method": run.method,
            "variant": run.variant,
            "seed": run.seed,
            "status": run.status,
            "final_return_last": m.final_return if m else np.nan,
            "final_return_best": m.final_best_return if m else np.nan,
            "episodes": int(run.train_returns.size),
            "env_steps": float(run.train_steps[-1]) if run.train_steps.size else np.nan,
            "greedy_steps_to_threshold": m.greedy.steps if m else np.nan,
            "greedy_own_steps_to_threshold": m.greedy.own_steps if m else np.nan,
            "greedy_episodes_to_threshold": m.greedy.episodes if m else np.nan,
            "first_eval_return": m.first_eval_return if m else np.nan,
            "stability": m.stability if m else np.nan,
            "best_last_gap": m.best_last_gap if m else np.nan,
            "auc": m.auc if m else np.nan,
        }
        for name in stats.SOLVE_THRESHOLDS:
            row[f"train_steps_to_solve_{name}"] = m.steps_to_solve[name] if m else np.nan
        row.update(
            mean_abs_force=m.mean_abs_force if m else np.nan,
            robustness=m.robustness if m else np.nan,
            error=run.error,
        )
        rows.append(row)
    return rows


def final_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Final greedy return per group, last and best checkpoint: the statistic across seeds with 95% CIs."""
    st = analysis.statistic
    rows = []
    for g in analysis.groups:
        x = g.values("final_return")
        last = stats.aggregate(x, st, seed=seed)
        best = stats.aggregate(g.values("final_best_return"), st, seed=seed)
        task = g.task
        rows.append(
            {
                "method": g.method,
                "variant": g.variant,
                "runs": last.n,
                "failed": len(g.failed),
                **_est_cols(f"last_{st}", last),
                **_est_cols(f"best_{st}", best),
                "max_return": task.max_return if task else np.nan,
                "threshold": task.threshold if task else np.nan,
                "seeds_at_threshold_last": int(np.sum(x >= (task.threshold if task else np.inf))),
                "median_last": float(np.median(x)) if x.size else np.nan,
                "mean_last": float(np.mean(x)) if x.size else np.nan,
            }
        )
    return rows


def sample_efficiency_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Greedy sample efficiency per trained group: seeds solved, and steps (teacher charged / own) to solve.

    The statistic is over the seeds that solved; ``median_*_all_seeds`` counts a seed that never
    solved as infinite (so it is finite only when more than half solved).
    """
    st = analysis.statistic
    rows = []
    for g in analysis.groups:
        if not g.trained:
            continue
        charged = np.asarray([m.greedy.steps for m in g.metrics], dtype=float)
        own = np.asarray([m.greedy.own_steps for m in g.metrics], dtype=float)
        episodes = np.asarray([m.greedy.episodes for m in g.metrics], dtype=float)
        solved = np.isfinite(charged)
        rows.append(
            {
                "method": g.method,
                "variant": g.variant,
                "threshold": g.task.threshold if g.task else np.nan,
                "seeds": int((~np.isnan(charged)).sum()),
                "solved": int(solved.sum()),
                **_est_cols(f"steps_{st}", stats.aggregate(charged[solved], st, seed=seed)),
                **_est_cols(f"own_steps_{st}", stats.aggregate(own[solved], st, seed=seed)),
                **_est_cols(f"episodes_{st}", stats.aggregate(episodes[solved], st, seed=seed)),
                "median_steps_all_seeds": _median_all(charged),
                "median_own_steps_all_seeds": _median_all(own),
                **_est_cols(f"auc_{st}", stats.aggregate(g.values("auc"), st, seed=seed)),
                "auc_budget_steps": analysis.auc_budget(g.variant),
                **_est_cols(
                    f"first_eval_{st}", stats.aggregate(g.values("first_eval_return"), st, seed=seed)
                ),
            }
        )
    return rows


def _median_all(x: np.ndarray) -> float:
    x = x[~np.isnan(x)]
    return float(np.median(x)) if x.size else np.nan


def stability_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Stability after the first greedy solve and the best-vs-last gap, per trained group."""
    st = analysis.statistic
    rows = []
    for g in analysis.groups:
        if not g.trained:
            continue
        stab = g.values("stability")
        measured = stab[~np.isnan(stab)]
        rows.append(
            {
                "method": g.method,
                "variant": g.variant,
                "seeds": len(g.metrics),
                "seeds_measured": int(measured.size),
                **_est_cols(f"stability_{st}", stats.aggregate(stab, st, seed=seed)),
                "seeds_stability_ge_0.9": int((measured >= 0.9).sum()),
                **_est_cols(f"best_last_gap_{st}", stats.aggregate(g.values("best_last_gap"), st, seed=seed)),
            }
        )
    return rows


def training_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Secondary measures on the epsilon-greedy training returns: the 100-episode-window criteria
    (the report's 195 and CartPole-v1's 475), the early return and the overall accuracy."""
    st = analysis.statistic
    rows = []
    for g in analysis.groups:
        if not g.trained:
            continue
        row: dict[str, Any] = {"method": g.method, "variant": g.variant, "seeds": len(g.metrics)}
        for name, threshold in stats.SOLVE_THRESHOLDS.items():
            x = g.values("steps_to_solve", name)
            x = x[~np.isnan(x)]
            ep = g.values("episodes_to_solve", name)
            ep = ep[np.isfinite(ep)]
            row[f"solved_{threshold:g}"] = int(np.isfinite(x).sum())
            row.update(
                _est_cols(f"steps_{threshold:g}_{st}", stats.aggregate(x[np.isfinite(x)], st, seed=seed))
            )
            row.update(_est_cols(f"episodes_{threshold:g}_{st}", stats.aggregate(ep, st, seed=seed)))
        row.update(_est_cols(f"early_return_{st}", stats.aggregate(g.values("early_return"), st, seed=seed)))
        row.update(_est_cols(f"overall_accuracy_{st}", stats.aggregate(g.values("overall_accuracy"), st,
                                                                         seed=seed)))  # fmt: skip
        rows.append(row)
    return rows


def effort_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Mean |F| per step of the final evaluation, only where it discriminates (not on bang-bang tasks)."""
    rows = []
    for g in analysis.groups:
        if g.task is None or g.task.bang_bang:
            continue
        est = stats.aggregate(g.values("mean_abs_force"), analysis.statistic, seed=seed)
        if est.n:
            rows.append(
                {"method": g.method, "variant": g.variant, "runs": est.n, **_est_cols("mean_abs_force", est)}
            )
    return rows


def robustness_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Mean final return per group and evaluation condition: the statistic across seeds with its CI."""
    rows = []
    for g in analysis.groups:
        names = list(dict.fromkeys(c for m in g.metrics for c in m.conditions))
        for cond in names:
            x = np.asarray([m.conditions.get(cond, np.nan) for m in g.metrics], dtype=float)
            est = stats.aggregate(x, analysis.statistic, seed=seed)
            rows.append(
                {
                    "method": g.method,
                    "variant": g.variant,
                    "condition": cond,
                    "runs": est.n,
                    **_est_cols(f"return_{analysis.statistic}", est),
                }
            )
    return rows


def improvement_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Probability of improvement of each trained method over the variant's reference learner."""
    rows = []
    for variant in analysis.variants:
        ref = analysis.reference(variant)
        if ref is None:
            continue
        for x in analysis.groups:
            if x.variant == variant and x.trained and x is not ref and not x.as_in_report:
                rows.extend(_poi_rows(x, ref, seed))
    return rows


POI_MEASURES: tuple[tuple[str, str | None, bool, str], ...] = (
    ("greedy", "steps", False, "greedy env steps to threshold (teacher charged)"),
    ("greedy", "own_steps", False, "greedy own env steps to threshold"),
    ("auc", None, True, "area under the greedy curve"),
    ("stability", None, True, "stability after the first solve"),
    ("final_return", None, True, "final greedy return, last checkpoint"),
    ("final_best_return", None, True, "final greedy return, best checkpoint"),
)
"""(metric, key, higher is better, label) compared by the probability of improvement."""


def _poi_rows(x: Group, y: Group, seed: int) -> list[dict[str, Any]]:
    rows = []
    for attr, key, higher, label in POI_MEASURES:
        a, b = metric_values(x, attr, key), metric_values(y, attr, key)
        if np.isnan(a).all() or np.isnan(b).all():
            continue
        est = stats.probability_of_improvement(a, b, seed=seed, higher_is_better=higher)
        rows.append(
            {
                "x": x.method,
                "y": y.method,
                "variant": x.variant,
                "measure": label,
                "runs_x": int((~np.isnan(a)).sum()),
                "runs_y": int((~np.isnan(b)).sum()),
                **_est_cols("p_improvement", est),
                "verdict": stats.verdict(est),
            }
        )
    return rows


def headline_rows(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Per method (variants as strata): greedy sample efficiency with solved counts, stability,
    best and last final return, effort (where it discriminates) and robustness."""
    st = analysis.statistic
    rows = []
    for method in analysis.methods:
        groups = [g for g in analysis.groups if g.method == method and g.metrics]
        if not groups:
            continue

        def strat(attr: str, key: str | None = None, solved_only: bool = False, gs=groups) -> stats.Estimate:
            xs = [metric_values(g, attr, key) for g in gs]
            if solved_only:
                xs = [x[np.isfinite(x)] for x in xs]
            return stats.stratified_aggregate(xs, st, seed=seed)

        trained = any(g.trained for g in groups)
        charged = np.concatenate([metric_values(g, "greedy", "steps") for g in groups])
        charged = charged[~np.isnan(charged)]
        continuous = [g for g in groups if g.task is not None and not g.task.bang_bang]
        rows.append(
            {
                "method": method,
                "role": groups[0].role,
                "trained": trained,
                "runs": sum(len(g.metrics) for g in groups),
                "failed": sum(len(g.failed) for g in groups),
                **_est_cols("final_last", strat("final_return")),
                **_est_cols("final_best", strat("final_best_return")),
                "solved": int(np.isfinite(charged).sum()),
                "seeds": int(charged.size),
                **_est_cols("greedy_steps", strat("greedy", "steps", True)),
                **_est_cols("greedy_own_steps", strat("greedy", "own_steps", True)),
                **_est_cols("stability", strat("stability")),
                **_est_cols("best_last_gap", strat("best_last_gap")),
                **_est_cols("auc", strat("auc")),
                **_est_cols("mean_abs_force", strat("mean_abs_force", gs=continuous)
                            if continuous else stats.Estimate(np.nan, np.nan, np.nan, 0)),
                **_est_cols("robustness", strat("robustness")),
            }
        )  # fmt: skip
    return rows
