"""Measure the CLI's error handling (benchmarks/RESULTS.md, "Reliability: hostile inputs").

- ``--cli`` command lines and ``--studies`` study files drawn from the strategies of
  ``tests/test_cli_fuzz.py`` (fixed seed, derandomized), each run in-process from a scratch
  directory: exit 0 / 1 / 2, other exit codes, tracebacks, internal errors, hangs.
- corrupted model files: each shipped model damaged in 28 ways, then ``cartpole-lab eval``: a clean
  exit 2 names the model; exit 0 is silently wrong unless the damage is harmless.
- every policy on every environment (``evaluate``): it runs (a controller adapted to the env, a
  model on the env it was trained on) or is refused with ``PolicyMismatchError``.

::

    PYTHONPATH=. python benchmarks/reliability_fuzz.py --cli 300 --studies 100
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import hashlib
import io
import json
import shutil
import signal
import sys
import tempfile
import warnings
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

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

    @settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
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


ROOT = Path(__file__).resolve().parent.parent
MODELS = ("hc-seed0", "ddqn-seed0")
HARMLESS = {"records deleted"}


def _meta(model: Path) -> dict:
    return json.loads((model / "metadata.json").read_text())


def _edit_meta(fn):
    def do(model: Path) -> None:
        meta = _meta(model)
        fn(meta)
        (model / "metadata.json").write_text(json.dumps(meta))

    return do


def _weights(model: Path) -> Path:
    return model / _meta(model)["file"]


def _rehash(model: Path) -> None:
    meta = _meta(model)
    meta["sha256"] = hashlib.sha256(_weights(model).read_bytes()).hexdigest()
    (model / "metadata.json").write_text(json.dumps(meta))


def _edit_bytes(fn, rehash: bool = False):
    def do(model: Path) -> None:
        _weights(model).write_bytes(fn(_weights(model).read_bytes()))
        if rehash:
            _rehash(model)

    return do


def _edit_arrays(fn):
    def do(model: Path) -> None:
        f = _weights(model)
        if f.suffix == ".json":
            w = np.asarray(json.loads(f.read_text())["W"])
            f.write_text(json.dumps({"W": fn({"W0": w})["W0"].tolist()}))
        else:
            from safetensors.numpy import load_file, save

            f.write_bytes(save(fn(dict(load_file(str(f))))))
        _rehash(model)

    return do


def _nan(t: dict) -> dict:
    t["W0"] = t["W0"].copy()
    t["W0"][0, 0] = np.nan
    return t


CORRUPTIONS = {
    "metadata garbage": lambda m: (m / "metadata.json").write_text("garbage{{{"),
    "metadata {}": lambda m: (m / "metadata.json").write_text("{}"),
    "metadata []": lambda m: (m / "metadata.json").write_text("[]"),
    "metadata binary": lambda m: (m / "metadata.json").write_bytes(b"\xff\xfe\x00"),
    "metadata deleted": lambda m: (m / "metadata.json").unlink(),
    "weights deleted": lambda m: _weights(m).unlink(),
    "weights truncated": _edit_bytes(lambda b: b[: len(b) // 2]),
    "weights truncated, rehashed": _edit_bytes(lambda b: b[: len(b) // 2], True),
    "weights empty, rehashed": _edit_bytes(lambda b: b"", True),
    "weights byte flipped": _edit_bytes(lambda b: b[:-5] + bytes([b[-5] ^ 1]) + b[-4:]),
    "weights garbage, rehashed": _edit_bytes(lambda b: b"garbage" * 10, True),
    "weights NaN, rehashed": _edit_arrays(_nan),
    "weights other shape, rehashed": _edit_arrays(lambda t: {**t, "W0": t["W0"][:3]}),
    "sha256 removed": _edit_meta(lambda d: d.pop("sha256")),
    "sha256 wrong type": _edit_meta(lambda d: d.update(sha256=5)),
    "method unknown": _edit_meta(lambda d: d.update(method="nope")),
    "method removed": _edit_meta(lambda d: d.pop("method")),
    "format_version 2": _edit_meta(lambda d: d.update(format_version=2)),
    "file outside": _edit_meta(lambda d: d.update(file="../../etc/passwd")),
    "file wrong type": _edit_meta(lambda d: d.update(file=[1])),
    "architecture string": _edit_meta(lambda d: d.update(architecture="x")),
    "architecture wrong": _edit_meta(lambda d: d.update(architecture={"sizes": [4, 3], "shape": [5, 2]})),
    "architecture strings": _edit_meta(lambda d: d.update(architecture={"sizes": ["a"], "shape": ["a"]})),
    "env_id swingup": _edit_meta(lambda d: d.update(env_id="cartpole_lab/SwingUp-v0")),
    "env_id unknown": _edit_meta(lambda d: d.update(env_id="Nope-v9")),
    "env_kwargs trig": _edit_meta(lambda d: d.update(env_kwargs={"observation": "trig"})),
    "env_kwargs list": _edit_meta(lambda d: d.update(env_kwargs=[1])),
    "records deleted": lambda m: (m / "records.jsonl").unlink(),
}


def corrupted_models() -> collections.Counter:
    counts: collections.Counter = collections.Counter()
    root = Path(tempfile.mkdtemp(prefix="cartpole-lab-models-"))
    for name in MODELS:
        for damage, corrupt in CORRUPTIONS.items():
            model = root / damage.replace(" ", "_").replace(",", "") / name
            shutil.copytree(ROOT / "models" / name, model)
            corrupt(model)
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = main(["eval", str(model), "--episodes", "3"])
            text = err.getvalue().strip()
            if "Traceback" in text or "internal error" in text:
                counts["traceback"] += 1
            elif code == 2:
                counts["exit 2" if str(model) in text and len(text.splitlines()) == 1 else "vague"] += 1
            elif code == 0:
                counts["exit 0" if damage in HARMLESS else "silently wrong"] += 1
            else:
                counts[f"exit {code}"] += 1
    return counts


def mismatched_envs() -> collections.Counter:
    from cartpole_lab import evaluate, load_policy
    from cartpole_lab.policies import PolicyMismatchError

    policies = ["lqr", "lqr-continuous", "energy-lqr", "pid", "random"]
    policies += [str(ROOT / "models" / m) for m in ("ddqn-seed0", "hc-seed0", "ddqn-hc-seed0")]
    envs = [
        ("cartpole_lab/Balance-v0", {}),
        ("cartpole_lab/BalanceContinuous-v0", {}),
        ("cartpole_lab/SwingUp-v0", {}),
        ("cartpole_lab/SwingUpContinuous-v0", {}),
        ("cartpole_lab/SwingUp-v0", {"observation": "trig"}),
        ("cartpole_lab/SwingUpContinuous-v0", {"observation": "trig"}),
        ("CartPole-v1", {}),
    ]
    counts: collections.Counter = collections.Counter()
    for name in policies:
        for env_id, options in envs:
            try:
                evaluate(load_policy(name), env_id, episodes=3, **options)
                counts["runs (adapted or fitting)"] += 1
            except PolicyMismatchError:
                counts["refused, naming both"] += 1
            except Exception as exc:
                counts[f"other {type(exc).__name__}"] += 1
    return counts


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
    warnings.simplefilter("ignore")
    rows["corrupted model files"] = corrupted_models()
    kinds = ["exit 0", "exit 1", "exit 2", "traceback", "internal error", "hang"]
    print("| category | tried | " + " | ".join(kinds) + " | other |")
    print("|---|---|" + "---|" * (len(kinds) + 1))
    for name, counts in rows.items():
        other = sum(v for k, v in counts.items() if k not in kinds)
        cells = " | ".join(str(counts.get(k, 0)) for k in kinds)
        print(f"| {name} | {sum(counts.values())} | {cells} | {other} |")
        if other:
            print(f"|   other: {dict((k, v) for k, v in counts.items() if k not in kinds)} |")
    mismatch = mismatched_envs()
    print(f"\npolicy on every environment ({sum(mismatch.values())} pairs): {dict(mismatch)}")


if __name__ == "__main__":
    main_()
