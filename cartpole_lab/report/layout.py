"""How a study report reads: the Markdown blocks of ``index.md`` and the headline table.

:func:`report_blocks` lays out what :func:`~cartpole_lab.report.build.build_report` computed
(provenance, headline, the claims and our questions, figures, tables, the spec) as
:mod:`~cartpole_lab.report.document` blocks; :func:`headline_table` is shared with the index
(``report/README.md``) and the README's generated headline block.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.report import analysis as an
from cartpole_lab.report import document as doc
from cartpole_lab.report import stats
from cartpole_lab.report.claims import ALPHA, CORRECTION, ClaimResult, correction_summary
from cartpole_lab.report.cost import STAYS_NOTE, WALL_NOTE, what_to_use
from cartpole_lab.report.figures import Figure
from cartpole_lab.report.records import StudyRecords
from cartpole_lab.report.targets import format_number
from cartpole_lab.report.teacher import moonshot, win_lines


def format_value(x: Any, digits: int = 1) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        if math.isnan(x):
            return "n/a"
        if math.isinf(x):
            return "never" if x > 0 else "-inf"
        return f"{x:,.{digits}f}"
    return str(x)


def format_ci(row: Mapping[str, Any], key: str, digits: int = 1, scale: float = 1.0) -> str:
    nan = float("nan")  # a digest of an older report may lack a column
    est = stats.Estimate(row.get(key, nan), row.get(f"{key}_ci_low", nan), row.get(f"{key}_ci_high", nan), 0)
    if not np.isfinite(est.value):
        return "n/a"
    v, lo, hi = est.value * scale, est.low * scale, est.high * scale
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{v:,.{digits}f}"
    return f"{v:,.{digits}f} [{lo:,.{digits}f}, {hi:,.{digits}f}]"


def format_steps(row: Mapping[str, Any], key: str, digits: int = 0) -> str:
    """A steps (or seconds) statistic with its CI, ``inf`` (a never-solved seed in the middle half)
    as "not reached"."""
    nan = float("nan")
    value, lo, hi = row.get(key, nan), row.get(f"{key}_ci_low", nan), row.get(f"{key}_ci_high", nan)

    def one(x: float) -> str:
        return "not reached" if x == math.inf else f"{x:,.{digits}f}"

    if not isinstance(value, (int, float)) or math.isnan(value):
        return "n/a"
    if value == lo == hi == math.inf:
        return "not reached"
    if (
        not (isinstance(lo, (int, float)) and isinstance(hi, (int, float)))
        or math.isnan(lo)
        or math.isnan(hi)
    ):
        return one(value)
    return f"{one(value)} [{one(lo)}, {one(hi)}]"


def _solved(r: Mapping[str, Any], key: str) -> str:
    return f"{format_steps(r, key)} ({r['solved']}/{r['seeds']} solved)"


def headline_table(rows: Sequence[Mapping[str, Any]], statistic: str) -> doc.Table:
    """The headline: greedy sample efficiency with solved counts, stability, last and best final
    return, control effort (where it discriminates) and robustness, with 95% CIs.

    One row per method when the rows pool each method over the same variants (``variant ==
    "pooled"``, or one variant); one per method and variant otherwise, with a variant column. Every
    seed counts: a never-solved seed is "not reached" steps and stability 0.
    """
    s = statistic.upper()
    effort = any(np.isfinite(r.get("mean_abs_force", np.nan)) for r in rows)
    robust = any(np.isfinite(r.get("robustness", np.nan)) for r in rows)
    per_variant = len({r.get("variant", "pooled") for r in rows} - {"pooled"}) > 1
    header = (
        ["method"]
        + ["variant"] * per_variant
        + [
            "runs",
            f"greedy env steps to threshold, teacher charged ({s} over every seed, never solved = "
            "not reached [95% CI])",
            "own env steps",
            "stability after solve (never solved = 0)",
            f"final greedy return, last ({s} [95% CI])",
            "best checkpoint",
        ]
    )
    header += ["mean abs force (N)"] * effort + ["robustness (mean return over conditions)"] * robust
    out = []
    for r in rows:
        runs = f"{r['runs']}" + (f" ({r['failed']} failed)" if r["failed"] else "")
        if r.get("trained", r.get("role") != "controller"):
            steps, own = (
                _solved(r, "greedy_steps") if "solved" in r else "n/a",
                format_steps(r, "greedy_own_steps"),
            )
            stab, best = format_ci(r, "stability", 2), format_ci(r, "final_best")
        else:
            steps = own = stab = best = "— (not trained)"
        row = [r["method"]] + [str(r.get("variant", ""))] * per_variant
        row += [runs, steps, own, stab, format_ci(r, "final_last"), best]
        row += [format_ci(r, "mean_abs_force", 2)] * effort + [format_ci(r, "robustness")] * robust
        out.append(tuple(row))
    return doc.Table(tuple(header), tuple(out))


def _p(x: float) -> str:
    if math.isnan(x):
        return "—"
    return "< 0.001" if x < 0.001 else f"{x:.3g}"


def headline_note(rows: Sequence[Mapping[str, Any]]) -> str:
    """How the headline's rows are formed: pooled over which variants, or per variant."""
    pooled = [r for r in rows if r.get("variant") == "pooled"]
    if pooled:
        variants = list(dict.fromkeys(v for r in pooled for v in r.get("variants", [])))
        if len(variants) > 1:
            return (
                f"Each method is pooled over the same {len(variants)} variants ({', '.join(variants)}; "
                "stratified bootstrap)."
            )
        return ""
    if len({r.get("variant") for r in rows}) > 1:
        return (
            "One row per method and variant: the methods ran on different sets of variants, so none is "
            "pooled over its own set beside another's."
        )
    return ""


