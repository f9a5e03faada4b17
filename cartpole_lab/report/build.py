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

from cartpole_lab.report import analysis as an
from cartpole_lab.report import document as doc
from cartpole_lab.report import stats
from cartpole_lab.report.claims import ClaimResult, evaluate_claims, evaluate_questions
from cartpole_lab.report.figures import Figure, all_figures
from cartpole_lab.report.records import StudyRecords, load_study_records
from cartpole_lab.report.animation import animate_study

logger = logging.getLogger(__name__)

SUMMARY_FILE = "report.json"
"""Machine-readable digest of a study report (headline rows, claims, provenance): read by the index."""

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
            raise ValueError(f"{path}: invalid TOML: {exc}") from None
        name = str(data.get("name") or path.stem)
        return name, str(path), data, text
    return str(study), "", {}, ""


# --- formatting ------------------------------------------------------------------------------------


def _fmt(x: Any, digits: int = 1) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        if math.isnan(x):
            return "n/a"
        if math.isinf(x):
            return "never" if x > 0 else "-inf"
        return f"{x:,.{digits}f}"
    return str(x)


def _ci(row: Mapping[str, Any], key: str, digits: int = 1, scale: float = 1.0) -> str:
    nan = float("nan")  # a digest of an older report may lack a column
    est = stats.Estimate(row.get(key, nan), row.get(f"{key}_ci_low", nan), row.get(f"{key}_ci_high", nan), 0)
    if not np.isfinite(est.value):
        return "n/a"
    v, lo, hi = est.value * scale, est.low * scale, est.high * scale
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{v:,.{digits}f}"
    return f"{v:,.{digits}f} [{lo:,.{digits}f}, {hi:,.{digits}f}]"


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


def _from_json(x: Any) -> Any:
    if isinstance(x, str) and x in ("nan", "inf", "-inf"):
        return float(x)
    if isinstance(x, Mapping):
        return {k: _from_json(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_from_json(v) for v in x]
    return x


# --- the report --------------------------------------------------------------------------------------


def _solved(r: Mapping[str, Any], key: str) -> str:
    return f"{_ci(r, key, 0)} ({r['solved']}/{r['seeds']} solved)"


def headline_table(rows: Sequence[Mapping[str, Any]], statistic: str) -> doc.Table:
    """The per-method headline: greedy sample efficiency with solved counts, stability, last and best
    final return, control effort (where it discriminates) and robustness, with 95% CIs."""
    s = statistic.upper()
    effort = any(np.isfinite(r.get("mean_abs_force", np.nan)) for r in rows)
    robust = any(np.isfinite(r.get("robustness", np.nan)) for r in rows)
    header = [
        "method",
        "runs",
        f"greedy env steps to threshold, teacher charged ({s} of solved [95% CI])",
        "own env steps",
        "stability after solve",
        f"final greedy return, last ({s} [95% CI])",
        "best checkpoint",
    ]
    header += ["mean abs force (N)"] * effort + ["robustness (mean return over conditions)"] * robust
    out = []
    for r in rows:
        runs = f"{r['runs']}" + (f" ({r['failed']} failed)" if r["failed"] else "")
        if r.get("trained", r.get("role") != "controller"):
            steps, own = _solved(r, "greedy_steps") if "solved" in r else "n/a", _ci(r, "greedy_own_steps", 0)
            stab, best = _ci(r, "stability", 2), _ci(r, "final_best")
        else:
            steps = own = stab = best = "— (not trained)"
        row = [r["method"], runs, steps, own, stab, _ci(r, "final_last"), best]
        row += [_ci(r, "mean_abs_force", 2)] * effort + [_ci(r, "robustness")] * robust
        out.append(tuple(row))
    return doc.Table(tuple(header), tuple(out))


def _claims_table(claims: Sequence[ClaimResult], multi_variant: bool, seed_report: bool) -> doc.Table:
    if seed_report:
        header = (
            "claim, tested as stated",
            "seed report (section: its words)",
            "verdict",
            "evidence (95% CI)",
        )
    else:
        header = ("question", "verdict", "evidence (95% CI)")
    rows = []
    for c in claims:
        claim = f"{c.claim} [{c.variant}]" if multi_variant else c.claim
        if seed_report:
            rows.append((claim, f"§{c.section}: “{c.words}”", f"**{c.verdict}**", c.evidence))
        else:
            rows.append((claim, f"**{c.verdict}**", c.evidence))
    return doc.Table(header, tuple(rows), "tables/claims.csv" if seed_report else "tables/questions.csv")


def _claim_rows(claims: Sequence[ClaimResult]) -> list[dict[str, Any]]:
    return [
        {
            "claim": c.claim,
            "section": c.section,
            "words": c.words,
            "variant": c.variant,
            "verdict": c.verdict,
            "estimate": c.estimate.value,
            "ci_low": c.estimate.low,
            "ci_high": c.estimate.high,
            "evidence": c.evidence,
        }
        for c in claims
    ]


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
        raise ValueError(f"statistic: expected one of {', '.join(stats.STATISTICS)}, got {statistic!r}")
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

    analysis = an.analyse(records, statistic)
    tables = {
        "runs": an.runs_table(analysis),
        "sample_efficiency": an.sample_efficiency_table(analysis, seed),
        "stability": an.stability_table(analysis, seed),
        "final_performance": an.final_table(analysis, seed),
        "training_returns": an.training_table(analysis, seed),
        "probability_of_improvement": an.improvement_table(analysis, seed),
        "control_effort": an.effort_table(analysis, seed),
        "robustness": an.robustness_table(analysis, seed),
        "headline": an.headline_rows(analysis, seed),
    }
    claims = evaluate_claims(analysis, seed)
    questions = evaluate_questions(analysis, seed)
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
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine_description(),
        "compute_seconds": records.compute_s(),
        "study_wall_seconds": records.elapsed_s(),
        "quick": quick,
        "statistic": statistic,
    }
    blocks = _blocks(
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
        "headline": tables["headline"],
        "claims": tables["claims"],
        "questions": tables["questions"],
    }
    (directory / SUMMARY_FILE).write_text(json.dumps(_json_safe(digest), indent=2) + "\n", encoding="utf-8")
    write_index(root)
    return BuiltReport(
        name, directory, markdown, page, figures, table_paths, claims, records, anim_files, questions
    )


