"""One error path in the CLI: each class of bad input is one line with the right exit code."""

from __future__ import annotations

from pathlib import Path

import pytest

from cartpole_lab.cli import main

ROOT = Path(__file__).resolve().parent.parent

CASES = [
    (["train", "hill-climbing", "--episodes", "2", "--out", ""], 2, "--out: expected a directory name"),
    (
        ["train", "hill-climbing", "--episodes", "2", "--env", "NoSuch-v0", "--out", "{tmp}/m"],
        2,
        "unknown environment 'NoSuch-v0'",
    ),
    (["train", "hill-climbing", "--episodes", "2", "--out", "{tmp}/file"], 2, "is not a directory"),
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
        "file exists",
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


def test_an_internal_error_is_one_line_and_exit_1(monkeypatch, capsys) -> None:
    from cartpole_lab import cli

    def broken(args):
        raise RuntimeError("a bug\nover two lines")

    build = cli.build_parser

    def parser_with_a_bug():
        parser = build()
        for action in parser._subparsers._group_actions:
            action.choices["linearize"].set_defaults(func=broken)
        return parser

    monkeypatch.setattr(cli, "build_parser", parser_with_a_bug)
    monkeypatch.delenv("CARTPOLE_LAB_TRACEBACK", raising=False)
    assert main(["linearize"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "internal error: RuntimeError: a bug over two lines" in err
