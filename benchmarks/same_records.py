"""Whether two runs directories hold the same records of the same studies (a refactor's check).

Each study's run directories are compared file by file with
:func:`cartpole_lab.study.store.comparable_records` (CSVs and JSON without their wall-clock data,
weights byte for byte); the run ids must match too, so runs already on disk would resume. Typical
use: run the shipped quick studies with the code before and after a change, then compare::

    cartpole-lab study run studies/seed_report.toml --quick --runs-dir /tmp/before   # old checkout
    cartpole-lab study run studies/seed_report.toml --quick --runs-dir /tmp/after    # new checkout
    python benchmarks/same_records.py /tmp/before /tmp/after --quick

Exit 0 when every study compared is the same, 1 when any differs (each difference is printed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cartpole_lab.study.store import comparable_records, study_dir


def differences(before: Path, after: Path) -> list[str]:
    """What differs between two study directories (run ids, files, file contents)."""
    old, new = comparable_records(before), comparable_records(after)
    out = [f"run only in {before}: {run_id}" for run_id in sorted(set(old) - set(new))]
    out += [f"run only in {after}: {run_id}" for run_id in sorted(set(new) - set(old))]
    for run_id in sorted(set(old) & set(new)):
        for name in sorted(set(old[run_id]) | set(new[run_id])):
            if name not in old[run_id] or name not in new[run_id]:
                out.append(f"{run_id}/{name}: in one directory only")
            elif old[run_id][name] != new[run_id][name]:
                out.append(f"{run_id}/{name}: differs")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path, help="runs directory written by the old code")
    parser.add_argument("after", type=Path, help="runs directory written by the new code")
    parser.add_argument("studies", nargs="*", help="study names (default: every study in BEFORE)")
    parser.add_argument("--quick", action="store_true", help="compare the --quick records (runs/_quick/)")
    args = parser.parse_intermixed_args(argv)
    root = study_dir(args.before, "any", args.quick).parent
    names = args.studies or sorted(
        p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith("_")
    )
    failed = False
    for name in names:
        before, after = study_dir(args.before, name, args.quick), study_dir(args.after, name, args.quick)
        if not after.is_dir():
            print(f"{name}: missing in {args.after}")
            failed = True
            continue
        found = differences(before, after)
        runs = sum(1 for p in before.iterdir() if p.is_dir() and not p.name.startswith("."))
        print(f"{name}: {runs} runs, " + ("the same records" if not found else f"{len(found)} differences"))
        for line in found:
            print(f"  {line}")
        failed = failed or bool(found)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
