"""Who wins on each plant: the teacher controller, the other controllers and the learners.

A study *has a teacher* when one of its teacher-assisted learners (a hybrid) names as its teacher
a policy that a controller method of the study also runs (``teacher = "lqr"`` beside a method
with ``policy = "lqr"``). For every variant (plant) where that controller ran,
:func:`teacher_rows` scores every method on the plant:

- controllers by their final return (one policy: no checkpoints);
- learners trained on the plant by their last checkpoint and their best one (selected on the
  periodic evaluations, scored on the same final episodes);
- learners trained on a variant without the teacher (e.g. a domain-randomised one) by their last
  checkpoint evaluated under an evaluation condition named like the plant (conditions are
  evaluated with the last checkpoint only; it stands for both checkpoints).

Each row has the statistic across seeds with its 95% CI on the last checkpoint and on the best,
the margin over the teacher and the probability of improvement over the teacher with its CI, at
each checkpoint. A taught row is also set beside the plant's untaught learner (plain DDQN trained
on the plant: did the teaching matter?) and its best controller (the controller method with the
highest statistic there, the teacher included), with P(taught better) and its CI.

:func:`beat_the_teacher` tests the beat-the-teacher target on these rows, on the last checkpoint
(what training ends with: it leads) and on the best: on at least two plants where the teacher's mean return is
below 300, a learner taught by it ends with a statistic above the teacher's and the 95% CI of its
probability of improvement above 0.5. It says which failing plants a taught learner was tried on
and which not; :func:`win_lines` gives each win with the two comparisons.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import Group, StudyAnalysis
from cartpole_lab.report.formatting import format_probability
from cartpole_lab.report.loader import OWN_CONDITION

FAILING_TEACHER = 300.0
"""A plant where the teacher's mean return is below this is one where the teacher fails."""

TARGET_PLANTS = 2
"""Plants where the teacher fails that the beat-the-teacher target asks a taught learner to win on."""

TARGET_SEEDS = 10
TARGET_EPISODES = 100
"""The beat-the-teacher target's protocol: seeds per method and final episodes per run."""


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
    out = [
        PlantEntry(
            teacher.method,
            "teacher",
            "",
            teacher.values("final_return"),
            teacher.values("final_return"),
            group=teacher,
        )
    ]
    for g in analysis.groups:
        if g.variant != variant or g is teacher or not g.metrics:
            continue
        if g.role == "controller":
            x = g.values("final_return")
            out.append(PlantEntry(g.method, "controller", "", x, x, group=g))
        elif g.trained:
            taught = g.role == "hybrid" and g.teacher == policy
            out.append(
                PlantEntry(
                    g.method,
                    g.role,
                    variant,
                    g.values("final_best_return"),
                    g.values("final_return"),
                    taught,
                    g,
                    checkpoint="best",
                )
            )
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


def _untaught(entries: Sequence[PlantEntry], variant: str) -> PlantEntry | None:
    """The untaught learner of a plant: the first plain DDQN trained on it, else the first other
    learner trained on it without a teacher (``None``: none)."""
    own = [
        e for e in entries if e.trained_on == variant and e.role not in ("teacher", "controller", "hybrid")
    ]
    return next((e for e in own if e.role == "ddqn"), own[0] if own else None)


def _best_controller(scored: Sequence[tuple[PlantEntry, Any, Any, Any, Any]]) -> PlantEntry | None:
    """The controller (the teacher included) with the highest statistic on the plant."""
    controllers = [
        scored_entry
        for scored_entry in scored
        if scored_entry[0].role in ("teacher", "controller") and np.isfinite(scored_entry[1].value)
    ]
    return max(controllers, key=lambda scored_entry: scored_entry[1].value)[0] if controllers else None


def _ci(prefix: str, est: stats.Estimate) -> dict[str, float]:
    return {prefix: est.value, f"{prefix}_ci_low": est.low, f"{prefix}_ci_high": est.high}


NAN_ESTIMATE = stats.Estimate(np.nan, np.nan, np.nan, 0)


