"""compare's scope (traces of x, theta, F under each panel), its --env-arg, and fake-rig --end-stop."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab.cli import main
from cartpole_lab.interactive import CompareSession, record
from cartpole_lab.interactive.panels import BAR_HEIGHT, SCOPE_HEIGHT
from cartpole_lab.interactive.scope import COLOURS

ROOT = Path(__file__).resolve().parents[1]
SMALL = (160, 120)


def test_a_session_with_a_scope_traces_every_step_of_every_panel() -> None:
    session = CompareSession(["lqr", "pid"], "balance", seed=3, scope=5.0)
    try:
        session.run(20)
        traces = session.traces()
        assert traces is not None and len(traces) == 2
        for panel, trace in zip(session.panels, traces, strict=True):
            assert len(trace) == 21  # the initial state and 20 steps
            t, x = trace.series("x")
            assert t[-1] == pytest.approx(20 * session.dt)
            assert x[-1] == pytest.approx(panel.state[0])
            assert trace.series("force")[1][-1] == pytest.approx(panel.force)
            assert trace.shown() == ["x", "theta", "force"]  # no filter: no intervention strip
        session.reset()
        assert all(len(t) == 1 for t in session.traces() or [])
    finally:
        session.close()
    plain = CompareSession(["lqr"], "balance")
    try:
        assert plain.traces() is None
    finally:
        plain.close()


def test_behind_a_filter_the_scope_shows_the_force_it_removed() -> None:
    session = CompareSession(["models/ddqn-seed0"], "balance", safety="cbf", scope=10.0, x_limit=1.0)
    try:
        session.run(100)
        plain, filtered = session.traces() or []
        assert plain.shown() == ["x", "theta", "force"]
        assert filtered.shown() == ["x", "theta", "force", "intervention"]
        removed = filtered.series("intervention")[1]
        assert np.count_nonzero(removed) == session.summary()[1]["interventions"]
        assert set(np.abs(removed[removed != 0])) == {20.0}  # a bang-bang action flipped: 2 x 10 N
    finally:
        session.close()


@pytest.mark.slow
def test_a_recording_draws_the_scope_under_each_panel() -> None:
    def frames(scope: float | None) -> np.ndarray:
        session = CompareSession(["lqr"], "balance", seed=1, scope=scope)
        try:
            return record(session, duration=0.4, fps=25, panel_size=(320, 240))[-1]
        finally:
            session.close()

    with_scope, without = frames(4.0), frames(None)
    assert without.shape[0] == 240 + BAR_HEIGHT and with_scope.shape[0] == 240 + SCOPE_HEIGHT + BAR_HEIGHT
    strip = with_scope[240 : 240 + SCOPE_HEIGHT].reshape(-1, 3)
    for name in ("x", "theta", "force"):
        assert (strip == np.array(COLOURS[name], dtype=np.uint8)).all(axis=1).any(), name


def test_compare_env_args_and_scope_on_the_command_line(tmp_path, capsys) -> None:
    assert main(["compare", "lqr", "--env-arg", "sensor_noise=0.1", "--save", str(tmp_path / "a.gif")]) == 2
    assert "give it as --noise" in capsys.readouterr().err
    assert main(["compare", "lqr", "--env-arg", "x_limit", "--save", str(tmp_path / "a.gif")]) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err
    assert main(["compare", "lqr", "--env-arg", "no_such_option=1", "--save", str(tmp_path / "a.gif")]) == 2
    assert main(["compare", "lqr", "--scope", "0", "--save", str(tmp_path / "a.gif")]) == 2
    assert "scope" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_compare_on_the_short_track_with_the_filter_and_the_scope(tmp_path, capsys) -> None:
    out = tmp_path / "short.gif"
    argv = ["compare", "models/ddqn-seed0", "--env-arg", "x_limit=1.0", "--safety", "cbf", "--scope"]
    argv += ["--save", str(out), "--duration", "3", "--fps", "5", "--panel-size", "320x240"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    # the short track: the model leaves it sooner than the 2.4 m one (step 75 on seed 0's start)
    assert "ddqn-seed0: off the track after" in printed and "ddqn-seed0 + cbf: running" in printed
    assert f"x{240 + SCOPE_HEIGHT + BAR_HEIGHT}" in printed  # the frames hold the scope


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "openpty"), reason="pseudo-terminals need a POSIX system")
def test_fake_rig_end_stop_flag_makes_a_cart_that_reaches_it_crash(capsys) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    command = [
        sys.executable,
        "-m",
        "cartpole_lab.cli",
        "fake-rig",
        "--pty",
        "--no-realtime",
        "--end-stop",
        "0.3",
    ]
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT
    )
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/"), path
        argv = ["loop", "lqr", "--plant", f"serial:{path}", "--seconds", "1", "--no-realtime"]
        argv += ["--initial-state", "0.25,2,0,0", "--track-limit", "5"]
        assert main(argv) == 0
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    assert "crash: the cart hit the end stop" in err and "1 end-stop crashes" in err
    capsys.readouterr()


def test_fake_rig_refuses_a_bad_end_stop(capsys) -> None:
    assert main(["fake-rig", "--pty", "--end-stop", "0"]) == 2
    assert "--end-stop" in capsys.readouterr().err
    assert main(["fake-rig", "--pty", "--end-stop", "inf"]) == 2
    assert main(["fake-rig", "--pty", "--firmware", "--end-stop", "1"]) == 2
    assert "limit switches" in capsys.readouterr().err
