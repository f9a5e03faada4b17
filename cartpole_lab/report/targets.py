"""A study's declared targets (``[[report.targets]]``), measured on its run records.

Each target names a method (and variant), a per-run measure, an across-seed statistic and a bound
(``at_most`` / ``at_least``); see :class:`cartpole_lab.study.spec.ReportTarget`. The seeds a target
is judged on are the method's seeds in the study spec: a seed whose run failed, is missing, or
never reached the threshold counts with the measure's *worst* value (``inf`` steps, stability 0,
...), so a target can never be met by dropping the seeds that did not make it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_lab.report import measures
from cartpole_lab.report.analysis import RunMetrics, StudyAnalysis
from cartpole_lab.report.formatting import format_number
from cartpole_lab.study.spec import ReportTarget
from cartpole_lab.study.spec import parse_targets as _parse

WORST: dict[str, float] = {
    "greedy_steps": math.inf,
    "greedy_own_steps": math.inf,
    "greedy_episodes": math.inf,
    "wall_seconds_to_threshold": math.inf,
    "stability": 0.0,
    "best_last_gap": math.inf,
    "first_eval": -math.inf,
    "auc": 0.0,
    "final_last": -math.inf,
    "final_best": -math.inf,
    "training_seconds": math.inf,
}
"""What a seed without a value (never solved, failed, missing) counts as, per measure."""

TOLERANCE = 1e-9
"""A measured value within this of the bound meets it (means of integers divided by n)."""


def wall_seconds_to_threshold(m: RunMetrics) -> float:
    """``wall_seconds`` of the run's first greedy evaluation at the threshold (``inf``: never; NaN:
    no greedy evaluations or no wall clock recorded)."""
    if not m.curve.size:
        return math.nan
    i = measures.first_solve(m.curve, m.task.threshold)
    if i is None:
        return math.inf
    wall = m.run.evaluations.get("wall_seconds")
    if wall is None or i >= wall.size:
        return math.nan
    return float(wall[i])


def training_seconds(m: RunMetrics) -> float:
    """Wall seconds the run trained: ``timing.training_seconds`` of its summary, else its wall time."""
    timing = m.run.summary.get("timing")
    value = timing.get("training_seconds") if isinstance(timing, Mapping) else None
    if isinstance(value, (int, float)) and value > 0:
        return float(value)
    wall = m.run.wall_s
    return math.nan if wall is None else float(wall)


def measure_value(m: RunMetrics, measure: str) -> float:
    """One run's value of a target measure (NaN: not measured)."""
    if measure == "greedy_steps":
        return m.greedy.steps
    if measure == "greedy_own_steps":
        return m.greedy.own_steps
    if measure == "greedy_episodes":
        return m.greedy.episodes
    if measure == "wall_seconds_to_threshold":
        return wall_seconds_to_threshold(m)
    if measure == "training_seconds":
        return training_seconds(m)
    attr = {
        "final_last": "final_return",
        "final_best": "final_best_return",
        "first_eval": "first_eval_return",
    }
    return float(getattr(m, attr.get(measure, measure)))


@dataclass(frozen=True)
class TargetResult:
    """A target measured: the value of its statistic, whether it meets the bound, and on what."""

    target: ReportTarget
    variant: str
    measured: float
    met: bool
    seeds: int
    """Seeds the target is judged on (the method's seeds in the spec, else the runs found)."""
    without_value: int
    """Of those, seeds counted with the worst value (never solved, failed, missing, not measured)."""

    @property
    def bound(self) -> str:
        """``<= 15,000`` / ``>= 0.9``."""
        t = self.target
        return (
            f"<= {format_number(t.at_most)}" if t.at_most is not None else f">= {format_number(t.at_least)}"
        )

    @property
    def measured_text(self) -> str:
        """The measured value in words (``9/10 seeds``, ``12,345``, ``0.93``)."""
        statistic = self.target.statistic
        if statistic.startswith("count") or statistic == "solved_count":
            return f"{int(self.measured)}/{self.seeds} seeds"
        return format_number(self.measured)

    def row(self) -> dict[str, Any]:
        """A flat row for ``tables/targets.csv`` and ``report.json``."""
        t = self.target
        return {
            "target": t.name,
            "method": t.method,
            "variant": self.variant,
            "measure": t.measure,
            "statistic": t.statistic,
            "value": t.value,
            "at_most": t.at_most,
            "at_least": t.at_least,
            "measured": self.measured,
            "measured_text": self.measured_text,
            "met": self.met,
            "seeds": self.seeds,
            "without_value": self.without_value,
        }


