"""The project report's claims, each tested in its own words and units, and our own questions.

Two tables come out of a study:

- **claims of the project report** (:func:`evaluate_claims`): only what the seed report
  (``shared/seed/``) says, each with its section and its words, tested in the units it was made
  in (its convergence claim is about *training episodes* to its criterion, so that is tested,
  and beside it the step-based and own-step versions);
- **our questions** (:func:`evaluate_questions`): what we ask of the same records (greedy sample
  efficiency to the environment's threshold with the teacher charged, final returns of the last
  and the best checkpoint, beating the teacher).

A comparison of two methods uses the probability of improvement: it holds when its 95% CI lies
above 1/2, does not hold when it lies below, and is inconclusive otherwise. A claim about one
method's level holds when the interval lies on the claimed side. The printed accuracies are
compared with the per-seed range of the method they belong to, recomputed with the report's own
procedure (its "as in the report" methods). Methods with the report's defects on count as
evidence only for the claims about the report's own printed numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import EARLY_EPISODES, Group, StudyAnalysis, metric_values

PRINTED_ACCURACY = {"hill-climbing": 0.7236, "ddqn": 0.8074, "hybrid": 0.8749}
"""The seed report's printed "Overall Model Accuracy Summary" (Appendix 2, console output), per method:
hill climbing only 72.36%, DDQN only 80.74%, DDQN + HC prefill 87.49%."""

HC_THRESHOLD = 180.0
"""The return the seed report's hill climbing is said to reach (section 5.1)."""

HC_TEACHER = "hill-climbing"
"""The teacher of the seed report's hybrid (a method with another teacher is not the report's hybrid)."""


@dataclass(frozen=True)
class ClaimResult:
    """One claim (or question) and what the records say about it."""

    claim: str
    variant: str
    verdict: str
    evidence: str
    estimate: stats.Estimate
    section: str = ""
    """Where the seed report makes it (empty for our questions)."""
    words: str = ""
    """The seed report's own words (a short quote)."""


# --- the comparisons -----------------------------------------------------------------------------


def _compare(
    claim: str,
    x: Group,
    y: Group,
    attr: str,
    key: str | None,
    higher: bool,
    seed: int,
    section: str = "",
    words: str = "",
    solve: bool = False,
    y_attr: str | None = None,
) -> ClaimResult | None:
    a, b = metric_values(x, attr, key), metric_values(y, y_attr or attr, key)
    if np.isnan(a).all() or np.isnan(b).all():
        return None
    est = stats.probability_of_improvement(a, b, seed=seed, higher_is_better=higher)
    verdict = stats.verdict(est)
    note = ""
    if solve:
        sa, sb = int(np.isfinite(a).sum()), int(np.isfinite(b).sum())
        note = f"; solved {sa}/{int((~np.isnan(a)).sum())} vs {sb}/{int((~np.isnan(b)).sum())} seeds"
        if sa == 0 and sb == 0:
            verdict = "inconclusive"
            note += "; neither solved within the budget"
        elif sa == 0:
            verdict = "did not hold"
            note += f"; {x.method} never solved"
    elif attr == "stability":
        na, nb = int((~np.isnan(a)).sum()), int((~np.isnan(b)).sum())
        note = f"; over the seeds that solved before their last evaluation ({na} vs {nb})"
    xn, yn = (
        (x.method, y.method)
        if x.method != y.method
        else (f"{x.method} [{x.variant}]", f"{y.method} [{y.variant}]")
    )
    evidence = f"P({xn} better than {yn}) = {est.format(2)}{note}"
    return ClaimResult(claim, x.variant, verdict, evidence, est, section, words)


def _level(
    claim: str,
    g: Group,
    values: np.ndarray,
    level: float,
    statistic: str,
    seed: int,
    section: str,
    words: str,
) -> ClaimResult | None:
    est = stats.aggregate(values, statistic, seed=seed)
    if not est.n:
        return None
    if np.isfinite(est.low) and est.low >= level:
        verdict = "held"
    elif np.isfinite(est.high) and est.high < level:
        verdict = "did not hold"
    else:
        verdict = "inconclusive"
    evidence = f"{statistic.upper()} over {est.n} seeds: {est.format(1)} (claimed at least {level:g})"
    return ClaimResult(claim, g.variant, verdict, evidence, est, section, words)


