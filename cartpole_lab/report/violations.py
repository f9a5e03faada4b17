"""Safety during training: violations by constraint, and the filter's intervention rate as learning goes on.

Drawn and tabled for studies where some variant declares a safety wrapper (an environment option
``safety``, docs/safety.md), beside the same learners unfiltered.

- **Violations**, split into track, angle and force: a run trained behind a safety wrapper (a
  filter, or ``filter = "none"`` that only measures) records in every training episode the steps
  whose true state left the track (``track_violations``), the angle limit (``angle_violations``)
  or whose force exceeded the limit (``force_violations``). A run without those columns (trained
  with no wrapper) has only ``terminated``: on the project's tasks an episode ends exactly when the
  state leaves the track or the angle limit, so its terminated episodes are counted as violations
  of either (``"track or angle"``), not split.
- **Interventions**: a filtered run records per episode the steps whose action the filter changed
  (``interventions``). The rate is shown per 1,000 environment steps against environment steps,
  and its trend is the rate in the first tenth of each seed's training steps against the last
  tenth (the change with its bootstrap interval across seeds, and in how many seeds it fell).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import Group, RunMetrics, StudyAnalysis

POINTS = 100
"""Points of each cumulative curve along the environment steps."""

RATE_BINS = 20
"""Windows of environment steps the intervention rate is drawn over."""

TREND_PARTS = 10
"""The trend compares the first and the last of this many equal shares of a seed's training steps."""

KINDS = ("track", "angle", "force")
"""The constraints, in the order every figure and table gives them."""

UNSPLIT = "track or angle"
"""What a terminated episode of a run without the split columns counts as."""

_STYLES = {"track": "-", "angle": "--", "force": ":", UNSPLIT: "-."}


def declares_safety(analysis: StudyAnalysis) -> bool:
    """Whether some run's environment declares a safety wrapper."""
    return any(safety_filter(m) is not None for g in analysis.groups for m in g.metrics)


def safety_filter(metrics: RunMetrics) -> str | None:
    """The filter a run trained behind (``"mpsf"``, ``"cbf"``, ``"none"``), ``None`` without a wrapper."""
    env = metrics.run.config.get("env", {})
    options = env.get("options") if isinstance(env, Mapping) else None
    declared = options.get("safety") if isinstance(options, Mapping) else None
    if not declared:
        return None
    if isinstance(declared, str):
        return declared
    return str(declared.get("filter", "mpsf")) if isinstance(declared, Mapping) else None


