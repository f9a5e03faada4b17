"""How a study report reads: the Markdown blocks of ``index.md``, one function per section.

:func:`~cartpole_lab.report.build.build_report` computes everything a report shows and hands it over
as one :class:`ReportContext`; :func:`report_blocks` lays it out as
:mod:`~cartpole_lab.report.document` blocks by calling each section of :data:`SECTIONS` in order
(the header, runs that did not complete, targets, headline, cost, who wins on each plant, the claims
of the seed report, our questions, figures, tables, the spec). :func:`headline_table` is shared with
the index (``report/README.md``) and the README's generated headline block.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import EARLY_EPISODES, StudyAnalysis
from cartpole_lab.report.claims import ALPHA, CORRECTION, ClaimResult, correction_summary
from cartpole_lab.report.cost import STAYS_NOTE, WALL_NOTE, what_to_use
from cartpole_lab.report.document import Block, Bullets, Code, Heading, Image, Paragraph, Table
from cartpole_lab.report.figures import Figure
from cartpole_lab.report.formatting import (
    format_ci,
    format_number,
    format_p_value,
    format_steps,
    format_value,
    format_worst_seed,
)
from cartpole_lab.report.loader import StudyRecords
from cartpole_lab.report.teacher import beat_the_teacher, win_lines

Rows = Mapping[str, list[dict[str, Any]]]


@dataclass(frozen=True)
class ReportContext:
    """Everything one study report shows, computed by
    :func:`~cartpole_lab.report.build.build_report`: each section of :data:`SECTIONS` reads it."""

    name: str
    """The study's name."""
    spec: Mapping[str, Any]
    """The parsed study spec (or the records' manifest's copy)."""
    spec_text: str
    """The spec's TOML as written (``""`` when the study was given by name)."""
    records: StudyRecords
    analysis: StudyAnalysis
    tables: Rows
    """The report's tables by name (``headline``, ``sample_efficiency``, ``who_wins``, ...): rows of
    flat dicts, as written to ``tables/NAME.csv``."""
    claims: Sequence[ClaimResult]
    """The seed report's claims, tested."""
    questions: Sequence[ClaimResult]
    """Our questions, tested."""
    figures: Sequence[Figure]
    figures_drawn: bool
    """False when the report was built without figures (``report --no-figures``)."""
    animation_files: Sequence[Path]
    animation_note: str
    """Why there is no animation (``""``: there is one, or none was asked for)."""
    provenance: Mapping[str, Any]
    """``report.json``'s ``provenance``: spec, code versions, records' age, quick, statistic, ..."""
    directory: Path
    """The report's folder (``out_dir / NAME``)."""

    @property
    def statistic(self) -> str:
        """The aggregate across seeds (``iqm``, ``median`` or ``mean``)."""
        return self.analysis.statistic

    @property
    def statistic_label(self) -> str:
        """The aggregate as the text names it (``IQM``)."""
        return self.statistic.upper()

    @property
    def multi_variant(self) -> bool:
        """Whether the study has more than one variant."""
        return len(self.analysis.variants) > 1


# --- the sections, in the order of the report ----------------------------------------------------


