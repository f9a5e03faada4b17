"""Measure the CLI's error handling over many fuzzed inputs (the table of issue 15).

Draws ``--cli`` command lines and ``--studies`` study files from the strategies of
``tests/test_cli_fuzz.py`` (fixed seed, derandomized), runs each in-process from a scratch
directory, and counts: exit 0 / 1 / 2, other exit codes, tracebacks, internal errors, hangs::

    PYTHONPATH=. python benchmarks/reliability_fuzz.py --cli 300 --studies 100
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import io
import signal
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cartpole_lab.cli import main
from tests.test_cli_fuzz import HANG_SECONDS, Hang, _alarm, cli_args, study_text


def classify(argv: list[str], scratch: Path) -> str:
    scratch.mkdir(parents=True, exist_ok=True)
    (scratch / "plain.txt").write_text("not a model\n")
    argv = [a.replace("{dir}", str(scratch)).replace("{file}", str(scratch / "plain.txt")) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(HANG_SECONDS)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 0
    except Hang:
        return "hang"
    except Exception:
        return "traceback"
    finally:
        signal.alarm(0)
    text = out.getvalue() + err.getvalue()
    if "Traceback" in text:
        return "traceback"
    if "internal error" in text:
        return "internal error"
    if code in (0, 1, 2):
        return f"exit {code}"
    return f"exit {code} (unexpected)"


def measure(strategy: st.SearchStrategy, n: int, make_argv) -> collections.Counter:
    counts: collections.Counter = collections.Counter()
    root = Path(tempfile.mkdtemp(prefix="cartpole-lab-fuzz-"))
    index = iter(range(10**9))

    @settings(max_examples=n, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(strategy)
    def run(example: object) -> None:
        work = root / str(next(index))
        work.mkdir()
        with contextlib.chdir(work):
            counts[classify(make_argv(example, work), work / "scratch")] += 1

    run()
    return counts


def _study_argv(example: tuple[str, str], work: Path) -> list[str]:
    text, action = example
    studies = work / "studies"
    studies.mkdir()
    (studies / "fuzz.toml").write_text(text, encoding="utf-8", errors="replace")
    if action == "list":
        return ["study", "list", "--studies-dir", str(studies), "--runs-dir", str(work / "runs")]
    return ["study", action, str(studies / "fuzz.toml"), "--runs-dir", str(work / "runs")]


def main_() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cli", type=int, default=300)
    parser.add_argument("--studies", type=int, default=100)
    args = parser.parse_args()
    rows = {
        "CLI inputs": measure(cli_args, args.cli, lambda argv, work: list(argv)),
        "study files": measure(
            st.tuples(study_text, st.sampled_from(["check", "status", "list"])), args.studies, _study_argv
        ),
    }
    kinds = ["exit 0", "exit 1", "exit 2", "traceback", "internal error", "hang"]
    print("| category | tried | " + " | ".join(kinds) + " | other |")
    print("|---|---|" + "---|" * (len(kinds) + 1))
    for name, counts in rows.items():
        other = sum(v for k, v in counts.items() if k not in kinds)
        cells = " | ".join(str(counts.get(k, 0)) for k in kinds)
        print(f"| {name} | {sum(counts.values())} | {cells} | {other} |")


if __name__ == "__main__":
    main_()