def claims_table(claims: Sequence[ClaimResult], multi_variant: bool, seed_report: bool) -> doc.Table:
    """The claims (``seed_report``) or questions table: the verdict after the Holm correction, the
    uncorrected one beside it, the seeds compared on each side and the Holm-adjusted p-value."""
    first = ("claim, tested as stated", "seed report (section: its words)") if seed_report else ("question",)
    header = (
        *first,
        "seeds (x vs y)",
        "verdict (Holm)",
        "uncorrected (95% CI alone)",
        "p (Holm-adjusted)",
        "evidence (95% CI)",
    )
    rows = []
    for c in claims:
        claim = f"{c.claim} [{c.variant}]" if multi_variant else c.claim
        seeds = f"{c.n_x} vs {c.n_y}" if c.n_y else str(c.n_x)
        evidence = c.evidence + (f" ({c.note})" if c.note else "")
        cells = (
            seeds,
            f"**{c.verdict}**",
            c.verdict_uncorrected or c.verdict,
            _p(c.p_holm),
            evidence,
        )
        if seed_report:
            rows.append((claim, f"§{c.section}: “{c.words}”", *cells))
        else:
            rows.append((claim, *cells))
    return doc.Table(header, tuple(rows), "tables/claims.csv" if seed_report else "tables/questions.csv")


