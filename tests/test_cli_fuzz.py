"""Fuzzing the command line and the study schema: every input ends in exit 0, 1 or 2, in time,
with a message and never a traceback.

Commands run in-process (``cartpole_lab.cli.main``) from a scratch directory, so that default
outputs (``models/...``, ``runs/...``) land there; budgets are kept tiny so that each example
takes well under a second or two. A ``SIGALRM`` turns a hang into a failure.
"""

from __future__ import annotations

import contextlib
import io
import json
import signal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cartpole_lab.cli import main

ROOT = Path(__file__).resolve().parent.parent
HANG_SECONDS = 90


class Hang(BaseException):
    """Raised by the alarm: not an ``Exception``, so that the CLI cannot swallow it."""


def _alarm(signum: int, frame: object) -> None:
    raise Hang()


NUMBERS = ["0", "1", "-1", "2", "0.5", "1e300", "-1e308", "nan", "inf", "-inf", "1e400", "10000000000", ""]
WORDS = [
    "abc",
    "",
    " ",
    "x=1",
    "a:b",
    "é",
    "--",
    "-1:2",
    "1:2:3:4",
    "pole_mass=0.2",
    "pole_mass=-1",
    "force_mag=nan",
    "observation=trig",
    "x_limit=3",
    "gravity=1e308",
]
ENVS = [
    "balance",
    "swingup",
    "swingup-continuous",
    "balance-continuous",
    "CartPole-v1",
    "NoSuch-v0",
    "cartpole_lab/SwingUp-v0",
    "",
]
POLICIES = [
    "lqr",
    "pid",
    "energy-lqr",
    "random",
    "nope",
    str(ROOT / "models" / "ddqn-seed0"),
    str(ROOT / "models" / "hc-seed0"),
    "{file}",
    "{dir}",
    "",
]
PATHS = [
    "{dir}/out",
    "{file}",
    "{file}/below",
    "",
    "{dir}",
    "/proc/forbidden/x",
    "{dir}/a.gif",
    "{dir}/a.txt",
]
PUSHES = ["2.0:+20", "1e308:5", "0.1:1e308", "0.2:-1e300", "nan:1", "-1:5", "0.1:5,0.2:-5", "5", "100:5", ""]
SMALL = ["1", "2", "0", "-3", "x", "1e9"]

value = st.sampled_from(NUMBERS + WORDS)


def flags(options: dict[str, st.SearchStrategy[str]]) -> st.SearchStrategy[list[str]]:
    """Some of ``options``, each with a drawn value (``""`` strategy value: a bare switch)."""
    names = sorted(options)
    return st.lists(st.sampled_from(names), unique=True, max_size=5).flatmap(
        lambda chosen: st.tuples(*[options[n] for n in chosen]).map(
            lambda values: [
                part for n, v in zip(chosen, values, strict=True) for part in ([n] if v is None else [n, v])
            ]
        )
    )


switch = st.none()
eval_args = st.tuples(
    st.sampled_from(POLICIES),
    flags(
        {
            "--env": st.sampled_from(ENVS),
            "--episodes": st.sampled_from(SMALL),
            "--seed": value,
            "--param": st.sampled_from(WORDS),
            "--sensor-noise": value,
            "--push": st.sampled_from(PUSHES),
            "--force-limit": value,
            "--force-noise": value,
            "--observation-delay": st.sampled_from(SMALL),
            "--env-arg": st.sampled_from(WORDS),
            "--randomize": st.sampled_from(["pole_mass=0.1:0.2", "x=1:2", "a"]),
            "--json": switch,
        }
    ),
).map(lambda t: ["eval", t[0], *t[1], *([] if "--episodes" in t[1] else ["--episodes", "2"])])
linearize_args = flags(
    {
        "--discrete": switch,
        "--at": st.sampled_from(["upright", "hanging", "x"]),
        "--param": st.sampled_from(WORDS),
        "--json": switch,
    }
).map(lambda f: ["linearize", *f])
roa_args = st.tuples(
    st.sampled_from(POLICIES),
    flags(
        {
            "--action": st.sampled_from(["discrete", "continuous", "x"]),
            "--forces": st.sampled_from(["-10,10", "a", "1"]),
            "--theta-max": value,
            "--out": st.sampled_from(PATHS),
            "--param": st.sampled_from(WORDS),
            "--n-theta": st.sampled_from(["3", "100000", "0"]),
            "--n-theta-dot": st.sampled_from(["3", "100000"]),
        }
    ),
).map(
    lambda t: [
        "roa",
        t[0],
        "--steps",
        "20",
        *t[1],
        *([] if "--n-theta" in t[1] else ["--n-theta", "3"]),
        *([] if "--n-theta-dot" in t[1] else ["--n-theta-dot", "3"]),
    ]
)
train_args = st.tuples(
    st.sampled_from(["hill-climbing", "ddqn", "ddqn-lqr", "nope"]),
    flags(
        {
            "--lr": value,
            "--gamma": value,
            "--env": st.sampled_from(ENVS),
            "--out": st.sampled_from(PATHS),
            "--seed": st.sampled_from(SMALL),
            "--hidden": st.sampled_from(["8", "8,8", "a", "0"]),
            "--on-divergence": st.sampled_from(["record", "raise", "x"]),
            "--noise-scale": value,
        }
    ),
).map(
    lambda t: [
        "train",
        t[0],
        "--episodes",
        "2",
        "--no-progress",
        *t[1],
        *([] if "--out" in t[1] else ["--out", "{dir}/model"]),
    ]
)
compare_args = st.tuples(
    st.lists(
        st.sampled_from(["lqr", "pid", "random", str(ROOT / "models" / "hc-seed0"), "nope"]),
        min_size=1,
        max_size=3,
    ),
    flags(
        {
            "--env": st.sampled_from(ENVS),
            "--push": st.sampled_from(PUSHES),
            "--fps": value,
            "--panel-size": st.sampled_from(["480x320", "100000x100000", "1x1", "axb", "200x150"]),
            "--noise": value,
            "--duration": st.sampled_from(["0.2", "0", "-1", "1e9", "nan"]),
        }
    ),
).map(
    lambda t: [
        "compare",
        *t[0],
        "--save",
        "{dir}/c.gif",
        *t[1],
        *([] if "--duration" in t[1] else ["--duration", "0.2"]),
    ]
)
other_args = st.sampled_from(
    [
        ["policies"],
        [],
        ["--version"],
        ["nope"],
        ["study"],
        ["study", "run", "nope"],
        ["report", "nope"],
        ["eval"],
        ["study", "status", "{file}"],
        ["robustness", "nope"],
    ]
)
cli_args = st.one_of(eval_args, linearize_args, roa_args, train_args, compare_args, other_args)