def parse_targets(spec: Mapping[str, Any], source: str = "<study>") -> list[ReportTarget]:
    """The validated ``[[report.targets]]`` of a parsed study spec.

    Raises
    ------
    cartpole_lab.study.spec.StudySpecError
        An unknown key, measure or statistic, or a bound missing (one line per problem, by path).
    """
    return _parse(spec, source)


_AGGREGATES: dict[str, Callable[[np.ndarray], Any]] = {
    "median": np.median,
    "mean": np.mean,
    "min": np.min,
    "max": np.max,
}


def _statistic(values: np.ndarray, target: ReportTarget) -> float:
    statistic = target.statistic
    if statistic == "solved_count":
        ok = np.isfinite(values)
        if target.value is not None:
            ok &= values <= target.value + TOLERANCE
        return float(ok.sum())
    if statistic in ("count_at_least", "fraction_at_least"):
        ok = values >= float(target.value) - TOLERANCE  # type: ignore[arg-type]
    elif statistic in ("count_at_most", "fraction_at_most"):
        ok = values <= float(target.value) + TOLERANCE  # type: ignore[arg-type]
    else:
        if not values.size:
            return math.nan
        if statistic == "iqm":
            # scipy's trim_mean(x, 0.25), by hand: an infinite value may sit in the middle half
            q = np.sort(values)
            k = int(0.25 * q.size)
            return float(np.mean(q[k : q.size - k]))
        return float(_AGGREGATES[statistic](values))
    return float(ok.sum()) if statistic.startswith("count") else float(ok.mean()) if ok.size else math.nan


def evaluate_target(
    analysis: StudyAnalysis, target: ReportTarget, seeds: Sequence[int] | None = None
) -> TargetResult:
    """Measure one target on the study's records.

    ``seeds``: the method's seeds in the spec (default: the seeds of its runs in the records); a
    seed without a complete run counts with the measure's worst value.
    """
    variant = target.variant
    if variant is None:
        on = [g.variant for g in analysis.groups if g.method == target.method]
        variant = on[0] if on else ""
    g = analysis.group(target.method, variant)
    by_seed = {m.run.seed: m for m in (g.metrics if g else [])}
    wanted = (
        list(seeds) if seeds is not None else sorted({*by_seed, *(r.seed for r in (g.failed if g else []))})
    )
    worst = WORST[target.measure]
    values = []
    missing = 0
    for s in wanted:
        m = by_seed.get(s)
        v = measure_value(m, target.measure) if m is not None else math.nan
        if not math.isfinite(v):
            missing += 1
        values.append(worst if math.isnan(v) else v)
    x = np.asarray(values, dtype=float)
    measured = _statistic(x, target)
    if math.isnan(measured):
        met = False
    elif target.at_most is not None:
        met = measured <= target.at_most + TOLERANCE
    else:
        met = measured >= float(target.at_least) - TOLERANCE  # type: ignore[arg-type]
    return TargetResult(target, variant, measured, bool(met), len(wanted), missing)


def method_seeds(spec: Mapping[str, Any], method: str) -> list[int] | None:
    """The seeds a method runs in a parsed study spec (``None``: the spec does not say)."""
    if not spec:
        return None
    for m in spec.get("methods", []):
        if isinstance(m, Mapping) and m.get("name") == method:
            seeds = m.get("seeds", spec.get("seeds", [0]))
            return list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    return None


def evaluate_targets(
    analysis: StudyAnalysis, spec: Mapping[str, Any], source: str = "<study>", quick: bool = False
) -> list[TargetResult]:
    """Every declared target of ``spec`` measured on ``analysis`` (quick: on the records' seeds,
    targets about methods the records lack left out)."""
    out = []
    for t in parse_targets(spec, source):
        if quick and t.method not in analysis.methods:
            continue
        seeds = None if quick else method_seeds(spec, t.method)
        out.append(evaluate_target(analysis, t, seeds))
    return out
