"""The project report's claims, each tested in its own words and units, and our own questions.

Two tables come out of a study:

- **claims of the project report** (:func:`evaluate_claims`): only what the seed report
  (``shared/seed/``) says, each with its section and its words, tested in the units it was made
  in, and only on **the seed report's own methods on its set-up** (:func:`is_seed_report_method`,
  :func:`on_seed_report_setup`): its hill climbing, its DDQN (and the plain DQN it compares it
  with), its hybrid (DDQN whose replay memory is prefilled by its hill climbing), with its
  hyper-parameters, on CartPole-v1;
- **our questions** (:func:`evaluate_questions`): what we ask of the same records (greedy sample
  efficiency to the environment's threshold with the teacher charged, area under the greedy curve,
  stability, final returns of the last and the best checkpoint, beating the teacher, the
  exploratory shapings), on any method.

A comparison of two methods uses the probability of improvement (PoI) over every seed of each
(a seed that never solved counts as the worst: steps ``inf``, stability 0): it holds when its 95%
bootstrap CI lies above 1/2, does not hold when it lies below, and is inconclusive otherwise. Its
p-value is the two-sided Mann-Whitney U test's (the PoI is that test's statistic over
``n_x * n_y``). A claim about one method's level holds when the CI of the statistic lies at or
above the level; its p-value is the two-sided Wilcoxon signed-rank test of the per-seed values
against the level. Each table is one family: :func:`correct` applies the Holm step-down correction
at family-wise level :data:`ALPHA`, and a verdict stays "held" / "did not hold" only where the
Holm-adjusted p-value is below it (the uncorrected verdict is kept beside it). The printed
accuracies are compared with a per-seed range, not tested: they have no p-value and stay outside
the family.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as scipy_stats

from cartpole_lab.agents.config import DDQNConfig, HillClimbingConfig
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.report import stats
from cartpole_lab.report.analysis import DEFECT_FLAGS, EARLY_EPISODES, Group, StudyAnalysis, metric_values

PRINTED_ACCURACY = {"hill-climbing": 0.7236, "ddqn": 0.8074, "hybrid": 0.8749}
"""The seed report's printed "Overall Model Accuracy Summary" (Appendix 2, console output), per method:
hill climbing only 72.36%, DDQN only 80.74%, DDQN + HC prefill 87.49%."""

HC_THRESHOLD = 180.0
"""The return the seed report's hill climbing is said to reach (section 5.1; its code's ``threshold``)."""

HC_FREQUENTLY = 0.5
"""Our reading of "frequently reaching ... 180": at least this share of the training episodes."""

HC_TEACHER = "hill-climbing"
"""The teacher of the seed report's hybrid (a method with another teacher is not the report's hybrid)."""

ALPHA = 0.05
"""Family-wise level of the Holm correction applied to each claims and questions table."""

CORRECTION = "Holm"
"""The multiple-comparison correction (Holm-Bonferroni step-down)."""

SEED_REPORT_PRESET = "seed-report"
"""The DDQN preset whose values are the seed report's (the ``DDQNConfig`` defaults)."""

SEED_REPORT_ENVS = ("CartPole-v1", "cartpole_lab/Balance-v0")
"""The seed report's environment (``cartpole_lab/Balance-v0`` is CartPole-v1 on the shared model)."""

NOT_THE_METHOD = frozenset(
    {
        *DEFECT_FLAGS,  # the report's defects: on ("as in the report") or fixed, still its method
        "stop_on_solved",  # the stopping rule and what it tests: a protocol choice of the study
        "solved_threshold",
        "solved_window",
        "episodes",  # budgets: the study's
        "max_env_steps",
        "prefill_episodes",
        "eval_every",  # the evaluation protocol: the study's
        "eval_every_steps",
        "eval_episodes",
        "eval_seed",
        "eval_stop_threshold",
        "final_eval",
        "on_divergence",
        "device",  # where it runs
        "num_threads",
    }
)
"""Method options that do not change which algorithm and hyper-parameters run (any value allowed)."""


# --- which methods are the seed report's --------------------------------------------------------

_HC_VALUES = HillClimbingConfig().to_dict()
_DDQN_VALUES = DDQNConfig().to_dict()


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return bool(a is b or a == b)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return bool(a == b)


