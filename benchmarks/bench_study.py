"""Wall time of a study with ``--jobs 1`` and ``--jobs 2``, side by side in one run.

Usage::

    PYTHONPATH=. python benchmarks/bench_study.py [studies/NAME.toml] [--quick] [--repeat N]

Each measurement runs the whole study from scratch into a fresh temporary ``runs/`` directory
(worker start-up included) and checks that both give the same records.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from _timing import machine

from cartpole_lab.study import expand, load_study, run_study
from cartpole_lab.study.store import comparable_records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", nargs="?", default="studies/baselines.toml")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    spec = load_study(args.study, quick=args.quick)
    n = len(expand(spec))
    label = f"{spec.name}{' (quick)' if args.quick else ''}"
    print(f"machine: {machine()}; load average {os.getloadavg()[0]:.2f} (2 cores, shared)")
    print(f"study {label}: {n} runs")
    best: dict[int, float] = {}
    records: dict[int, dict] = {}
    for _ in range(args.repeat):
        for jobs in (1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                start = time.perf_counter()
                result = run_study(spec, runs_dir=tmp, jobs=jobs)
                wall = time.perf_counter() - start
                assert len(result.completed) == n and not result.failed
                records[jobs] = comparable_records(result.records_dir)
            best[jobs] = min(best.get(jobs, float("inf")), wall)
    assert records[1] == records[2], "jobs 1 and jobs 2 gave different records"
    for jobs, wall in best.items():
        print(f"--jobs {jobs}: {wall:6.2f} s (best of {args.repeat}), {wall / n * 1000:6.1f} ms per run")
    print(f"speed-up jobs 2 / jobs 1: {best[1] / best[2]:.2f}x; records identical")


if __name__ == "__main__":
    main()
