"""`cartpole-lab loop lqr --plant serial:<pty>` balances the simulated Uno's cart-pole at 50 Hz:
the ATmega328P firmware in simavr, its plant in the firmware, the real frame protocol at 250000 baud.

The test runs :data:`SECONDS` (simavr is paced to the wall clock, so the test takes that long while
its process waits: marked slow, and run first, see ``tests/conftest.py``). The 30 s balance of
issue 28 is the same command with ``--seconds 30`` (docs/hardware.md, "Tests", gives it with its
measured result): after the first seconds the balanced state and the link's counts do not change
with the length of the run, so the test's shorter run checks the same protocol, pacing and law."""

from __future__ import annotations

import json

import pytest

from cartpole_lab.cli import main
from cartpole_lab.rig.avr import SimulatedUno, build_firmware, missing_tools

SECONDS = 10
"""Length of the test's run, s (500 steps at 50 Hz; the documented measurement: 30 s)."""
STEPS = 50 * SECONDS

STARVED_MS = 200.0
"""Simulated time this far behind the wall clock (ten periods at 50 Hz) means the host starved simavr."""


@pytest.fixture(scope="module")
def uno_build(tmp_path_factory):
    if missing_tools("avr-sim") or missing_tools("sim"):
        pytest.skip(
            "the simavr runner needs avr-gcc and simavr's headers "
            "(apt-get install gcc-avr avr-libc simavr libsimavr-dev libsimavrparts1 libelf-dev pkg-config)"
        )
    build = build_firmware(["avr-sim", "sim"], tmp_path_factory.mktemp("uno-loop"), watchdog_s=0.5)
    return build / "cp_simavr", build / "avr" / "rig_uno_sim.elf"


@pytest.mark.slow
def test_lqr_balances_the_simulated_uno_at_50_hz(uno_build, tmp_path, capsys):
    runner, elf = uno_build
    log = tmp_path / "loop.csv"
    with SimulatedUno(runner=runner, elf=elf) as uno:
        code = main(
            [
                "loop",
                "lqr",
                "--plant",
                f"serial:{uno.path}",
                "--baud",
                "250000",
                "--rate",
                "50",
                "--seconds",
                str(SECONDS),
                # a 250000-baud round trip through simavr's pty takes 2-4 ms (p99 10 ms at load 14):
                # more than the default wait of a tenth of the period (docs/hardware.md); five
                # resends of 10 ms ride out a simulator that the loaded machine starves for a while
                "--timeout",
                "0.01",
                "--retries",
                "5",
                # the machine, not the rig, decides how late the host wakes: count misses, do not stop
                "--max-overruns",
                str(STEPS),
                "--log",
                str(log),
                "--json",
            ]
        )
        summary = uno.close()
    out = json.loads(capsys.readouterr().out)
    # simavr never runs ahead of the wall clock; on a machine that starves it (a niced test at a load
    # of 15 on 2 cores: seconds behind) a real-time loop cannot be judged, and the test says so
    starved = summary.get("worst_lag_ms", 0.0) > STARVED_MS
    if starved and (code != 0 or out["link"]["lost_steps"] > 15):
        pytest.skip(
            f"the machine starved simavr ({summary['worst_lag_ms']:.0f} ms behind the wall clock at worst, "
            f"{summary['simulated_s']:.1f} simulated s in {summary['wall_s']:.1f} s): the real-time loop "
            f"could not be judged (it ended with: {out['fault']})"
        )
    assert code == 0 and out["fault"] is None, (out["fault"], out["link"], summary)
    assert out["steps"] == STEPS and out["return"] == STEPS
    # a lost step (all tries of one COMMAND unanswered: the loop goes on with the last state) happens
    # only when the host starves simavr for more than a period, in bursts (a 0.3 s stall loses 15
    # whatever the run's length: the bound of the 30 s run is kept); the link itself loses nothing
    assert out["link"]["lost_steps"] <= 15 and out["link"]["crc_errors"] == 0, out["link"]
    x, _, theta, _ = out["final_obs"]
    assert abs(theta) < 0.02 and abs(x) < 0.2
    # the firmware's clock and the wall clock agree: simavr was paced, not free-running
    assert summary["simulated_s"] <= summary["wall_s"] + 0.01
    if not starved:
        assert summary["simulated_s"] == pytest.approx(summary["wall_s"], rel=0.02)
    rows = log.read_text().splitlines()
    assert len(rows) == 1 + STEPS
