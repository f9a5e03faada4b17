"""The export, loop and fake-rig command lines: outputs and one-line user errors."""

from __future__ import annotations

import csv
import json

import pytest

from cartpole_lab.cli import main
from cartpole_lab.export import find_compiler, load_compiled


def test_export_c_and_json(tmp_path, capsys):
    assert main(["export", "pid", "--format", "json", "--out", str(tmp_path / "j")]) == 0
    desc = json.loads((tmp_path / "j" / "cartpole_policy.json").read_text())
    assert desc["law"]["type"] == "pid" and desc["output"] == "action" and desc["stateful"]
    assert (
        main(
            [
                "export",
                "lqr",
                "--format",
                "c",
                "--out",
                str(tmp_path / "c"),
                "--action",
                "continuous",
                "--param",
                "pole_mass=0.2",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out.split()
    assert printed[-2:] == [
        str(tmp_path / "c" / "cartpole_policy.h"),
        str(tmp_path / "c" / "cartpole_policy.c"),
    ]
    assert "pole_mass 0.2" in (tmp_path / "c" / "cartpole_policy.h").read_text()
    if find_compiler() is not None:
        assert load_compiled(tmp_path / "c").act([0.0, 0.0, 0.1, 0.0]) > 0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["export", "mpc", "--format", "c"], "not exportable"),
        (["export", "lqr", "--format", "onnx"], "networks"),
        (["export", "models/hc-seed0", "--format", "c", "--action", "continuous"], "acts as it was trained"),
        (["export", "nope", "--format", "c"], "unknown policy"),
        (["export", "lqr", "--format", "c", "--forces", "a,b"], "--forces"),
    ],
)
def test_export_user_errors(tmp_path, capsys, argv, message):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_loop_json_log_params_and_excitation(tmp_path, capsys):
    log = tmp_path / "run.csv"
    rc = main(
        [
            "loop",
            "lqr",
            "--plant",
            "sim",
            "--rate",
            "50",
            "--seconds",
            "30",
            "--log",
            str(log),
            "--param",
            "pole_mass=0.15",
            "--param",
            "theta_resolution=0.0015",
            "--param",
            "sensor_noise=0.001",
            "--excite",
            "chirp:1",
            "--json",
            "--no-realtime",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["steps"] == 1500 and out["return"] == 1500  # (misses depend on the machine's load)
    assert {"jitter_p50_ms", "jitter_p99_ms"} <= set(out)
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1500
    theta = [float(r["theta_rad"]) for r in rows]
    assert all(abs(t / 0.0015 - round(t / 0.0015)) < 1e-6 for t in theta)  # quantised
    assert max(abs(float(r["excitation_N"])) for r in rows) > 0.9


def test_loop_at_another_rate_designs_at_that_rate(capsys):
    assert main(["loop", "pid", "--rate", "100", "--seconds", "5", "--no-realtime", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 500


def test_loop_fault_exits_1_with_the_log(tmp_path, capsys):
    log = tmp_path / "run.csv"
    rc = main(
        [
            "loop",
            "lqr",
            "--seconds",
            "5",
            "--no-realtime",
            "--log",
            str(log),
            "--initial-state",
            "2.3,1.5,0,0",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 1 and "beyond the track" in err and "zero force sent" in err
    assert log.read_text().startswith("step,t_s,")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--param", "dt=0.01"], "--rate"),
        (["--param", "wheel=1"], "unknown"),
        (["--plant", "usb"], "expected sim or serial:PORT"),
        (["--excite", "square:1"], "--excite"),
        (["--initial-state", "1,2"], "--initial-state"),
        (["--rate", "0"], "--rate"),
        (["--param", "actuator_latency=1.5"], "whole number"),
    ],
)
def test_loop_user_errors(capsys, argv, message):
    assert main(["loop", "lqr", "--seconds", "1", "--no-realtime", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_fake_rig_needs_pty(capsys):
    assert main(["fake-rig"]) == 2
    assert "--pty" in capsys.readouterr().err