def header_section(context: ReportContext) -> list[Block]:
    """The title, the study's description and what the numbers are: spec, records, runs, statistic."""
    provenance, records, analysis = context.provenance, context.records, context.analysis
    title = f"Study report: {context.name}" + (" (quick)" if provenance["quick"] else "")
    blocks: list[Block] = [Heading(title, 1)]
    if context.spec.get("description"):
        blocks.append(Paragraph(str(context.spec["description"]).strip()))
    # Only what changes with the numbers: the build's date, machine and timings are in report.json.
    stale = provenance.get("records_stale_text")
    blocks.append(
        Bullets(
            (
                f"Study spec: `{provenance['spec']}`; records written by code version "
                f"`{provenance['records_code_version']}`"
                + (f" ({stale})" if stale else "")
                + " (the report's own build, date, machine and timings: [report.json](report.json))",
                f"Runs: {len(records.complete)} complete, {len(records.failed)} failed, "
                f"{len(records.incomplete)} incomplete"
                + (f", {len(records.broken)} BROKEN (records do not verify)" if records.broken else "")
                + f", over {len(analysis.methods)} methods x "
                f"{len(analysis.variants)} variants",
                f"Statistics: {context.statistic_label} across seeds; 95% percentile-bootstrap confidence "
                "intervals over seeds (scipy.stats.bootstrap); probability of improvement from the "
                "Mann-Whitney U statistic. Every measure is defined in docs/report.md.",
                f"Area under the greedy curve: over {analysis.budget.text}, the same budget for every "
                "method and variant",
            )
        )
    )
    return blocks


def failed_runs_section(context: ReportContext) -> list[Block]:
    """The runs that failed or did not finish (nothing when every run completed)."""
    records = context.records
    if not (records.failed or records.incomplete or records.broken):
        return []
    rows: list[tuple[str, ...]] = [
        (r.run_id, r.method, r.variant, str(r.seed), r.status, r.error) for r in records.failed
    ]
    rows += [(r.run_id, r.method, r.variant, str(r.seed), r.status, "") for r in records.incomplete]
    # broken: records that do not verify (report --allow-broken); left out of every statistic
    rows += [(r.run_id, r.method, r.variant, str(r.seed), "BROKEN", r.error) for r in records.broken]
    return [
        Heading("Runs that did not complete"),
        Table(("run", "method", "variant", "seed", "status", "error"), tuple(rows)),
        Paragraph("The statistics below use the complete runs only."),
    ]


def targets_section(context: ReportContext) -> list[Block]:
    """The declared targets (:func:`targets_blocks`)."""
    return targets_blocks(context.tables.get("targets", []))


def headline_section(context: ReportContext) -> list[Block]:
    """The headline table (:func:`headline_table`) and what its columns measure."""
    analysis, label = context.analysis, context.statistic_label
    thresholds = sorted({f"{g.task.threshold:g}" for g in analysis.groups if g.task and g.trained})
    return [
        Heading("Headline"),
        headline_table(context.tables["headline"], context.statistic),
        Paragraph(
            "Greedy env steps: environment steps until the first periodic greedy evaluation whose mean "
            f"return reaches the task's threshold ({', '.join(thresholds) or 'n/a'}), the teacher's steps "
            f'charged; the {label} is over every seed, a seed that never solved counting as infinite ("not '
            'reached" when one is in the middle half), and the solved count is beside it. Own env '
            "steps: the same without the teacher's. Stability: after the first solve, the share of later "
            "greedy evaluations still at the threshold; 0 for a seed that never solved (a seed whose first "
            "solve is its last evaluation is judged by its final evaluation). Final: the last checkpoint "
            "and the best one (selected on the periodic evaluations, whose episodes are disjoint from the "
            "final ones), both on the same final episodes. " + headline_note(context.tables["headline"])
        ),
    ]


def cost_section(context: ReportContext) -> list[Block]:
    """What reaching and keeping the threshold cost (:func:`cost_blocks`)."""
    return cost_blocks(context.tables.get("cost", []), context.statistic)


def who_wins_section(context: ReportContext) -> list[Block]:
    """Who wins on each plant and the beat-the-teacher target (:func:`who_wins_blocks`)."""
    return who_wins_blocks(context.tables.get("who_wins", []), context.statistic)


def claims_section(context: ReportContext) -> list[Block]:
    """The seed report's claims, tested (or why this study tests none)."""
    claims = context.claims
    blocks: list[Block] = [Heading("Claims of the project report")]
    if not claims:
        blocks.append(
            Paragraph(
                "This study runs none of the seed report's own methods on its set-up, so it tests none of "
                "its claims (" + _SCOPE_RULE + ")."
            )
        )
        return blocks
    blocks.append(Paragraph(_verdict_counts(claims) + " " + _SCOPE + " " + _RULE))
    blocks.append(claims_table(claims, context.multi_variant, True))
    blocks.append(Paragraph(correction_summary(claims)))
    return blocks