def _records_version(manifest: Mapping[str, Any]) -> str:
    for key in ("code_version", "git_commit", "commit", "version"):
        value = manifest.get(key)
        if isinstance(value, str) and value:
            return value
        if isinstance(value, Mapping):
            return ", ".join(f"{k} {v}" for k, v in value.items())
    return "not recorded"


def _animate(records: StudyRecords, directory: Path, video: bool = False) -> tuple[list[Path], str]:

    try:
        files, note = animate_study(records, directory)
        if not video:  # the MP4 twin is for the HTML page only
            for f in [f for f in files if f.suffix == ".mp4"]:
                f.unlink()
            files = [f for f in files if f.suffix != ".mp4"]
        return files, note
    except Exception as exc:  # an animation problem must not cost the whole report
        logger.warning("animation failed: %s", exc)
        return [], f"not made: {type(exc).__name__}: {exc}"


def _blocks(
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
                f"`{prov['records_code_version']}` (the report's own build, date, machine and timings: "
                "[report.json](report.json))",
                f"Runs: {len(records.complete)} complete, {len(records.failed)} failed, "
                f"{len(records.incomplete)} incomplete, over {len(analysis.methods)} methods x "
                f"{len(analysis.variants)} variants",
                f"Statistics: {s} across seeds; 95% percentile-bootstrap confidence intervals over seeds "
                "(scipy.stats.bootstrap); probability of improvement from the Mann-Whitney U statistic. "
                "Every measure is defined in docs/report.md.",
            )
        )
    )
    if records.failed or records.incomplete:
        b.append(doc.Heading("Runs that did not complete"))
        rows = [(r.run_id, r.method, r.variant, str(r.seed), r.status, r.error) for r in records.failed]
        rows += [(r.run_id, r.method, r.variant, str(r.seed), r.status, "") for r in records.incomplete]
        b.append(doc.Table(("run", "method", "variant", "seed", "status", "error"), tuple(rows)))
        b.append(doc.Paragraph("The statistics below use the complete runs only."))

    b.append(doc.Heading("Headline"))
    b.append(headline_table(tables["headline"], st))
    thresholds = sorted({f"{g.task.threshold:g}" for g in analysis.groups if g.task and g.trained})
    b.append(
        doc.Paragraph(
            "Greedy env steps: environment steps until the first periodic greedy evaluation whose mean "
            f"return reaches the task's threshold ({', '.join(thresholds) or 'n/a'}), the teacher's steps "
            f"charged; the {s} is over the seeds that solved, and the solved count is beside it. Own env "
            "steps: the same without the teacher's. Stability: after the first solve, the share of later "
            "greedy evaluations still at the threshold. Final: the last checkpoint and the best one "
            "(selected on the periodic evaluations, whose episodes are disjoint from the final ones), "
            "both on the same final episodes."
        )
    )

    b.append(doc.Heading("Claims of the project report"))
    if claims:
        b.append(doc.Paragraph(_verdict_counts(claims) + " " + _RULE))
        b.append(_claims_table(claims, multi, True))
    else:
        b.append(doc.Paragraph("This study has none of the methods the project report's claims are about."))
    if questions:
        b.append(doc.Heading("Our questions"))
        b.append(doc.Paragraph(_verdict_counts(questions) + " Not claims of the project report. " + _RULE))
        b.append(_claims_table(questions, multi, False))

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
            (r["method"], r["variant"], f"{r['threshold']:g}", f"{r['solved']}/{r['seeds']}",
             _ci(r, f"steps_{st}", 0), _ci(r, f"own_steps_{st}", 0), _ci(r, f"episodes_{st}", 0),
             _fmt(r["median_steps_all_seeds"], 0), _ci(r, f"auc_{st}", 3), _ci(r, f"first_eval_{st}"))
            for r in eff
        ]  # fmt: skip
        header = ("method", "variant", "threshold", "solved", f"env steps, teacher charged ({s} of solved)",
                  "own env steps", "training episodes", "median env steps, all seeds",
                  "area under greedy curve", "first greedy evaluation")  # fmt: skip
        b.append(doc.Table(header, tuple(rows), "tables/sample_efficiency.csv"))
        b.append(
            doc.Paragraph(
                "Area under the greedy curve: the greedy return as a step function of environment steps "
                "(teacher charged; 0 before the first evaluation), integrated over the variant's common budget "
                "(the last evaluation of the shortest run that trained its whole budget; n/a for a run that "
                "stopped before it) and divided by budget x maximum return. First greedy "
                "evaluation: before the first own step (after any prefill or pretraining)."
            )
        )
    stab = tables["stability"]
    if stab:
        b.append(doc.Heading("Stability", 3))
        rows = [
            (r["method"], r["variant"], f"{r['seeds_measured']}/{r['seeds']}", _ci(r, f"stability_{st}", 2),
             str(r["seeds_stability_ge_0.9"]), _ci(r, f"best_last_gap_{st}"))
            for r in stab
        ]  # fmt: skip
        header = ("method", "variant", "seeds measured", f"stability ({s} [95% CI])",
                  "seeds with stability >= 0.9", "best - last greedy evaluation")  # fmt: skip
        b.append(doc.Table(header, tuple(rows), "tables/stability.csv"))
    final = tables["final_performance"]
    if final:
        b.append(doc.Heading("Final greedy return", 3))
        rows = [
            (r["method"], r["variant"], str(r["runs"]), _ci(r, f"last_{st}"), _ci(r, f"best_{st}"),
             f"{r['seeds_at_threshold_last']}/{r['runs']}", _fmt(r["median_last"]))
            for r in final
        ]  # fmt: skip
        header = ("method", "variant", "runs", f"last checkpoint ({s} [95% CI])", "best checkpoint",
                  "seeds at threshold (last)", "median (last)")  # fmt: skip
        b.append(doc.Table(header, tuple(rows), "tables/final_performance.csv"))
    poi = tables["probability_of_improvement"]
    if poi:
        b.append(doc.Heading("Probability of improvement over the reference learner", 3))
        rows = [(r["x"], r["y"], r["measure"], _ci(r, "p_improvement", 2), r["verdict"]) for r in poi]
        header = ("X", "Y (reference)", "measure", "P(X better than Y) [95% CI]", "X better?")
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
                _ci(r, f"episodes_195_{st}", 0),
                f"{r['solved_475']}/{r['seeds']}",
                _ci(r, f"steps_475_{st}", 0),
                _ci(r, f"early_return_{st}"),
            ]
            if horizon_500:
                row.append(_ci(r, f"overall_accuracy_{st}", 1, 100.0))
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
            (r["method"], r["variant"], r["condition"], str(r["runs"]), _ci(r, f"return_{st}"))
            for r in rob
        ]  # fmt: skip
        header = ("method", "variant", "condition", "runs", f"final return, {s} [95% CI]")
        b.append(doc.Table(header, tuple(rows), "tables/robustness.csv"))
    effort = tables["control_effort"]
    if effort:
        b.append(doc.Heading("Control effort", 3))
        rows = [(r["method"], r["variant"], str(r["runs"]), _ci(r, "mean_abs_force", 3)) for r in effort]
        header = ("method", "variant", "runs", f"mean abs force per step, N ({s} [95% CI])")
        b.append(doc.Table(header, tuple(rows), "tables/control_effort.csv"))
    b.append(doc.Paragraph("Every run: [tables/runs.csv](tables/runs.csv)."))
    if spec_text:
        b.append(doc.Heading("Study spec"))
        b.append(doc.Code(spec_text, "toml"))
    return b


