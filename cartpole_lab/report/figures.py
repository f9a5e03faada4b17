"""The report's figures, drawn with matplotlib (Agg) and saved as PNG (and SVG on demand).

Every figure function takes a :class:`~cartpole_lab.report.analysis.StudyAnalysis` and an output
directory, and returns the :class:`Figure` it wrote, or ``None`` when the records hold nothing to
draw (no trained runs, no robustness conditions, ...). Statistics across seeds are the analysis'
statistic (IQM by default) with 95% percentile-bootstrap intervals from :mod:`.stats`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure as PlotFigure

from cartpole_lab.report import measures, stats, violations
from cartpole_lab.report.analysis import (
    Group,
    StudyAnalysis,
    learning_curves,
    metric_values,
)
from cartpole_lab.report.loader import load_roa
from cartpole_lab.report.tables import improvement_table

FORMATS = ("png",)
"""Formats written by default; :func:`all_figures` takes ``formats=("png", "svg")`` for the HTML page."""
DPI = 85
"""Resolution of the PNG figures: a 4.3-inch panel is 366 pixels wide, its 7-point legend still
legible, and the committed reports' PNGs about 0.7 of their size at 100 dpi."""
PNG_COLOURS = 64
"""Palette size of the committed PNG figures (:func:`save_png`)."""
PANEL_METHODS = 4
"""At most this many methods per panel of a small-multiples figure (the reference method repeated in each)."""
SMOOTH = 10
"""Trailing mean (episodes) applied to each seed's training returns before the statistics."""


@dataclass(frozen=True)
class Figure:
    """A written figure: its name (file stem), title, caption and the files (relative to the report)."""

    name: str
    title: str
    caption: str
    files: tuple[str, ...]

    @property
    def png(self) -> str:
        """The PNG file."""
        return next(f for f in self.files if f.endswith(".png"))


_formats: tuple[str, ...] = FORMATS


def _save(fig: PlotFigure, out_dir: Path, name: str, title: str, caption: str) -> Figure:
    sub = out_dir / "figures"
    sub.mkdir(parents=True, exist_ok=True)
    files = []
    for fmt in _formats:
        path = sub / f"{name}.{fmt}"
        # No date or software version in the files: a rebuild of the same records gives the same bytes.
        if fmt == "png":
            save_png(fig, path)
        else:
            meta = {"Date": None} if fmt == "svg" else {}
            fig.savefig(path, dpi=DPI, format=fmt, metadata=meta, bbox_inches="tight")
        files.append(f"figures/{name}.{fmt}")
    plt.close(fig)
    return Figure(name, title, caption, tuple(files))