def questions_section(context: ReportContext) -> list[Block]:
    """Our questions, tested (nothing when the study asks none)."""
    questions = context.questions
    if not questions:
        return []
    return [
        Heading("Our questions"),
        Paragraph(_verdict_counts(questions) + " Not claims of the project report. " + _RULE),
        claims_table(questions, context.multi_variant, False),
        Paragraph(correction_summary(questions)),
    ]


def figures_section(context: ReportContext) -> list[Block]:
    """Every figure, then the animation (or why it was not made)."""
    blocks: list[Block] = [Heading("Figures")]
    if not context.figures_drawn:
        blocks.append(
            Paragraph("Not drawn: this report was built with `--no-figures` (text and tables only).")
        )
    for figure in context.figures:
        others = tuple(file for file in figure.files if file != figure.png)
        blocks.append(Image(figure.title, figure.caption, figure.png, others))
    animation_files = context.animation_files
    if animation_files:
        gif = next((path for path in animation_files if path.suffix == ".gif"), None)
        others = tuple(
            path.relative_to(context.directory).as_posix() for path in animation_files if path != gif
        )
        if gif is not None:
            blocks.append(
                Image(
                    "Policies side by side",
                    "The study's policies from the same initial state, with the same pushes.",
                    gif.relative_to(context.directory).as_posix(),
                    others,
                )
            )
    if context.animation_note:
        blocks.append(Paragraph(f"Animation: {context.animation_note}."))
    return blocks


def sample_efficiency_section(context: ReportContext) -> list[Block]:
    """Greedy sample efficiency per method and variant, with the area under the greedy curve."""
    rows = context.tables["sample_efficiency"]
    if not rows:
        return []
    statistic, label, budget = context.statistic, context.statistic_label, context.analysis.budget
    table = [
        (
            r["method"],
            r["variant"],
            f"{r['threshold']:g}",
            f"{r['solved']}/{r['seeds']}",
            format_steps(r, f"steps_{statistic}"),
            format_steps(r, f"own_steps_{statistic}"),
            format_steps(r, f"episodes_{statistic}"),
            format_steps(r, "median_steps_all_seeds"),
            r.get("auc_status") or format_ci(r, f"auc_{statistic}", 3),
            format_ci(r, f"first_eval_{statistic}"),
        )
        for r in rows
    ]
    budget_steps = format_steps({"budget": budget.steps}, "budget")
    header = (
        "method",
        "variant",
        "threshold",
        "solved",
        f"env steps, teacher charged ({label}, every seed)",
        "own env steps",
        "training episodes",
        "median env steps, all seeds",
        f"area under greedy curve (budget {budget_steps} env steps)",
        "first greedy evaluation",
    )
    return [
        Heading("Greedy sample efficiency", 3),
        Table(header, tuple(table), "tables/sample_efficiency.csv"),
        Paragraph(
            "Area under the greedy curve: the greedy return as a step function of environment steps "
            "(teacher charged; 0 before the first evaluation), integrated over the study's budget of "
            f"{budget.text}, the same for every method and variant, and divided by budget x "
            "maximum return. A run that stopped training before the budget keeps its final policy: its "
            "last evaluation holds until the budget. A method whose teacher costs more than the budget "
            "has no area (its reason stands in the column) and is not compared on it. First greedy "
            "evaluation: before the first own step (after any prefill or pretraining)."
        ),
    ]