def _run(argv: list[str], scratch: Path) -> tuple[int, str]:
    scratch.mkdir(parents=True, exist_ok=True)
    (scratch / "plain.txt").write_text("not a model\n")
    argv = [a.replace("{dir}", str(scratch)).replace("{file}", str(scratch / "plain.txt")) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(HANG_SECONDS)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse's --help / --version
                code = exc.code if isinstance(exc.code, int) else 0
    except Hang:
        pytest.fail(f"cartpole-lab {' '.join(argv)}: no answer within {HANG_SECONDS} s")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    text = out.getvalue() + err.getvalue()
    assert code in (0, 1, 2), (argv, code, text)
    assert "Traceback" not in text and "internal error" not in text, (argv, text)
    if code:
        assert text.strip(), (argv, "failed without a message")
    return code, text


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=cli_args)
def test_the_cli_never_tracebacks_or_hangs(argv: list[str], tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    _run(argv, tmp_path / "scratch")


def _toml_value(v: object) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v) if isinstance(v, str) else str(v)


def _toml(doc: dict[str, object]) -> str:
    lines = [
        f"{k} = {_toml_value(v)}"
        for k, v in doc.items()
        if not isinstance(v, dict | list) or (isinstance(v, list) and not (v and isinstance(v[0], dict)))
    ]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += [f"[{k}]", *(f"{a} = {_toml_value(b)}" for a, b in v.items())]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += [f"[[{k}]]", *(f"{a} = {_toml_value(b)}" for a, b in item.items())]
    return "\n".join(lines) + "\n"


scalar = st.sampled_from(
    [0, 1, -1, 2, 10**8, 10**30, 0.5, float("nan"), float("inf"), "x", "", True, [0, 1], [1, 1]]
)
method = st.fixed_dictionaries(
    {"name": st.sampled_from(["a", "b", "a b", ""]), "kind": st.sampled_from(["controller", "agent", "x"])},
    optional={
        "policy": st.sampled_from(["lqr", "pid", "nope", "energy-lqr"]),
        "trainer": st.sampled_from(["ddqn", "hill-climbing", "nope", "tests.study_plugins:RANDOM_SEARCH"]),
        "action": st.sampled_from(["auto", "discrete", "continuous", "x"]),
        "forces": st.sampled_from([[-10.0, 10.0], [1.0], [-10.0, 0.0, 10.0], "x"]),
        "seeds": scalar,
        "lr": scalar,
        "junk": scalar,
    },
)
variant = st.fixed_dictionaries(
    {"name": st.sampled_from(["v", "w", ""])},
    optional={
        "env": st.sampled_from(ENVS),
        "params": st.sampled_from(
            [{"pole_mass": 0.2}, {"pole_mass": -1.0}, {"nope": 1}, {"force_mag": float("nan")}]
        ),
        "options": st.sampled_from([{"sensor_noise": 0.01}, {"observation": "trig"}, {"x": 1}]),
    },
)
study_doc = st.fixed_dictionaries(
    {
        "name": st.sampled_from(["s", "bad name", ""]),
        "methods": st.lists(method, max_size=2),
        "variants": st.lists(variant, max_size=2),
    },
    optional={
        "seeds": scalar,
        "description": st.sampled_from(["d", ""]),
        "training": st.fixed_dictionaries({}, optional={"episodes": scalar}),
        "evaluation": st.fixed_dictionaries(
            {}, optional={"final_episodes": scalar, "every": scalar, "episodes": scalar, "seed": scalar}
        ),
        "junk": scalar,
    },
)
study_text = st.one_of(study_doc.map(_toml), st.sampled_from(["garbage{{{", "", "name = 1\n[[", "\x00\xff"]))


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=study_text, action=st.sampled_from(["check", "status", "list"]))
def test_study_files_never_traceback_or_hang(text: str, action: str, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    studies = tmp_path / "studies"
    studies.mkdir(exist_ok=True)
    (studies / "fuzz.toml").write_text(text, encoding="utf-8", errors="replace")
    argv = ["study", action, str(studies / "fuzz.toml"), "--runs-dir", str(tmp_path / "runs")]
    if action == "list":
        argv = ["study", "list", "--studies-dir", str(studies), "--runs-dir", str(tmp_path / "runs")]
    _run(argv, tmp_path / "scratch")