def save_png(fig: PlotFigure, path: Path) -> None:
    """Save ``fig`` at :data:`DPI` as a palette PNG (:data:`PNG_COLOURS` colours, no dithering; about a
    quarter of the RGBA file's size, the same look for line plots and their bands: 256 colours made
    files a third larger for no visible gain, 32 lost the thin seed lines).

    The committed reports hold one PNG per figure, so their size matters; the quantisation is
    deterministic, and no date or software version is written (the same figure, the same bytes).
    """
    import io

    from PIL import Image

    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=DPI, format="png", metadata={"Software": None}, bbox_inches="tight")
    with Image.open(buffer) as image:
        rgb = image.convert("RGB")
    palette = rgb.quantize(colors=PNG_COLOURS, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    palette.save(path, format="PNG", optimize=True)


def _colors(names: Sequence[str]) -> dict[str, str]:
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {n: cycle[i % len(cycle)] for i, n in enumerate(names)}


def _trained(analysis: StudyAnalysis, variant: str) -> list[Group]:
    return [
        g
        for g in analysis.groups
        if g.variant == variant and any(m.run.train_returns.size for m in g.metrics)
    ]


def _panels(n: int, width: float = 6.4, height: float = 4.0) -> tuple[PlotFigure, list[Axes]]:
    fig, axes = plt.subplots(1, n, figsize=(width * n, height), squeeze=False)
    return fig, list(axes[0])


def _draw_curves(
    ax: Axes,
    xs: np.ndarray,
    groups: Sequence[Group],
    curves: Sequence[np.ndarray],
    colors: dict[str, str],
    statistic: str,
    scale: float = 1.0,
    style: str = "-",
    label_suffix: str = "",
) -> None:
    for g, c in zip(groups, curves, strict=True):
        if not c.size:
            continue
        color = colors[g.method]
        for seed_curve in c:
            ax.plot(xs, seed_curve * scale, color=color, lw=0.6, alpha=0.4, ls=style)
        # The statistic only where at least half of the seeds have data (thin lines show the rest).
        band = stats.curve_band(c, statistic, x=xs, min_runs=(c.shape[0] + 1) // 2)
        label = f"{g.method}{label_suffix} ({statistic.upper()}, {c.shape[0]} seeds)"
        ax.plot(xs, band.value * scale, color=color, lw=2, ls=style, label=label)
        ax.fill_between(xs, band.low * scale, band.high * scale, color=color, alpha=0.2, lw=0)


def _chunks(analysis: StudyAnalysis, variant: str) -> list[list[Group]]:
    """Panels of at most :data:`PANEL_METHODS` trained groups, the variant's reference in every panel."""
    groups = _trained(analysis, variant)
    ref = analysis.reference(variant)
    if ref is None or ref not in groups:
        return [groups[i : i + PANEL_METHODS] for i in range(0, len(groups), PANEL_METHODS)]
    others = [g for g in groups if g is not ref]
    step = PANEL_METHODS - 1
    return [[ref, *others[i : i + step]] for i in range(0, len(others), step)] or [[ref]]


def _small_multiples(
    analysis: StudyAnalysis, width: float = 4.3, height: float = 2.9
) -> tuple[PlotFigure, list[tuple[Axes, str, list[Group]]]] | None:
    layout = [(v, chunk) for v in analysis.variants for chunk in _chunks(analysis, v) if chunk]
    if not layout:
        return None
    cols = min(3, len(layout))
    rows = -(-len(layout) // cols)
    # Constrained layout keeps a panel's title clear of the x label of the panel above it; it fills the
    # figure (no margins to crop), hence a smaller size per panel than before for the same pixels.
    fig, axes = plt.subplots(
        rows, cols, figsize=(width * cols, height * rows), squeeze=False, layout="constrained"
    )
    flat = list(axes.ravel())
    for ax in flat[len(layout) :]:
        ax.set_visible(False)
    return fig, [(ax, v, chunk) for ax, (v, chunk) in zip(flat, layout, strict=False)]


def greedy_curves_figure(analysis: StudyAnalysis, out_dir: Path, points: int = 200) -> Figure | None:
    """Greedy evaluation return against environment steps (teacher charged), small multiples."""
    made = _small_multiples(analysis)
    if made is None:
        return None
    fig, panels = made
    colors = _colors(analysis.methods)
    drawn = False
    for ax, variant, groups in panels:
        groups = [g for g in groups if any(m.curve.size for m in g.metrics)]
        top = max((float(m.curve.steps[-1]) for g in groups for m in g.metrics if m.curve.size), default=0.0)
        if not groups or top <= 0:
            ax.set_visible(False)
            continue
        drawn = True
        xs = np.linspace(0.0, top, points)
        curves = [np.stack([measures.curve_on_grid(m.curve, xs) for m in g.metrics]) for g in groups]
        _draw_curves(ax, xs, groups, curves, colors, analysis.statistic)
        task = groups[0].task
        if task is not None and np.isfinite(task.threshold):
            ax.axhline(task.threshold, color="grey", ls="--", lw=0.8)
        ax.set_xlabel("environment steps (teacher steps charged)")
        ax.set_ylabel("greedy return")
        ax.set_title(variant if len(analysis.variants) > 1 else "greedy evaluations", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
        ax.grid(alpha=0.3)
    if not drawn:
        plt.close(fig)
        return None
    caption = (
        "Mean return of each periodic greedy evaluation (on episodes disjoint from the final ones) against "
        "environment steps, the teacher's charged (a teacher-assisted method's curve starts after them). "
        f"Thick line: {analysis.statistic.upper()} across seeds where at least half of them have data, band: "
        "95% percentile-bootstrap CI, thin lines: seeds. Dashed: the task's threshold. At most four "
        "methods per panel; the reference learner is repeated in each."
    )
    return _save(fig, out_dir, "greedy_curves", "Greedy evaluations during training", caption)


def training_curves_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Secondary: epsilon-greedy training returns against training episodes, small multiples."""
    made = _small_multiples(analysis)
    if made is None:
        return None
    fig, panels = made
    colors = _colors(analysis.methods)
    for ax, variant, groups in panels:
        xs, curves = learning_curves(groups, smooth=SMOOTH)
        _draw_curves(ax, xs, groups, curves, colors, analysis.statistic)
        ax.set_xlabel("training episode")
        ax.set_ylabel("training return (epsilon-greedy)")
        ax.set_title(variant if len(analysis.variants) > 1 else "training returns", fontsize=9)
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    caption = (
        f"Secondary measure: the epsilon-greedy training return on the original reward ({SMOOTH}-episode "
        f"trailing mean per seed); thick line: {analysis.statistic.upper()} across seeds, band: 95% "
        "bootstrap CI, thin lines: seeds. It mixes exploration into the score; the greedy evaluations "
        "judge the learner."
    )
    return _save(fig, out_dir, "training_curves", "Training returns (epsilon-greedy, secondary)", caption)


def final_performance_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Final greedy return per group, last and best checkpoint side by side."""
    groups = [g for g in analysis.groups if np.isfinite(g.values("final_return")).any()]
    if not groups:
        return None
    best = any(np.isfinite(g.values("final_best_return")).any() for g in groups)
    panels = [("final_return", "last checkpoint")]
    if best:
        panels.append(("final_best_return", "best checkpoint"))
    fig, axes = _panels(len(panels), 5.6, 0.42 * len(groups) + 1.5)
    fig.subplots_adjust(wspace=0.05)
    for k, (ax, (attr, title)) in enumerate(zip(axes, panels, strict=True)):
        _dots(ax, analysis, groups, _values_of(attr), labels=k == 0)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("mean return over the final episodes")
    caption = (
        "Each seed's mean greedy return over the final evaluation episodes (dots), for the policy at the "
        "end of training (last) and the best periodic evaluation's weights (best; selected on other "
        f"episodes); black: {analysis.statistic.upper()} across seeds, bar: 95% bootstrap CI."
    )
    return _save(fig, out_dir, "final_performance", "Final greedy return, last and best checkpoint", caption)


def _labels(analysis: StudyAnalysis, groups: Sequence[Group]) -> list[str]:
    return [f"{g.method} / {g.variant}" if len(analysis.variants) > 1 else g.method for g in groups]


def _values_of(attr: str) -> Callable[[Group], np.ndarray]:
    """A group's per-seed values of ``attr`` (:meth:`~cartpole_lab.report.analysis.Group.values`)."""
    return lambda group: group.values(attr)


def _greedy_values_of(key: str) -> Callable[[Group], np.ndarray]:
    """A group's per-seed greedy sample-efficiency values of ``key`` (``steps``, ``own_steps``)."""
    return lambda group: metric_values(group, "greedy", key)


def _dots(
    ax: Axes,
    analysis: StudyAnalysis,
    groups: Sequence[Group],
    value: Callable[[Group], np.ndarray],
    labels: bool = True,
    suffix: Callable[[Group], str] | None = None,
) -> None:
    colors = _colors(analysis.methods)
    for i, g in enumerate(groups):
        every = value(g)  # a never-solved seed (inf steps) is not drawn but counts in the statistic
        v = every[np.isfinite(every)]
        y = len(groups) - 1 - i
        if v.size:
            jitter = np.linspace(-0.15, 0.15, v.size) if v.size > 1 else np.zeros(1)
            ax.scatter(v, y + jitter, s=10, color=colors[g.method], alpha=0.5)
        est = stats.aggregate(every, analysis.statistic)
        if np.isfinite(est.low):
            high = est.high if np.isfinite(est.high) else float(v.max())  # low finite: a seed solved
            ax.plot([est.low, high], [y, y], color=colors[g.method], lw=3, alpha=0.6)
        if np.isfinite(est.value):
            ax.plot([est.value], [y], "o", color="black", ms=5)
    names = _labels(analysis, groups)
    if suffix is not None:
        names = [f"{n} ({suffix(g)})" for n, g in zip(names, groups, strict=True)]
    ax.set_yticks(range(len(groups))[::-1], names if labels else [""] * len(groups))
    ax.grid(alpha=0.3, axis="x")


def sample_efficiency_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Greedy steps to the threshold per seed, teacher charged and own steps, with solved counts."""
    groups = [g for g in analysis.groups if g.trained]
    if not groups:
        return None

    def solved(g: Group) -> str:
        v = metric_values(g, "greedy", "steps")
        return f"{int(np.isfinite(v).sum())}/{int((~np.isnan(v)).sum())} solved"

    fig, axes = _panels(2, 5.6, 0.42 * len(groups) + 1.6)
    fig.subplots_adjust(wspace=0.05)
    for k, (ax, key, title) in enumerate(
        zip(axes, ("steps", "own_steps"), ("teacher steps charged", "own steps only"), strict=True)
    ):
        _dots(ax, analysis, groups, _greedy_values_of(key), labels=k == 0, suffix=solved if k == 0 else None)
        ax.set_xlim(left=0)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("environment steps to the first greedy evaluation >= threshold")
    caption = (
        "Environment steps until the first periodic greedy evaluation whose mean return reaches the task's "
        "threshold (475 on the balance tasks), with the teacher's steps charged (left) and the learner's "
        f"own steps only (right). Dots: seeds that solved; black: {analysis.statistic.upper()} over every "
        "seed, a seed that never solved counting as infinite (not drawn; no black dot when the statistic "
        "is infinite), bar: 95% bootstrap CI (cut at the largest solved seed when it reaches infinity); "
        "in brackets: seeds solved (a never-solved seed ranks last in every comparison)."
    )
    return _save(fig, out_dir, "sample_efficiency", "Greedy sample efficiency", caption)


def stability_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Stability after the first solve, and the best-vs-last gap, per trained group."""
    groups = [g for g in analysis.groups if g.trained]
    if not groups or not any(np.isfinite(g.values("best_last_gap")).any() for g in groups):
        return None
    fig, axes = _panels(2, 5.6, 0.42 * len(groups) + 1.6)
    fig.subplots_adjust(wspace=0.05)

    def measured(g: Group) -> str:
        v = metric_values(g, "greedy", "steps")
        return f"{int(np.isfinite(v).sum())}/{int((~np.isnan(v)).sum())} solved"

    _dots(axes[0], analysis, groups, lambda g: g.values("stability"), suffix=measured)
    axes[0].set_xlim(-0.03, 1.03)
    axes[0].set_title("stability after the first solve", fontsize=9)
    axes[0].set_xlabel("fraction of later greedy evaluations >= threshold")
    _dots(axes[1], analysis, groups, lambda g: g.values("best_last_gap"), labels=False)
    axes[1].set_xlim(left=0)
    axes[1].set_title("best - last greedy evaluation", fontsize=9)
    axes[1].set_xlabel("return lost between the best and the last evaluation")
    caption = (
        "Left: after a seed's first greedy evaluation at the threshold, the fraction of its later "
        "evaluations still there; 0 for a seed that never solved, and for a seed whose first solve is its "
        "last evaluation 1 or 0 as its final evaluation is at the threshold or not. Right: the best "
        "periodic evaluation's mean return minus the last one's (0: the seed ended at its best). "
        f"Black: {analysis.statistic.upper()} across seeds, bar: 95% bootstrap CI."
    )
    return _save(fig, out_dir, "stability", "Stability", caption)


def improvement_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Probability of improvement of teacher-assisted DQN over plain DQN, per measure."""
    rows = improvement_table(analysis)
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(rows) + 1.4))
    for i, row in enumerate(rows):
        y = len(rows) - 1 - i
        lo, hi = row["p_improvement_ci_low"], row["p_improvement_ci_high"]
        if np.isfinite(lo):
            ax.plot([lo, hi], [y, y], color="tab:blue", lw=4, alpha=0.5)
        ax.plot([row["p_improvement"]], [y], "o", color="black")
    ax.axvline(0.5, color="grey", ls="--")
    ax.set_xlim(-0.02, 1.02)
    labels = [
        f"{r['x']} vs {r['y']}: {r['measure']}"
        + (f" ({r['verdict']})" if str(r["verdict"]).startswith("not compared") else "")
        for r in rows
    ]
    ax.set_yticks(range(len(rows))[::-1], labels, fontsize=8)
    ax.set_xlabel("P(X better than Y)")
    ax.grid(alpha=0.3, axis="x")
    caption = (
        "Probability that a random seed of X does better than a random seed of Y (Mann-Whitney U / n_x n_y, "
        "ties count 1/2), with a 95% bootstrap CI resampling each method's seeds. 0.5: no difference. For "
        "steps to solve, fewer is better and a seed that never solved ranks last."
    )
    return _save(fig, out_dir, "probability_of_improvement", "Probability of improvement", caption)


def effort_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Mean |F| per step of the final evaluation, where it discriminates (not on bang-bang tasks)."""
    groups = [g for g in analysis.groups if g.task is not None and not g.task.bang_bang]
    groups = [g for g in groups if np.isfinite(g.values("mean_abs_force")).any()]
    if not groups:
        return None
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(groups) + 1.4))
    _dots(ax, analysis, groups, lambda g: g.values("mean_abs_force"))
    ax.set_xlabel("mean |F| per step over the final episodes (N)")
    caption = (
        f"Mean absolute force per step of each seed's final greedy evaluation (dots), "
        f"{analysis.statistic.upper()} (black) and 95% bootstrap CI. Not drawn for two-action (bang-bang) "
        "tasks, where |F| is the force magnitude at every step."
    )
    return _save(fig, out_dir, "control_effort", "Control effort", caption)


def robustness_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Heatmap of the final return per method (rows) and evaluation condition (columns)."""
    conditions = list(dict.fromkeys(c for g in analysis.groups for m in g.metrics for c in m.conditions))
    groups = [g for g in analysis.groups if any(m.conditions for m in g.metrics)]
    if not conditions or not groups:
        return None
    own = "own environment"
    conditions = [own, *conditions]
    table = np.full((len(groups), len(conditions)), np.nan)
    for i, g in enumerate(groups):
        for j, c in enumerate(conditions):
            if c == own:
                x = g.values("final_return")
            else:
                x = np.asarray([m.conditions.get(c, np.nan) for m in g.metrics])
            table[i, j] = stats.aggregate(x, analysis.statistic).value
    fig, ax = plt.subplots(figsize=(1.1 * len(conditions) + 3, 0.5 * len(groups) + 2))
    im = ax.imshow(table, vmin=0, vmax=stats.MAX_RETURN, cmap="viridis", aspect="auto")
    for i in range(table.shape[0]):
        for j in range(table.shape[1]):
            if np.isfinite(table[i, j]):
                color = "white" if table[i, j] < 250 else "black"
                ax.text(j, i, f"{table[i, j]:.0f}", ha="center", va="center", fontsize=8, color=color)
    ax.set_xticks(range(len(conditions)), conditions, rotation=45, ha="right")
    labels = [f"{g.method} / {g.variant}" if len(analysis.variants) > 1 else g.method for g in groups]
    ax.set_yticks(range(len(groups)), labels)
    fig.colorbar(im, ax=ax, label=f"final return ({analysis.statistic.upper()} across seeds)")
    caption = (
        f"{analysis.statistic.upper()} across seeds of the mean final greedy return on the run's own "
        "environment and under each evaluation condition (robustness.csv has the 95% CIs)."
    )
    return _save(fig, out_dir, "robustness_heatmap", "Robustness", caption)


def roa_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Region-of-attraction maps: success fraction across seeds over (theta, theta_dot)."""
    maps = []
    for g in analysis.groups:
        loaded = [load_roa(m.run) for m in g.metrics]
        grids = [r for r in loaded if r is not None]
        if grids:
            success = np.mean([np.asarray(r["success"], dtype=float) for r in grids], axis=0)
            maps.append((g, grids[0]["theta"], grids[0]["theta_dot"], success, len(grids)))
    if not maps:
        return None
    fig, axes = _panels(len(maps), 4.0, 3.6)
    for ax, (g, theta, theta_dot, success, n) in zip(axes, maps, strict=True):
        mesh = ax.pcolormesh(theta, theta_dot, success.T, vmin=0, vmax=1, cmap="RdYlGn", shading="auto")
        ax.set_title(f"{g.method} ({n} seed{'s' if n > 1 else ''})", fontsize=9)
        ax.set_xlabel("initial theta (rad)")
        ax.set_ylabel("initial theta_dot (rad/s)")
    fig.colorbar(mesh, ax=axes, label="fraction of seeds that recover")
    caption = (
        "Region of attraction: initial states from which the policy brings the pole back and keeps "
        "the cart on the track (fraction of seeds)."
    )
    return _save(fig, out_dir, "region_of_attraction", "Region of attraction", caption)


def defects_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Corrected against as-in-the-report learning curves, one panel per method pair."""
    pairs = [(a, b) for a, b in analysis.defect_pairs() if a.metrics and b.metrics]
    pairs = [(a, b) for a, b in pairs if any(m.run.train_returns.size for m in (*a.metrics, *b.metrics))]
    if not pairs:
        return None
    fig, axes = _panels(len(pairs), 5.5, 4.0)
    for ax, (fixed, report) in zip(axes, pairs, strict=True):
        xs, curves = learning_curves([fixed, report], smooth=SMOOTH)
        colors = {fixed.method: "tab:blue", report.method: "tab:red"}
        _draw_curves(ax, xs, [fixed], curves[:1], colors, analysis.statistic, label_suffix=" corrected")
        _draw_curves(
            ax, xs, [report], curves[1:], colors, analysis.statistic, style="--", label_suffix=" as in report"
        )
        ax.axhline(195, color="grey", ls=":", lw=0.8)
        ax.axhline(475, color="grey", ls=":", lw=0.8)
        ax.set_title(f"{fixed.method} vs {report.method}", fontsize=9)
        ax.set_xlabel("training episode")
        ax.set_ylabel("original return")
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    caption = (
        "The same method with the report's defects fixed (solid) and switched on (dashed): "
        f"{analysis.statistic.upper()} across seeds with 95% bootstrap bands, thin lines: seeds."
    )
    return _save(fig, out_dir, "defects", "Corrected against as in the report", caption)


def violations_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """Cumulative constraint violations during training (studies with a safety filter; :mod:`.violations`)."""
    figure: Figure | None = violations.violations_figure(analysis, out_dir, _save, _colors(analysis.methods))
    return figure


def interventions_figure(analysis: StudyAnalysis, out_dir: Path) -> Figure | None:
    """The safety filter's intervention rate against env steps (filtered runs; :mod:`.violations`)."""
    figure: Figure | None = violations.interventions_figure(
        analysis, out_dir, _save, _colors(analysis.methods)
    )
    return figure


FIGURES: tuple[Callable[[StudyAnalysis, Path], Figure | None], ...] = (
    greedy_curves_figure,
    sample_efficiency_figure,
    stability_figure,
    final_performance_figure,
    improvement_figure,
    training_curves_figure,
    violations_figure,
    interventions_figure,
    effort_figure,
    robustness_figure,
    roa_figure,
    defects_figure,
)
"""Every figure of a study report, in the order the report shows them."""


def all_figures(analysis: StudyAnalysis, out_dir: Path, formats: Sequence[str] = FORMATS) -> list[Figure]:
    """Draw every figure the records allow (PNG; ``formats`` adds e.g. SVG); returns those written."""
    global _formats
    previous, _formats = _formats, tuple(formats)
    try:
        out = []
        for draw in FIGURES:
            fig = draw(analysis, Path(out_dir))
            if fig is not None:
                out.append(fig)
        return out
    finally:
        _formats = previous