def stability_section(context: ReportContext) -> list[Block]:
    """Stability after the first solve per method and variant."""
    rows = context.tables["stability"]
    if not rows:
        return []
    statistic, label = context.statistic, context.statistic_label
    table = [
        (
            r["method"],
            r["variant"],
            f"{r['seeds_solved']}/{r['seeds']}"
            + (f" ({r['seeds_unknown']} unknown)" if r["seeds_unknown"] else ""),
            format_ci(r, f"stability_{statistic}", 2),
            str(r["seeds_stability_ge_0.9"]),
            format_ci(r, f"best_last_gap_{statistic}"),
        )
        for r in rows
    ]
    header = (
        "method",
        "variant",
        "seeds solved",
        f"stability ({label} over every seed, never solved = 0 [95% CI])",
        "seeds with stability >= 0.9",
        "best - last greedy evaluation",
    )
    return [Heading("Stability", 3), Table(header, tuple(table), "tables/stability.csv")]


def final_return_section(context: ReportContext) -> list[Block]:
    """The final greedy return on the last checkpoint and the best."""
    rows = context.tables["final_performance"]
    if not rows:
        return []
    statistic, label = context.statistic, context.statistic_label
    table = [
        (
            r["method"],
            r["variant"],
            str(r["runs"]),
            format_ci(r, f"last_{statistic}"),
            format_ci(r, f"best_{statistic}"),
            f"{r['seeds_at_threshold_last']}/{r['runs']}",
            format_value(r["median_last"]),
        )
        for r in rows
    ]
    header = (
        "method",
        "variant",
        "runs",
        f"last checkpoint ({label} [95% CI])",
        "best checkpoint",
        "seeds at threshold (last)",
        "median (last)",
    )
    return [Heading("Final greedy return", 3), Table(header, tuple(table), "tables/final_performance.csv")]


def improvement_section(context: ReportContext) -> list[Block]:
    """The probability of improvement of each learner over the reference learner."""
    rows = context.tables["probability_of_improvement"]
    if not rows:
        return []
    table = [(r["x"], r["y"], r["measure"], format_ci(r, "p_improvement", 2), r["verdict"]) for r in rows]
    header = (
        "X",
        "Y (reference)",
        "measure",
        "P(X better than Y) [95% CI]",
        "X better? (95% CI alone, no correction)",
    )
    return [
        Heading("Probability of improvement over the reference learner", 3),
        Table(header, tuple(table), "tables/probability_of_improvement.csv"),
    ]


def training_returns_section(context: ReportContext) -> list[Block]:
    """The secondary measures on the epsilon-greedy training episodes."""
    rows = context.tables["training_returns"]
    if not rows:
        return []
    statistic = context.statistic
    groups = context.analysis.groups
    horizon_500 = any(g.task and g.task.horizon == int(stats.MAX_RETURN) for g in groups)
    table = []
    for r in rows:
        cells = [
            r["method"],
            r["variant"],
            f"{r['solved_195']}/{r['seeds']}",
            format_steps(r, f"episodes_195_{statistic}"),
            f"{r['solved_475']}/{r['seeds']}",
            format_steps(r, f"steps_475_{statistic}"),
            format_ci(r, f"early_return_{statistic}"),
        ]
        if horizon_500:
            cells.append(format_ci(r, f"overall_accuracy_{statistic}", 1, 100.0))
        table.append(tuple(cells))
    header = [
        "method",
        "variant",
        "solved 195 (100-episode mean)",
        "training episodes to 195",
        "solved 475",
        "env steps to 475",
        f"mean return, first {EARLY_EPISODES} episodes",
    ]
    if horizon_500:
        header.append("overall accuracy (% of 500)")
    return [
        Heading("Secondary: epsilon-greedy training returns", 3),
        Table(tuple(header), tuple(table), "tables/training_returns.csv"),
        Paragraph(
            "Measured on the training episodes, exploration included: full 100-episode windows only "
            "(the report's code also accepted shorter ones, defect 3), steps counted with the teacher's."
        ),
    ]