def report_blocks(
    name: str,
    spec: Mapping[str, Any],
    spec_text: str,
    records: StudyRecords,
    analysis: an.StudyAnalysis,
    tables: Mapping[str, list[dict[str, Any]]],
    claims: Sequence[ClaimResult],
    questions: Sequence[ClaimResult],
    figures: Sequence[Figure],
    anim_files: Sequence[Path],
    anim_note: str,
    prov: Mapping[str, Any],
    directory: Path,
) -> list[doc.Block]:
    st = analysis.statistic
    s = st.upper()
    multi = len(analysis.variants) > 1
    b: list[doc.Block] = [doc.Heading(f"Study report: {name}" + (" (quick)" if prov["quick"] else ""), 1)]
    if spec.get("description"):
        b.append(doc.Paragraph(str(spec["description"]).strip()))
    # Only what changes with the numbers: the build's date, machine and timings are in report.json.
    b.append(
        doc.Bullets(
            (
                f"Study spec: `{prov['spec']}`; records written by code version "
                f"`{prov['records_code_version']}`"
                + (f" ({prov['records_stale_text']})" if prov.get("records_stale_text") else "")
                + " (the report's own build, date, machine and timings: [report.json](report.json))",
                f"Runs: {len(records.complete)} complete, {len(records.failed)} failed, "
                f"{len(records.incomplete)} incomplete, over {len(analysis.methods)} methods x "
                f"{len(analysis.variants)} variants",
                f"Statistics: {s} across seeds; 95% percentile-bootstrap confidence intervals over seeds "
                "(scipy.stats.bootstrap); probability of improvement from the Mann-Whitney U statistic. "
                "Every measure is defined in docs/report.md.",
                f"Area under the greedy curve: over {analysis.budget.text}, the same budget for every "
                "method and variant",
            )
        )
    )
    if records.failed or records.incomplete:
        b.append(doc.Heading("Runs that did not complete"))
        rows = [(r.run_id, r.method, r.variant, str(r.seed), r.status, r.error) for r in records.failed]
        rows += [(r.run_id, r.method, r.variant, str(r.seed), r.status, "") for r in records.incomplete]
        b.append(doc.Table(("run", "method", "variant", "seed", "status", "error"), tuple(rows)))
        b.append(doc.Paragraph("The statistics below use the complete runs only."))

    b.extend(targets_blocks(tables.get("targets", [])))
    b.append(doc.Heading("Headline"))
    b.append(headline_table(tables["headline"], st))
    thresholds = sorted({f"{g.task.threshold:g}" for g in analysis.groups if g.task and g.trained})
    b.append(
        doc.Paragraph(
            "Greedy env steps: environment steps until the first periodic greedy evaluation whose mean "
            f"return reaches the task's threshold ({', '.join(thresholds) or 'n/a'}), the teacher's steps "
            f'charged; the {s} is over every seed, a seed that never solved counting as infinite ("not '
            'reached" when one is in the middle half), and the solved count is beside it. Own env '
            "steps: the same without the teacher's. Stability: after the first solve, the share of later "
            "greedy evaluations still at the threshold; 0 for a seed that never solved (a seed whose first "
            "solve is its last evaluation is judged by its final evaluation). Final: the last checkpoint "
            "and the best one (selected on the periodic evaluations, whose episodes are disjoint from the "
            "final ones), both on the same final episodes. " + headline_note(tables["headline"])
        )
    )

    b.extend(cost_blocks(tables.get("cost", []), st))
    b.extend(who_wins_blocks(tables.get("who_wins", []), st))

    b.append(doc.Heading("Claims of the project report"))
    if claims:
        b.append(doc.Paragraph(_verdict_counts(claims) + " " + _SCOPE + " " + _RULE))
        b.append(claims_table(claims, multi, True))
        b.append(doc.Paragraph(correction_summary(claims)))
    else:
        b.append(
            doc.Paragraph(
                "This study runs none of the seed report's own methods on its set-up, so it tests none of "
                "its claims (" + _SCOPE_RULE + ")."
            )
        )
    if questions:
        b.append(doc.Heading("Our questions"))
        b.append(doc.Paragraph(_verdict_counts(questions) + " Not claims of the project report. " + _RULE))
        b.append(claims_table(questions, multi, False))
        b.append(doc.Paragraph(correction_summary(questions)))

    b.append(doc.Heading("Figures"))
    for f in figures:
        b.append(doc.Image(f.title, f.caption, f.png, tuple(x for x in f.files if x != f.png)))
    if anim_files:
        gif = next((p for p in anim_files if p.suffix == ".gif"), None)
        others = tuple(p.relative_to(directory).as_posix() for p in anim_files if p != gif)
        if gif is not None:
            b.append(
                doc.Image(
                    "Policies side by side",
                    "The study's policies from the same initial state, with the same pushes.",
                    gif.relative_to(directory).as_posix(),
                    others,
                )
            )
    if anim_note:
        b.append(doc.Paragraph(f"Animation: {anim_note}."))

    b.append(doc.Heading("Tables"))
    eff = tables["sample_efficiency"]
    if eff:
        b.append(doc.Heading("Greedy sample efficiency", 3))
        rows = [
            (
                r["method"],
                r["variant"],
                f"{r['threshold']:g}",
                f"{r['solved']}/{r['seeds']}",
                format_steps(r, f"steps_{st}"),
                format_steps(r, f"own_steps_{st}"),
                format_steps(r, f"episodes_{st}"),
                format_steps(r, "median_steps_all_seeds"),
                r.get("auc_status") or format_ci(r, f"auc_{st}", 3),
                format_ci(r, f"first_eval_{st}"),
            )
            for r in eff
        ]
        budget = format_steps({"b": analysis.budget.steps}, "b")
        header = ("method", "variant", "threshold", "solved", f"env steps, teacher charged ({s}, every seed)",
                  "own env steps", "training episodes", "median env steps, all seeds",
                  f"area under greedy curve (budget {budget} env steps)",
                  "first greedy evaluation")  # fmt: skip
        b.append(doc.Table(header, tuple(rows), "tables/sample_efficiency.csv"))
        b.append(
            doc.Paragraph(
                "Area under the greedy curve: the greedy return as a step function of environment steps "
                "(teacher charged; 0 before the first evaluation), integrated over the study's budget of "
                f"{analysis.budget.text}, the same for every method and variant, and divided by budget x "
                "maximum return. A run that stopped training before the budget keeps its final policy: its "
                "last evaluation holds until the budget. A method whose teacher costs more than the budget "
                "has no area (its reason stands in the column) and is not compared on it. First greedy "
                "evaluation: before the first own step (after any prefill or pretraining)."
            )
        )
    stab = tables["stability"]
    if stab:
        b.append(doc.Heading("Stability", 3))
        rows = [
            (
                r["method"],
                r["variant"],
                f"{r['seeds_solved']}/{r['seeds']}"
                + (f" ({r['seeds_unknown']} unknown)" if r["seeds_unknown"] else ""),
                format_ci(r, f"stability_{st}", 2),
                str(r["seeds_stability_ge_0.9"]),
                format_ci(r, f"best_last_gap_{st}"),
            )
            for r in stab
        ]  # fmt: skip
        header = ("method", "variant", "seeds solved", f"stability ({s} over every seed, never solved = 0 "
                  "[95% CI])", "seeds with stability >= 0.9", "best - last greedy evaluation")  # fmt: skip
        b.append(doc.Table(header, tuple(rows), "tables/stability.csv"))
    final = tables["final_performance"]
    if final:
        b.append(doc.Heading("Final greedy return", 3))
        rows = [
            (
                r["method"],
                r["variant"],
                str(r["runs"]),
                format_ci(r, f"last_{st}"),
                format_ci(r, f"best_{st}"),
                f"{r['seeds_at_threshold_last']}/{r['runs']}",
                format_value(r["median_last"]),
            )
            for r in final
        ]
        header = ("method", "variant", "runs", f"last checkpoint ({s} [95% CI])", "best checkpoint",
                  "seeds at threshold (last)", "median (last)")  # fmt: skip
        b.append(doc.Table(header, tuple(rows), "tables/final_performance.csv"))
    poi = tables["probability_of_improvement"]
    if poi:
        b.append(doc.Heading("Probability of improvement over the reference learner", 3))
        rows = [(r["x"], r["y"], r["measure"], format_ci(r, "p_improvement", 2), r["verdict"]) for r in poi]
        header = ("X", "Y (reference)", "measure", "P(X better than Y) [95% CI]",
                  "X better? (95% CI alone, no correction)")  # fmt: skip
        b.append(doc.Table(header, tuple(rows), "tables/probability_of_improvement.csv"))
    train = tables["training_returns"]
    if train:
        b.append(doc.Heading("Secondary: epsilon-greedy training returns", 3))
        horizon_500 = any(g.task and g.task.horizon == int(stats.MAX_RETURN) for g in analysis.groups)
        rows = []
        for r in train:
            row = [
                r["method"],
                r["variant"],
                f"{r['solved_195']}/{r['seeds']}",
                format_steps(r, f"episodes_195_{st}"),
                f"{r['solved_475']}/{r['seeds']}",
                format_steps(r, f"steps_475_{st}"),
                format_ci(r, f"early_return_{st}"),
            ]
            if horizon_500:
                row.append(format_ci(r, f"overall_accuracy_{st}", 1, 100.0))
            rows.append(tuple(row))  # fmt: skip
        header = [
            "method",
            "variant",
            "solved 195 (100-episode mean)",
            "training episodes to 195",
            "solved 475",
            "env steps to 475",
            f"mean return, first {an.EARLY_EPISODES} episodes",
        ]
        if horizon_500:
            header.append("overall accuracy (% of 500)")  # fmt: skip
        b.append(doc.Table(tuple(header), tuple(rows), "tables/training_returns.csv"))
        b.append(
            doc.Paragraph(
                "Measured on the training episodes, exploration included: full 100-episode windows only "
                "(the report's code also accepted shorter ones, defect 3), steps counted with the teacher's."
            )
        )
    rob = tables["robustness"]
    if rob:
        b.append(doc.Heading("Robustness", 3))
        rows = [
            (r["method"], r["variant"], r["condition"], str(r["runs"]), format_ci(r, f"return_{st}"))
            for r in rob
        ]  # fmt: skip
        header = ("method", "variant", "condition", "runs", f"final return, {s} [95% CI]")
        b.append(doc.Table(header, tuple(rows), "tables/robustness.csv"))
    effort = tables["control_effort"]
    if effort:
        b.append(doc.Heading("Control effort", 3))
        rows = [
            (r["method"], r["variant"], str(r["runs"]), format_ci(r, "mean_abs_force", 3)) for r in effort
        ]
        header = ("method", "variant", "runs", f"mean abs force per step, N ({s} [95% CI])")
        b.append(doc.Table(header, tuple(rows), "tables/control_effort.csv"))
    b.append(doc.Paragraph("Every run: [tables/runs.csv](tables/runs.csv)."))
    if spec_text:
        b.append(doc.Heading("Study spec"))
        b.append(doc.Code(spec_text, "toml"))
    return b