def _report_values(options: Mapping[str, Any], values: Mapping[str, Any]) -> bool:
    """Whether every option that changes the method is a field of the config at the report's value."""
    return all(
        key in NOT_THE_METHOD or (key in values and _same(value, values[key]))
        for key, value in options.items()
    )


def is_seed_report_method(g: Group) -> bool:
    """Whether a group runs one of the seed report's own methods, with its hyper-parameters.

    The rule: the trainer is ``hill-climbing`` or ``ddqn`` and every option the method sets is
    either the seed report's value (the defaults of ``HillClimbingConfig`` / ``DDQNConfig``, which
    are its values; ``preset = "seed-report"`` is the same) or one of :data:`NOT_THE_METHOD`
    (its defects switched on or fixed, budgets, stopping rule, evaluation protocol, device). A
    ``ddqn`` method is the report's DDQN; with ``double = false`` it is the traditional DQN the
    report compares DDQN with; with ``teacher = "hill-climbing"`` and ``prefill_episodes > 0`` (and
    nothing else from a teacher) it is the report's hybrid, whose hill-climbing teacher must follow
    the same rule (``teacher_options``). Any other option (a preset such as ``dqfd`` or
    ``stable``, another teacher, pretraining, a demonstration buffer, guided starts, another
    epsilon schedule, ...) makes it a method of ours.
    """
    if not g.metrics:
        return False
    run = g.metrics[0].run
    options = dict(run.options)
    if g.role == "hill-climbing":
        return run.trainer == "hill-climbing" and _report_values(options, _HC_VALUES)
    if g.role not in ("ddqn", "dqn", "hybrid") or run.trainer != "ddqn":
        return False
    if options.pop("preset", SEED_REPORT_PRESET) != SEED_REPORT_PRESET:
        return False
    if g.role == "dqn":
        options.pop("double", None)
    if g.role == "hybrid":
        teacher = options.pop("teacher", None)
        teacher_options = options.pop("teacher_options", None) or {}
        if teacher != HC_TEACHER or options.pop("prefill_teacher", HC_TEACHER) != HC_TEACHER:
            return False
        if not options.get("prefill_episodes") or not isinstance(teacher_options, Mapping):
            return False
        if not _report_values(teacher_options, _HC_VALUES):
            return False
    elif "teacher" in options or "teacher_options" in options:
        return False
    return _report_values(options, _DDQN_VALUES)


def on_seed_report_setup(g: Group, shaping_allowed: bool = False) -> bool:
    """Whether a group runs on the seed report's set-up: CartPole-v1 (or its twin on the shared
    model), nominal parameters, no disturbances or other env options, no reward shaping (unless
    ``shaping_allowed``: the shaping claim). Records without an env description count as on it."""
    if not g.metrics:
        return False
    config = g.metrics[0].run.config
    if g.shaping and not shaping_allowed:
        return False
    env = config.get("env")
    if not isinstance(env, Mapping):
        return True
    nominal = CartPoleParams().to_dict()
    return (
        env.get("id") in SEED_REPORT_ENVS
        and dict(env.get("params") or nominal) == nominal
        and not env.get("options")
    )


def _the_reports(g: Group, shaping_allowed: bool = False) -> bool:
    return is_seed_report_method(g) and on_seed_report_setup(g, shaping_allowed)


# --- results, p-values and the correction -------------------------------------------------------