def teacher_rows(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """The "who wins" table: one row per method and plant (see the module docstring).

    Columns: ``variant``, ``method``, ``role`` (``teacher``, ``controller``, ``ddqn``, ``hybrid``,
    ...), ``trained_on``, ``taught`` (by this plant's teacher), ``runs``, ``final_episodes`` /
    ``final_episodes_last`` (per run, fewest), ``teacher``, ``teacher_mean`` (the teacher's mean
    return over its seeds), ``demo_length`` (a prefill's mean demonstration length, teacher steps
    per episode), ``env_steps`` (a learner's median training budget spent, teacher steps included).

    Per checkpoint, the **last** (``last_<st>`` + CI, ``margin_last``, ``p_improvement_last`` + CI,
    ``verdict_last``, ``winner``: highest last on the plant) and the **best** (``score_<st>`` + CI:
    the best checkpoint of a learner trained on the plant, otherwise as the last; ``margin``,
    ``p_improvement`` + CI, ``verdict``, ``winner_best``). Margins are over the teacher's statistic,
    P is the probability that a run of the method scores above a run of the teacher.

    Taught rows also have the two comparisons that say whether the teaching is what wins, at each
    checkpoint (``_last`` suffix: the last; none: the best): ``untaught`` (the plant's untaught
    learner, :func:`_untaught`), ``untaught_score_<st>`` / ``untaught_last_<st>``,
    ``p_vs_untaught`` / ``p_vs_untaught_last`` (+ CI: P(taught better than untaught));
    ``best_controller`` (the controller with the highest statistic on the plant, the teacher
    included), ``best_controller_<st>``, ``p_vs_controller`` / ``p_vs_controller_last`` (+ CI).
    """
    statistic = analysis.statistic
    rows: list[dict[str, Any]] = []
    for variant in analysis.variants:
        entries = plant_entries(analysis, variant)
        if not entries:
            continue
        teacher = entries[0]
        t_est = stats.aggregate(teacher.score, statistic, seed=seed)
        scored = []
        for e in entries:
            score = stats.aggregate(e.score, statistic, seed=seed)
            last = stats.aggregate(e.last, statistic, seed=seed)
            if e is teacher:
                poi = poi_last = NAN_ESTIMATE
            else:
                poi = stats.probability_of_improvement(e.score, teacher.score, seed=seed)
                poi_last = stats.probability_of_improvement(e.last, teacher.score, seed=seed)
            scored.append((e, score, last, poi, poi_last))
        finite = [entry for entry in scored if np.isfinite(entry[2].value)]
        best_last = max(finite, key=lambda entry: entry[2].value, default=None)
        finite = [entry for entry in scored if np.isfinite(entry[1].value)]
        best_best = max(finite, key=lambda entry: entry[1].value, default=None)
        untaught = _untaught(entries, variant)
        controller = _best_controller(scored)
        by_entry = {id(entry[0]): entry for entry in scored}
        for e, score, last, poi, poi_last in scored:
            row: dict[str, Any] = {
                "variant": variant,
                "method": e.method,
                "role": e.role,
                "trained_on": e.trained_on,
                "taught": e.taught,
                "runs": score.n,
                "final_episodes": _final_episodes(e, e.checkpoint),
                "final_episodes_last": _final_episodes(e, "last"),
                **_ci(f"score_{statistic}", score),
                **_ci(f"last_{statistic}", last),
                "teacher": teacher.method,
                "teacher_mean": float(np.nanmean(teacher.score)) if teacher.score.size else np.nan,
                "margin": score.value - t_est.value,
                "margin_last": last.value - t_est.value,
                **_ci("p_improvement", poi),
                **_ci("p_improvement_last", poi_last),
                "verdict": "" if e is teacher else stats.verdict(poi),
                "verdict_last": "" if e is teacher else stats.verdict(poi_last),
                "winner": best_last is not None and e is best_last[0],
                "winner_best": best_best is not None and e is best_best[0],
                "demo_length": _demo_length(e.group) if e.taught else np.nan,
                "env_steps": _env_steps(e.group) if e.role not in ("teacher", "controller") else np.nan,
            }
            row.update(_comparisons(e, untaught, controller, by_entry, statistic, seed))
            rows.append(row)
    return rows


def _comparisons(
    e: PlantEntry,
    untaught: PlantEntry | None,
    controller: PlantEntry | None,
    by_entry: Mapping[int, tuple[PlantEntry, Any, Any, Any, Any]],
    statistic: str,
    seed: int,
) -> dict[str, Any]:
    """A taught row's comparisons with the untaught learner and the best controller (NaN / ``""``
    for the other rows and where the plant has no such method)."""
    out: dict[str, Any] = {"untaught": "", "best_controller": ""}
    u = by_entry[id(untaught)] if e.taught and untaught is not None else None
    c = by_entry[id(controller)] if e.taught and controller is not None else None
    out["untaught"] = u[0].method if u else ""
    out[f"untaught_score_{statistic}"] = u[1].value if u else np.nan
    out[f"untaught_last_{statistic}"] = u[2].value if u else np.nan
    pu = stats.probability_of_improvement(e.score, u[0].score, seed=seed) if u else NAN_ESTIMATE
    pu_last = stats.probability_of_improvement(e.last, u[0].last, seed=seed) if u else NAN_ESTIMATE
    out.update(_ci("p_vs_untaught", pu))
    out.update(_ci("p_vs_untaught_last", pu_last))
    out["best_controller"] = c[0].method if c else ""
    out[f"best_controller_{statistic}"] = c[1].value if c else np.nan
    pc = stats.probability_of_improvement(e.score, c[0].score, seed=seed) if c else NAN_ESTIMATE
    pc_last = stats.probability_of_improvement(e.last, c[0].score, seed=seed) if c else NAN_ESTIMATE
    out.update(_ci("p_vs_controller", pc))
    out.update(_ci("p_vs_controller_last", pc_last))
    return out


def _env_steps(g: Group | None) -> float:
    """Median over seeds of a learner's training budget spent (env steps, teacher's included)."""
    steps = [float(m.run.train_steps[-1]) for m in (g.metrics if g else []) if m.run.train_steps.size]
    return float(np.median(steps)) if steps else np.nan


def _final_episodes(e: PlantEntry, checkpoint: str) -> int:
    """Final episodes per run behind the entry's ``checkpoint`` (the fewest over its runs; 0 if
    unknown)."""
    if e.group is None:
        return 0
    counts = []
    for m in e.group.metrics:
        source = m.run.final_best if checkpoint == "best" else m.run.final
        cols = source.get(e.condition) or {}
        if "return" in cols:
            counts.append(int(cols["return"].size))
    return min(counts) if counts else 0


CHECKPOINTS = ("last", "best")
"""The checkpoints the beat-the-teacher target is answered on, the last first (what training ends
with)."""


def _columns(checkpoint: str, statistic: str) -> dict[str, str]:
    """The row columns of one checkpoint (see :func:`teacher_rows`)."""
    if checkpoint == "last":
        value, p, untaught, episodes = f"last_{statistic}", "p_improvement_last", "untaught_last", "_last"
        p_untaught, p_controller = "p_vs_untaught_last", "p_vs_controller_last"
    else:
        value, p, untaught, episodes = f"score_{statistic}", "p_improvement", "untaught_score", ""
        p_untaught, p_controller = "p_vs_untaught", "p_vs_controller"
    return {
        "value": value,
        "p": p,
        "untaught": f"{untaught}_{statistic}",
        "p_untaught": p_untaught,
        "p_controller": p_controller,
        "episodes": f"final_episodes{episodes}",
    }


def _p(r: Mapping[str, Any], key: str) -> dict[str, float]:
    return {key: r[key], f"{key}_ci_low": r[f"{key}_ci_low"], f"{key}_ci_high": r[f"{key}_ci_high"]}


def _finite(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) and np.isfinite(x) else -np.inf


@dataclass(frozen=True)
class BeatTheTeacher:
    """The beat-the-teacher target on a study's records, on the last checkpoint and on the best: on at
    least :data:`TARGET_PLANTS` plants where the teacher fails, a learner taught by it ends above it."""

    met_last: bool
    """The target as stated (its protocol included: 10 seeds, 100 final episodes), last checkpoint."""
    met_best: bool
    """The same on the best checkpoint (selected on the periodic evaluations)."""
    plants: list[str]
    """Plants where the teacher's mean return is below :data:`FAILING_TEACHER`."""
    tried: list[str]
    """Those of :attr:`plants` where a learner taught by the teacher ran."""
    not_tried: list[str]
    """Those where none did."""
    won_last: dict[str, str]
    """Plant -> taught learner that beats the teacher there on the last checkpoint (statistic above,
    P CI above 0.5)."""
    won_best: dict[str, str]
    """The same on the best checkpoint."""
    protocol_last: bool
    protocol_best: bool
    """Whether the winning rows have the target's seeds and final episodes."""
    failing_plants: list[dict[str, Any]]
    """Per plant of :attr:`plants`: the teacher, the best controller and, per checkpoint (``last``,
    ``best``), the best taught learner with its P over the teacher, whether it won, the untaught
    learner and P(taught better than untaught), P(taught better than the best controller)."""
    reasons: dict[str, str]
    """Plant -> why no taught learner beats the teacher there on the last checkpoint (measured)."""
    text: str

    def digest(self) -> dict[str, Any]:
        """``report.json``'s ``beat_the_teacher``."""
        keys = (
            "met_last",
            "met_best",
            "plants",
            "tried",
            "not_tried",
            "won_last",
            "won_best",
            "protocol_last",
            "protocol_best",
            "failing_plants",
            "text",
        )
        return {k: getattr(self, k) for k in keys}


def _plant_checkpoint(rs: Sequence[Mapping[str, Any]], checkpoint: str, statistic: str) -> dict[str, Any]:
    """One failing plant at one checkpoint: its best taught learner (a winner first), whether it
    beats the teacher, the protocol and the two comparisons."""
    c = _columns(checkpoint, statistic)
    teacher = rs[0]
    t_value = teacher[f"score_{statistic}"]
    taught = [r for r in rs if r["taught"]]
    winners = [
        r
        for r in taught
        if r[c["value"]] > t_value and np.isfinite(r[f"{c['p']}_ci_low"]) and r[f"{c['p']}_ci_low"] > 0.5
    ]
    pool = winners or taught
    if not pool:
        return {"learner": "", "won": False}
    best = max(pool, key=lambda r: _finite(r[c["value"]]))
    protocol = (
        best["runs"] >= TARGET_SEEDS
        and teacher["runs"] >= TARGET_SEEDS
        and best[c["episodes"]] >= TARGET_EPISODES
    )
    return {
        "learner": str(best["method"]),
        "learner_score": best[c["value"]],
        **{k.replace(c["p"], "p_improvement"): v for k, v in _p(best, c["p"]).items()},
        "won": bool(winners),
        "protocol": bool(protocol),
        "env_steps": best.get("env_steps", np.nan),
        "untaught": str(best.get("untaught", "")),
        "untaught_score": best.get(c["untaught"], np.nan),
        **{k.replace(c["p_untaught"], "p_vs_untaught"): v for k, v in _p(best, c["p_untaught"]).items()},
        "best_controller": str(best.get("best_controller", "")),
        "best_controller_score": best.get(f"best_controller_{statistic}", np.nan),
        **{
            k.replace(c["p_controller"], "p_vs_controller"): v for k, v in _p(best, c["p_controller"]).items()
        },
    }


def beat_the_teacher(rows: Sequence[Mapping[str, Any]], statistic: str = "iqm") -> BeatTheTeacher:
    """Test the beat-the-teacher target on :func:`teacher_rows`'s rows, on the last checkpoint and the
    best."""
    label = statistic.upper()
    by_plant: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_plant.setdefault(str(r["variant"]), []).append(r)
    failing = [v for v, rs in by_plant.items() if rs[0]["teacher_mean"] < FAILING_TEACHER]
    tried = [v for v in failing if any(r["taught"] for r in by_plant[v])]
    not_tried = [v for v in failing if v not in tried]
    plants: list[dict[str, Any]] = []
    won: dict[str, dict[str, str]] = {k: {} for k in CHECKPOINTS}
    protocol = dict.fromkeys(CHECKPOINTS, True)
    reasons: dict[str, str] = {}
    for v in failing:
        rs = by_plant[v]
        teacher = rs[0]
        controllers = [r for r in rs if r["role"] in ("teacher", "controller")]
        ctrl = max(controllers, key=lambda r: _finite(r[f"score_{statistic}"]))
        entry: dict[str, Any] = {
            "plant": v,
            "teacher": str(teacher["method"]),
            "teacher_score": teacher[f"score_{statistic}"],
            "teacher_mean": teacher["teacher_mean"],
            "tried": v in tried,
            "best_controller": str(ctrl["method"]),
            "best_controller_score": ctrl[f"score_{statistic}"],
        }
        for checkpoint in CHECKPOINTS:
            at = _plant_checkpoint(rs, checkpoint, statistic)
            entry[checkpoint] = at
            if at["won"]:
                won[checkpoint][v] = at["learner"]
                protocol[checkpoint] = protocol[checkpoint] and at["protocol"]
        plants.append(entry)
        t_text = (
            f"the teacher {teacher['method']} has {label} {entry['teacher_score']:.1f} "
            f"(mean {teacher['teacher_mean']:.1f})"
        )
        if v not in tried:
            reasons[v] = f"no learner taught by {teacher['method']} ran here; {t_text}"
        elif not entry["last"]["won"]:
            last, best = entry["last"], entry["best"]
            why = (
                f"{t_text}; the best taught learner {last['learner']} has {label} "
                f"{last['learner_score']:.1f} on the last checkpoint, P(better than the teacher) = "
                f"{format_probability(last, 'p_improvement')}"
            )
            if np.isfinite(last.get("env_steps", np.nan)):
                why += f", after {last['env_steps']:,.0f} env steps (median, teacher's included)"
            why += (
                f"; on the best checkpoint {best['learner']} "
                + ("beats it" if best["won"] else "does not")
                + f" ({label} {best['learner_score']:.1f}, P = {format_probability(best, 'p_improvement')})"
            )
            demos = [r["demo_length"] for r in rs if r["taught"] and np.isfinite(r["demo_length"])]
            if demos:
                why += f"; the teacher's prefill demonstrations lasted {np.mean(demos):.1f} steps on average"
            reasons[v] = why
    met = {k: len(won[k]) >= TARGET_PLANTS and protocol[k] for k in CHECKPOINTS}
    text = _beat_the_teacher_text(failing, tried, not_tried, won, met, label)
    return BeatTheTeacher(
        met["last"],
        met["best"],
        failing,
        tried,
        not_tried,
        won["last"],
        won["best"],
        protocol["last"],
        protocol["best"],
        plants,
        reasons,
        text,
    )


def _beat_the_teacher_text(
    failing: Sequence[str],
    tried: Sequence[str],
    not_tried: Sequence[str],
    won: Mapping[str, Mapping[str, str]],
    met: Mapping[str, bool],
    label: str,
) -> str:
    if not failing:
        return f"Not applicable: on no plant is the teacher's mean return below {FAILING_TEACHER:g}."
    head = (
        f"The teacher's mean return is below {FAILING_TEACHER:g} on {len(failing)} plant(s) "
        f"({', '.join(failing)}); a learner taught by it was tried on {len(tried)} of them"
        + (f" (not tried: {', '.join(not_tried)})" if not_tried else "")
        + f". A taught learner beats the teacher ({label} above, 95% CI of the probability of improvement "
        "above 0.5) "
    )
    parts = []
    for k in CHECKPOINTS:
        names = f" ({', '.join(f'{v}: {m}' for v, m in won[k].items())})" if won[k] else ""
        parts.append(f"on the {k} checkpoint on {len(won[k])} of {len(tried)} tried{names}")
    head += ", ".join(parts) + (
        f". The target asks for {TARGET_PLANTS} such plants with {TARGET_SEEDS} seeds and "
        f"{TARGET_EPISODES} final episodes: "
    )
    verdicts = []
    for k in CHECKPOINTS:
        if met[k]:
            v = "**met**"
        elif len(won[k]) >= TARGET_PLANTS:
            v = "**not met on the target's protocol** (too few seeds or final episodes in these records)"
        else:
            v = "**not met**"
        verdicts.append(f"on the {k} checkpoint {v}")
    text = head + ", ".join(verdicts) + "."
    if met["best"] and not met["last"]:
        text += " The best-checkpoint result does not hold for the policy training ends with."
    return text


def win_lines(answer: BeatTheTeacher, statistic: str = "iqm") -> list[str]:
    """One line per plant and checkpoint where a taught learner beats the teacher, with the untaught
    learner and the best controller beside it (did the teaching matter? is a controller better?)."""
    label = statistic.upper()
    out = []
    for p in answer.failing_plants:
        for k in CHECKPOINTS:
            at = p.get(k) or {}
            if not at.get("won"):
                continue
            line = (
                f"{p['plant']}, {k} checkpoint: {at['learner']} {label} {at['learner_score']:.1f} "
                f"against the teacher {p['teacher']}'s {p['teacher_score']:.1f}, P(better than the "
                f"teacher) = {format_probability(at, 'p_improvement')}"
            )
            if at.get("untaught"):
                line += (
                    f"; untaught {at['untaught']} {label} {at['untaught_score']:.1f}, P(taught better than "
                    f"untaught) = {format_probability(at, 'p_vs_untaught')} ({_teaching(at)})"
                )
            else:
                line += "; no untaught learner on this plant"
            if at.get("best_controller"):
                line += (
                    f"; best controller {at['best_controller']} {label} {at['best_controller_score']:.1f}, "
                    f"P(taught better than {at['best_controller']}) = "
                    f"{format_probability(at, 'p_vs_controller')}"
                )
            out.append(line)
    return out


def _teaching(at: Mapping[str, Any]) -> str:
    """What P(taught better than untaught) says about the teaching."""
    verdict = stats.verdict(
        stats.Estimate(at["p_vs_untaught"], at["p_vs_untaught_ci_low"], at["p_vs_untaught_ci_high"], 0)
    )
    return {
        "held": "the teaching helped",
        "did not hold": "the untaught learner is better",
        "inconclusive": "no clear difference: the teaching may not be what wins",
    }[verdict]