def who_wins_blocks(rows: Sequence[Mapping[str, Any]], statistic: str) -> list[doc.Block]:
    """The "who wins on each plant" section (:func:`~cartpole_lab.report.teacher.teacher_rows`)
    and the answer to issue 14's moonshot on the last checkpoint and the best, each win beside the
    untaught learner and the best controller; nothing for a study without a teacher."""
    if not rows:
        return []
    s = statistic.upper()
    st = statistic
    out: list[doc.Block] = [doc.Heading("Who wins on each plant")]
    out.append(
        doc.Paragraph(
            f"Per plant (variant with the teacher controller `{rows[0]['teacher']}`): every method's {s} "
            "across seeds with its 95% CI, on the last checkpoint (what training ends with: it leads) "
            "and on the best (selected on the periodic evaluations, scored on the same final episodes). "
            "A learner trained elsewhere (no teacher on its variant, e.g. domain randomised) is scored by "
            "its last checkpoint under the evaluation condition named like the plant, on both columns; a "
            "controller by its final return. P: probability that a run of the method scores above a run "
            "of the teacher, with its 95% CI; it beats the teacher when the CI lies above 0.5. "
            "**Bold**: the winner on the last checkpoint (highest). Margins over the teacher are in "
            "`tables/who_wins.csv`."
        )
    )
    table = []
    for r in rows:
        name = f"**{r['method']}**" if r["winner"] else str(r["method"])
        trained = (
            "" if not r["trained_on"] or r["trained_on"] == r["variant"] else f"trained on {r['trained_on']}"
        )
        role = str(r["role"]) + (" (taught)" if r["taught"] else "")
        teacher = r["role"] == "teacher"
        table.append(
            (
                str(r["variant"]),
                name,
                ", ".join(x for x in (role, trained) if x),
                str(r["runs"]),
                format_ci(r, f"last_{st}"),
                "" if teacher else format_ci(r, "p_improvement_last", 2),
                "" if teacher else str(r.get("verdict_last", "")),
                format_ci(r, f"score_{st}"),
                "" if teacher else format_ci(r, "p_improvement", 2),
                "" if teacher else str(r["verdict"]),
            )
        )
    header = ("plant", "method", "role", "runs", f"last checkpoint ({s} [95% CI])",
              "P(better than teacher), last", "beats teacher? last", "best checkpoint",
              "P(better than teacher), best", "beats teacher? best")  # fmt: skip
    out.append(doc.Table(header, tuple(table), "tables/who_wins.csv"))
    answer = moonshot(rows, statistic)
    out.append(doc.Heading("The moonshot (issue 14)", 3))
    out.append(
        doc.Paragraph(
            "Target: on at least two plants where the nominal teacher's mean return is below 300, a learner "
            f"taught by it ends (100 final episodes, 10 seeds) with an {s} above the teacher's, with the "
            "95% CI of the probability of improvement above 0.5; answered on the last checkpoint and on "
            "the best. " + answer.text
        )
    )
    wins = win_lines(answer, statistic)
    if wins:
        out.append(
            doc.Paragraph(
                "Each win beside the plant's untaught learner (did the teaching matter?) and the best "
                "controller on the plant:"
            )
        )
        out.append(doc.Bullets(tuple(f"{line}." for line in wins)))
    if answer.reasons:
        out.append(
            doc.Bullets(
                tuple(
                    f"{v}: no taught learner beats the teacher on the last checkpoint: {why}."
                    for v, why in answer.reasons.items()
                )
            )
        )
    out.extend(_teaching_table(rows, answer.plants, statistic))
    return out


