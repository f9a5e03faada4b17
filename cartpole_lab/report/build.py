"""Build a study's report from its run records: ``report/<study>/index.md``, ``index.html``, figures, CSVs.

:func:`build_report` reads the records (:mod:`.records`), measures and aggregates them
(:mod:`.analysis`, :mod:`.stats`), tests the project report's claims (:mod:`.claims`), draws the
figures (:mod:`.figures`) and writes everything under ``out_dir / <study>``; then
:func:`write_index` rewrites ``out_dir / README.md``, the index of every study report with the
headline table. Nothing in a report is typed in by hand: a number that is not in the records is
not in the report.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import json
import logging
import math
import os
import platform
import shutil
import subprocess
import time
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.errors import ConfigError, StudyFileError
from cartpole_lab.report import analysis as an
from cartpole_lab.report import document as doc
from cartpole_lab.report import stats
from cartpole_lab.report import tables as tb
from cartpole_lab.report.animation import animate_study
from cartpole_lab.report.claims import ClaimResult, evaluate_claims, evaluate_questions
from cartpole_lab.report.cost import cost_rows
from cartpole_lab.report.figures import Figure, all_figures
from cartpole_lab.report.layout import report_blocks
from cartpole_lab.report.provenance import SUMMARY_FILE, load_digests, records_staleness
from cartpole_lab.report.readme import index_markdown
from cartpole_lab.report.records import StudyRecords, load_study_records
from cartpole_lab.report.targets import evaluate_targets
from cartpole_lab.report.teacher import moonshot, teacher_rows

logger = logging.getLogger(__name__)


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


# --- provenance ------------------------------------------------------------------------------------


CODE_PATHS = ("cartpole_lab", "studies", "pyproject.toml", "constraints.txt")
"""What the numbers of a report depend on, relative to the checkout: ``+dirty`` means one of these
has uncommitted changes (the reports themselves, docs or benchmarks being edited do not count, so
building several reports in a row from a clean tree does not mark the later ones dirty)."""


def git_commit(path: Path | None = None) -> str:
    """``<sha>`` of the checkout holding this package (``+dirty`` when its code or study specs have
    uncommitted changes, see :data:`CODE_PATHS`); ``unknown`` outside a git checkout."""
    where = path or Path(__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=where, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()

    try:
        sha = git("rev-parse", "HEAD")
        top = Path(git("rev-parse", "--show-toplevel"))
        dirty = git(
            "status", "--porcelain", "--untracked-files=no", "--", *(str(top / p) for p in CODE_PATHS)
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


def machine_description() -> str:
    """CPU model, cores, OS and Python of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    system = f"{platform.system()} {platform.release()}"
    return f"{cpu}, {os.cpu_count()} logical cores, {system}, Python {platform.python_version()}"


def _read_spec(study: str | Path) -> tuple[str, str, dict[str, Any], str]:
    """(name, spec path, parsed spec, spec text) of a study given by TOML path or by name."""
    path = Path(study)
    if path.suffix == ".toml" or path.exists():
        text = path.read_text(encoding="utf-8")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise StudyFileError(f"{path}: invalid TOML: {exc}") from None
        name = str(data.get("name") or path.stem)
        return name, str(path), data, text
    return str(study), "", {}, ""


