"""A continuous SB3 actor (SAC, TD3) in ``cartpole-lab loop`` (Python and ``--native`` C) and ``compare``."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cartpole_lab.cli import main
from cartpole_lab.export import find_compiler
from cartpole_lab.interactive import CompareSession, record
from tests.actor_models import HYPERPARAMS, save_model, sb3_model

pytest.importorskip("stable_baselines3", reason="SB3 is not installed (the 'peers' extra)")

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no system C compiler (cc/gcc/clang) on PATH")


@pytest.fixture(scope="module")
def sac(tmp_path_factory):
    """A SAC model trained 300 steps (20 gradient steps) on balance-continuous, saved as the
    trainers save theirs."""
    hp = {**HYPERPARAMS["SAC"], "learning_starts": 280}
    model = sb3_model("SAC", hyperparams=hp)
    return save_model(model, "SAC", tmp_path_factory.mktemp("sac") / "sac", hyperparams=hp)


OVERRUNS = ("--max-overruns", "1000000")
"""A loaded machine can make Python steps overrun 20 ms; these tests are about the actor, not timing."""


def loop_rows(path, capsys, *extra):
    argv = ["loop", str(path), "--seconds", "1", "--no-realtime", "--json", "--seed", "3", *OVERRUNS, *extra]
    assert main(argv) in (0, 1)  # 1: a fault (an untrained actor may drive off the track)
    summary = json.loads(capsys.readouterr().out)
    log = extra[extra.index("--log") + 1]
    with open(log, newline="") as f:
        return summary, list(csv.DictReader(f))


@pytest.mark.slow
@needs_cc
def test_loop_runs_the_actor_in_python_and_as_native_c(tmp_path, capsys, monkeypatch, sac):
    monkeypatch.setenv("CARTPOLE_LAB_CACHE", str(tmp_path / "cache"))
    py, py_rows = loop_rows(sac, capsys, "--log", str(tmp_path / "py.csv"))
    native, c_rows = loop_rows(sac, capsys, "--log", str(tmp_path / "c.csv"), "--native")
    assert not py["native"] and native["native"]
    assert py["steps"] == native["steps"] > 10
    forces = [[float(r["force_cmd_N"]) for r in rows] for rows in (py_rows, c_rows)]
    assert np.std(forces[0]) > 0.01  # the actor's force varies: a continuous output, not +-F
    assert len(set(np.round(forces[0], 6))) > 10
    np.testing.assert_allclose(forces[1], forces[0], rtol=0, atol=1e-3)
    assert max(abs(f) for f in forces[0]) <= 10.0


@pytest.mark.slow
def test_loop_checks_the_rate_and_the_action_kind_of_an_actor(capsys, sac):
    base = ["loop", str(sac), "--seconds", "0.2", "--no-realtime", *OVERRUNS]
    assert main([*base, "--rate", "100"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "trained at dt = 0.02 s (50 Hz)" in err and "--allow-rate-mismatch" in err
    assert main([*base, "--rate", "100", "--allow-rate-mismatch"]) in (0, 1)
    assert "trained at" not in capsys.readouterr().err
    assert main([*base, "--action", "discrete"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "continuous actions" in err and "--action discrete" in err
    assert main([*base, "--action", "continuous"]) in (0, 1)


@pytest.mark.slow
def test_compare_shows_the_actor_beside_a_controller(tmp_path, capsys, sac):
    session = CompareSession([str(sac), "lqr"], "balance-continuous", seed=1)
    try:
        frames = record(session, duration=0.4, fps=25, panel_size=(200, 150))
        summary = session.summary()
    finally:
        session.close()
    assert len(frames) == 10 and frames[0].shape[1] == 2 * 200
    assert [item["name"] for item in summary] == ["sac", "lqr"]
    gif = tmp_path / "cmp.gif"
    argv = ["compare", str(sac), "lqr", "--env", "swingup-continuous", "--duration", "0.4"]
    assert main([*argv, "--save", str(gif), "--panel-size", "200x150"]) == 0
    out = capsys.readouterr().out
    assert gif.is_file() and "sac:" in out and "lqr:" in out


@pytest.mark.slow
def test_a_continuous_actor_on_a_discrete_env_is_a_clear_error(tmp_path, capsys, sac):
    for argv in (
        ["compare", str(sac), "lqr", "--env", "balance", "--save", str(tmp_path / "x.gif")],
        ["eval", str(sac), "--env", "swingup", "--episodes", "1"],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
        assert "continuous force in [-10, 10] N" in err and "actions {" in err, err
    assert not (tmp_path / "x.gif").exists()


@pytest.mark.slow
@needs_cc
def test_a_td3_actor_loops_natively_on_a_swingup_model(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CARTPOLE_LAB_CACHE", str(tmp_path / "cache"))
    env = "swingup-continuous"
    path = save_model(sb3_model("TD3", env=env, steps=0), "TD3", tmp_path / "td3", env=env)
    argv = [
        "loop",
        str(path),
        "--seconds",
        "0.5",
        "--no-realtime",
        "--native",
        "--initial-state",
        "0,0,3.1,0",
        *OVERRUNS,
    ]
    assert main(argv) in (0, 1)
    assert "25 steps" in capsys.readouterr().out