_SCOPE_RULE = (
    "a claim is tested only on the seed report's own methods (its hill climbing, its DDQN and the "
    "traditional DQN it compares DDQN with, its DDQN with a hill-climbing prefill), with its "
    "hyper-parameters, its defects fixed or on, on CartPole-v1; every other method is ours"
)
_SCOPE = f"Scope: {_SCOPE_RULE} (docs/report.md)."


def _teaching_table(
    rows: Sequence[Mapping[str, Any]], plants: Sequence[str], statistic: str
) -> list[doc.Block]:
    """Every taught learner on the plants where the teacher fails, per checkpoint, beside the
    untaught learner and the best controller of the plant."""
    s = statistic.upper()
    st = statistic
    table = []
    for r in rows:
        if not r["taught"] or r["variant"] not in plants:
            continue
        for checkpoint, value, untaught, pu, pc in (
            ("last", f"last_{st}", f"untaught_last_{st}", "p_vs_untaught_last", "p_vs_controller_last"),
            ("best", f"score_{st}", f"untaught_score_{st}", "p_vs_untaught", "p_vs_controller"),
        ):
            u = r.get("untaught") or ""
            c = r.get("best_controller") or ""
            table.append(
                (
                    str(r["variant"]),
                    str(r["method"]),
                    checkpoint,
                    format_ci(r, value),
                    f"{u} {format_ci(r, untaught)}" if u else "none",
                    format_ci(r, pu, 2) if u else "",
                    f"{c} {format_ci(r, f'best_controller_{st}')}" if c else "none",
                    format_ci(r, pc, 2) if c else "",
                )
            )
    if not table:
        return []
    header = ("plant", "taught learner", "checkpoint", s, f"untaught learner ({s})",
              "P(taught better than untaught)", f"best controller ({s})",
              "P(taught better than the best controller)")  # fmt: skip
    return [
        doc.Paragraph(
            "Did the teaching matter? Every taught learner on the plants where the teacher fails, beside "
            "the plant's untaught learner (plain DDQN) and its best controller (the teacher included)."
        ),
        doc.Table(header, tuple(table)),
    ]