def safety_section(context: ReportContext) -> list[Block]:
    """Violations during training by constraint, and the filter's intervention trend (studies with
    a safety wrapper: :func:`~cartpole_lab.report.violations.safety_table`)."""
    rows = context.tables.get("safety", [])
    if not rows:
        return []
    statistic, label = context.statistic, context.statistic_label

    def count(r: Mapping[str, Any], kind: str) -> str:
        key = kind.replace(" ", "_")
        total = r.get(f"{key}_violations")
        if total is None:
            return "–"
        return f"{total:,} ({format_ci(r, f'{key}_per_1000_{statistic}', 2)})"

    table = []
    for r in rows:
        filtered = f"interventions_first_{statistic}" in r
        table.append(
            (
                r["method"],
                r["variant"],
                r["filter"] or "none",
                str(r["seeds"]),
                f"{r['env_steps']:,}",
                count(r, "track"),
                count(r, "angle"),
                count(r, "force"),
                count(r, "track or angle"),
                format_ci(r, f"interventions_first_{statistic}", 1) if filtered else "–",
                format_ci(r, f"interventions_last_{statistic}", 1) if filtered else "–",
                format_ci(r, f"interventions_change_{statistic}", 1) if filtered else "–",
                f"{r['seeds_falling']}/{r['seeds_with_interventions']}" if filtered else "–",
            )
        )
    header = (
        "method",
        "variant",
        "filter",
        "seeds",
        "training env steps (all seeds)",
        f"track violations (per 1,000 steps, {label})",
        "angle violations",
        "force violations",
        "track or angle (not split)",
        "interventions per 1,000 steps, first tenth",
        "last tenth",
        "change, last - first",
        "seeds falling",
    )
    return [
        Heading("Safety during training", 3),
        Table(header, tuple(table), "tables/safety.csv"),
        Paragraph(
            "Violations: training steps whose true state left the track or the angle limit, or whose "
            "applied force exceeded the limit, summed over seeds (in brackets: per 1,000 training steps, "
            f"{label} across seeds with its 95% bootstrap interval). A run trained without a safety "
            "wrapper records only how its episodes ended: its terminated episodes are counted under "
            '"track or angle (not split)". Interventions: steps whose action the filter changed, per '
            "1,000 steps in the first and the last tenth of each seed's training steps; the change is "
            "last minus first (negative: the learner needs the filter less as it learns), and the seeds "
            "in which it fell. docs/safety.md."
        ),
    ]


def robustness_section(context: ReportContext) -> list[Block]:
    """The final return under each evaluation condition."""
    rows = context.tables["robustness"]
    if not rows:
        return []
    statistic = context.statistic
    table = [
        (r["method"], r["variant"], r["condition"], str(r["runs"]), format_ci(r, f"return_{statistic}"))
        for r in rows
    ]
    header = ("method", "variant", "condition", "runs", f"final return, {context.statistic_label} [95% CI]")
    return [Heading("Robustness", 3), Table(header, tuple(table), "tables/robustness.csv")]


def control_effort_section(context: ReportContext) -> list[Block]:
    """The mean absolute force per step."""
    rows = context.tables["control_effort"]
    if not rows:
        return []
    table = [(r["method"], r["variant"], str(r["runs"]), format_ci(r, "mean_abs_force", 3)) for r in rows]
    header = ("method", "variant", "runs", f"mean abs force per step, N ({context.statistic_label} [95% CI])")
    return [Heading("Control effort", 3), Table(header, tuple(table), "tables/control_effort.csv")]


TABLE_SECTIONS: tuple[Callable[[ReportContext], list[Block]], ...] = (
    sample_efficiency_section,
    stability_section,
    final_return_section,
    improvement_section,
    training_returns_section,
    safety_section,
    robustness_section,
    control_effort_section,
)
"""The sub-sections of "Tables", in order."""


