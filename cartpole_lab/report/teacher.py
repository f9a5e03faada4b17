"""Who wins on each plant: the teacher controller, the other controllers and the learners.

A study *has a teacher* when one of its teacher-assisted learners (a hybrid) names as its teacher
a policy that a controller method of the study also runs (``teacher = "lqr"`` beside a method
with ``policy = "lqr"``). For every variant (plant) where that controller ran,
:func:`teacher_rows` ranks every method on the plant:

- controllers by their final return (one policy: no checkpoints);
- learners trained on the plant by their best checkpoint (selected on the periodic evaluations,
  scored on the final episodes), their last checkpoint beside it;
- learners trained on a variant without the teacher (e.g. a domain-randomised one) by their last
  checkpoint evaluated under an evaluation condition named like the plant (conditions are
  evaluated with the last checkpoint only).

Each row has the statistic across seeds with its 95% CI, the margin over the teacher and the
probability of improvement over the teacher with its CI. :func:`moonshot` tests issue 14's
target on these rows: on at least two plants where the teacher's mean return is below 300, a
learner taught by it ends (best checkpoint) with a statistic above the teacher's and the 95% CI
of its probability of improvement above 0.5.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import Group, StudyAnalysis
from cartpole_lab.report.records import OWN_CONDITION

FAILING_TEACHER = 300.0
"""A plant where the teacher's mean return is below this is one where the teacher fails (issue 14)."""

MOONSHOT_PLANTS = 2
"""Plants the moonshot asks a taught learner to win on."""

MOONSHOT_SEEDS = 10
MOONSHOT_EPISODES = 100
"""The moonshot's protocol: seeds per method and final episodes per run."""


@dataclass
class PlantEntry:
    """One method's scores on one plant (one value per seed)."""

    method: str
    role: str
    trained_on: str
    """Variant the policy was trained on (``""`` for controllers)."""
    score: np.ndarray
    """What ranks it: best checkpoint (learners on the plant), last checkpoint under the plant's
    condition (learners trained elsewhere), final return (controllers)."""
    last: np.ndarray
    taught: bool = False
    """A learner taught by the plant's teacher."""
    group: Group | None = field(default=None, repr=False)
    condition: str = OWN_CONDITION
    """The ``final.csv`` condition the score comes from (the plant's name for a transfer)."""
    checkpoint: str = "last"
    """The checkpoint the score comes from (``best`` for learners trained on the plant)."""


def teacher_policies(analysis: StudyAnalysis) -> set[str]:
    """Policy names that a hybrid uses as teacher and a controller method of the study runs."""
    taught = {g.teacher for g in analysis.groups if g.role == "hybrid" and g.teacher}
    controllers = {m.run.trainer for g in analysis.groups if g.role == "controller" for m in g.metrics}
    return taught & controllers


def teacher_group(analysis: StudyAnalysis, variant: str) -> Group | None:
    """The first controller on ``variant`` whose policy is a teacher of the study (``None``: none)."""
    names = teacher_policies(analysis)
    for g in analysis.groups:
        if (
            g.variant == variant
            and g.role == "controller"
            and g.metrics
            and g.metrics[0].run.trainer in names
        ):
            return g
    return None


def plant_entries(analysis: StudyAnalysis, variant: str) -> list[PlantEntry]:
    """Every method's scores on ``variant`` (see the module docstring), teacher first."""
    teacher = teacher_group(analysis, variant)
    if teacher is None:
        return []
    policy = teacher.metrics[0].run.trainer
    out = [PlantEntry(teacher.method, "teacher", "", teacher.values("final_return"),
                      teacher.values("final_return"), group=teacher)]  # fmt: skip
    for g in analysis.groups:
        if g.variant != variant or g is teacher or not g.metrics:
            continue
        if g.role == "controller":
            x = g.values("final_return")
            out.append(PlantEntry(g.method, "controller", "", x, x, group=g))
        elif g.trained:
            taught = g.role == "hybrid" and g.teacher == policy
            out.append(PlantEntry(g.method, g.role, variant, g.values("final_best_return"),
                                  g.values("final_return"), taught, g, checkpoint="best"))  # fmt: skip
    no_teacher = {v for v in analysis.variants if teacher_group(analysis, v) is None}
    for g in analysis.groups:
        if g.variant in no_teacher and g.trained and g.metrics:
            x = np.asarray([m.conditions.get(variant, np.nan) for m in g.metrics], dtype=float)
            if not np.isnan(x).all():
                taught = g.role == "hybrid" and g.teacher == policy
                out.append(PlantEntry(g.method, g.role, g.variant, x, x, taught, g, condition=variant))
    return out


