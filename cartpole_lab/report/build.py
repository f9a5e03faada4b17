"""Build a study's report from its run records: ``report/<study>/index.md``, ``index.html``, figures, CSVs.

:func:`build_report` orchestrates: it reads the spec and the records (:mod:`.files`,
:mod:`.records`), measures and aggregates them (:mod:`.analysis`, :mod:`.tables`), tests the seed
report's claims and our questions (:mod:`.claims`), draws the figures (:mod:`.figures`), lays the
report out section by section (:mod:`.layout`) and writes everything under ``out_dir / <study>``
with its digest, ``report.json`` (:mod:`.digests`); then :func:`~cartpole_lab.report.readme.write_index`
rewrites ``out_dir / README.md``, the index of every study report. Nothing in a report is typed in by
hand: a number that is not in the records is not in the report.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cartpole_lab.csv_tables import write_table
from cartpole_lab.errors import ConfigError
from cartpole_lab.outputs import relocate, staged_dir
from cartpole_lab.report import document, stats, tables, violations
from cartpole_lab.report.analysis import StudyAnalysis, analyse, declared_auc_budget
from cartpole_lab.report.animation import animate_study
from cartpole_lab.report.claims import ClaimResult, evaluate_claims, evaluate_questions
from cartpole_lab.report.cost import cost_rows
from cartpole_lab.report.digests import TABLES_DIR, report_provenance, write_digest
from cartpole_lab.report.figures import Figure, all_figures
from cartpole_lab.report.files import read_spec
from cartpole_lab.report.layout import ReportContext, report_blocks
from cartpole_lab.report.loader import StudyRecords, load_study_records
from cartpole_lab.report.readme import write_index
from cartpole_lab.report.targets import evaluate_targets
from cartpole_lab.report.teacher import beat_the_teacher, teacher_rows

logger = logging.getLogger(__name__)

__all__ = ["QUICK_DIR", "BuiltReport", "build_report", "primary_shaping", "write_index"]

QUICK_DIR = "_quick"


@dataclass
class BuiltReport:
    """What :func:`build_report` wrote."""

    name: str
    directory: Path
    markdown: Path
    html: Path | None
    figures: list[Figure]
    tables: dict[str, Path]
    claims: list[ClaimResult]
    records: StudyRecords
    animation: list[Path]
    questions: list[ClaimResult] = dataclasses.field(default_factory=list)

    def __str__(self) -> str:
        return str(self.markdown)


def build_report(
    study: str | Path,
    runs_dir: str | Path = "runs",
    out_dir: str | Path = "report",
    quick: bool = False,
    statistic: str = "iqm",
    animation: bool = False,
    seed: int = 0,
    html: bool = False,
    figures: bool = True,
) -> BuiltReport:
    """Build the report of one study from its run records.

    Parameters
    ----------
    study : str or Path
        The study spec (``studies/NAME.toml``) or the study's name.
    runs_dir : str or Path
        Root of the run records (``runs/``); the study's are in ``runs_dir/NAME`` (quick:
        ``runs_dir/_quick/NAME``).
    out_dir : str or Path
        Root of the reports; this one goes to ``out_dir/NAME`` (quick: ``out_dir/_quick/NAME``),
        and ``README.md`` there is rewritten to index every study report.
    statistic : {"iqm", "median", "mean"}
        Aggregate across seeds.
    animation : bool
        Also render the side-by-side animation (a GIF; needs the environments' renderer).
    seed : int
        Seed of the bootstrap resampling.
    html : bool
        Also write ``index.html`` (figures embedded) and SVG figures (and an MP4 of the animation):
        built on demand, git-ignored; the committed report is Markdown, CSV, JSON and PNG.
    figures : bool
        Draw the figures (the default). ``False`` writes the text, tables and ``report.json``
        only, several times faster (drawing is most of a report's time), and says in the
        figures section that they were not drawn; with ``html`` it has no effect.

    Raises
    ------
    FileNotFoundError
        No records for the study.
    ValueError
        Unknown statistic or unreadable spec.
    """
    if statistic not in stats.STATISTICS:
        raise ConfigError(f"statistic: expected one of {', '.join(stats.STATISTICS)}, got {statistic!r}")
    started = time.perf_counter()
    name, spec_path, spec, spec_text = read_spec(study)
    records = load_study_records(name, runs_dir, quick=quick)
    if not spec and isinstance(records.manifest.get("spec"), Mapping):
        spec = dict(records.manifest["spec"])
    methods = [m.get("name") for m in spec.get("methods", []) if isinstance(m, Mapping)]
    variants = [v.get("name") for v in spec.get("variants", []) if isinstance(v, Mapping)]
    records.ordered([m for m in methods if m] or None, [v for v in variants if v] or None)

    root = Path(out_dir) / QUICK_DIR if quick else Path(out_dir)
    final = root / name
    # built in a hidden sibling and put in place whole at the end: a failure or an interrupt in the
    # middle leaves the previous report as it was, and nothing of an earlier build stays stale
    with staged_dir(final, replace=True) as directory:
        source = spec_path or name
        analysis = analyse(records, statistic, auc_budget_steps=declared_auc_budget(spec, source, quick))
        report_tables = _tables(analysis, spec, source, quick, seed)
        shaping = primary_shaping(spec)
        claims = evaluate_claims(analysis, seed, shaping)
        questions = evaluate_questions(analysis, seed, shaping)
        report_tables["claims"] = [claim.row() for claim in claims]
        report_tables["questions"] = [question.row() for question in questions]
        table_paths = {
            key: write_table(directory / TABLES_DIR / f"{key}.csv", rows)
            for key, rows in report_tables.items()
            if rows
        }
        draw = figures or html
        drawn = all_figures(analysis, directory, ("png", "svg") if html else ("png",)) if draw else []
        animation_files: list[Path] = []
        animation_note = ""
        if animation:
            animation_files, animation_note = _animate(records, directory, video=html)

        provenance = report_provenance(name, spec_path, records, quick, statistic)
        context = ReportContext(
            name=name,
            spec=spec,
            spec_text=spec_text,
            records=records,
            analysis=analysis,
            tables=report_tables,
            claims=claims,
            questions=questions,
            figures=drawn,
            figures_drawn=draw,
            animation_files=animation_files,
            animation_note=animation_note,
            provenance=provenance,
            directory=directory,
        )
        blocks = report_blocks(context)
        markdown = directory / "index.md"
        markdown.write_text(document.to_markdown(blocks), encoding="utf-8")
        page = None
        if html:
            page = directory / "index.html"
            page.write_text(
                document.to_html(blocks, f"cartpole-lab report: {name}", directory), encoding="utf-8"
            )
        provenance["report_seconds"] = time.perf_counter() - started
        write_digest(directory, _digest(name, spec, provenance, records, analysis, report_tables))
    write_index(root)
    return BuiltReport(
        name,
        final,
        relocate(markdown, directory, final),
        None if page is None else relocate(page, directory, final),
        drawn,
        {key: relocate(path, directory, final) for key, path in table_paths.items()},
        claims,
        records,
        [relocate(path, directory, final) for path in animation_files],
        questions,
    )


def _tables(
    analysis: StudyAnalysis, spec: Mapping[str, Any], source: str, quick: bool, seed: int
) -> dict[str, list[dict[str, Any]]]:
    """The report's tables by name (each written to ``tables/NAME.csv`` when it has rows)."""
    return {
        "runs": tables.runs_table(analysis),
        "sample_efficiency": tables.sample_efficiency_table(analysis, seed),
        "stability": tables.stability_table(analysis, seed),
        "final_performance": tables.final_table(analysis, seed),
        "training_returns": tables.training_table(analysis, seed),
        "probability_of_improvement": tables.improvement_table(analysis, seed),
        "control_effort": tables.effort_table(analysis, seed),
        "robustness": tables.robustness_table(analysis, seed),
        "safety": violations.safety_table(analysis, seed),  # empty unless a variant declares a safety wrapper
        "headline": tables.headline_rows(analysis, seed),
        "who_wins": teacher_rows(analysis, seed),  # empty unless a hybrid's teacher is a controller method
        "cost": cost_rows(analysis, seed),
        "targets": [target.row() for target in evaluate_targets(analysis, spec, source, quick)],
    }


def _digest(
    name: str,
    spec: Mapping[str, Any],
    provenance: Mapping[str, Any],
    records: StudyRecords,
    analysis: StudyAnalysis,
    report_tables: Mapping[str, list[dict[str, Any]]],
) -> dict[str, Any]:
    """``report.json`` (docs/report.md): provenance, runs, AUC budget, headline, claims, questions,
    targets, cost and, for a study with a teacher, ``beat_the_teacher``."""
    digest: dict[str, Any] = {
        "name": name,
        "description": str(spec.get("description", "")),
        "provenance": provenance,
        "runs": {
            "complete": len(records.complete),
            "failed": len(records.failed),
            "incomplete": len(records.incomplete),
            **({"broken": len(records.broken)} if records.broken else {}),  # report --allow-broken
        },
        "auc_budget": analysis.budget.row(),
        "headline": report_tables["headline"],
        "claims": report_tables["claims"],
        "questions": report_tables["questions"],
        "targets": report_tables["targets"],
        "cost": report_tables["cost"],
    }
    if report_tables["who_wins"]:
        answer = beat_the_teacher(report_tables["who_wins"], analysis.statistic)
        digest["beat_the_teacher"] = answer.digest()  # per checkpoint (last, best)
    return digest


def primary_shaping(spec: Mapping[str, Any]) -> str | None:
    """``[report] primary_shaping`` of a parsed spec (``None``: not declared)."""
    section = spec.get("report")
    value = section.get("primary_shaping") if isinstance(section, Mapping) else None
    return str(value) if value else None


def _animate(records: StudyRecords, directory: Path, video: bool = False) -> tuple[list[Path], str]:
    try:
        return animate_study(records, directory, mp4=video)  # the MP4 twin is for the HTML page only
    except Exception as exc:  # an animation problem must not cost the whole report
        logger.warning("animation failed: %s", exc)
        return [], f"not made: {type(exc).__name__}: {exc}"
