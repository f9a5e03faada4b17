"""One error path in the CLI: each class of bad input is one line with the right exit code."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from cartpole_lab.agents import DDQNConfig
from cartpole_lab.cli import DEBUG_HINT, main
from cartpole_lab.errors import ConfigError, PolicyLoadError, UnknownPolicyError, UserError
from cartpole_lab.study import StudySpecError

ROOT = Path(__file__).resolve().parent.parent

CASES = [
    (["train", "hill-climbing", "--episodes", "2", "--out", ""], 2, "--out: expected a path"),
    (
        ["train", "hill-climbing", "--episodes", "2", "--env", "NoSuch-v0", "--out", "{tmp}/m"],
        2,
        "unknown environment 'NoSuch-v0'",
    ),
    (
        ["train", "hill-climbing", "--episodes", "2", "--out", "{tmp}/file"],
        2,
        "exists and is not a directory",
    ),
    (["train", "hill-climbing", "--episodes", "2", "--out", "{tmp}/file/x"], 2, "not a directory"),
    (["train", "ddqn", "--episodes", "2", "--lr", "inf"], 2, "expected a finite number"),
    (["eval", "lqr", "--env", "balance", "--force-limit", "nan", "--episodes", "2"], 2, "finite number"),
    (["eval", "lqr", "--env", "balance", "--push", "100000:5", "--episodes", "2"], 2, "outside the episodes"),
    (["eval", "lqr", "--env", "balance", "--push", "10:1e308", "--episodes", "2"], 2, "at most"),
    (["eval", "lqr", "--episodes", "100000000"], 2, "at most 1,000,000 episodes"),
    (["eval", "lqr", "--env", "swingup", "--env-arg", "observation=trig", "--episodes", "2"], 2, "cos theta"),
    (["compare", "lqr", "--save", "{tmp}/a.gif", "--push", "1e308:5"], 2, "push time"),
    (
        ["compare", "lqr", "--save", "{tmp}/a.gif", "--push", "5:5", "--duration", "1"],
        2,
        "after the end of the 1 s simulation",
    ),
    (["compare", "lqr", "--save", "{tmp}/a.gif", "--panel-size", "100000x100000"], 2, "at most 4096"),
    (["compare", "lqr", "--save", "{tmp}/a.gif", "--duration", "1e9"], 2, "duration: at most"),
    (["roa", "lqr", "--n-theta", "100000", "--n-theta-dot", "100000"], 2, "grid points"),
    (
        ["roa", "lqr", "--n-theta", "3", "--n-theta-dot", "3", "--steps", "10", "--out", "{tmp}/file"],
        2,
        "exists and is not a directory",
    ),
]


@pytest.mark.parametrize(("argv", "code", "words"), CASES, ids=[" ".join(c[0][:3]) for c in CASES])
def test_bad_inputs_are_one_line(tmp_path: Path, capsys, monkeypatch, argv, code, words) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("record", [False, True], ids=["raise", "record"])
def test_a_diverged_training_fails_with_exit_1_and_saves_nothing(tmp_path: Path, capsys, record) -> None:
    out = tmp_path / "model"
    argv = ["train", "ddqn", "--episodes", "3", "--lr", "1e300", "--out", str(out), "--no-progress"]
    assert main(argv + (["--on-divergence", "record"] if record else [])) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("cartpole-lab: training failed:") and not out.exists()


def _linearize_raises(monkeypatch, exc: BaseException) -> None:
    """Make ``cartpole-lab linearize`` raise ``exc`` (its command function is looked up per call)."""
    from cartpole_lab.cli import linearize_cmd

    def broken(args):
        raise exc

    monkeypatch.setattr(linearize_cmd, "run", broken)


def _numpy_bug() -> ValueError:
    """A genuine numpy error (a shape mismatch), i.e. a bug rather than a bad input."""
    try:
        np.zeros(3) @ np.zeros(4)
    except ValueError as exc:
        return exc
    raise AssertionError("numpy accepted mismatched shapes")


def test_an_internal_error_is_one_line_and_exit_1(monkeypatch, capsys) -> None:
    _linearize_raises(monkeypatch, RuntimeError("a bug\nover two lines"))
    assert main(["linearize"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "internal error: RuntimeError: a bug over two lines" in err


@pytest.mark.parametrize(
    ("exc", "name"),
    [
        (ZeroDivisionError("division by zero"), "ZeroDivisionError"),
        (_numpy_bug(), "ValueError"),
        (KeyError("missing"), "KeyError"),
        (TypeError("bad operand"), "TypeError"),
    ],
    ids=["zero-division", "numpy-value-error", "key-error", "type-error"],
)
def test_an_unexpected_exception_exits_1_in_one_line(monkeypatch, capsys, exc, name) -> None:
    """Not a user error, a plain ``ValueError`` from numpy included: exit 1, one line, a hint."""
    _linearize_raises(monkeypatch, exc)
    assert main(["linearize"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith(f"cartpole-lab: internal error: {name}: ") and err.endswith(DEBUG_HINT)


@pytest.mark.parametrize(
    "exc",
    [
        UserError("a mistake the user can fix"),
        ConfigError("--thing: expected a number, got 'x'"),
        StudySpecError("studies/x.toml", ["seeds: expected a list"]),
        PolicyLoadError("m: corrupted"),
        UnknownPolicyError("unknown policy 'nope'"),
    ],
    ids=["user-error", "config-error", "study-spec-error", "policy-load-error", "unknown-policy"],
)
def test_a_user_error_exits_2_in_one_line(monkeypatch, capsys, exc) -> None:
    _linearize_raises(monkeypatch, exc)
    assert main(["linearize"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"cartpole-lab: error: {exc}" and len(err.splitlines()) == 1


def test_a_pydantic_validation_error_is_a_user_error(monkeypatch, capsys) -> None:
    try:
        DDQNConfig(lr=-1.0)
    except ValidationError as exc:
        _linearize_raises(monkeypatch, exc)
    assert main(["linearize"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("cartpole-lab: error: DDQNConfig: lr: expected a positive number")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["linearize", "--param", "pole_mass=-1"], "CartPoleParams.pole_mass: expected a positive number"),
        (["linearize", "--param", "nope=1"], "CartPoleParams.nope: unknown key"),
        (["linearize", "--param", "gravity=1e308"], "no gain for these physical parameters"),
        (["eval", "nope", "--episodes", "2"], "unknown policy 'nope'"),
        (["eval", "lqr", "--env", "NoSuch-v0", "--episodes", "2"], "unknown environment"),
        (["eval", "{tmp}/file", "--episodes", "2"], "no metadata sidecar"),
        (["study", "check", "{tmp}/file"], "invalid TOML"),
    ],
    ids=[
        "bad-param",
        "unknown-param",
        "overflowing-param",
        "unknown-policy",
        "unknown-env",
        "not-a-model",
        "bad-study",
    ],
)
def test_real_user_errors_exit_2(tmp_path: Path, monkeypatch, capsys, argv, words) -> None:
    """What the user gives, rejected by the library's own checks: the project's classes, exit 2."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("not a model\n")
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "internal error" not in err and "Traceback" not in err


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_shows_the_traceback(monkeypatch, capsys, where) -> None:
    _linearize_raises(monkeypatch, ZeroDivisionError("division by zero"))
    argv = ["--debug", "linearize"] if where == "before" else ["linearize", "--debug"]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == "Traceback (most recent call last):"
    assert any("in broken" in line for line in err) and "ZeroDivisionError: division by zero" in err
    assert err[-1].startswith("cartpole-lab: internal error: ZeroDivisionError: division by zero")


def test_debug_shows_the_traceback_of_a_user_error_too(capsys) -> None:
    assert main(["linearize", "--param", "pole_mass=-1", "--debug"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == "Traceback (most recent call last):" and any("params.py" in line for line in err)
    assert err[-1] == "cartpole-lab: error: CartPoleParams.pole_mass: expected a positive number, got -1.0"


def test_debug_after_a_nested_sub_command(tmp_path: Path, capsys) -> None:
    """``study status FILE --debug``: the flag is accepted by every sub-command's parser."""
    assert main(["study", "status", str(tmp_path / "none.toml"), "--debug"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == "Traceback (most recent call last):" and err[-1].startswith("cartpole-lab: error: ")


def test_without_debug_no_traceback_even_for_a_user_error(capsys) -> None:
    assert main(["linearize", "--param", "pole_mass=-1"]) == 2
    assert "Traceback" not in capsys.readouterr().err