# --- files ------------------------------------------------------------------------------------------


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Rows of flat dicts as CSV (full precision; NaN as ``nan``, never solved as ``inf``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([repr(v) if isinstance(v, float) else v for v in (r.get(c, "") for c in columns)])
    return path


def _json_safe(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else str(x)
    if isinstance(x, Mapping):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.generic):
        return _json_safe(x.item())
    return x


# --- the report --------------------------------------------------------------------------------------


def _claim_rows(claims: Sequence[ClaimResult]) -> list[dict[str, Any]]:
    return [c.row() for c in claims]


def build_report(
    study: str | Path,
    runs_dir: str | Path = "runs",
    out_dir: str | Path = "report",
    quick: bool = False,
    statistic: str = "iqm",
    animation: bool = False,
    seed: int = 0,
    html: bool = False,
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
    name, spec_path, spec, spec_text = _read_spec(study)
    records = load_study_records(name, runs_dir, quick=quick)
    if not spec and isinstance(records.manifest.get("spec"), Mapping):
        spec = dict(records.manifest["spec"])
    methods = [m.get("name") for m in spec.get("methods", []) if isinstance(m, Mapping)]
    variants = [v.get("name") for v in spec.get("variants", []) if isinstance(v, Mapping)]
    records.ordered([m for m in methods if m] or None, [v for v in variants if v] or None)

    root = Path(out_dir) / QUICK_DIR if quick else Path(out_dir)
    directory = root / name
    directory.mkdir(parents=True, exist_ok=True)
    # A rebuild replaces what an earlier build wrote, so nothing stale is left behind.
    for sub in ("figures", "tables", "animation"):
        if (directory / sub).is_dir():
            shutil.rmtree(directory / sub)
    if (directory / "index.html").exists():
        (directory / "index.html").unlink()

    declared = an.declared_auc_budget(spec, spec_path or name, quick)
    analysis = an.analyse(records, statistic, auc_budget_steps=declared)
    tables = {
        "runs": tb.runs_table(analysis),
        "sample_efficiency": tb.sample_efficiency_table(analysis, seed),
        "stability": tb.stability_table(analysis, seed),
        "final_performance": tb.final_table(analysis, seed),
        "training_returns": tb.training_table(analysis, seed),
        "probability_of_improvement": tb.improvement_table(analysis, seed),
        "control_effort": tb.effort_table(analysis, seed),
        "robustness": tb.robustness_table(analysis, seed),
        "headline": tb.headline_rows(analysis, seed),
        "who_wins": teacher_rows(analysis, seed),  # empty unless a hybrid's teacher is a controller method
    }
    tables["cost"] = cost_rows(analysis, seed)
    tables["targets"] = [t.row() for t in evaluate_targets(analysis, spec, spec_path or name, quick)]
    primary_shaping = _primary_shaping(spec)
    claims = evaluate_claims(analysis, seed, primary_shaping)
    questions = evaluate_questions(analysis, seed, primary_shaping)
    tables["claims"] = _claim_rows(claims)
    tables["questions"] = _claim_rows(questions)
    table_paths = {
        k: write_csv(directory / "tables" / f"{k}.csv", rows) for k, rows in tables.items() if rows
    }
    figures = all_figures(analysis, directory, ("png", "svg") if html else ("png",))
    anim_files: list[Path] = []
    anim_note = ""
    if animation:
        anim_files, anim_note = _animate(records, directory, video=html)

    provenance = {
        "study": name,
        "spec": spec_path or "(from the records' manifest)",
        "code_version": git_commit(),
        "records_code_version": _records_version(records.manifest),
        **{
            k: v
            for k, v in records_staleness(_records_version(records.manifest)).items()
            if k != "records_commit"
        },
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine_description(),
        "compute_seconds": records.compute_s(),
        "study_wall_seconds": records.elapsed_s(),
        "quick": quick,
        "statistic": statistic,
    }
    blocks = report_blocks(
        name,
        spec,
        spec_text,
        records,
        analysis,
        tables,
        claims,
        questions,
        figures,
        anim_files,
        anim_note,
        provenance,
        directory,
    )
    markdown = directory / "index.md"
    markdown.write_text(doc.to_markdown(blocks), encoding="utf-8")
    page = None
    if html:
        page = directory / "index.html"
        page.write_text(doc.to_html(blocks, f"cartpole-lab report: {name}", directory), encoding="utf-8")
    provenance["report_seconds"] = time.perf_counter() - started
    digest = {
        "name": name,
        "description": str(spec.get("description", "")),
        "provenance": provenance,
        "runs": {
            "complete": len(records.complete),
            "failed": len(records.failed),
            "incomplete": len(records.incomplete),
        },
        "auc_budget": analysis.budget.row(),
        "headline": tables["headline"],
        "claims": tables["claims"],
        "questions": tables["questions"],
        "targets": tables["targets"],
        "cost": tables["cost"],
    }
    if tables["who_wins"]:
        answer = moonshot(tables["who_wins"], statistic)
        digest["moonshot"] = answer.digest()  # per checkpoint (last, best); docs/report.md
    (directory / SUMMARY_FILE).write_text(json.dumps(_json_safe(digest), indent=2) + "\n", encoding="utf-8")
    write_index(root)
    return BuiltReport(
        name, directory, markdown, page, figures, table_paths, claims, records, anim_files, questions
    )


def _primary_shaping(spec: Mapping[str, Any]) -> str | None:
    """``[report] primary_shaping`` of a parsed spec (``None``: not declared)."""
    section = spec.get("report")
    value = section.get("primary_shaping") if isinstance(section, Mapping) else None
    return str(value) if value else None


def _records_version(manifest: Mapping[str, Any]) -> str:
    """The commit the records were written at (``git_commit`` of the runner's ``study.json``)."""
    value = manifest.get("git_commit")
    return value if isinstance(value, str) and value else "not recorded"


def _animate(records: StudyRecords, directory: Path, video: bool = False) -> tuple[list[Path], str]:

    try:
        return animate_study(records, directory, mp4=video)  # the MP4 twin is for the HTML page only
    except Exception as exc:  # an animation problem must not cost the whole report
        logger.warning("animation failed: %s", exc)
        return [], f"not made: {type(exc).__name__}: {exc}"


# --- the index ------------------------------------------------------------------------------------------


def write_index(root: str | Path) -> Path:
    """Rewrite ``root/README.md``: every study report under ``root``, the age of its records and its
    headline (:func:`cartpole_lab.report.readme.index_markdown`)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / "README.md"
    path.write_text(index_markdown(load_digests(root), root.resolve()), encoding="utf-8")
    return path
