"""A hostile trial of the command line: hundreds of fresh bad (and borderline) inputs, each outcome
classified automatically.

Run from the repository root::

    nice -n 10 python benchmarks/hostile_trial.py --jobs 2 --out /tmp/hostile

Surfaces: ``flags`` (every long-running command's numeric and text flags with hostile values),
``study`` (study files), ``model`` (tampered saved models, checksum recomputed), ``pairs``
(every policy on every environment), ``rig`` (loop and fake-rig), ``sysid`` (tampered loop logs),
``export`` and ``tune``. The cases are generated from a seed (``--seed``), so a run is
reproducible; a new seed gives fresh values where a generator draws them.

Each case runs ``cartpole_lab.cli.main`` in one of ``--jobs`` worker processes (one import for
many cases; each worker is replaced after 20 cases, each case runs in its own temporary working
directory, under an alarm of ``--timeout`` seconds); ``fake-rig`` cases run in a subprocess that
is sent SIGTERM after a second. An outcome is:

- ``clean``: exit 2 (or the documented 1 of a fault), no traceback, and the last line of the
  error names the input at fault (one of the case's words: the flag, the value, the file);
- ``accepted``: exit 0 on an input that is valid, and the case's oracle holds (for a policy/env
  pair: it fits by the table of what each policy was trained on; for a value: the flag's rule);
- ``vague``: a one-line error (exit 1 or 2) that does not name the input;
- ``traceback``: a traceback, ``internal error``, or an exception out of ``main``;
- ``hang``: the alarm fired (or the subprocess outlived its SIGTERM by 10 s);
- ``silently wrong``: exit 0 on an input that should have been refused, or an oracle that fails.

Writes ``OUT/outcomes.jsonl`` (one line per case) and prints the tallies per surface.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import multiprocessing
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUTCOMES = ("clean", "accepted", "vague", "traceback", "hang", "silently wrong")


@dataclass
class Case:
    """One input: the command line (``{tmp}``: the case's directory, ``{fix}``: the fixtures),
    what it should do (``error``, ``ok`` or ``either``), the words a refusal must name, and the
    files to write first (name -> bytes, or a special kind: ``fifo``, ``devzero``)."""

    surface: str
    argv: list[str]
    expect: str
    names: list[str] = field(default_factory=list)
    files: dict[str, Any] = field(default_factory=dict)
    subprocess: str = ""
    """``""``: in a worker; ``"serve"``: a subprocess sent SIGTERM once it prints its first line
    (fake-rig); ``"plain"``: a subprocess run to its end (commands that start worker pools)."""


# --- case generators ------------------------------------------------------------------------------

HOSTILE_NUMBERS = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "1e999",
    "99999999999999999999",
    "abc",
    "",
    "0x10",
    "1_0",
    "\u0661\u0662",
    " 3 ",
    "-0",
    "1e-320",
    "3.5",
    "2",
]


def _is_int(text: str) -> int | None:
    try:
        return int(text)
    except ValueError:
        return None


def _is_float(text: str) -> float | None:
    import math

    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def positive_int_upto(limit: int):
    def rule(text: str) -> bool:
        v = _is_int(text)
        return v is not None and 0 < v <= limit

    return rule


def non_negative_int_upto(limit: int):
    def rule(text: str) -> bool:
        v = _is_int(text)
        return v is not None and 0 <= v <= limit

    return rule


def positive_float_upto(limit: float):
    def rule(text: str) -> bool:
        v = _is_float(text)
        return v is not None and 0 < v <= limit

    return rule


FLAG_TABLE: list[tuple[list[str], str, Any]] = [
    (["eval", "lqr", "--env", "balance"], "--episodes", positive_int_upto(10**6)),
    (["eval", "lqr", "--env", "balance", "--episodes", "2"], "--seed", non_negative_int_upto(10**100)),
    (
        ["eval", "lqr", "--env", "balance", "--episodes", "2"],
        "--history-actions",
        non_negative_int_upto(1000),
    ),
    (
        ["eval", "lqr", "--env", "balance", "--episodes", "2"],
        "--history-observations",
        non_negative_int_upto(1000),
    ),
    (
        ["eval", "lqr", "--env", "balance", "--episodes", "2"],
        "--actuator-latency",
        non_negative_int_upto(1000),
    ),
    (["eval", "lqr", "--env", "balance", "--episodes", "2"], "--force-noise", None),
    (["eval", "lqr", "--env", "balance", "--episodes", "2"], "--sensor-noise", None),
    (["eval", "lqr", "--env", "balance", "--episodes", "2"], "--force-limit", None),
    (
        ["roa", "lqr", "--n-theta-dot", "3", "--steps", "20", "--out", "{tmp}/roa"],
        "--n-theta",
        positive_int_upto(333333),
    ),
    (
        ["roa", "lqr", "--n-theta", "3", "--n-theta-dot", "3", "--out", "{tmp}/roa"],
        "--steps",
        positive_int_upto(100000),
    ),
    (
        ["roa", "lqr", "--n-theta", "3", "--n-theta-dot", "3", "--steps", "20", "--out", "{tmp}/roa"],
        "--theta-max",
        None,
    ),
    (
        ["roa", "lqr", "--n-theta", "3", "--n-theta-dot", "3", "--steps", "20", "--out", "{tmp}/roa"],
        "--forces",
        None,
    ),
    (["robustness", "lqr"], "--episodes", positive_int_upto(10**6)),
    (["robustness", "lqr", "--episodes", "2"], "--forces", None),
    (["loop", "lqr", "--no-realtime"], "--seconds", positive_float_upto(86400)),
    (["loop", "lqr", "--no-realtime", "--seconds", "0.2"], "--rate", None),
    (["loop", "lqr", "--no-realtime", "--seconds", "0.2"], "--initial-state", None),
    (["linearize"], "--param", None),
    (
        ["train", "hill-climbing", "--no-progress", "--out", "{tmp}/hc"],
        "--episodes",
        positive_int_upto(10**100),
    ),
    (["compare", "lqr", "--save", "{tmp}/c.gif"], "--duration", positive_float_upto(20000)),
    (["compare", "lqr", "--save", "{tmp}/c.gif", "--duration", "0.2"], "--fps", None),
]
"""(base command, flag, rule): the rule says which values are valid (``None``: no simple rule,
the value may be accepted or refused, the run must only be clean)."""

PARAM_VALUES = [
    "pole_mass=nan",
    "pole_mass=-1",
    "pole_mass=1e308",
    "dt=0",
    "dt=1e9",
    "gravity=inf",
    "nosuch=1",
    "pole_mass",
    "=1",
    "integrator=euler",
    "integrator=magic",
    "force_mag=0",
]
FORCES_VALUES = ["nan,inf", "0,0", "1", "-10,10", "a,b", "", "1e9,-1e9", "-10,0,10", "10,-10", ",", "5,5,5"]
STATE_VALUES = ["0,0,0.1,0", "nan,0,0,0", "0,0,0", "1e308,0,0,0", "a,b,c,d", "0,0,0.1,0,9", "100,0,0,0"]


def flag_cases(rng: random.Random) -> list[Case]:
    cases = []
    for base, flag, rule in FLAG_TABLE:
        if flag == "--param":
            values = PARAM_VALUES
        elif flag == "--forces":
            values = FORCES_VALUES
        elif flag == "--initial-state":
            values = STATE_VALUES
        elif flag == "--sensor-noise":
            values = [*HOSTILE_NUMBERS[:12], "0.1,0.1", "0.1,0.1,0.1,0.1", "-0.1"]
        else:
            values = list(HOSTILE_NUMBERS)
            values.append(str(rng.randint(-20, 20)))  # fresh, and quick when valid
        for value in values:
            expect = "either" if rule is None else ("ok" if rule(value) else "error")
            names = [flag, flag.lstrip("-").replace("-", "_")]  # the flag, as option and as field
            names += [value, value.partition("=")[0]] if value.strip("= ") else []  # --param NAME=...
            cases.append(Case("flags", [*base, flag, value], expect, names))
    return cases


STUDY_OK = """name = "hostile"
seeds = 1
[training]
episodes = 3
[[methods]]
name = "lqr"
kind = "controller"
policy = "lqr"
[[variants]]
name = "nominal"
"""


def study_cases(rng: random.Random) -> list[Case]:
    edits = [
        ("seeds = 1", "seeds = -1", "seeds"),
        ("seeds = 1", "seeds = 1e9", "seeds"),
        ("seeds = 1", 'seeds = "many"', "seeds"),
        ("seeds = 1", "seeds = 100000000000", "seeds"),
        ("episodes = 3", "episodes = 0", "episodes"),
        ("episodes = 3", "episodes = nan", "episodes"),
        ("episodes = 3", "episodes = 10000000000000", "episodes"),
        ('policy = "lqr"', 'policy = "nosuch"', "nosuch"),
        ('policy = "lqr"', 'policy = "os:system"', "os:system"),
        ('kind = "controller"', 'kind = "magic"', "kind"),
        ('name = "hostile"', 'name = "../../etc"', "name"),
        ('name = "hostile"', 'name = ""', "name"),
        ('name = "nominal"', 'name = "a/b"', "name"),
        ("[training]", "[training]\nbogus = 1", "bogus"),
        ('name = "lqr"', 'name = "lqr"\nextra = [1, 2]', "extra"),
        ("seeds = 1", "seeds = 1\nseeds = 2", "seeds"),
        ("[[variants]]", '[[variants]]\nenv = "nope"', "nope"),
        ('name = "nominal"', 'name = "nominal"\nparams = {pole_mass = -1}', "pole_mass"),
        ('name = "nominal"', 'name = "nominal"\nparams = {pole_mass = inf}', "pole_mass"),
        ('name = "nominal"', 'name = "nominal"\neffects = {sensor_noise = -1}', "sensor_noise"),
        ('name = "nominal"', 'name = "nominal"\neffects = {history_actions = 100000000}', "history_actions"),
        ("[[methods]]", "[[methods]]\n[[methods]]", "methods"),
    ]
    cases = []
    for old, new, word in edits:
        text = STUDY_OK.replace(old, new, 1)
        cases.append(
            Case("study", ["study", "check", "{tmp}/s.toml"], "error", [word, "s.toml"], {"s.toml": text})
        )
    cases.append(Case("study", ["study", "check", "{tmp}/s.toml"], "ok", [], {"s.toml": STUDY_OK}))
    raw = [
        b"",
        b"\xff\xfe\x00garbage",
        STUDY_OK.encode()[:50],
        b'name = "x"\n' * 3,
        b"[" * 5000,
        bytes(rng.getrandbits(8) for _ in range(300)),
        b"a = 1\n" + b"b = [" * 2000,
    ]
    for data in raw:
        cases.append(Case("study", ["study", "check", "{tmp}/s.toml"], "error", ["s.toml"], {"s.toml": data}))
    for special in ("fifo", "devzero", "dir"):
        cases.append(
            Case("study", ["study", "check", "{tmp}/s.toml"], "error", ["s.toml"], {"s.toml": special})
        )
    cases.append(Case("study", ["study", "check", "{tmp}/missing.toml"], "error", ["missing.toml"]))
    cases.append(
        Case(
            "study",
            ["study", "run", "{tmp}/s.toml", "--runs-dir", ""],
            "error",
            ["--runs-dir"],
            {"s.toml": STUDY_OK},
            subprocess="plain",
        )
    )
    cases.append(
        Case(
            "study",
            ["study", "status", "{tmp}/s.toml", "--runs-dir", "{tmp}/nowhere"],
            "either",
            ["nowhere"],
            {"s.toml": STUDY_OK},
        )
    )
    return cases


MODEL_TAMPERS = [
    "int32",
    "overflow",
    "extra",
    "missing",
    "activation",
    "dtype",
    "sizes",
    "no-sizes",
    "bad-json",
    "sha",
    "truncate",
    "method",
    "format",
    "env",
    "nan",
    "empty-weights",
    "fifo-meta",
    "devzero-meta",
    "dir-weights",
    "history-huge",
    "env-kwargs",
    "non-utf8-meta",
    "list-meta",
    "deep-json",
    "huge-shape",
]


def model_cases(rng: random.Random) -> list[Case]:
    cases = []
    for tamper in MODEL_TAMPERS:
        base = (
            "hc-seed0"
            if tamper in ("bad-json", "truncate", "list-meta") and rng.random() < 0.5
            else "ddqn-seed0"
        )
        cases.append(
            Case(
                "model",
                ["eval", "{tmp}/m", "--episodes", "2"],
                "error",
                ["{tmp}/m"],
                {"m": ("model", base, tamper)},
            )
        )
    for name in ("ddqn-seed0", "hc-seed0", "ddqn-hc-seed0", "beat-the-teacher-latency4"):
        cases.append(
            Case(
                "model",
                ["eval", "{tmp}/m", "--episodes", "2", "--env", "balance"],
                "ok",
                [],
                {"m": ("model", name, None)},
            )
        )
    cases.append(
        Case(
            "model",
            ["eval", "{tmp}/m", "--episodes", "2", "--checkpoint", "best"],
            "ok",
            [],
            {"m": ("model", "ddqn-seed0", None)},
        )
    )
    return cases


POLICIES = [
    "lqr",
    "pid",
    "energy-lqr",
    "random",
    "models/ddqn-seed0",
    "models/hc-seed0",
    "models/ddqn-hc-seed0",
    "models/beat-the-teacher-latency4",
]
ENVS = {
    "CartPole-v1": [],
    "balance": ["--env", "balance"],
    "balance-continuous": ["--env", "balance-continuous"],
    "swingup": ["--env", "swingup"],
    "swingup-continuous": ["--env", "swingup-continuous"],
    "balance-history6": ["--env", "balance", "--history-actions", "6", "--actuator-latency", "4"],
    "balance-history2": ["--env", "balance", "--history-actions", "2"],
    "balance-frames2": ["--env", "balance", "--history-observations", "2"],
}
MODEL_FITS = {
    "models/ddqn-seed0": {"CartPole-v1", "balance"},
    "models/hc-seed0": {"CartPole-v1", "balance"},
    "models/ddqn-hc-seed0": {"CartPole-v1", "balance"},
    "models/beat-the-teacher-latency4": {"CartPole-v1", "balance", "balance-history6"},
}
"""What each shipped model acts on: 2 actions {-F, +F}, the state observation (and the history
model also its own history observation): the oracle of the pairs."""


def pair_cases(rng: random.Random) -> list[Case]:
    cases = []
    for policy in POLICIES:
        for env, flags in ENVS.items():
            if policy in MODEL_FITS:
                expect = "ok" if env in MODEL_FITS[policy] else "error"
            elif policy == "random":
                expect = "either"  # a random discrete policy: adapted or refused, never wrong
            else:
                expect = "ok"  # controllers adapt to every state observation and action space
            cases.append(Case("pairs", ["eval", policy, "--episodes", "2", *flags], expect, [policy, env]))
    return cases


def rig_cases(rng: random.Random) -> list[Case]:
    loop = ["loop", "lqr", "--seconds", "0.2", "--no-realtime"]
    cases = [
        Case("rig", [*loop, "--plant", "serial:/nonexistent/tty"], "error", ["/nonexistent/tty"]),
        Case("rig", [*loop, "--plant", "serial:{tmp}/f"], "error", ["{tmp}/f", "serial"], {"f": b"x"}),
        Case("rig", [*loop, "--plant", "serial:"], "error", ["serial", "--plant"]),
        Case("rig", [*loop, "--plant", "magic"], "error", ["--plant", "magic"]),
        Case("rig", [*loop, "--log", ""], "error", ["--log"]),
        Case("rig", [*loop, "--log", "{tmp}"], "error", ["--log", "{tmp}"]),
        Case("rig", [*loop, "--log", "{tmp}/no/such/dir/log.csv"], "error", ["log.csv", "{tmp}/no"]),
        Case("rig", [*loop, "--excite", "prbs:nan"], "error", ["--excite", "nan"]),
        Case("rig", [*loop, "--excite", "magic:1"], "error", ["--excite", "magic"]),
        Case("rig", [*loop, "--excite", "prbs:1e308"], "error", ["--excite", "1e308"]),
        Case("rig", [*loop, "--excite", "chirp:3"], "ok", []),
        Case("rig", [*loop, "--track-limit", "nan"], "error", ["--track-limit"]),
        Case("rig", [*loop, "--track-limit", "-1"], "error", ["--track-limit"]),
        Case("rig", [*loop, "--timeout", "0"], "error", ["--timeout"]),
        Case("rig", [*loop, "--retries", "-1"], "error", ["--retries"]),
        Case("rig", [*loop, "--max-overruns", "0"], "error", ["--max-overruns"]),
        Case("rig", [*loop, "--param", "sensor_noise=-1"], "error", ["sensor_noise"]),
        Case("rig", [*loop, "--param", "actuator_latency=100000000"], "error", ["actuator_latency"]),
        Case("rig", [*loop, "--param", "force_limit=nan"], "error", ["force_limit"]),
        Case(
            "rig",
            ["loop", "models/ddqn-seed0", "--seconds", "0.2", "--no-realtime", "--action", "continuous"],
            "error",
            ["models/ddqn-seed0", "continuous"],
        ),
        Case("rig", ["loop", "nosuch", "--seconds", "0.2"], "error", ["nosuch"]),
        Case("rig", [*loop, "--rate", "1e9"], "either", ["--rate"]),
    ]
    for flags in (
        ["--rate", "nan"],
        ["--rate", "-5"],
        ["--drop-bytes", "2"],
        ["--corrupt", "nan"],
        ["--seed", "-1"],
    ):
        cases.append(Case("rig", ["fake-rig", "--pty", *flags], "error", [flags[0]]))
    for flags in ([], ["--rate", "10"], ["--garbage", "0.5"], ["--silent-after", "0"]):
        cases.append(Case("rig", ["fake-rig", "--pty", *flags], "ok", [], subprocess="serve"))
    return cases


def sysid_cases(rng: random.Random) -> list[Case]:
    tampers = [
        "nan",
        "huge",
        "inf",
        "truncate-row",
        "header-only",
        "empty",
        "binary",
        "non-utf8",
        "fifo",
        "devzero",
        "dir",
        "constant",
        "text-value",
        "duplicate-time",
        "backwards-time",
        "one-row",
        "extra-column",
        "missing-column",
        "bom",
        "crlf",
    ]
    cases = [
        Case(
            "sysid",
            ["sysid", "{tmp}/log.csv", "--json"],
            "error" if t not in ("bom", "crlf", "extra-column", "missing-column") else "either",
            ["log.csv"],
            {"log.csv": ("log", t)},
        )
        for t in tampers
    ]
    cases.append(Case("sysid", ["sysid", "{tmp}/log.csv", "--json"], "ok", [], {"log.csv": ("log", None)}))
    for flags in (
        ["--fit", "nosuch"],
        ["--noise", "nan,1,1,1"],
        ["--segment", "0"],
        ["--actuator-gain", "nan"],
        ["--out", ""],
        ["--redesign", "magic"],
    ):
        cases.append(
            Case("sysid", ["sysid", "{tmp}/log.csv", *flags], "error", [flags[0]], {"log.csv": ("log", None)})
        )
    return cases


def export_cases(rng: random.Random) -> list[Case]:
    ex = ["export", "lqr", "--format", "json"]
    cases = [
        Case("export", [*ex, "--out", ""], "error", ["--out"]),
        Case("export", [*ex, "--out", "{tmp}/f"], "error", ["{tmp}/f"], {"f": b"file"}),
        Case("export", [*ex, "--out", "/dev/null"], "error", ["/dev/null"]),
        Case("export", ["export", "mpc", "--format", "c", "--out", "{tmp}/o"], "error", ["mpc"]),
        Case("export", ["export", "nosuch", "--format", "c", "--out", "{tmp}/o"], "error", ["nosuch"]),
        Case("export", ["export", "lqr", "--format", "onnx", "--out", "{tmp}/o"], "error", ["onnx", "lqr"]),
        Case(
            "export",
            ["export", "lqr", "--format", "c", "--forces", "nan,1", "--out", "{tmp}/o"],
            "error",
            ["--forces"],
        ),
        Case(
            "export",
            ["export", "lqr", "--format", "c", "--forces", "0,0", "--out", "{tmp}/o"],
            "error",
            ["--forces"],
        ),
        Case(
            "export",
            ["export", "lqr", "--format", "c", "--param", "pole_mass=-1", "--out", "{tmp}/o"],
            "error",
            ["pole_mass"],
        ),
        Case(
            "export",
            ["export", "{tmp}/m", "--format", "c", "--out", "{tmp}/o"],
            "error",
            ["{tmp}/m"],
            {"m": ("model", "ddqn-seed0", "overflow")},
        ),
        Case("export", ["export", "models/hc-seed0", "--format", "c", "--out", "{tmp}/o"], "ok", []),
        Case("export", ["export", "models/ddqn-seed0", "--format", "json", "--out", "{tmp}/o"], "ok", []),
        Case("export", ["export", "pid", "--format", "c", "--out", "{tmp}/o"], "ok", []),
        Case(
            "export",
            ["export", "lqr", "--format", "magic", "--out", "{tmp}/o"],
            "error",
            ["--format", "magic"],
        ),
        Case("export", [*ex, "--out", "{tmp}/o", "--action", "continuous"], "ok", []),
    ]
    return cases


def tune_cases(rng: random.Random) -> list[Case]:
    space = str(ROOT / "studies" / "tune" / "stable.toml")
    t = ["tune", space, "--trials", "0"]
    text = (ROOT / "studies" / "tune" / "stable.toml").read_text()
    return [
        Case("tune", [*t, "--storage", "bogus://x"], "error", ["bogus://x"]),
        Case("tune", [*t, "--storage", "not a url"], "error", ["not a url"]),
        Case(
            "tune",
            [*t, "--storage", "sqlite:///{tmp}/c.db"],
            "error",
            ["{tmp}/c.db"],
            {"c.db": b"garbage" * 99},
        ),
        Case("tune", [*t, "--storage", "sqlite:///{tmp}/f/x.db"], "error", ["{tmp}/f/x.db"], {"f": b"x"}),
        Case("tune", [*t, "--storage", "sqlite:///{tmp}"], "error", ["{tmp}"]),
        Case(
            "tune",
            [*t, "--storage", "postgresql://u@127.0.0.1:1/db"],
            "error",
            ["postgresql://u@127.0.0.1:1/db"],
        ),
        Case("tune", [*t, "--storage", "sqlite:///{tmp}/ok.db"], "ok", []),
        Case(
            "tune",
            ["tune", "{tmp}/s.toml", "--trials", "1", "--storage", "sqlite:///{tmp}/t.db"],
            "error",
            ["no-such-env"],
            {"s.toml": text.replace('env = "CartPole-v1"', 'env = "no-such-env"')},
        ),
        Case("tune", ["tune", "{tmp}/s.toml", "--trials", "1"], "error", ["s.toml"], {"s.toml": b"\xff\xfe"}),
        Case("tune", ["tune", "{tmp}/s.toml", "--trials", "1"], "error", ["s.toml"], {"s.toml": "fifo"}),
        Case("tune", ["tune", "{tmp}/s.toml", "--trials", "1"], "error", ["s.toml"], {"s.toml": "[[["}),
        Case("tune", ["tune", "nosuch-space", "--trials", "1"], "error", ["nosuch-space"]),
        Case(
            "tune",
            [*t, "--study-name", "../../etc", "--storage", "sqlite:///{tmp}/x.db"],
            "error",
            ["--study-name", "../../etc"],
        ),
        Case(
            "tune", [*t, "--study-name", "", "--storage", "sqlite:///{tmp}/x.db"], "error", ["--study-name"]
        ),
        Case("tune", ["tune", space, "--trials", "-1"], "error", ["--trials"]),
        Case("tune", ["tune", space, "--trials", "1", "--jobs", "0"], "error", ["--jobs"]),
        Case(
            "tune",
            [*t, "--save-preset", "x", "--storage", "sqlite:///{tmp}/x.db"],
            "error",
            ["--save-preset"],
        ),
        Case(
            "tune",
            ["tune", "{tmp}/s.toml", "--trials", "0", "--storage", "sqlite:///{tmp}/t.db"],
            "error",
            ["budget"],
            {"s.toml": text.replace("budget = ", "budget = -", 1)},
        ),
    ]


GENERATORS = {
    "flags": flag_cases,
    "study": study_cases,
    "model": model_cases,
    "pairs": pair_cases,
    "rig": rig_cases,
    "sysid": sysid_cases,
    "export": export_cases,
    "tune": tune_cases,
}


# --- fixtures ---------------------------------------------------------------------------------------


def _tamper_model(dest: Path, base: str, tamper: str | None) -> None:
    import hashlib

    import numpy as np

    shutil.copytree(ROOT / "models" / base, dest)
    if tamper is None:
        return
    meta_path = dest / "metadata.json"
    meta = json.loads(meta_path.read_text())
    weights = dest / meta["file"]

    def rewrite(fn):
        from safetensors.numpy import load_file, save_file

        save_file(fn(load_file(str(weights))), str(weights))

    if tamper == "int32":
        rewrite(lambda t: {k: v.astype(np.int32) for k, v in t.items()})
    elif tamper == "overflow":
        rewrite(lambda t: {**t, "W0": t["W0"] * 1e30, "W1": t["W1"] * 1e30})
    elif tamper == "extra":
        rewrite(lambda t: {**t, "W9": t["W0"]})
    elif tamper == "missing":
        rewrite(lambda t: {k: v for k, v in t.items() if k != "b1"})
    elif tamper == "nan":
        rewrite(lambda t: {**t, "b0": np.full_like(t["b0"], np.nan)})
    elif tamper == "empty-weights":
        rewrite(lambda t: {})
    elif tamper == "huge-shape":
        meta["architecture"]["sizes"] = [4, 10**9, 2]
    elif tamper == "activation":
        meta["architecture"]["activation"] = "tanh"
    elif tamper == "dtype":
        meta["architecture"]["dtype"] = "float8"
    elif tamper == "sizes":
        meta["architecture"]["sizes"] = [4, 32, 2]
    elif tamper == "no-sizes":
        meta["architecture"].pop("sizes", None)
    elif tamper == "method":
        meta["method"] = "magic"
    elif tamper == "format":
        meta["format_version"] = 99
    elif tamper == "env":
        meta["env_id"] = "NoSuchEnv-v9"
    elif tamper == "env-kwargs":
        meta["env_kwargs"] = {"bogus": 1}
    elif tamper == "history-huge":
        meta["observation"] = {"history_actions": 10**8, "history_observations": 0, "action_values": [-1, 1]}
    if tamper not in ("sha",) and weights.is_file():
        meta["sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    text = json.dumps(meta)
    if tamper == "bad-json":
        text = text[: len(text) // 2]
    elif tamper == "list-meta":
        text = "[1, 2, 3]"
    elif tamper == "deep-json":
        text = "[" * 100000 + "]" * 100000
    meta_path.write_text(text)
    if tamper == "truncate":
        weights.write_bytes(weights.read_bytes()[:64])
    elif tamper == "sha":
        weights.write_bytes(weights.read_bytes()[:-1] + b"\x00")
    elif tamper == "fifo-meta":
        meta_path.unlink()
        os.mkfifo(meta_path)
    elif tamper == "devzero-meta":
        meta_path.unlink()
        meta_path.symlink_to("/dev/zero")
    elif tamper == "non-utf8-meta":
        meta_path.write_bytes(b'{"method": "\xff\xfe"}')
    elif tamper == "dir-weights":
        weights.unlink()
        weights.mkdir()


def _tamper_log(dest: Path, fixtures: Path, tamper: str | None) -> None:
    lines = (fixtures / "log.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    cols = header.split(",")
    if tamper in ("fifo", "devzero", "dir"):
        _special(dest, tamper)
        return
    if tamper == "nan":
        rows[5] = ",".join(["nan"] * len(cols))
    elif tamper == "huge":
        rows = [",".join("1e308" if i in (1, 3) else v for i, v in enumerate(r.split(","))) for r in rows]
    elif tamper == "inf":
        rows[7] = rows[7].replace(rows[7].split(",")[2], "inf", 1)
    elif tamper == "truncate-row":
        rows[3] = rows[3][: len(rows[3]) // 2]
    elif tamper == "header-only":
        rows = []
    elif tamper == "empty":
        header, rows = "", []
    elif tamper == "binary":
        dest.write_bytes(os.urandom(2000))
        return
    elif tamper == "non-utf8":
        dest.write_bytes(("\n".join([header, *rows]) + "\n").encode() + b"\xff\xfe\xfa")
        return
    elif tamper == "constant":
        rows = [rows[0]] * len(rows)
    elif tamper == "text-value":
        rows[2] = ",".join(["abc"] * len(cols))
    elif tamper == "duplicate-time":
        rows = [rows[0], *rows]
    elif tamper == "backwards-time":
        rows = rows[::-1]
    elif tamper == "one-row":
        rows = rows[:1]
    elif tamper == "extra-column":
        header += ",bogus"
        rows = [r + ",1" for r in rows]
    elif tamper == "missing-column":
        header = ",".join(cols[:-1])
        rows = [",".join(r.split(",")[:-1]) for r in rows]
    text = "\n".join([header, *rows]) + "\n"
    if tamper == "bom":
        text = "\ufeff" + text
    if tamper == "crlf":
        text = text.replace("\n", "\r\n")
    dest.write_text(text)


def _special(dest: Path, kind: str) -> None:
    if kind == "fifo":
        os.mkfifo(dest)
    elif kind == "devzero":
        dest.symlink_to("/dev/zero")
    elif kind == "dir":
        dest.mkdir()


def _write_files(case: Case, tmp: Path, fixtures: Path) -> None:
    for name, content in case.files.items():
        dest = tmp / name
        if isinstance(content, tuple) and content[0] == "model":
            _tamper_model(dest, content[1], content[2])
        elif isinstance(content, tuple) and content[0] == "log":
            _tamper_log(dest, fixtures, content[1])
        elif content in ("fifo", "devzero", "dir"):
            _special(dest, content)
        elif isinstance(content, bytes):
            dest.write_bytes(content)
        else:
            dest.write_text(content)


def make_fixtures(where: Path) -> None:
    """A loop log of the simulated plant (what sysid reads), made once."""
    from cartpole_lab.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        code = main(
            [
                "loop",
                "lqr",
                "--no-realtime",
                "--seconds",
                "4",
                "--excite",
                "prbs:3",
                "--log",
                str(where / "log.csv"),
            ]
        )
    if code != 0:
        raise SystemExit(f"fixture loop log: exit {code}")


# --- running and classifying ------------------------------------------------------------------------


class CaseTimeout(BaseException):
    """The alarm of a case: not an ``Exception``, so ``main`` does not report it as an error."""


def _alarm(signum: int, frame: object) -> None:
    raise CaseTimeout()


def _subst(words: list[str], tmp: Path, fixtures: Path) -> list[str]:
    """The words with ``{tmp}``, ``{fix}`` filled in and the shipped ``models/`` made absolute (a
    case runs in its own directory: a command that writes where it should not writes there)."""
    out = [w.replace("{tmp}", str(tmp)).replace("{fix}", str(fixtures)) for w in words]
    return [f"{ROOT}/{w}" if w.startswith("models/") else w for w in out]


def run_case(job: tuple[int, dict[str, Any], str, float]) -> dict[str, Any]:
    index, data, fixtures_dir, timeout = job
    case = Case(**data)
    fixtures = Path(fixtures_dir)
    tmp = Path(tempfile.mkdtemp(prefix=f"hostile{index}-"))
    argv = _subst(case.argv, tmp, fixtures)
    names = _subst(case.names, tmp, fixtures)
    start = time.monotonic()
    try:
        _write_files(case, tmp, fixtures)
        if case.subprocess:
            code, _out, err, hung = _run_subprocess(argv, tmp, case.subprocess, timeout)
        else:
            code, _out, err, hung = _run_in_process(argv, tmp, timeout)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    outcome = classify(case, code, err, hung, names)
    message = [line for line in err.strip().splitlines() if line.strip()]
    return {
        "index": index,
        "surface": case.surface,
        "argv": case.argv,
        "expect": case.expect,
        "code": code,
        "outcome": outcome,
        "message": message[-1] if message else "",
        "stderr_lines": len(message),
        "seconds": round(time.monotonic() - start, 2),
    }


def _run_in_process(argv: list[str], tmp: Path, timeout: float) -> tuple[int | None, str, str, bool]:
    from cartpole_lab.cli import main

    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(tmp)
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    code: int | None = None
    hung = False
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # --help, --version
                code = exc.code if isinstance(exc.code, int) else 0
            except CaseTimeout:
                hung = True
            except BaseException:  # an exception out of main: the worst outcome
                import traceback

                traceback.print_exc()
                code = None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        os.chdir(cwd)
    return code, out.getvalue(), err.getvalue(), hung


def _run_subprocess(
    argv: list[str], tmp: Path, mode: str, timeout: float
) -> tuple[int | None, str, str, bool]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "cartpole_lab.cli", *argv],
        cwd=tmp,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        if mode == "serve":
            proc.stdout.readline()  # the device path: it is serving
            proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10 if mode == "serve" else timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        return None, out, err, True
    code = proc.returncode
    if mode == "serve" and code == 143:
        code = 0  # stopped as asked: the run was fine
    return code, out, err, False


def classify(case: Case, code: int | None, err: str, hung: bool, names: list[str]) -> str:
    """The outcome of a case (see the module docstring)."""
    if hung:
        return "hang"
    if code is None or "Traceback (most recent call last)" in err or "internal error" in err:
        return "traceback"
    lines = [line for line in err.strip().splitlines() if line.strip()]
    last = lines[-1].lower() if lines else ""
    if code == 0:
        return "silently wrong" if case.expect == "error" else "accepted"
    text = err.lower()  # (a study's problems come one per line under their file's name)
    named = any(n.lower() in text for n in names if n) if names else bool(last)
    if case.expect == "ok":
        return "vague" if not named else "clean"  # refused a valid input: counted, reported
    return "clean" if named and code in (1, 2) else "vague"


def cases_for(seed: int, surfaces: list[str]) -> list[Case]:
    rng = random.Random(seed)
    cases = []
    for surface in surfaces:
        cases += GENERATORS[surface](rng)
    return cases


def _init_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cartpole_lab.cli  # noqa: F401  (imported once per worker)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/hostile"), help="outcomes.jsonl folder")
    parser.add_argument("--seed", type=int, default=27, help="seed of the drawn values (27)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    parser.add_argument("--timeout", type=float, default=90.0, help="seconds before a case is a hang (90)")
    parser.add_argument(
        "--surface", action="append", choices=sorted(GENERATORS), help="only these (repeatable)"
    )
    parser.add_argument("--list", action="store_true", help="print the case counts and exit")
    args = parser.parse_args(argv)
    surfaces = args.surface or list(GENERATORS)
    cases = cases_for(args.seed, surfaces)
    if args.list:
        print(Counter(c.surface for c in cases), len(cases))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    fixtures = Path(tempfile.mkdtemp(prefix="hostile-fixtures-"))
    make_fixtures(fixtures)
    jobs = [(i, asdict(c), str(fixtures), args.timeout) for i, c in enumerate(cases)]
    start = time.monotonic()
    results = []
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(args.jobs, initializer=_init_worker, maxtasksperchild=20) as pool:
        for result in pool.imap_unordered(run_case, jobs):
            results.append(result)
    results.sort(key=lambda r: r["index"])
    with (args.out / "outcomes.jsonl").open("w") as f:
        for r in results:
            f.write(json.dumps(r) + "\n")
    shutil.rmtree(fixtures, ignore_errors=True)
    tallies: dict[str, Counter[str]] = defaultdict(Counter)
    for r in results:
        tallies[r["surface"]][r["outcome"]] += 1
        tallies["all"][r["outcome"]] += 1
    print(f"{len(results)} cases in {time.monotonic() - start:.0f} s (seed {args.seed}, {args.jobs} jobs)")
    print("| surface | cases | " + " | ".join(OUTCOMES) + " |")
    print("|---|---:|" + "---:|" * len(OUTCOMES))
    for surface in [*surfaces, "all"]:
        t = tallies[surface]
        print(f"| {surface} | {sum(t.values())} | " + " | ".join(str(t[o]) for o in OUTCOMES) + " |")
    bad = [r for r in results if r["outcome"] not in ("clean", "accepted")]
    for r in bad:
        print(f"{r['outcome']}: {' '.join(r['argv'])} -> exit {r['code']}: {r['message'][:200]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