_RULE = (
    "A comparison compares every seed of each side (a seed that never solved counts as the worst). "
    "Uncorrected, it holds when the 95% CI of the probability of improvement lies above 0.5, does not "
    "hold when it lies below, and is inconclusive when it contains 0.5; a level claim likewise with the "
    f"CI of the statistic against the level. The verdict is kept only where the {CORRECTION}-adjusted "
    f"p-value over the table (Mann-Whitney U for a comparison, Wilcoxon signed-rank for a level; "
    f"family-wise level {ALPHA:g}) is below {ALPHA:g}; otherwise it is inconclusive."
)


def _verdict_counts(claims: Sequence[ClaimResult]) -> str:
    held = sum(c.verdict == "held" for c in claims)
    failed = sum(c.verdict == "did not hold" for c in claims)
    skipped = sum(c.verdict.startswith("not compared") for c in claims)
    checks = sum(not c.in_family and not c.verdict.startswith("not compared") for c in claims)
    text = f"{held} held, {failed} did not hold, {len(claims) - held - failed - skipped} inconclusive"
    if skipped:
        text += f", {skipped} not compared (no area within the AUC budget)"
    if checks:
        text += (
            f" ({checks} of these {'are range checks' if checks > 1 else 'is a range check'} without a test)"
        )
    return text + "."


# --- declared targets and cost (cartpole_lab/report/targets.py, cost.py) ---------------------------