def _printed(claim: str, g: Group, printed: float, beside: Sequence[Group], words: str) -> ClaimResult | None:
    """A printed accuracy against the per-seed range of the method it belongs to."""
    x = g.values("overall_accuracy")
    x = x[~np.isnan(x)]
    if not x.size:
        return None
    low, high = float(x.min()), float(x.max())
    verdict = "held" if low <= printed <= high else "did not hold"
    est = stats.Estimate(float(np.median(x)), low, high, int(x.size))
    evidence = (
        f"recomputed as the report does (mean of return / 500 over its training episodes): per-seed "
        f"range {low * 100:.1f}% to {high * 100:.1f}%, median {np.median(x) * 100:.1f}% over {x.size} seeds "
        f"(printed {printed * 100:.2f}%)"
    )
    for other in beside:
        y = other.values("overall_accuracy")
        y = y[~np.isnan(y)]
        if y.size:
            evidence += f"; corrected {other.method}: {y.min() * 100:.1f}% to {y.max() * 100:.1f}%"
    return ClaimResult(claim, g.variant, verdict, evidence, est, "Appendix 2 (console output)", words)


# --- claims of the seed report ------------------------------------------------------------------


_CONVERGE = (
    "5.3 DDQN + Hill Climbing Pre-fill",
    'faster and often more stable convergence to the "solved" state (average reward >= 195)',
)
_ASCENT = (
    "5.3 DDQN + Hill Climbing Pre-fill",
    "a significantly faster ascent in total reward and accuracy during the initial training phases "
    "compared to the plain DDQN",
)
_STABLE = (
    "5 Comparison with Existing Models: Enhanced Stability",
    "the Hill Climbing pre-fill contributes to a more stable training process",
)
_HC_180 = (
    "5.1 Hill Climbing Only",
    "frequently reaching and occasionally surpassing the set threshold of 180",
)
_HC_MAX = (
    "5.1 Hill Climbing Only, Limitations",
    "struggles to achieve maximum possible rewards consistently compared to deep learning methods",
)
_DOUBLE = (
    "5 Comparison with Existing Models: Enhanced Stability",
    "Double DQN (which inherently improves stability over traditional DQN by decoupling target value "
    "estimation)",
)
_SHAPING = (
    "1 Contributions: Effective Custom Reward Shaping",
    "engineered to accelerate the convergence speed of the learning agents and significantly enhance "
    "the stability of the training process",
)


def evaluate_claims(analysis: StudyAnalysis, seed: int = 0) -> list[ClaimResult]:
    """Test the seed report's claims wherever the study has the methods they are about."""
    out: list[ClaimResult | None] = []
    st = analysis.statistic
    for variant in analysis.variants:
        out.extend(_shaping_claims(analysis, variant, seed))
        if _shaped(analysis, variant):
            continue  # the report's comparisons are about its unshaped setup
        # the report's hybrid is DDQN with a hill-climbing prefill: other teachers are our questions
        hybrids = [g for g in analysis.by_role("hybrid", variant) if g.teacher == HC_TEACHER]
        ddqns = analysis.by_role("ddqn", variant)
        dqns = analysis.by_role("dqn", variant)
        hcs = analysis.by_role("hill-climbing", variant)
        for x in hybrids:
            for y in ddqns:
                sec, words = _CONVERGE
                for key, unit in (("episodes", "training episodes"), ("steps", "env steps, teacher charged"),
                                  ("own_steps", "own env steps")):  # fmt: skip
                    text = (
                        f"{x.method} reaches the report's solved criterion (195) in fewer {unit} "
                        f"than {y.method}"
                    )
                    out.append(_compare(text, x, y, "train_solve", key, False, seed, sec, words, solve=True))
                sec, words = _ASCENT
                text = (
                    f"{x.method} has a higher mean training return over the first {EARLY_EPISODES} "
                    f"episodes than {y.method}"
                )
                out.append(_compare(text, x, y, "early_return", None, True, seed, sec, words))
                sec, words = _STABLE
                text = f"{x.method} is more stable than {y.method} (greedy evaluations after the first solve)"
                out.append(_compare(text, x, y, "stability", None, True, seed, sec, words))
        for x in ddqns:
            for y in dqns:
                sec, words = _DOUBLE
                text = f"{x.method} (Double DQN) is more stable than {y.method} (DQN) after the first solve"
                out.append(_compare(text, x, y, "stability", None, True, seed, sec, words))
                text = f"{x.method} (Double DQN) ends closer to its best than {y.method} (best - last gap)"
                out.append(_compare(text, x, y, "best_last_gap", None, False, seed, sec, words))
        for g in [g for g in hcs if g.on_report_setup]:
            sec, words = _HC_180
            text = (
                f"{g.method} (hill climbing) learns a policy reaching {HC_THRESHOLD:g} (final greedy return)"
            )
            out.append(_level(text, g, g.values("final_return"), HC_THRESHOLD, st, seed, sec, words))
            for y in ddqns:
                sec, words = _HC_MAX
                text = (
                    f"{y.method} reaches the maximum return (500) consistently more often than {g.method} "
                    "(share of final episodes at 500)"
                )
                out.append(_compare(text, y, g, "share_at_max", None, True, seed, sec, words))
    out.extend(_printed_accuracies(analysis))
    return [c for c in out if c is not None]


