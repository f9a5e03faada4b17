"""``cartpole-lab report studies/NAME.toml``: build a study's report from its run records."""

from __future__ import annotations

import argparse
from pathlib import Path

from cartpole_lab.errors import ConfigError, RecordsError
from cartpole_lab.outputs import check_target, child_path, path_argument
from cartpole_lab.report.build import build_report
from cartpole_lab.report.files import read_spec
from cartpole_lab.report.loader import QUICK_DIR, load_study_records
from cartpole_lab.report.readme import update_readme, write_index


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``report`` sub-command."""
    p = sub.add_parser(
        "report",
        help="build a study's report (figures, tables, claims) from its run records",
        description=(
            "Read the run records of a study (runs/NAME/) and write report/NAME/index.md, "
            "report.json, figures (PNG) and tables (CSV) -- with --html also index.html and SVG "
            "figures; then rewrite report/README.md, the index of every study report. --readme "
            "rewrites the README's Findings block (and the index) from the reports."
        ),
    )
    p.add_argument(
        "study",
        nargs="?",
        help="the study spec (studies/NAME.toml) or the study's name (optional with --readme)",
    )
    p.add_argument("--runs-dir", default="runs", type=path_argument, help="root of the run records (runs)")
    p.add_argument(
        "--out",
        default="report",
        type=path_argument,
        help="root of the reports (report); OUT/NAME is rebuilt in place when it is a report "
        "(holds report.json), any other non-empty OUT/NAME needs --force",
    )
    p.add_argument(
        "--force", action="store_true", help="write into an OUT/NAME that is not empty and not a report"
    )
    p.add_argument(
        "--allow-broken",
        action="store_true",
        help="report even when some runs' records do not verify (they are left out and marked BROKEN)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="report the quick runs (RUNS_DIR/_quick/NAME) into OUT/_quick/NAME (git-ignored)",
    )
    p.add_argument(
        "--statistic", choices=("iqm", "median", "mean"), default="iqm", help="aggregate across seeds (iqm)"
    )
    p.add_argument("--animation", action="store_true", help="also render the side-by-side animation (GIF)")
    p.add_argument("--no-animation", action="store_true", help=argparse.SUPPRESS)  # the default now
    p.add_argument(
        "--html",
        action="store_true",
        help="also write index.html, SVG figures (and the animation's MP4); built on demand, git-ignored",
    )
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="write the text, tables and report.json without drawing the figures (several times faster)",
    )
    p.add_argument(
        "--readme",
        nargs="?",
        const="README.md",
        metavar="README",
        help=(
            "rewrite the Findings block of README (README.md) and the index OUT/README.md "
            "(every study's headline table) from the reports under --out"
        ),
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Build the report and print where it is (and/or rewrite the README's Findings and the index)."""

    if args.study is None and args.readme is None:
        raise ConfigError("report: give a study (studies/NAME.toml or NAME), --readme, or both")
    if args.study is None:
        return _readme(args)
    _check_inputs(args)
    built = build_report(
        args.study,
        runs_dir=args.runs_dir,
        out_dir=args.out,
        quick=args.quick,
        statistic=args.statistic,
        animation=args.animation and not args.no_animation,
        html=args.html,
        figures=not args.no_figures,
    )
    records = built.records
    verdicts = [c.verdict for c in built.claims]
    print(
        f"report {built.name}: {len(records.complete)} complete runs, {len(records.failed)} failed, "
        f"{len(records.incomplete)} incomplete; {len(built.figures)} figures, {len(built.tables)} tables"
    )
    for r in records.failed:
        print(f"  failed: {r.run_id}: {r.error}")
    for r in records.broken:
        print(f"  BROKEN (left out, marked in the report): {r.run_id}: {r.error}")
    if verdicts:
        print(
            f"  claims of the project report: {verdicts.count('held')} held, "
            f"{verdicts.count('did not hold')} did not hold, {verdicts.count('inconclusive')} inconclusive"
        )
    print(f"  {built.markdown}" + (f"\n  {built.html}" if built.html else ""))
    return _readme(args) if args.readme is not None else 0


def _check_inputs(args: argparse.Namespace) -> None:
    """Refuse broken records (unless --allow-broken) and a foreign output folder (unless --force)."""
    name = read_spec(args.study)[0]
    root = Path(args.out) / QUICK_DIR if args.quick else Path(args.out)
    check_target(
        child_path(root, name, what="study name"),
        force=args.force,
        flag="--out",
        kind="dir",
        owned_by="report.json",
    )
    try:
        records = load_study_records(name, args.runs_dir, quick=args.quick)
    except FileNotFoundError:
        return  # build_report says so
    if records.broken and not args.allow_broken:
        first = records.broken[0]
        raise RecordsError(
            f"report {name}: {len(records.broken)} run(s) have records that do not verify, e.g. "
            f"{first.run_id}: {first.error.split('; ')[0]} (study run redoes them; --allow-broken "
            "reports without them, marked)"
        )


def _readme(args: argparse.Namespace) -> int:
    readme = Path(args.readme)
    if not readme.is_file():
        raise ConfigError(f"--readme: {readme} is not a file")
    update_readme(readme, args.out)
    index = write_index(args.out)
    print(f"  Findings block of {readme} and {index} rewritten from {args.out}/*/report.json")
    return 0
