"""The report's tables: lists of flat dicts (one per row) computed from a :class:`StudyAnalysis`.

Each table is written as ``tables/<name>.csv`` at full precision and shown in ``index.md``; the
statistic across seeds and its 95% bootstrap interval come from :mod:`.stats`.

One rule for seeds that did not make it: a seed that never reached the threshold counts as the
worst, never as dropped: ``inf`` steps (an IQM with such a seed in its middle half is ``inf``,
"not reached") and stability 0; the solved count stands beside.
"""

from __future__ import annotations

from collections.abc import Sequence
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
            "auc_status": m.auc_status if m else "",
            "eval_env_steps": m.eval_env_steps if m else np.nan,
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
    statistic = analysis.statistic
    rows = []
    for g in analysis.groups:
        x = g.values("final_return")
        last = stats.aggregate(x, statistic, seed=seed)
        best = stats.aggregate(g.values("final_best_return"), statistic, seed=seed)
        task = g.task
        rows.append(
            {
                "method": g.method,
                "variant": g.variant,
                "runs": last.n,
                "failed": len(g.failed),
                **_est_cols(f"last_{statistic}", last),
                **_est_cols(f"best_{statistic}", best),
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

    The statistic is over every seed, a seed that never solved counting as ``inf`` (so the IQM is
    ``inf``, "not reached", when such a seed is in its middle half); ``median_*_all_seeds`` the same
    with the median. The area under the greedy curve is over the study's budget
    (``auc_budget_steps``, ``auc_budget_source``); ``auc_status`` says why a group has none.
    """
    statistic = analysis.statistic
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
                **_est_cols(f"steps_{statistic}", stats.aggregate(charged, statistic, seed=seed)),
                **_est_cols(f"own_steps_{statistic}", stats.aggregate(own, statistic, seed=seed)),
                **_est_cols(f"episodes_{statistic}", stats.aggregate(episodes, statistic, seed=seed)),
                "median_steps_all_seeds": _median_all(charged),
                "median_own_steps_all_seeds": _median_all(own),
                **_est_cols(f"auc_{statistic}", stats.aggregate(g.values("auc"), statistic, seed=seed)),
                "auc_budget_steps": analysis.budget.steps,
                "auc_budget_source": analysis.budget.source,
                "auc_status": g.auc_status,
                **_est_cols(
                    f"first_eval_{statistic}",
                    stats.aggregate(g.values("first_eval_return"), statistic, seed=seed),
                ),
            }
        )
    return rows


def _median_all(x: np.ndarray) -> float:
    x = x[~np.isnan(x)]
    return float(np.median(x)) if x.size else np.nan


def stability_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Stability after the first greedy solve and the best-vs-last gap, per trained group.

    Every seed counts: one that never solved has stability 0 (``seeds_solved`` says how many did);
    ``seeds_unknown``: seeds whose first solve was their last evaluation and whose final return is
    not recorded (left out).
    """
    statistic = analysis.statistic
    rows = []
    for g in analysis.groups:
        if not g.trained:
            continue
        stab = g.values("stability")
        solved = np.isfinite(metric_values(g, "greedy", "steps"))
        measured = stab[~np.isnan(stab)]
        rows.append(
            {
                "method": g.method,
                "variant": g.variant,
                "seeds": len(g.metrics),
                "seeds_solved": int(solved.sum()),
                "seeds_measured": int(measured.size),
                "seeds_unknown": int(np.isnan(stab).sum()),
                **_est_cols(f"stability_{statistic}", stats.aggregate(stab, statistic, seed=seed)),
                "seeds_stability_ge_0.9": int((measured >= 0.9).sum()),
                **_est_cols(
                    f"best_last_gap_{statistic}",
                    stats.aggregate(g.values("best_last_gap"), statistic, seed=seed),
                ),
            }
        )
    return rows


def training_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Secondary measures on the epsilon-greedy training returns: the 100-episode-window criteria
    (the report's 195 and CartPole-v1's 475), the early return and the overall accuracy."""
    statistic = analysis.statistic
    rows = []
    for g in analysis.groups:
        if not g.trained:
            continue
        row: dict[str, Any] = {"method": g.method, "variant": g.variant, "seeds": len(g.metrics)}
        for name, threshold in stats.SOLVE_THRESHOLDS.items():  # never solved: inf, counted
            x = g.values("steps_to_solve", name)
            ep = g.values("episodes_to_solve", name)
            row[f"solved_{threshold:g}"] = int(np.isfinite(x).sum())
            row.update(
                _est_cols(f"steps_{threshold:g}_{statistic}", stats.aggregate(x, statistic, seed=seed))
            )
            row.update(
                _est_cols(f"episodes_{threshold:g}_{statistic}", stats.aggregate(ep, statistic, seed=seed))
            )
        row.update(
            _est_cols(
                f"early_return_{statistic}", stats.aggregate(g.values("early_return"), statistic, seed=seed)
            )
        )
        row.update(
            _est_cols(
                f"overall_accuracy_{statistic}",
                stats.aggregate(g.values("overall_accuracy"), statistic, seed=seed),
            )
        )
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
        base = {"x": x.method, "y": y.method, "variant": x.variant, "measure": label}
        skip = _auc_skip(x, y) if attr == "auc" else ""
        if skip:  # no area is never a zero area: the comparison is not made, and says why
            nan = stats.Estimate(np.nan, np.nan, np.nan, 0)
            rows.append(
                {
                    **base,
                    "runs_x": 0,
                    "runs_y": 0,
                    **_est_cols("p_improvement", nan),
                    "verdict": f"not compared: {skip}",
                }
            )
            continue
        a, b = metric_values(x, attr, key), metric_values(y, attr, key)
        if np.isnan(a).all() or np.isnan(b).all():
            continue
        est = stats.probability_of_improvement(a, b, seed=seed, higher_is_better=higher)
        rows.append(
            {
                **base,
                "runs_x": int((~np.isnan(a)).sum()),
                "runs_y": int((~np.isnan(b)).sum()),
                **_est_cols("p_improvement", est),
                "verdict": stats.verdict(est),
            }
        )
    return rows


def _auc_skip(x: Group, y: Group) -> str:
    """Why an area comparison of ``x`` with ``y`` is not made (``""``: it is)."""
    return "; ".join(f"{g.method}: {g.auc_status}" for g in (x, y) if g.auc_status)


def headline_pooled(analysis: StudyAnalysis) -> bool:
    """Whether the headline pools each method over its variants: one variant, or every method on the
    same set of variants. Otherwise (different sets side by side) it has one row per method and variant."""
    sets = {
        method: frozenset(g.variant for g in analysis.groups if g.method == method and g.metrics)
        for method in analysis.methods
    }
    sets = {m: v for m, v in sets.items() if v}
    return len(analysis.variants) <= 1 or len(set(sets.values())) <= 1


def headline_rows(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Per method, or per method and variant: greedy sample efficiency with solved counts, stability,
    best and last final return, area under the greedy curve, effort (where it discriminates) and
    robustness.

    A method is pooled over its variants (strata of a stratified bootstrap) only when every method
    ran on the same set (:func:`headline_pooled`); otherwise each row is one method on one variant,
    so no row sets a pool of nine plants beside a pool of two. Every row carries ``variant`` (its
    variant, or ``"pooled"``) and ``variants`` (the list pooled). Steps count a never-solved seed as
    ``inf`` and stability counts it as 0 (``solved`` / ``seeds`` beside).
    """
    statistic = analysis.statistic
    pooled = headline_pooled(analysis)
    sets: list[tuple[str, list[Group]]] = []
    for method in analysis.methods:
        groups = [g for g in analysis.groups if g.method == method and g.metrics]
        if not groups:
            continue
        if pooled:
            sets.append((method, groups))
        else:
            sets.extend((method, [g]) for g in groups)
    rows = []
    for method, groups in sets:

        def strat(attr: str, key: str | None = None, gs: Sequence[Group] = groups) -> stats.Estimate:
            return stats.stratified_aggregate([metric_values(g, attr, key) for g in gs], statistic, seed=seed)

        trained = any(g.trained for g in groups)
        charged = np.concatenate([metric_values(g, "greedy", "steps") for g in groups])
        charged = charged[~np.isnan(charged)]
        continuous = [g for g in groups if g.task is not None and not g.task.bang_bang]
        variants = [g.variant for g in groups]
        rows.append(
            {
                "method": method,
                "variant": variants[0] if not pooled else "pooled",
                "variants": variants,
                "role": groups[0].role,
                "trained": trained,
                "runs": sum(len(g.metrics) for g in groups),
                "failed": sum(len(g.failed) for g in groups),
                **_est_cols("final_last", strat("final_return")),
                **_est_cols("final_best", strat("final_best_return")),
                "solved": int(np.isfinite(charged).sum()),
                "seeds": int(charged.size),
                **_est_cols("greedy_steps", strat("greedy", "steps")),
                **_est_cols("greedy_own_steps", strat("greedy", "own_steps")),
                **_est_cols("stability", strat("stability")),
                **_est_cols("best_last_gap", strat("best_last_gap")),
                **_est_cols("auc", strat("auc")),
                "auc_status": "; ".join(g.auc_status for g in groups if g.auc_status),
                **_est_cols(
                    "mean_abs_force",
                    strat("mean_abs_force", gs=continuous)
                    if continuous
                    else stats.Estimate(np.nan, np.nan, np.nan, 0),
                ),
                **_est_cols("robustness", strat("robustness")),
            }
        )
    return rows