def _shaped(analysis: StudyAnalysis, variant: str) -> bool:
    return any(g.shaping for g in analysis.groups if g.variant == variant)


def _shaping_claims(analysis: StudyAnalysis, variant: str, seed: int) -> list[ClaimResult | None]:
    """Each shaped variant against the unshaped one, per learner: convergence speed and stability."""
    out: list[ClaimResult | None] = []
    shaped = [g for g in analysis.groups if g.variant == variant and g.trained and g.shaping]
    sec, words = _SHAPING
    for x in shaped:
        y = next(
            (g for g in analysis.groups if g.method == x.method and g.trained and not g.shaping
             and g.task == x.task),
            None,
        )  # fmt: skip
        if y is None:
            continue
        name = f"{x.method} with {x.shaping} shaping"
        for attr, key, higher, what in (
            ("greedy", "steps", False, "reaches the greedy threshold in fewer env steps"),
            ("auc", None, True, "has a larger area under the greedy curve"),
            ("stability", None, True, "is more stable after the first solve"),
        ):
            text = f"{name} {what} than without shaping ({y.variant})"
            res = _compare(text, x, y, attr, key, higher, seed, sec, words, solve=attr == "greedy")
            out.append(res)
    return out


def _printed_accuracies(analysis: StudyAnalysis) -> list[ClaimResult | None]:
    out: list[ClaimResult | None] = []
    for variant in analysis.variants:
        for role, printed in PRINTED_ACCURACY.items():
            mine = [g for g in analysis.by_role(role, variant, as_in_report=True) if g.on_report_setup]
            for g in [g for g in mine if role != "hybrid" or g.teacher == HC_TEACHER]:
                beside = [c for c in analysis.by_role(role, variant) if c.on_report_setup]
                label = {"hill-climbing": "Hill Climbing Only", "ddqn": "DDQN Only (no HC)",
                         "hybrid": "DDQN + HC Prefill"}[role]  # fmt: skip
                text = f"{g.method}'s overall training accuracy is {printed * 100:.2f}%"
                out.append(_printed(text, g, printed, beside, f"{label} Accuracy : {printed * 100:.2f}%"))
    return out


# --- our questions ------------------------------------------------------------------------------


def evaluate_questions(analysis: StudyAnalysis, seed: int = 0) -> list[ClaimResult]:
    """Our questions of the same records: greedy sample efficiency, final returns, beating the teacher."""
    out: list[ClaimResult | None] = []
    for variant in analysis.variants:
        hybrids = analysis.by_role("hybrid", variant)
        ddqns = analysis.by_role("ddqn", variant)
        for x in hybrids:
            for y in ddqns:
                thr = x.task.threshold if x.task else float("nan")
                for key, unit in (("steps", "env steps, teacher charged"), ("own_steps", "own env steps")):
                    text = f"{x.method} reaches greedy {thr:g} in fewer {unit} than {y.method}"
                    out.append(_compare(text, x, y, "greedy", key, False, seed, solve=True))
                text = (
                    f"{x.method} has a larger area under the greedy curve than {y.method} (teacher charged)"
                )
                out.append(_compare(text, x, y, "auc", None, True, seed))
                for attr, which in (("final_return", "last"), ("final_best_return", "best")):
                    text = (
                        f"{x.method} ends with a higher final greedy return than {y.method} "
                        f"({which} checkpoint)"
                    )
                    out.append(_compare(text, x, y, attr, None, True, seed))
        controllers = {
            g.metrics[0].run.trainer: g for g in analysis.by_role("controller", variant) if g.metrics
        }
        for x in hybrids:
            y = controllers.get(x.teacher) if x.teacher else None
            if y is None:
                continue
            for attr, which in (("final_best_return", "best"), ("final_return", "last")):
                text = (
                    f"{x.method} surpasses its teacher {y.method} (final greedy return, {which} checkpoint)"
                )
                # a controller has one policy: its final return is compared with either checkpoint
                out.append(_compare(text, x, y, attr, None, True, seed, y_attr="final_return"))
    return [c for c in out if c is not None]
