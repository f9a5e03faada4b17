"""A study report's learners side by side, as Markdown for ``benchmarks/RESULTS.md``.

Reads the committed report's CSV tables (``report/NAME/tables/``), so the numbers are the
report's own, never typed by hand: per method, seeds solved, env steps to the greedy threshold
(teacher charged; median over all seeds, unsolved seeds counting as never), own steps, wall
seconds to the threshold, stability after the first solve, and the final return of the last and
the best checkpoint. The ratio column compares the median steps with a reference method's.

Run: ``python benchmarks/study_results.py peers --reference sb3-dqn``
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path


def _rows(path: Path) -> dict[str, dict[str, str]]:
    with path.open(newline="") as f:
        return {r["method"]: r for r in csv.DictReader(f)}


def _num(text: str, digits: int = 0) -> str:
    x = float(text)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "never"
    return f"{x:,.{digits}f}"


def table(report: Path, reference: str | None) -> str:
    """The Markdown table of a report's learners."""
    tables = report / "tables"
    eff, cost = _rows(tables / "sample_efficiency.csv"), _rows(tables / "cost.csv")
    stab, final = _rows(tables / "stability.csv"), _rows(tables / "final_performance.csv")
    ref = float(eff[reference]["median_steps_all_seeds"]) if reference in eff else None
    lines = [
        "| method | seeds solved | median env steps to 475, teacher charged (all seeds) | ratio to "
        f"{reference or '-'} | median own steps | wall s to 475 (IQM of solved) | stability (IQM) | "
        "final, last (IQM) | final, best (IQM) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for method, e in eff.items():
        med = float(e["median_steps_all_seeds"])
        ratio = f"{med / ref:.2f}x" if ref and math.isfinite(med) and math.isfinite(ref) else "n/a"
        c, s, fi = cost.get(method, {}), stab.get(method, {}), final.get(method, {})
        lines.append(
            f"| {method} | {e['solved']}/{e['seeds']} | {_num(e['median_steps_all_seeds'])} | {ratio} | "
            f"{_num(e['median_own_steps_all_seeds'])} | {_num(c.get('wall_to_threshold_iqm', 'nan'), 1)} | "
            f"{_num(s.get('stability_iqm', 'nan'), 2)} | {_num(fi.get('last_iqm', 'nan'), 1)} | "
            f"{_num(fi.get('best_iqm', 'nan'), 1)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", help="the study's report folder name under report/")
    parser.add_argument("--reference", help="method the median steps are compared with")
    parser.add_argument("--report-dir", default="report")
    args = parser.parse_args()
    print(table(Path(args.report_dir) / args.study, args.reference))


if __name__ == "__main__":
    main()
