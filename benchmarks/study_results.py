"""A study report's learners side by side, as a Markdown section for ``benchmarks/RESULTS.md``.

Reads the committed report's CSV tables (``report/NAME/tables/``) and its ``report.json``, so the
numbers are the report's own, never typed by hand: per method (and variant), seeds solved, env
steps to the greedy threshold (teacher charged; median over all seeds, unsolved seeds counting as
never), own steps, wall seconds to the threshold, stability after the first solve, and the final
return of the last and the best checkpoint. The ratio column compares the median steps with a
reference method's. The section's first line names the command that wrote it and the commits the
numbers come from: the report's ``code_version`` (the build) and ``records_code_version`` (the
commit that made the run records), with the runs and the study's wall time from its provenance.

Run: ``python benchmarks/study_results.py peers --reference sb3-dqn`` (``--table-only``: the
table without the heading and the provenance line).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import shlex
from pathlib import Path
from typing import Any

from cartpole_lab.report.formatting import format_value


def _rows(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    with path.open(newline="") as f:
        return {(r["method"], r.get("variant", "")): r for r in csv.DictReader(f)}


def _num(text: str, digits: int = 0) -> str:
    """A CSV cell as the report writes numbers (``n/a``, ``never`` for a never-reached infinity)."""
    return format_value(float(text), digits)


def _threshold(eff: dict[tuple[str, str], dict[str, str]]) -> str:
    values = {float(r["threshold"]) for r in eff.values() if r.get("threshold")}
    return f"{values.pop():g}" if len(values) == 1 else "the threshold"


def table(report: Path, reference: str | None) -> str:
    """The Markdown table of a report's learners (one row per method, or per method and variant)."""
    tables = report / "tables"
    eff, cost = _rows(tables / "sample_efficiency.csv"), _rows(tables / "cost.csv")
    stab, final = _rows(tables / "stability.csv"), _rows(tables / "final_performance.csv")
    multi = len({v for _, v in eff}) > 1
    refs = {v: float(r["median_steps_all_seeds"]) for (m, v), r in eff.items() if m == reference}
    at = _threshold(eff)
    lines = [
        f"| method | seeds solved | median env steps to {at}, teacher charged (all seeds) | ratio to "
        f"{reference or '-'} | median own steps | wall s to {at} (IQM, every seed) | stability (IQM, "
        "never solved = 0) | final, last (IQM) | final, best (IQM) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for key, e in eff.items():
        method, variant = key
        med, ref = float(e["median_steps_all_seeds"]), refs.get(variant)
        ratio = f"{med / ref:.2f}x" if ref and math.isfinite(med) and math.isfinite(ref) else "n/a"
        c, s, fi = cost.get(key, {}), stab.get(key, {}), final.get(key, {})
        name = f"{method} [{variant}]" if multi else method
        lines.append(
            f"| {name} | {e['solved']}/{e['seeds']} | {_num(e['median_steps_all_seeds'])} | {ratio} | "
            f"{_num(e['median_own_steps_all_seeds'])} | {_num(c.get('wall_to_threshold_iqm', 'nan'), 1)} | "
            f"{_num(s.get('stability_iqm', 'nan'), 2)} | {_num(fi.get('last_iqm', 'nan'), 1)} | "
            f"{_num(fi.get('best_iqm', 'nan'), 1)} |"
        )
    return "\n".join(lines)


def provenance_line(report: Path, command: str) -> str:
    """``Command: ... — report built at <code_version>, records made by <records_code_version>; ...``."""
    digest: dict[str, Any] = {}
    if (report / "report.json").is_file():
        digest = json.loads((report / "report.json").read_text(encoding="utf-8"))
    prov, runs = digest.get("provenance", {}), digest.get("runs", {})
    parts = [
        f"report built at code_version `{prov.get('code_version', 'unknown')}`",
        f"run records made by records_code_version `{prov.get('records_code_version', 'unknown')}`",
    ]
    if prov.get("records_stale_text"):
        parts.append(f"at that build: {prov['records_stale_text']}")
    if runs:
        parts.append(f"{runs.get('complete', 0)} runs complete, {runs.get('failed', 0)} failed")
    wall = prov.get("study_wall_seconds")
    if isinstance(wall, (int, float)) and math.isfinite(wall):
        machine = prov.get("machine", "an unrecorded machine")
        parts.append(
            f"the study's wall time (first run's start to last run's end) {wall:,.0f} s on {machine}"
        )
    if prov.get("date"):
        parts.append(f"built {prov['date']}")
    return f"Command: `{command}` (from `{report.as_posix()}/tables/*.csv`; " + "; ".join(parts) + ")."


def section(report: Path, reference: str | None, command: str, title: str | None = None) -> str:
    """A ``### `` section: heading, the provenance line (:func:`provenance_line`) and the table."""
    heading = title or f"The `{report.name}` study's learners side by side"
    return f"### {heading}\n\n{provenance_line(report, command)}\n\n{table(report, reference)}\n"


def update_results(results: Path) -> list[str]:
    """Rewrite, in ``results`` (``benchmarks/RESULTS.md``), every study section's provenance line and
    the table that follows it from the committed report its command names; returns the commands."""
    lines = results.read_text(encoding="utf-8").splitlines()
    done = []
    for i, line in enumerate(lines):
        m = re.match(r"Command: `(python benchmarks/study_results\.py [^`]*)`", line)
        if not m:
            continue
        args = shlex.split(m.group(1))[2:]
        study = args[0]
        reference = args[args.index("--reference") + 1] if "--reference" in args else None
        report_dir = args[args.index("--report-dir") + 1] if "--report-dir" in args else "report"
        report = Path(report_dir) / study
        lines[i] = provenance_line(report, m.group(1))
        start = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("| method |"))
        end = next((j for j in range(start, len(lines)) if not lines[j].startswith("|")), len(lines))
        lines[start:end] = table(report, reference).splitlines()
        done.append(m.group(1))
    results.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return done


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", nargs="?", help="the study's report folder name under report/")
    parser.add_argument("--reference", help="method the median steps are compared with")
    parser.add_argument("--report-dir", default="report")
    parser.add_argument("--title", help="the section's heading (default: the study's learners side by side)")
    parser.add_argument("--table-only", action="store_true", help="the table alone, no heading or provenance")
    parser.add_argument(
        "--update",
        metavar="RESULTS",
        help=(
            "rewrite every study section of this file (benchmarks/RESULTS.md) from the committed reports; "
            "STUDY is ignored"
        ),
    )
    args = parser.parse_args()
    if args.update:
        for command in update_results(Path(args.update)):
            print(f"updated: {command}")
        return
    if not args.study:
        parser.error("a study name is needed (or --update RESULTS)")
    report = Path(args.report_dir) / args.study
    if args.table_only:
        print(table(report, args.reference))
        return
    command = f"python benchmarks/study_results.py {args.study}" + (
        f" --reference {args.reference}" if args.reference else ""
    )
    if args.report_dir != "report":
        command += f" --report-dir {shlex.quote(args.report_dir)}"
    if args.title:
        command += f" --title {shlex.quote(args.title)}"
    print(section(report, args.reference, command, args.title), end="")


if __name__ == "__main__":
    main()