@dataclass(frozen=True)
class ClaimResult:
    """One claim (or question) and what the records say about it."""

    claim: str
    variant: str
    verdict: str
    """After the multiple-comparison correction (:func:`correct`); before it until corrected."""
    evidence: str
    estimate: stats.Estimate
    section: str = ""
    """Where the seed report makes it (empty for our questions)."""
    words: str = ""
    """The seed report's own words (a short quote)."""
    n_x: int = 0
    """Seeds (complete runs) of the method the claim is about, every one of them compared."""
    n_y: int = 0
    """Seeds of the method it is compared with (0: a level claim about one method)."""
    test: str = ""
    """The test behind ``p_value`` (empty: not a test, outside the family)."""
    p_value: float = math.nan
    """Two-sided p-value before the correction (NaN: outside the family)."""
    p_holm: float = math.nan
    """Holm-adjusted p-value over the table's family (NaN: outside the family)."""
    verdict_uncorrected: str = ""
    """The verdict from the 95% CI alone (set by :func:`correct`)."""
    note: str = ""

    @property
    def in_family(self) -> bool:
        """Whether the claim has a p-value and so counts in the table's correction."""
        return not math.isnan(self.p_value)

    @property
    def changed(self) -> bool:
        """Whether the correction turned its verdict to inconclusive."""
        return bool(self.verdict_uncorrected) and self.verdict != self.verdict_uncorrected

    def row(self) -> dict[str, Any]:
        """A flat row for ``tables/claims.csv`` / ``tables/questions.csv`` and ``report.json``."""
        return {
            "claim": self.claim,
            "section": self.section,
            "words": self.words,
            "variant": self.variant,
            "verdict": self.verdict,
            "verdict_uncorrected": self.verdict_uncorrected or self.verdict,
            "n_x": self.n_x,
            "n_y": self.n_y,
            "estimate": self.estimate.value,
            "ci_low": self.estimate.low,
            "ci_high": self.estimate.high,
            "test": self.test,
            "p_value": self.p_value,
            "p_holm": self.p_holm,
            "evidence": self.evidence,
            "note": self.note,
        }


MANN_WHITNEY = "Mann-Whitney U, two-sided"
SIGNED_RANK = "Wilcoxon signed-rank against the level, two-sided"