def tables_section(context: ReportContext) -> list[Block]:
    """ "Tables": each of :data:`TABLE_SECTIONS`, then the link to every run."""
    blocks: list[Block] = [Heading("Tables")]
    for section in TABLE_SECTIONS:
        blocks.extend(section(context))
    blocks.append(Paragraph("Every run: [tables/runs.csv](tables/runs.csv)."))
    return blocks


def spec_section(context: ReportContext) -> list[Block]:
    """The study spec as written (nothing when the study was given by name)."""
    if not context.spec_text:
        return []
    return [Heading("Study spec"), Code(context.spec_text, "toml")]


SECTIONS: tuple[Callable[[ReportContext], list[Block]], ...] = (
    header_section,
    failed_runs_section,
    targets_section,
    headline_section,
    cost_section,
    who_wins_section,
    claims_section,
    questions_section,
    figures_section,
    tables_section,
    spec_section,
)
"""The sections of ``index.md``, in order."""


def report_blocks(context: ReportContext) -> list[Block]:
    """The blocks of a study's ``index.md``: every section of :data:`SECTIONS` in order."""
    return [block for section in SECTIONS for block in section(context)]


# --- tables and sections also used on their own (the index, the README) -------------------------


def _solved(row: Mapping[str, Any], key: str) -> str:
    return f"{format_steps(row, key)} ({row['solved']}/{row['seeds']} solved)"


