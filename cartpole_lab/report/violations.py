"""Constraint violations during training: cumulative violations against environment steps.

On the project's tasks an episode ends (``terminated``) exactly when the state leaves the track or
the angle limit, so every terminated training episode is one violation of the task's constraints,
at the environment step it ended. The figure shows, for every trained method on every variant,
the cumulative count of them against environment steps (the statistic across seeds, thin lines
for the seeds). It is drawn for studies where some variant declares a safety filter (an
environment option ``safety``, docs/safety.md), beside the same learners unfiltered.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import Group, StudyAnalysis

POINTS = 100
"""Points of each curve along the environment steps."""


def declares_safety(analysis: StudyAnalysis) -> bool:
    """Whether some run's environment declares a safety filter."""
    for g in analysis.groups:
        for m in g.metrics:
            env = m.run.config.get("env", {})
            if (
                isinstance(env, dict)
                and isinstance(env.get("options"), dict)
                and env["options"].get("safety")
            ):
                return True
    return False


def cumulative_violations(group: Group, steps: np.ndarray) -> np.ndarray:
    """Terminated training episodes up to each of ``steps``, one row per seed ``(seeds, len(steps))``."""
    rows = []
    for m in group.metrics:
        ep = m.run.episodes
        if "env_steps" not in ep or "terminated" not in ep or not len(ep["env_steps"]):
            continue
        at = np.asarray(ep["env_steps"], dtype=np.float64)
        ended = np.asarray(ep["terminated"], dtype=np.float64) > 0.5
        counts = np.cumsum(ended)
        index = np.searchsorted(at, steps, side="right") - 1
        rows.append(np.where(index >= 0, counts[np.clip(index, 0, None)], 0.0))
    return np.asarray(rows, dtype=np.float64).reshape(len(rows), len(steps))


def violations_figure(
    analysis: StudyAnalysis, out_dir: Path, save: Callable[..., Any], colors: dict[str, str]
) -> Any:
    """The figure (through the report's ``save``), or ``None`` when no variant declares a filter."""
    if not declares_safety(analysis):
        return None
    variants = [v for v in analysis.variants if any(g.variant == v and g.metrics for g in analysis.groups)]
    panels = []
    for v in variants:
        groups = [g for g in analysis.groups if g.variant == v and any(m.run.episodes for m in g.metrics)]
        if groups:
            panels.append((v, groups))
    if not panels:
        return None
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.3 * cols, 2.9 * rows), squeeze=False, layout="constrained"
    )
    flat = list(axes.ravel())
    for ax in flat[len(panels) :]:
        ax.set_visible(False)
    for ax, (variant, groups) in zip(flat, panels, strict=False):
        last = max(float(np.nanmax(m.run.episodes["env_steps"])) for g in groups for m in g.metrics)
        steps = np.linspace(0.0, last, POINTS)
        for g in groups:
            curves = cumulative_violations(g, steps)
            if not curves.size:
                continue
            color = colors[g.method]
            for seed_curve in curves:
                ax.plot(steps, seed_curve, color=color, lw=0.6, alpha=0.4)
            value = np.asarray(stats.STATISTICS[analysis.statistic](curves, axis=0), dtype=np.float64)
            label = f"{g.method} ({analysis.statistic.upper()}, {curves.shape[0]} seeds)"
            ax.plot(steps, value, color=color, lw=2, label=label)
        ax.set_title(variant, fontsize=9)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("cumulative violations")
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(alpha=0.3)
    caption = (
        "Constraint violations during training: terminated training episodes (the state left the "
        f"track or the angle limit) against environment steps; thick line: {analysis.statistic.upper()} "
        "across seeds, thin lines: seeds. Variants named -mpsf / -cbf train behind the predictive / "
        "barrier safety filter (docs/safety.md)."
    )
    return save(fig, out_dir, "violations", "Constraint violations during training", caption)