def targets_blocks(rows: Sequence[Mapping[str, Any]]) -> list[doc.Block]:
    """The report's "Targets" section from :meth:`~cartpole_lab.report.targets.TargetResult.row`
    rows (nothing without targets)."""
    if not rows:
        return []
    met = sum(bool(r["met"]) for r in rows)
    table = []
    for r in rows:
        bound = (
            f"<= {format_number(r['at_most'])}"
            if r.get("at_most") is not None
            else f">= {format_number(r['at_least'])}"
        )
        stat = str(r["statistic"]) + (
            f" (value {format_number(r['value'])})" if r.get("value") is not None else ""
        )
        table.append(
            (
                str(r["target"]),
                str(r["method"]) + (f" [{r['variant']}]" if r.get("variant") else ""),
                f"{r['measure']}, {stat}",
                bound,
                str(r["measured_text"]),
                "**met**" if r["met"] else "**missed**",
                f"{r['without_value']}/{r['seeds']}",
            )
        )
    header = ("target", "method", "measure, statistic", "bound", "measured", "verdict",
              "seeds without a value (counted as not reaching)")  # fmt: skip
    return [
        doc.Heading("Targets"),
        doc.Paragraph(
            f"{met} of {len(rows)} declared targets met (`[[report.targets]]` of the study spec). Each is "
            "measured over the method's seeds in the spec: a seed that never reached the threshold, "
            "failed or has no record counts with the measure's worst value (never solved: infinite "
            "steps; stability 0), never as dropped."
        ),
        doc.Table(header, tuple(table), "tables/targets.csv"),
    ]


def _last(x: float, digits: int) -> str:
    if math.isinf(x):
        return "not every seed"
    return "n/a" if math.isnan(x) else f"{x:,.{digits}f}"


def cost_blocks(rows: Sequence[Mapping[str, Any]], statistic: str = "iqm") -> list[doc.Block]:
    """The report's "Cost" section from :func:`~cartpole_lab.report.cost.cost_rows`' rows (nothing
    without learners): reaching, keeping, wall seconds, and the env steps of training and of the
    selection evaluations."""
    if not rows:
        return []
    s = statistic.upper()
    multi = len({r["variant"] for r in rows}) > 1
    nan = float("nan")
    table = []
    for r in rows:
        stays = r.get("stays_solved")
        table.append(
            (
                str(r["method"]) + (f" [{r['variant']}]" if multi else ""),
                f"{r['solved']}/{r['seeds']}",
                format_steps(r, f"steps_{statistic}"),
                _last(r["steps_max"], 0),
                format_ci(r, f"stability_{statistic}", 2),
                format_ci(r, f"final_last_{statistic}"),
                "yes" if stays else "no" if stays is False else "n/a",
                format_steps(r, f"wall_to_threshold_{statistic}", 1),
                _last(r["wall_to_threshold_max"], 1),
                format_ci(r, f"training_seconds_{statistic}", 1),
                format_ci(r, f"train_env_steps_{statistic}", 0),
                format_ci(r, f"eval_env_steps_{statistic}", 0)
                if math.isfinite(r.get(f"eval_env_steps_{statistic}", nan))
                else "not recorded",
            )
        )
    header = ("method", "seeds solved", f"env steps to threshold, teacher charged ({s}, every seed [95% CI])",
              "all seeds solved by (steps)", f"stability ({s})", f"last checkpoint ({s})", "stays solved",
              f"wall seconds to threshold ({s}, every seed)", "all seeds solved by (s)",
              f"training wall seconds ({s}, every run)", f"training env steps per run ({s})",
              f"selection-evaluation env steps per run ({s})")  # fmt: skip
    out: list[doc.Block] = [doc.Heading("Cost"), doc.Table(header, tuple(table), "tables/cost.csv")]
    sentences = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        text = what_to_use([r for r in rows if r["variant"] == variant], statistic)
        sentences.append(f"{variant}: {text}" if multi else text)
    out.append(
        doc.Paragraph(
            "Wall seconds to threshold: the `wall_seconds` (since the trainer began) of the first greedy "
            "evaluation at the threshold. " + WALL_NOTE + " A method " + STAYS_NOTE + ". Selection-"
            "evaluation env steps: what the periodic greedy evaluations (which pick the best checkpoint) "
            "spent on the plant, per run, beside the steps it trained (`eval_env_steps` of "
            "evaluations.csv; older records: mean length x episodes; else not recorded)."
        )
    )
    out.extend(doc.Paragraph(f"**{text.split(':', 1)[0]}**:{text.split(':', 1)[1]}") for text in sentences)
    return out