def headline_table(rows: Sequence[Mapping[str, Any]], statistic: str) -> Table:
    """The headline: greedy sample efficiency with solved counts, stability, last and best final
    return, control effort (where it discriminates) and robustness, with 95% CIs.

    One row per method when the rows pool each method over the same variants (``variant ==
    "pooled"``, or one variant); one per method and variant otherwise, with a variant column. Every
    seed counts: a never-solved seed is "not reached" steps and stability 0.
    """
    label = statistic.upper()
    effort = any(np.isfinite(r.get("mean_abs_force", np.nan)) for r in rows)
    robust = any(np.isfinite(r.get("robustness", np.nan)) for r in rows)
    per_variant = len({r.get("variant", "pooled") for r in rows} - {"pooled"}) > 1
    header = (
        ["method"]
        + ["variant"] * per_variant
        + [
            "runs",
            f"greedy env steps to threshold, teacher charged ({label} over every seed, never solved = "
            "not reached [95% CI])",
            "own env steps",
            "stability after solve (never solved = 0)",
            f"final greedy return, last ({label} [95% CI])",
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
            stability, best = format_ci(r, "stability", 2), format_ci(r, "final_best")
        else:
            steps = own = stability = best = "— (not trained)"
        cells = [r["method"]] + [str(r.get("variant", ""))] * per_variant
        cells += [runs, steps, own, stability, format_ci(r, "final_last"), best]
        cells += [format_ci(r, "mean_abs_force", 2)] * effort + [format_ci(r, "robustness")] * robust
        out.append(tuple(cells))
    return Table(tuple(header), tuple(out))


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


def claims_table(claims: Sequence[ClaimResult], multi_variant: bool, seed_report: bool) -> Table:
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
    rows: list[tuple[str, ...]] = []
    for c in claims:
        claim = f"{c.claim} [{c.variant}]" if multi_variant else c.claim
        seeds = f"{c.n_x} vs {c.n_y}" if c.n_y else str(c.n_x)
        evidence = c.evidence + (f" ({c.note})" if c.note else "")
        cells = (
            seeds,
            f"**{c.verdict}**",
            c.verdict_uncorrected or c.verdict,
            format_p_value(c.p_holm),
            evidence,
        )
        if seed_report:
            rows.append((claim, f"§{c.section}: “{c.words}”", *cells))
        else:
            rows.append((claim, *cells))
    return Table(header, tuple(rows), "tables/claims.csv" if seed_report else "tables/questions.csv")


def who_wins_blocks(rows: Sequence[Mapping[str, Any]], statistic: str) -> list[Block]:
    """The "who wins on each plant" section (:func:`~cartpole_lab.report.teacher.teacher_rows`)
    and the answer to the beat-the-teacher target on the last checkpoint and the best, each win
    beside the untaught learner and the best controller; nothing for a study without a teacher."""
    if not rows:
        return []
    label = statistic.upper()
    out: list[Block] = [Heading("Who wins on each plant")]
    out.append(
        Paragraph(
            f"Per plant (variant with the teacher controller `{rows[0]['teacher']}`): every method's {label} "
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
                ", ".join(part for part in (role, trained) if part),
                str(r["runs"]),
                format_ci(r, f"last_{statistic}"),
                "" if teacher else format_ci(r, "p_improvement_last", 2),
                "" if teacher else str(r.get("verdict_last", "")),
                format_ci(r, f"score_{statistic}"),
                "" if teacher else format_ci(r, "p_improvement", 2),
                "" if teacher else str(r["verdict"]),
            )
        )
    header = (
        "plant",
        "method",
        "role",
        "runs",
        f"last checkpoint ({label} [95% CI])",
        "P(better than teacher), last",
        "beats teacher? last",
        "best checkpoint",
        "P(better than teacher), best",
        "beats teacher? best",
    )
    out.append(Table(header, tuple(table), "tables/who_wins.csv"))
    answer = beat_the_teacher(rows, statistic)
    out.append(Heading("Beat the teacher where it fails", 3))
    out.append(
        Paragraph(
            "Target: on at least two plants where the nominal teacher's mean return is below 300, a learner "
            f"taught by it ends (100 final episodes, 10 seeds) with an {label} above the teacher's, with the "
            "95% CI of the probability of improvement above 0.5; answered on the last checkpoint and on "
            "the best. " + answer.text
        )
    )
    wins = win_lines(answer, statistic)
    if wins:
        out.append(
            Paragraph(
                "Each win beside the plant's untaught learner (did the teaching matter?) and the best "
                "controller on the plant:"
            )
        )
        out.append(Bullets(tuple(f"{line}." for line in wins)))
    if answer.reasons:
        out.append(
            Bullets(
                tuple(
                    f"{plant}: no taught learner beats the teacher on the last checkpoint: {why}."
                    for plant, why in answer.reasons.items()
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


def _teaching_table(rows: Sequence[Mapping[str, Any]], plants: Sequence[str], statistic: str) -> list[Block]:
    """Every taught learner on the plants where the teacher fails, per checkpoint, beside the
    untaught learner and the best controller of the plant."""
    label = statistic.upper()
    table = []
    for r in rows:
        if not r["taught"] or r["variant"] not in plants:
            continue
        for checkpoint, value, untaught, p_untaught, p_controller in (
            (
                "last",
                f"last_{statistic}",
                f"untaught_last_{statistic}",
                "p_vs_untaught_last",
                "p_vs_controller_last",
            ),
            ("best", f"score_{statistic}", f"untaught_score_{statistic}", "p_vs_untaught", "p_vs_controller"),
        ):
            untaught_name = r.get("untaught") or ""
            controller_name = r.get("best_controller") or ""
            table.append(
                (
                    str(r["variant"]),
                    str(r["method"]),
                    checkpoint,
                    format_ci(r, value),
                    f"{untaught_name} {format_ci(r, untaught)}" if untaught_name else "none",
                    format_ci(r, p_untaught, 2) if untaught_name else "",
                    f"{controller_name} {format_ci(r, f'best_controller_{statistic}')}"
                    if controller_name
                    else "none",
                    format_ci(r, p_controller, 2) if controller_name else "",
                )
            )
    if not table:
        return []
    header = (
        "plant",
        "taught learner",
        "checkpoint",
        label,
        f"untaught learner ({label})",
        "P(taught better than untaught)",
        f"best controller ({label})",
        "P(taught better than the best controller)",
    )
    return [
        Paragraph(
            "Did the teaching matter? Every taught learner on the plants where the teacher fails, beside "
            "the plant's untaught learner (plain DDQN) and its best controller (the teacher included)."
        ),
        Table(header, tuple(table)),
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


def targets_blocks(rows: Sequence[Mapping[str, Any]]) -> list[Block]:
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
        statistic = str(r["statistic"]) + (
            f" (value {format_number(r['value'])})" if r.get("value") is not None else ""
        )
        table.append(
            (
                str(r["target"]),
                str(r["method"]) + (f" [{r['variant']}]" if r.get("variant") else ""),
                f"{r['measure']}, {statistic}",
                bound,
                str(r["measured_text"]),
                "**met**" if r["met"] else "**missed**",
                f"{r['without_value']}/{r['seeds']}",
            )
        )
    header = (
        "target",
        "method",
        "measure, statistic",
        "bound",
        "measured",
        "verdict",
        "seeds without a value (counted as not reaching)",
    )
    return [
        Heading("Targets"),
        Paragraph(
            f"{met} of {len(rows)} declared targets met (`[[report.targets]]` of the study spec). Each is "
            "measured over the method's seeds in the spec: a seed that never reached the threshold, "
            "failed or has no record counts with the measure's worst value (never solved: infinite "
            "steps; stability 0), never as dropped."
        ),
        Table(header, tuple(table), "tables/targets.csv"),
    ]


def cost_blocks(rows: Sequence[Mapping[str, Any]], statistic: str = "iqm") -> list[Block]:
    """The report's "Cost" section from :func:`~cartpole_lab.report.cost.cost_rows`' rows (nothing
    without learners): reaching, keeping, wall seconds, and the env steps of training and of the
    selection evaluations."""
    if not rows:
        return []
    label = statistic.upper()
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
                format_worst_seed(r["steps_max"], 0),
                format_ci(r, f"stability_{statistic}", 2),
                format_ci(r, f"final_last_{statistic}"),
                "yes" if stays else "no" if stays is False else "n/a",
                format_steps(r, f"wall_to_threshold_{statistic}", 1),
                format_worst_seed(r["wall_to_threshold_max"], 1),
                format_ci(r, f"training_seconds_{statistic}", 1),
                format_ci(r, f"train_env_steps_{statistic}", 0),
                format_ci(r, f"eval_env_steps_{statistic}", 0)
                if math.isfinite(r.get(f"eval_env_steps_{statistic}", nan))
                else "not recorded",
            )
        )
    header = (
        "method",
        "seeds solved",
        f"env steps to threshold, teacher charged ({label}, every seed [95% CI])",
        "all seeds solved by (steps)",
        f"stability ({label})",
        f"last checkpoint ({label})",
        "stays solved",
        f"wall seconds to threshold ({label}, every seed)",
        "all seeds solved by (s)",
        f"training wall seconds ({label}, every run)",
        f"training env steps per run ({label})",
        f"selection-evaluation env steps per run ({label})",
    )
    out: list[Block] = [Heading("Cost"), Table(header, tuple(table), "tables/cost.csv")]
    sentences = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        text = what_to_use([r for r in rows if r["variant"] == variant], statistic)
        sentences.append(f"{variant}: {text}" if multi else text)
    out.append(
        Paragraph(
            "Wall seconds to threshold: the `wall_seconds` (since the trainer began) of the first greedy "
            "evaluation at the threshold. " + WALL_NOTE + " A method " + STAYS_NOTE + ". Selection-"
            "evaluation env steps: what the periodic greedy evaluations (which pick the best checkpoint) "
            "spent on the plant, per run, beside the steps it trained (`eval_env_steps` of "
            "evaluations.csv; older records: mean length x episodes; else not recorded)."
        )
    )
    out.extend(Paragraph(f"**{text.split(':', 1)[0]}**:{text.split(':', 1)[1]}") for text in sentences)
    return out