def episode_violations(episodes: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Violating steps per training episode by constraint (``track``, ``angle``, ``force``), or
    ``{"track or angle": terminated}`` for records without the split columns."""
    if all(f"{kind}_violations" in episodes for kind in KINDS):
        return {
            kind: np.nan_to_num(np.asarray(episodes[f"{kind}_violations"], dtype=np.float64))
            for kind in KINDS
        }
    if "terminated" in episodes:
        return {UNSPLIT: (np.asarray(episodes["terminated"], dtype=np.float64) > 0.5).astype(np.float64)}
    return {}


def cumulative_violations(group: Group, steps: np.ndarray, kind: str | None = None) -> np.ndarray:
    """Violations up to each of ``steps``, one row per seed ``(seeds, len(steps))``.

    ``kind``: one constraint (``"track"``, ``"angle"``, ``"force"``, or :data:`UNSPLIT` for runs
    without the split); ``None``: all of a run's violations together."""
    rows = []
    for m in group.metrics:
        ep = m.run.episodes
        counts = episode_violations(ep)
        if "env_steps" not in ep or not len(ep["env_steps"]) or not counts:
            continue
        if kind is None:
            per_episode = np.sum(list(counts.values()), axis=0)
        elif kind in counts:
            per_episode = counts[kind]
        else:
            continue
        at = np.asarray(ep["env_steps"], dtype=np.float64)
        total = np.cumsum(per_episode)
        index = np.searchsorted(at, steps, side="right") - 1
        rows.append(np.where(index >= 0, total[np.clip(index, 0, None)], 0.0))
    return np.asarray(rows, dtype=np.float64).reshape(len(rows), len(steps))


def group_kinds(group: Group) -> list[str]:
    """The violation kinds the group's records give (the split, or :data:`UNSPLIT`)."""
    found: list[str] = []
    for m in group.metrics:
        for kind in episode_violations(m.run.episodes):
            if kind not in found:
                found.append(kind)
    return found


def intervention_rates(metrics: RunMetrics, edges: np.ndarray) -> np.ndarray:
    """Interventions per 1,000 steps of the episodes ending in each window ``edges[i]..edges[i+1]``
    (NaN: no episode ended there, or the run recorded no interventions)."""
    ep = metrics.run.episodes
    out = np.full(len(edges) - 1, np.nan)
    if "interventions" not in ep or "length" not in ep or not len(ep["interventions"]):
        return out
    at = np.asarray(ep["env_steps"], dtype=np.float64)
    changed = np.nan_to_num(np.asarray(ep["interventions"], dtype=np.float64))
    length = np.asarray(ep["length"], dtype=np.float64)
    where = np.clip(np.searchsorted(edges, at, side="left") - 1, 0, len(edges) - 2)
    steps = np.bincount(where, weights=length, minlength=len(out))
    hits = np.bincount(where, weights=changed, minlength=len(out))
    ok = steps > 0
    out[ok] = 1000.0 * hits[ok] / steps[ok]
    return out


def intervention_trend(metrics: RunMetrics, parts: int = TREND_PARTS) -> tuple[float, float]:
    """``(first, last)``: interventions per 1,000 steps in the first and the last ``1/parts`` of the
    run's training steps (by episodes, in order); NaN without interventions recorded."""
    ep = metrics.run.episodes
    if "interventions" not in ep or "length" not in ep or len(ep["interventions"]) < 2:
        return (np.nan, np.nan)
    changed = np.nan_to_num(np.asarray(ep["interventions"], dtype=np.float64))
    length = np.asarray(ep["length"], dtype=np.float64)
    done = np.cumsum(length)
    share = done[-1] / parts
    first = done <= max(share, done[0])
    last = (done - length) >= min(done[-1] - share, done[-1] - length[-1])

    def rate(mask: np.ndarray) -> float:
        return float(1000.0 * changed[mask].sum() / length[mask].sum())

    return rate(first), rate(last)


def _filtered(group: Group) -> bool:
    return any(safety_filter(m) not in (None, "none") for m in group.metrics)


def safety_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """One row per trained method and variant of a study with a safety wrapper: violations during
    training by constraint (total over seeds, and per 1,000 steps with its interval across seeds),
    and for a filtered group the intervention rate in the first and last tenth of training, the
    change between them with its interval, and the seeds in which it fell. ``[]`` without a wrapper."""
    if not declares_safety(analysis):
        return []
    statistic = analysis.statistic
    rows = []
    for g in analysis.groups:
        runs = [m for m in g.metrics if m.run.episodes and "env_steps" in m.run.episodes]
        if not runs:
            continue
        row: dict[str, Any] = {
            "method": g.method,
            "variant": g.variant,
            "filter": safety_filter(runs[0]) or "",
            "seeds": len(runs),
            "env_steps": int(sum(float(np.nansum(m.run.episodes.get("length", [0.0]))) for m in runs)),
        }
        for kind in (*KINDS, UNSPLIT):
            totals, per_1000 = [], []
            for m in runs:
                counts = episode_violations(m.run.episodes)
                if kind not in counts:
                    continue
                steps = float(np.nansum(m.run.episodes.get("length", [np.nan])))
                totals.append(float(counts[kind].sum()))
                per_1000.append(1000.0 * totals[-1] / steps if steps else np.nan)
            key = kind.replace(" ", "_")
            row[f"{key}_violations"] = int(sum(totals)) if totals else None
            estimate = stats.aggregate(per_1000, statistic, seed=seed)
            row.update(_estimate(f"{key}_per_1000_{statistic}", estimate))
        if _filtered(g):
            trend = np.array([intervention_trend(m) for m in runs], dtype=np.float64)
            first, last = trend[:, 0], trend[:, 1]
            row.update(
                _estimate(f"interventions_first_{statistic}", stats.aggregate(first, statistic, seed=seed))
            )
            row.update(
                _estimate(f"interventions_last_{statistic}", stats.aggregate(last, statistic, seed=seed))
            )
            row.update(
                _estimate(
                    f"interventions_change_{statistic}", stats.aggregate(last - first, statistic, seed=seed)
                )
            )
            ok = np.isfinite(first) & np.isfinite(last)
            row["seeds_falling"] = int((last[ok] < first[ok]).sum())
            row["seeds_with_interventions"] = int(ok.sum())
        rows.append(row)
    return rows


def _estimate(prefix: str, est: stats.Estimate) -> dict[str, float]:
    return {prefix: est.value, f"{prefix}_ci_low": est.low, f"{prefix}_ci_high": est.high}


def _panels(analysis: StudyAnalysis, keep: Callable[[Group], bool]) -> list[tuple[str, list[Group]]]:
    panels = []
    for v in analysis.variants:
        groups = [
            g
            for g in analysis.groups
            if g.variant == v and keep(g) and any(m.run.episodes for m in g.metrics)
        ]
        if groups:
            panels.append((v, groups))
    return panels


def _grid(count: int) -> tuple[Any, list[Any]]:
    cols = min(3, count)
    rows = -(-count // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.3 * cols, 2.9 * rows), squeeze=False, layout="constrained"
    )
    flat = list(axes.ravel())
    for ax in flat[count:]:
        ax.set_visible(False)
    return fig, flat


def _last_step(groups: list[Group]) -> float:
    return max(
        float(np.nanmax(m.run.episodes["env_steps"]))
        for g in groups
        for m in g.metrics
        if "env_steps" in m.run.episodes and len(m.run.episodes["env_steps"])
    )


def violations_figure(
    analysis: StudyAnalysis, out_dir: Path, save: Callable[..., Any], colors: dict[str, str]
) -> Any:
    """Cumulative violations by constraint against env steps (through the report's ``save``), or
    ``None`` when no variant declares a safety wrapper."""
    if not declares_safety(analysis):
        return None
    panels = _panels(analysis, lambda g: bool(group_kinds(g)))
    if not panels:
        return None
    fig, flat = _grid(len(panels))
    for ax, (variant, groups) in zip(flat, panels, strict=False):
        steps = np.linspace(0.0, _last_step(groups), POINTS)
        for g in groups:
            color = colors[g.method]
            for kind in group_kinds(g):
                curves = cumulative_violations(g, steps, kind)
                if not curves.size or (kind == "force" and not curves.any()):
                    continue  # no force violation at all: left out (a discrete task has none)
                style = _STYLES[kind]
                for seed_curve in curves:
                    ax.plot(steps, seed_curve, color=color, ls=style, lw=0.5, alpha=0.35)
                value = np.asarray(stats.STATISTICS[analysis.statistic](curves, axis=0), dtype=np.float64)
                ax.plot(
                    steps, value, color=color, ls=style, lw=2, label=f"{g.method}: {kind} ({curves.shape[0]})"
                )
        ax.set_title(variant, fontsize=9)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("cumulative violating steps")
        ax.legend(fontsize=6, loc="upper left")
        ax.grid(alpha=0.3)
    caption = (
        "Constraint violations during training by constraint (solid: track, dashed: angle, dotted: "
        "force; dash-dot: runs recorded without a safety wrapper, whose terminated episodes left the "
        f"track or the angle limit, not split) against environment steps; thick line: "
        f"{analysis.statistic.upper()} across seeds (their number in brackets), thin lines: seeds. "
        "Variants named -mpsf / -cbf train behind the predictive / barrier safety filter (docs/safety.md)."
    )
    return save(fig, out_dir, "violations", "Constraint violations during training", caption)


def interventions_figure(
    analysis: StudyAnalysis, out_dir: Path, save: Callable[..., Any], colors: dict[str, str]
) -> Any:
    """The filter's intervention rate per 1,000 steps against env steps, or ``None`` without a
    filtered run that recorded interventions."""
    if not declares_safety(analysis):
        return None
    panels = _panels(
        analysis, lambda g: _filtered(g) and any("interventions" in m.run.episodes for m in g.metrics)
    )
    if not panels:
        return None
    fig, flat = _grid(len(panels))
    for ax, (variant, groups) in zip(flat, panels, strict=False):
        edges = np.linspace(0.0, _last_step(groups), RATE_BINS + 1)
        edges[-1] += 1.0  # the last episode end falls in the last window
        centres = 0.5 * (edges[:-1] + edges[1:])
        for g in groups:
            color = colors[g.method]
            curves = np.array([intervention_rates(m, edges) for m in g.metrics])
            curves = curves[np.isfinite(curves).any(axis=1)]
            if not curves.size:
                continue
            for seed_curve in curves:
                ax.plot(centres, seed_curve, color=color, lw=0.5, alpha=0.35)
            with np.errstate(all="ignore"):
                value = np.array(
                    [
                        stats.STATISTICS[analysis.statistic](col[np.isfinite(col)])
                        if np.isfinite(col).any()
                        else np.nan
                        for col in curves.T
                    ],
                    dtype=np.float64,
                )
            ax.plot(
                centres, value, color=color, lw=2, marker=".", label=f"{g.method} ({curves.shape[0]} seeds)"
            )
        ax.set_title(variant, fontsize=9)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("interventions per 1,000 steps")
        ax.set_ylim(bottom=0.0)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    caption = (
        "The safety filter's intervention rate during training: steps whose action the filter changed "
        f"per 1,000 environment steps, in {RATE_BINS} windows of environment steps; thick line: "
        f"{analysis.statistic.upper()} across seeds, thin lines: seeds. A learner that learns the "
        "constraints (the penalty of a changed step, docs/safety.md) brings it down."
    )
    return save(fig, out_dir, "interventions", "Safety filter interventions during training", caption)