_RULE = (
    "A comparison holds when the 95% CI of the probability of improvement lies above 0.5, does not hold "
    "when it lies below, and is inconclusive when it contains 0.5."
)


def _verdict_counts(claims: Sequence[ClaimResult]) -> str:
    held = sum(c.verdict == "held" for c in claims)
    failed = sum(c.verdict == "did not hold" for c in claims)
    return f"{held} held, {failed} did not hold, {len(claims) - held - failed} inconclusive."


# --- the index ------------------------------------------------------------------------------------------


def _load_digests(root: Path) -> list[dict[str, Any]]:
    out = []
    for path in sorted(root.glob(f"*/{SUMMARY_FILE}")):
        try:
            out.append(_from_json(json.loads(path.read_text(encoding="utf-8"))))
        except (OSError, json.JSONDecodeError) as exc:
            logger.warning("skipping %s: %s", path, exc)
    return out


def write_index(root: str | Path) -> Path:
    """Rewrite ``root/README.md``: every study report under ``root`` and the headline table."""
    root = Path(root)
    digests = _load_digests(root)
    blocks: list[doc.Block] = [
        doc.Heading("Reports", 1),
        doc.Paragraph(
            "One folder per study, regenerated from the run records by `cartpole-lab report "
            "studies/NAME.toml`. Every number carries a 95% bootstrap confidence interval across seeds."
        ),
    ]
    rows = []
    for d in digests:
        verdicts = [c.get("verdict") for c in d.get("claims", [])]
        claims = (
            f"{verdicts.count('held')} held, {verdicts.count('did not hold')} did not hold, "
            f"{verdicts.count('inconclusive')} inconclusive"
            if verdicts
            else "none tested"
        )
        runs = d.get("runs", {})
        prov = d.get("provenance", {})
        rows.append(
            (
                f"[{d['name']}]({d['name']}/index.md)",
                " ".join(str(d.get("description", "")).split())[:120],
                f"{runs.get('complete', 0)} complete, {runs.get('failed', 0)} failed",
                claims,
                f"`{str(prov.get('records_code_version', ''))[:12]}`",
            )
        )
    blocks.append(doc.Table(("study", "description", "runs", "claims of the project report", "records code"),
                            tuple(rows)))  # fmt: skip
    blocks.append(doc.Heading("Headline"))
    for d in digests:
        if d.get("headline"):
            blocks.append(doc.Heading(d["name"], 3))
            blocks.append(headline_table(d["headline"], str(d.get("provenance", {}).get("statistic", "iqm"))))
    path = root / "README.md"
    root.mkdir(parents=True, exist_ok=True)
    path.write_text(doc.to_markdown(blocks), encoding="utf-8")
    return path