def mann_whitney_p(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided Mann-Whitney U p-value of two samples (``inf`` allowed; NaN dropped; 1 when every
    value is equal, NaN when a side is empty)."""
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if not a.size or not b.size:
        return math.nan
    both = np.concatenate([a, b])
    if np.all(both == both[0]):
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        return float(scipy_stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)


def signed_rank_p(x: np.ndarray, level: float) -> float:
    """Two-sided Wilcoxon signed-rank p-value of per-seed values against ``level`` (values equal to
    the level dropped; 1 when none is left, NaN without values)."""
    v = np.asarray(x, dtype=float)
    v = v[~np.isnan(v)]
    if not v.size:
        return math.nan
    d = v - level
    d = d[d != 0]
    if not d.size:
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        return float(scipy_stats.wilcoxon(d, alternative="two-sided").pvalue)


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm step-down adjusted p-values (NaN entries stay NaN and do not count in the family)."""
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(~np.isnan(p))
    m = idx.size
    if m:
        order = idx[np.argsort(p[idx], kind="stable")]
        adjusted = np.maximum.accumulate((m - np.arange(m)) * p[order])
        out[order] = np.minimum(adjusted, 1.0)
    return out


def correct(results: Sequence[ClaimResult], alpha: float = ALPHA) -> list[ClaimResult]:
    """One table's results with the Holm correction over those that have a p-value.

    A "held" or "did not hold" verdict stays only where the Holm-adjusted p-value is below
    ``alpha`` (the direction is the CI's, which must exclude 1/2 or lie on one side of the level);
    otherwise it becomes "inconclusive". The uncorrected verdict is kept in ``verdict_uncorrected``.
    """
    adjusted = holm([r.p_value for r in results])
    out = []
    for r, q in zip(results, adjusted, strict=True):
        verdict = r.verdict
        if r.in_family and verdict in ("held", "did not hold") and not q < alpha:
            verdict = "inconclusive"
        out.append(dataclasses.replace(r, verdict=verdict, verdict_uncorrected=r.verdict, p_holm=float(q)))
    return out


def correction_summary(results: Sequence[ClaimResult], alpha: float = ALPHA) -> str:
    """The line under a table: how many comparisons the correction ran over and what it changed."""
    n = sum(r.in_family for r in results)
    changed = sum(r.changed for r in results)
    outside = len(results) - n
    text = (
        f"{CORRECTION} correction over {n} comparisons at family-wise level {alpha:g}: {changed} "
        f"verdict{'s' if changed != 1 else ''} changed from held/did not hold to inconclusive"
    )
    if outside:
        text += (
            f" ({outside} without a test kept outside the family: range checks of printed numbers, "
            "rows not compared)"
        )
    return text + "."


# --- one value per seed ----------------------------------------------------------------------------


def seed_values(g: Group, attr: str, key: str | None = None) -> np.ndarray:
    """One value per complete run of ``g`` (:func:`~cartpole_lab.report.analysis.metric_values`), none
    dropped: the measure itself gives a seed that never solved stability 0 (and one first solved at its
    last evaluation 1 or 0 by its final evaluation); a seed still without a stability (nothing recorded
    to judge it) counts 0, the worst; steps to a threshold never reached are already ``inf``."""
    x = metric_values(g, attr, key)
    if attr == "stability":
        has_curve = np.asarray([m.curve.size > 0 for m in g.metrics], dtype=bool)
        x = np.where(np.isnan(x) & has_curve, 0.0, x)
    return x


def _label(x: Group, y: Group) -> tuple[str, str]:
    if x.method != y.method:
        return x.method, y.method
    return f"{x.method} [{x.variant}]", f"{y.method} [{y.variant}]"


def compare_values(
    claim: str,
    variant: str,
    a: np.ndarray,
    b: np.ndarray,
    higher: bool,
    seed: int,
    names: tuple[str, str] = ("X", "Y"),
    section: str = "",
    words: str = "",
    solve: bool = False,
    note: str = "",
) -> ClaimResult | None:
    """A comparison of per-seed values ``a`` (the claim's method) and ``b`` (the other): PoI with its
    95% CI, the uncorrected verdict, and the Mann-Whitney p-value (``None`` when a side is empty).

    ``solve``: "fewer steps to a threshold" (``inf``: never): neither solved is inconclusive, and
    ``a`` never solving while ``b`` did does not hold.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if np.isnan(a).all() or np.isnan(b).all():
        return None
    est = stats.probability_of_improvement(a, b, seed=seed, higher_is_better=higher)
    verdict = stats.verdict(est)
    na, nb = int((~np.isnan(a)).sum()), int((~np.isnan(b)).sum())
    extra = ""
    if solve:
        sa, sb = int(np.isfinite(a).sum()), int(np.isfinite(b).sum())
        extra = f"; solved {sa}/{na} vs {sb}/{nb} seeds (never: ranked last)"
        if sa == 0 and sb == 0:
            verdict = "inconclusive"
            extra += "; neither solved within the budget"
        elif sa == 0:
            verdict = "did not hold"
            extra += f"; {names[0]} never solved"
    p = mann_whitney_p(a if higher else -a, b if higher else -b)
    evidence = f"P({names[0]} better than {names[1]}) = {est.format(2)}; n = {na} vs {nb} seeds{extra}"
    return ClaimResult(
        claim, variant, verdict, evidence, est, section, words, na, nb, MANN_WHITNEY, p, note=note
    )


def compare_groups(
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
    note: str = "",
) -> ClaimResult | None:
    """One claim's comparison of two groups of runs on one measure (``attr``, ``key``): the
    effect, its bootstrap interval and the test over the seeds, as a :class:`ClaimResult`
    (``"not compared"`` when a group has no area within the budget; ``None`` when a group has
    no values). ``higher``: whether a larger value is better."""
    if attr == "auc" and (x.auc_status or y.auc_status):  # no area within the budget: not a zero
        why = "; ".join(f"{g.method}: {g.auc_status}" for g in (x, y) if g.auc_status)
        na = stats.Estimate(math.nan, math.nan, math.nan, 0)
        return ClaimResult(
            claim,
            x.variant,
            "not compared",
            f"not compared: {why}",
            na,
            section=section,
            words=words,
            n_x=len(x.metrics),
            n_y=len(y.metrics),
            note=note,
        )
    a, b = seed_values(x, attr, key), seed_values(y, y_attr or attr, key)
    if attr == "stability" and not note:
        note = (
            "stability 0 for a seed that never solved (a seed first solved at its last evaluation: "
            "its final evaluation decides)"
        )
    return compare_values(claim, x.variant, a, b, higher, seed, _label(x, y), section, words, solve, note)


def level_values(
    claim: str,
    variant: str,
    values: np.ndarray,
    level: float,
    statistic: str,
    seed: int,
    section: str = "",
    words: str = "",
    what: str = "",
    note: str = "",
) -> ClaimResult | None:
    """A claim that one method's per-seed ``values`` are at or above ``level``: the statistic's 95% CI
    (held at or above, did not hold below) and the signed-rank p-value against the level."""
    est = stats.aggregate(values, statistic, seed=seed)
    if not est.n:
        return None
    if np.isfinite(est.low) and est.low >= level:
        verdict = "held"
    elif np.isfinite(est.high) and est.high < level:
        verdict = "did not hold"
    else:
        verdict = "inconclusive"
    evidence = f"{statistic.upper()} {what}over {est.n} seeds: {est.format(2)} (claimed at least {level:g})"
    p = signed_rank_p(values, level)
    return ClaimResult(
        claim,
        variant,
        verdict,
        evidence,
        est,
        section=section,
        words=words,
        n_x=est.n,
        test=SIGNED_RANK,
        p_value=p,
        note=note,
    )


def _printed(claim: str, g: Group, printed: float, beside: Sequence[Group], words: str) -> ClaimResult | None:
    """A printed accuracy against the per-seed range of the method it belongs to (no test)."""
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
    note = "a range check, not a test: outside the correction's family"
    section = "Appendix 2 (console output)"
    return ClaimResult(claim, g.variant, verdict, evidence, est, section, words, n_x=int(x.size), note=note)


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
    "The training logs revealed a gradual increase in total reward and accuracy, frequently reaching "
    "and occasionally surpassing the set threshold of 180 total reward",
)
_HC_MAX = (
    "5.1 Hill Climbing Only, Limitations",
    "struggles to achieve maximum possible rewards consistently compared to deep learning methods due "
    "to its linear nature",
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
SHAPING_NOTE = (
    "the seed report's code has no reward shaping (DESIGN.md, defect 6): tested on the primary shaping "
    "{primary!r} declared in the study spec ([report] primary_shaping) before the results; the other "
    "shapings are exploratory (our questions)"
)


def evaluate_claims(
    analysis: StudyAnalysis, seed: int = 0, primary_shaping: str | None = None
) -> list[ClaimResult]:
    """Test the seed report's claims on its own methods on its set-up, Holm-corrected as one family.

    ``primary_shaping``: the shaping (``[report] primary_shaping`` of the spec) its shaping claim is
    tested on; without one the study has no shaping claim (every shaping is then our question).
    """
    out: list[ClaimResult | None] = []
    statistic = analysis.statistic
    out.extend(_shaping_claims(analysis, primary_shaping, seed))
    for variant in analysis.variants:
        mine = [g for g in analysis.groups if g.variant == variant and _the_reports(g)]
        hybrids = [g for g in mine if g.role == "hybrid" and not g.as_in_report]
        ddqns = [g for g in mine if g.role == "ddqn" and not g.as_in_report]
        dqns = [g for g in mine if g.role == "dqn" and not g.as_in_report]
        hcs = [g for g in mine if g.role == "hill-climbing"]
        for x in hybrids:
            for y in ddqns:
                sec, words = _CONVERGE
                for key, unit in (
                    ("episodes", "training episodes"),
                    ("steps", "env steps, teacher charged"),
                    ("own_steps", "own env steps"),
                ):
                    text = (
                        f"{x.method} reaches the report's solved criterion (195) in fewer {unit} "
                        f"than {y.method}"
                    )
                    out.append(
                        compare_groups(text, x, y, "train_solve", key, False, seed, sec, words, solve=True)
                    )
                sec, words = _ASCENT
                text = (
                    f"{x.method} has a higher mean training return over the first {EARLY_EPISODES} "
                    f"episodes than {y.method}"
                )
                out.append(compare_groups(text, x, y, "early_return", None, True, seed, sec, words))
                sec, words = _STABLE
                text = f"{x.method} is more stable than {y.method} (greedy evaluations after the first solve)"
                out.append(compare_groups(text, x, y, "stability", None, True, seed, sec, words))
        for x in ddqns:
            for y in dqns:
                sec, words = _DOUBLE
                text = f"{x.method} (Double DQN) is more stable than {y.method} (DQN) after the first solve"
                out.append(compare_groups(text, x, y, "stability", None, True, seed, sec, words))
                text = f"{x.method} (Double DQN) ends closer to its best than {y.method} (best - last gap)"
                out.append(compare_groups(text, x, y, "best_last_gap", None, False, seed, sec, words))
        # "the training logs": the report's hill climbing as it ran (one episode per candidate), where
        # the study runs it; else its corrected twin
        as_ran = [g for g in hcs if g.as_in_report and g.trained] or [g for g in hcs if g.trained]
        for g in as_ran:
            out.append(_hc_training_claim(g, statistic, seed))
        for g in [g for g in hcs if not g.as_in_report]:
            for y in ddqns:
                sec, words = _HC_MAX
                text = (
                    f"{y.method} reaches the maximum return (500) consistently more often than {g.method} "
                    "(share of final greedy episodes at 500, last checkpoint)"
                )
                note = (
                    "about the learned linear policy, 'due to its linear nature': its final greedy episodes"
                )
                out.append(
                    compare_groups(text, y, g, "share_at_max", None, True, seed, sec, words, note=note)
                )
    out.extend(_printed_accuracies(analysis))
    return correct([c for c in out if c is not None])


def report_hc_converged(returns: np.ndarray, threshold: float = HC_THRESHOLD, window: int = 100) -> bool:
    """Whether the report's own stopping test fires on a run's training returns: the mean of the
    last ``window`` returns (fewer at the start, as its code takes them) at or above ``threshold``."""
    r = np.asarray(returns, dtype=float)
    if not r.size:
        return False
    csum = np.cumsum(np.r_[0.0, r])
    k = np.arange(1, r.size + 1)
    lo = np.maximum(k - window, 0)
    means = (csum[k] - csum[lo]) / (k - lo)
    return bool(np.any(means >= threshold - 1e-9))


def _hc_training_claim(g: Group, statistic: str, seed: int) -> ClaimResult | None:
    """Hill climbing "frequently reaching ... 180" on its training returns (the report's logs)."""
    runs = [m.run.train_returns for m in g.metrics]
    shares = np.asarray([np.mean(r >= HC_THRESHOLD) if r.size else np.nan for r in runs], dtype=float)
    trained = [r for r in runs if r.size]
    reached = sum(bool(r.max() >= HC_THRESHOLD) for r in trained)
    converged = sum(report_hc_converged(r) for r in trained)
    sec, words = _HC_180
    text = (
        f"{g.method} (hill climbing{', as in the report' if g.as_in_report else ''}): its training returns "
        f"reach {HC_THRESHOLD:g} in at least {HC_FREQUENTLY:.0%} of its training episodes (share of "
        f"training episodes with return >= {HC_THRESHOLD:g})"
    )
    what = f"share of training episodes >= {HC_THRESHOLD:g} "
    res = level_values(text, g.variant, shares, HC_FREQUENTLY, statistic, seed, sec, words, what=what)
    if res is None:
        return None
    evidence = (
        f"{res.evidence}; seeds whose training return ever reached {HC_THRESHOLD:g}: "
        f"{reached}/{len(trained)}; "
        f"seeds that met the report's own stopping test (mean of the last 100 training returns, fewer at "
        f"the start, >= {HC_THRESHOLD:g}): {converged}/{len(trained)}"
    )
    note = f'our reading of "frequently": at least {HC_FREQUENTLY:.0%} of the training episodes'
    return dataclasses.replace(res, evidence=evidence, note=note)


def _shaping_claims(analysis: StudyAnalysis, primary: str | None, seed: int) -> list[ClaimResult | None]:
    """The report's one shaping sentence on the declared primary shaping, per report learner against
    the same learner unshaped: convergence speed (its definition: training episodes to 195) and
    stability."""
    out: list[ClaimResult | None] = []
    if not primary:
        return out
    sec, words = _SHAPING
    note = SHAPING_NOTE.format(primary=primary)
    shaped = [
        g
        for g in analysis.groups
        if g.trained and g.shaping == primary and not g.as_in_report and _the_reports(g, shaping_allowed=True)
    ]
    for x in shaped:
        y = _unshaped_twin(analysis, x)
        if y is None or not _the_reports(y):
            continue
        name = f"{x.method} with the primary shaping {primary}"
        text = (
            f"{name} reaches the report's solved criterion (195) in fewer training episodes than without "
            f"shaping ({y.variant})"
        )
        out.append(
            compare_groups(
                text, x, y, "train_solve", "episodes", False, seed, sec, words, solve=True, note=note
            )
        )
        text = f"{name} is more stable after the first solve than without shaping ({y.variant})"
        out.append(compare_groups(text, x, y, "stability", None, True, seed, sec, words, note=note))
    return out


def _unshaped_twin(analysis: StudyAnalysis, x: Group) -> Group | None:
    return next(
        (
            g
            for g in analysis.groups
            if g.method == x.method and g.trained and not g.shaping and g.task == x.task
        ),
        None,
    )


def _printed_accuracies(analysis: StudyAnalysis) -> list[ClaimResult | None]:
    out: list[ClaimResult | None] = []
    for variant in analysis.variants:
        for role, printed in PRINTED_ACCURACY.items():
            mine = [g for g in analysis.by_role(role, variant, as_in_report=True) if _the_reports(g)]
            beside = [c for c in analysis.by_role(role, variant) if _the_reports(c)]
            for g in mine:
                label = {
                    "hill-climbing": "Hill Climbing Only",
                    "ddqn": "DDQN Only (no HC)",
                    "hybrid": "DDQN + HC Prefill",
                }[role]
                text = f"{g.method}'s overall training accuracy is {printed * 100:.2f}%"
                out.append(_printed(text, g, printed, beside, f"{label} Accuracy : {printed * 100:.2f}%"))
    return out


# --- our questions ------------------------------------------------------------------------------


def evaluate_questions(
    analysis: StudyAnalysis, seed: int = 0, primary_shaping: str | None = None
) -> list[ClaimResult]:
    """Our questions of the same records, on any method, Holm-corrected as one family: greedy sample
    efficiency, area, stability, final returns, beating the teacher, and every shaping against none
    (exploratory but the primary one)."""
    out: list[ClaimResult | None] = []
    for variant in analysis.variants:
        hybrids = analysis.by_role("hybrid", variant)
        ddqns = analysis.by_role("ddqn", variant)
        for x in hybrids:
            for y in ddqns:
                thr = x.task.threshold if x.task else float("nan")
                for key, unit in (("steps", "env steps, teacher charged"), ("own_steps", "own env steps")):
                    text = f"{x.method} reaches greedy {thr:g} in fewer {unit} than {y.method}"
                    out.append(compare_groups(text, x, y, "greedy", key, False, seed, solve=True))
                text = (
                    f"{x.method} has a larger area under the greedy curve than {y.method} (teacher charged)"
                )
                out.append(compare_groups(text, x, y, "auc", None, True, seed))
                if not (_the_reports(x) and _the_reports(y)):  # the report's pair has it among its claims
                    text = (
                        f"{x.method} is more stable than {y.method} (greedy evaluations after a first solve)"
                    )
                    out.append(compare_groups(text, x, y, "stability", None, True, seed))
                for attr, which in (("final_return", "last"), ("final_best_return", "best")):
                    text = (
                        f"{x.method} ends with a higher final greedy return than {y.method} "
                        f"({which} checkpoint)"
                    )
                    out.append(compare_groups(text, x, y, attr, None, True, seed))
        controllers = {
            g.metrics[0].run.trainer: g for g in analysis.by_role("controller", variant) if g.metrics
        }
        for x in hybrids:
            teacher = controllers.get(x.teacher) if x.teacher else None
            if teacher is None:
                continue
            for attr, which in (("final_best_return", "best"), ("final_return", "last")):
                text = (
                    f"{x.method} surpasses its teacher {teacher.method} (final greedy return, {which} "
                    "checkpoint)"
                )
                # a controller has one policy: its final return is compared with either checkpoint
                out.append(compare_groups(text, x, teacher, attr, None, True, seed, y_attr="final_return"))
    out.extend(_shaping_questions(analysis, primary_shaping, seed))
    return correct([c for c in out if c is not None])


def _shaping_questions(analysis: StudyAnalysis, primary: str | None, seed: int) -> list[ClaimResult | None]:
    """Each shaped variant against the unshaped one, per learner: greedy steps, area, stability."""
    out: list[ClaimResult | None] = []
    for x in [g for g in analysis.groups if g.trained and g.shaping]:
        y = _unshaped_twin(analysis, x)
        if y is None:
            continue
        kind = "primary" if x.shaping == primary else "exploratory"
        name = f"{x.method} with {x.shaping} shaping ({kind})"
        for attr, key, higher, what in (
            ("greedy", "steps", False, "reaches the greedy threshold in fewer env steps"),
            ("auc", None, True, "has a larger area under the greedy curve"),
            ("stability", None, True, "is more stable after the first solve"),
        ):
            text = f"{name} {what} than without shaping ({y.variant})"
            out.append(compare_groups(text, x, y, attr, key, higher, seed, solve=attr == "greedy"))
    return out