def _demo_length(g: Group | None) -> float:
    """Mean length of a hybrid's prefill demonstrations (teacher steps before its first own step /
    prefill episodes, averaged over seeds); NaN without a prefill."""
    if g is None or not g.metrics:
        return np.nan
    n = g.metrics[0].run.options.get("prefill_episodes") or 0
    if not isinstance(n, int) or n <= 0:
        return np.nan
    steps = []
    for m in g.metrics:
        ev = m.run.evaluations
        if "teacher_steps" in ev and ev["teacher_steps"].size and "train_episode" in ev:
            at0 = ev["teacher_steps"][ev["train_episode"] == 0]
            if at0.size:
                steps.append(float(at0[0]) / n)
    return float(np.mean(steps)) if steps else np.nan


def teacher_rows(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """The "who wins" table: one row per method and plant (see the module docstring).

    Columns: ``variant``, ``method``, ``role`` (``teacher``, ``controller``, ``ddqn``, ``hybrid``,
    ...), ``trained_on``, ``taught`` (by this plant's teacher), ``runs``, ``score_<st>`` (+ CI:
    the ranking value), ``last_<st>`` (+ CI), ``teacher_mean`` (the teacher's mean return over
    its seeds), ``margin`` (score minus the teacher's statistic), ``p_improvement`` (+ CI, the
    score against the teacher's final returns), ``verdict``, ``winner`` (highest score on the
    plant), ``demo_length`` (a prefill's mean demonstration length, teacher-steps per episode),
    ``env_steps`` (a learner's median training budget spent, teacher steps included).
    """
    st = analysis.statistic
    rows: list[dict[str, Any]] = []
    for variant in analysis.variants:
        entries = plant_entries(analysis, variant)
        if not entries:
            continue
        teacher = entries[0]
        t_est = stats.aggregate(teacher.score, st, seed=seed)
        scored = []
        for e in entries:
            score = stats.aggregate(e.score, st, seed=seed)
            last = stats.aggregate(e.last, st, seed=seed)
            if e is teacher:
                poi = stats.Estimate(np.nan, np.nan, np.nan, 0)
            else:
                poi = stats.probability_of_improvement(e.score, teacher.score, seed=seed)
            scored.append((e, score, last, poi))
        best = max((s for s in scored if np.isfinite(s[1].value)), key=lambda s: s[1].value, default=None)
        for e, score, last, poi in scored:
            rows.append(
                {
                    "variant": variant,
                    "method": e.method,
                    "role": e.role,
                    "trained_on": e.trained_on,
                    "taught": e.taught,
                    "runs": score.n,
                    "final_episodes": _final_episodes(e),
                    f"score_{st}": score.value,
                    f"score_{st}_ci_low": score.low,
                    f"score_{st}_ci_high": score.high,
                    f"last_{st}": last.value,
                    f"last_{st}_ci_low": last.low,
                    f"last_{st}_ci_high": last.high,
                    "teacher": teacher.method,
                    "teacher_mean": float(np.nanmean(teacher.score)) if teacher.score.size else np.nan,
                    "margin": score.value - t_est.value,
                    "p_improvement": poi.value,
                    "p_improvement_ci_low": poi.low,
                    "p_improvement_ci_high": poi.high,
                    "verdict": "" if e is teacher else stats.verdict(poi),
                    "winner": best is not None and e is best[0],
                    "demo_length": _demo_length(e.group) if e.taught else np.nan,
                    "env_steps": _env_steps(e.group) if e.role not in ("teacher", "controller") else np.nan,
                }
            )
    return rows


def _env_steps(g: Group | None) -> float:
    """Median over seeds of a learner's training budget spent (env steps, teacher's included)."""
    steps = [float(m.run.train_steps[-1]) for m in (g.metrics if g else []) if m.run.train_steps.size]
    return float(np.median(steps)) if steps else np.nan


def _final_episodes(e: PlantEntry) -> int:
    """Final episodes per run behind the entry's score (the fewest over its runs; 0 if unknown)."""
    if e.group is None:
        return 0
    counts = []
    for m in e.group.metrics:
        source = m.run.final_best if e.checkpoint == "best" else m.run.final
        cols = source.get(e.condition) or {}
        if "return" in cols:
            counts.append(int(cols["return"].size))
    return min(counts) if counts else 0


@dataclass(frozen=True)
class Moonshot:
    """Issue 14's target on a study's records."""

    met: bool
    """The target as stated, including its protocol (10 seeds, 100 final episodes)."""
    plants: list[str]
    """Plants where the teacher's mean return is below :data:`FAILING_TEACHER`."""
    won: dict[str, str]
    """Plant -> taught learner that beats the teacher there (statistic above, P CI above 0.5)."""
    protocol: bool
    """Whether the winning rows have the target's seeds and final episodes."""
    reasons: dict[str, str]
    """Plant -> why no taught learner beats the teacher there (measured)."""
    text: str


def moonshot(rows: Sequence[Mapping[str, Any]], statistic: str = "iqm") -> Moonshot:
    """Test issue 14's moonshot on :func:`teacher_rows`'s rows."""
    s = statistic.upper()
    by_plant: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_plant.setdefault(str(r["variant"]), []).append(r)
    failing = [v for v, rs in by_plant.items() if rs[0]["teacher_mean"] < FAILING_TEACHER]
    won: dict[str, str] = {}
    reasons: dict[str, str] = {}
    protocol = True
    for v in failing:
        rs = by_plant[v]
        teacher = rs[0]
        t_value = teacher[f"score_{statistic}"]
        taught = [r for r in rs if r["taught"]]
        winners = [
            r for r in taught
            if r[f"score_{statistic}"] > t_value and np.isfinite(r["p_improvement_ci_low"])
            and r["p_improvement_ci_low"] > 0.5
        ]  # fmt: skip
        if winners:
            w = max(winners, key=lambda r: r[f"score_{statistic}"])
            won[v] = str(w["method"])
            ok = (w["runs"] >= MOONSHOT_SEEDS and teacher["runs"] >= MOONSHOT_SEEDS
                  and w["final_episodes"] >= MOONSHOT_EPISODES)  # fmt: skip
            protocol = protocol and ok
            continue
        t_text = f"the teacher {teacher['method']} has {s} {t_value:.1f} (mean {teacher['teacher_mean']:.1f})"
        if not taught:
            reasons[v] = f"no learner taught by {teacher['method']} ran here; {t_text}"
            continue
        b = max(
            taught, key=lambda r: r[f"score_{statistic}"] if np.isfinite(r[f"score_{statistic}"]) else -np.inf
        )
        why = (
            f"{t_text}; the best taught learner {b['method']} has {s} {b[f'score_{statistic}']:.1f} "
            f"(best checkpoint), P(better than the teacher) = {_fmt_p(b)}"
        )
        if np.isfinite(b.get("env_steps", np.nan)):
            why += f", after {b['env_steps']:,.0f} env steps (median, teacher's included)"
        demos = [r["demo_length"] for r in taught if np.isfinite(r["demo_length"])]
        if demos:
            why += f"; the teacher's prefill demonstrations lasted {np.mean(demos):.1f} steps on average"
        reasons[v] = why
    met = len(won) >= MOONSHOT_PLANTS and protocol
    if not failing:
        text = f"Not applicable: on no plant is the teacher's mean return below {FAILING_TEACHER:g}."
    else:
        head = (
            f"The teacher's mean return is below {FAILING_TEACHER:g} on {len(failing)} plant(s) "
            f"({', '.join(failing)}); a learner taught by it beats it ({s} above, 95% CI of the "
            f"probability of improvement above 0.5) on {len(won)}"
            + (f" ({', '.join(f'{v}: {m}' for v, m in won.items())})" if won else "")
            + f". The target asks for {MOONSHOT_PLANTS} such plants with {MOONSHOT_SEEDS} seeds and "
            f"{MOONSHOT_EPISODES} final episodes: "
        )
        if met:
            verdict = "**met**."
        elif len(won) >= MOONSHOT_PLANTS:
            verdict = (
                "**not met on the target's protocol** (too few seeds or final episodes in these records)."
            )
        else:
            verdict = "**not met**."
        text = head + verdict
    return Moonshot(met, failing, won, protocol, reasons, text)


def _fmt_p(r: Mapping[str, Any]) -> str:
    return stats.Estimate(r["p_improvement"], r["p_improvement_ci_low"], r["p_improvement_ci_high"],
                          int(r["runs"])).format(2)  # fmt: skip
