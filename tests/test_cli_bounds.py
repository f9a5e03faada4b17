"""Sizes, durations and forces are bounded and checked before any work: one line, exit 2."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

import cartpole_lab.cli.evaluate_cmd as evaluate_cmd
from cartpole_lab.cli import main

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["loop", "lqr", "--no-realtime", "--seconds", "1e12"], "--seconds: expected at most 86,400"),
        (["eval", "lqr", "--history-observations", "1000000"], "at most 1,000 steps of history"),
        (["eval", "lqr", "--actuator-latency", "100000000"], "at most 1,000 steps of history"),
        (["eval", "lqr", "--env", "balance", "--env-arg", "history_actions=100000000"], "history_actions"),
        (["eval", "lqr", "--env", "balance", "--randomize-latency", "0:99999999"], "--randomize-latency"),
        (["eval", "lqr", "--env", "balance", "--env-arg", "pushes=3"], "pushes: expected a list"),
        (["roa", "random", "--forces", "1"], "--forces: expected at least two forces"),
        (["roa", "lqr", "--forces", "nan,inf"], "--forces: expected finite forces"),
        (["robustness", "lqr", "--forces", "0,0"], "--forces: expected distinct forces"),
        (["robustness", "lqr", "--forces", "a,b"], "--forces: expected comma-separated numbers"),
        (
            ["loop", "lqr", "--no-realtime", "--seconds", "0.2", "--rate", "1e9"],
            "--rate: expected 0.1 to 10000",
        ),
        (["loop", "lqr", "--no-realtime", "--seconds", "0.2", "--track-limit", "-1"], "--track-limit"),
        (["loop", "lqr", "--no-realtime", "--param", "actuator_latency=100000000"], "actuator_latency"),
        (["roa", "lqr", "--theta-max", "1e308"], "--theta-max: at most pi"),
        (["roa", "lqr", "--theta-dot-max", "1e9"], "--theta-dot-max: at most 100"),
        (["export", "lqr", "--format", "c", "--forces", "nan,1", "--out", "unused"], "--forces"),
        (["train", "ddqn", "--hidden", "a,b"], "--hidden: invalid value: 'a,b'"),
    ],
)
def test_out_of_bounds_inputs_are_one_line_errors(capsys, argv, words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "internal error" not in err


def test_the_bounds_are_stated_in_help(capsys):
    for argv, words in ((["eval", "--help"], "<= 1,000"), (["loop", "--help"], "at most 86,400")):
        with pytest.raises(SystemExit):
            main(argv)
        assert words in " ".join(capsys.readouterr().out.split())


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_model_file_that_is_not_a_regular_file_is_refused(tmp_path, capsys, kind):
    model = tmp_path / "m"
    shutil.copytree(ROOT / "models" / "hc-seed0", model)
    (model / "metadata.json").unlink()
    if kind == "fifo":
        os.mkfifo(model / "metadata.json")
    else:
        (model / "metadata.json").symlink_to("/dev/zero")
    assert main(["eval", str(model), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{model}/metadata.json: not a regular file" in err and len(err.splitlines()) == 1


def test_a_failed_huge_allocation_is_a_user_error(monkeypatch, capsys):
    def allocate(*args, **kwargs):
        raise RuntimeError("[enforce fail at alloc_cpu.cpp:117] DefaultCPUAllocator: can't allocate memory")

    monkeypatch.setattr(evaluate_cmd, "evaluate", allocate)
    assert main(["eval", "lqr", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cartpole-lab: error: out of memory") and "internal error" not in err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["compare", "lqr", "--fps", "1e-320", "--duration", "0.2"], "--fps: expected 0.1 to 240"),
        (["loop", "lqr", "--no-realtime", "--initial-state", "nan,0,0,0"], "expected finite numbers"),
        (["loop", "lqr", "--no-realtime", "--initial-state", "100,0,0,0"], "starts beyond the track"),
        (["loop", "lqr", "--no-realtime", "--excite", "prbs:1e308"], "a positive force up to 100 N"),
        (
            ["eval", "lqr", "--env", "swingup-continuous", "--episodes", "1", "--sensor-noise", "1e300"],
            "sensor_noise.x: expected a number <= 1000",
        ),
    ],
)
def test_values_no_run_can_use_are_refused_before_it_starts(argv, words, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err


def test_a_study_file_that_is_not_utf8_or_asks_for_no_end_is_a_study_file_error(tmp_path, capsys) -> None:
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b'\xff\xfename = "x"\n')
    assert main(["study", "check", str(binary)]) == 2
    assert "not UTF-8 text (byte 0xff at offset 0)" in capsys.readouterr().err
    endless = tmp_path / "endless.toml"
    endless.write_text(
        'name = "s"\nseeds = 1\n[training]\nepisodes = 10000000000000\n'
        '[[methods]]\nname = "a"\nkind = "agent"\ntrainer = "ddqn"\n[[variants]]\nname = "v"\n'
    )
    assert main(["study", "check", str(endless)]) == 2
    assert "training.episodes: expected a number <= 10000000" in capsys.readouterr().err
