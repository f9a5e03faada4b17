"""The rig's envelope in the fixed-rate loop: braking before the end stop, pole-fallen abort, the
limits file, the filter as guard; the fake rig's end stops."""

from __future__ import annotations

import csv
import logging
import os
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab.cli import main
from cartpole_lab.errors import ConfigError
from cartpole_lab.model import CartPoleParams
from cartpole_lab.rig import SimulatedPlant, run_loop
from cartpole_lab.rig.fake_rig import FakeRig
from cartpole_lab.rig.frame import COMMAND, RESET, encode
from cartpole_lab.safety.envelope import Envelope, RigLimits, load_limits


class Push:
    """Full force towards +x, always."""

    def act(self, obs: np.ndarray) -> float:
        return 10.0


def _max_x(log: Path) -> float:
    with open(log, newline="") as handle:
        return max(abs(float(row["x_m"])) for row in csv.DictReader(handle))


@pytest.mark.parametrize("latency", [0, 3])
def test_the_guard_stops_a_cart_driven_at_the_stop_before_it_reaches_it(tmp_path: Path, latency: int) -> None:
    limits = RigLimits(x_max=1.0, stop_margin=0.1, deceleration=5.0, theta_fallen=None, latency_steps=latency)
    envelope = Envelope(limits, 0.02)
    plant = SimulatedPlant(CartPoleParams(), {"actuator_latency": latency}, seed=0)
    log = tmp_path / "loop.csv"
    result = run_loop(
        Push(), plant, 50.0, 10.0, log=log, realtime=False, track_limit=1.0, guard=envelope.guard
    )
    assert result.fault is not None and "braked to rest" in result.fault
    assert _max_x(log) < limits.x_max
    assert abs(plant.state[1]) < 0.1  # at rest (the zero force of the fail-safe stop after it)
    assert envelope.brakes == 1


def test_a_fallen_pole_aborts_the_run() -> None:
    envelope = Envelope(RigLimits(x_max=5.0, theta_fallen=0.5), 0.02)
    plant = SimulatedPlant(CartPoleParams(), seed=0)
    result = run_loop(Push(), plant, 50.0, 10.0, realtime=False, track_limit=5.0, guard=envelope.guard)
    assert result.fault is not None and "pole fallen" in result.fault


def test_the_slew_limit_holds() -> None:
    envelope = Envelope(RigLimits(x_max=5.0, slew=1.5, theta_fallen=None), 0.02)
    forces = [envelope.guard(np.zeros(4), f)[0] for f in (10.0, 10.0, -10.0, -10.0)]
    assert forces == [1.5, 3.0, 1.5, 0.0]


def test_the_limits_file(tmp_path: Path) -> None:
    good = tmp_path / "rig.toml"
    good.write_text("x_max = 1.0\nstop_margin = 0.05\nslew = 2.0\n")
    assert load_limits(good) == RigLimits(x_max=1.0, stop_margin=0.05, slew=2.0)
    for text, words in (
        ("x_max = 1.0\nend_stop = 2\n", "limits.end_stop: unknown key"),
        ("x_max = nan\n", "limits.x_max"),
        ("x_max = 1.0\nstop_margin = 1.5\n", "stop_margin"),
        ("x_max = [\n", "not valid TOML"),
    ):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=words):
            load_limits(bad)


@pytest.mark.slow
def test_loop_with_bad_limits_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "rig.toml"
    bad.write_text("x_max = 1.0\nspeed = 3\n")
    assert main(["loop", "lqr", "--no-realtime", "--seconds", "1", "--limits", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "limits.speed: unknown key" in err[0]


@pytest.mark.slow
@pytest.mark.parametrize("safety", ["mpsf", "cbf"])
def test_the_shipped_ddqn_runs_a_minute_on_the_short_track_behind_the_filter(
    tmp_path: Path, safety: str, capsys
) -> None:
    limits = tmp_path / "rig.toml"
    limits.write_text("x_max = 1.0\nstop_margin = 0.1\ndeceleration = 5.0\ntheta_fallen = 0.8\n")
    log = tmp_path / "loop.csv"
    argv = ["loop", "models/ddqn-seed0", "--no-realtime", "--seconds", "60", "--track-limit", "1.0"]
    assert main([*argv, "--log", str(log), "--limits", str(limits), "--safety", safety]) == 0
    assert _max_x(log) < 0.9
    assert "3000 steps" in capsys.readouterr().out
    assert main([*argv]) == 1  # unfiltered it leaves the short track


def test_the_fake_rig_crashes_into_its_end_stops(caplog) -> None:
    plant = SimulatedPlant(CartPoleParams(), seed=0)
    sink = os.open(os.devnull, os.O_WRONLY)
    try:
        rig = FakeRig(plant, sink, end_stop=0.5)
        rig.handle(encode(RESET, 1, ()))
        with caplog.at_level(logging.ERROR, logger="cartpole_lab.rig.fake_rig"):
            for seq in range(2, 200):
                rig.handle(encode(COMMAND, seq, (10.0,)))
    finally:
        os.close(sink)
    assert rig.crashes >= 1
    assert abs(plant.state[0]) <= 0.5 + 0.2  # never far past the stop: it stops the cart dead
    assert any("crash: the cart hit the end stop" in r.getMessage() for r in caplog.records)
    with pytest.raises(ConfigError, match="end_stop"):
        FakeRig(plant, 0, end_stop=float("inf"))
