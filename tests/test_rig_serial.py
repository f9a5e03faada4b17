"""The serial plant against the fake rig on a pseudo-terminal (Linux/macOS), through the CLI."""

from __future__ import annotations

import csv
import json
import os
import re
import selectors
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.cli import main
from cartpole_lab.rig import FakeRig, LinkFaults, PlantError, SerialPlant, SimulatedPlant, open_pty, run_loop

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="pseudo-terminals need a POSIX system")
ROOT = Path(__file__).resolve().parents[1]


def start_rig(*flags: str):
    """``cartpole-lab fake-rig --pty FLAGS`` in a subprocess; returns (process, device path)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "cartpole_lab.cli", "fake-rig", "--pty", *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    if not sel.select(timeout=120):  # the import of the package is slow on a loaded machine
        proc.kill()
        pytest.fail("fake-rig did not print its device path within 120 s")
    path = proc.stdout.readline().strip()
    assert path.startswith("/dev/"), path
    return proc, path


def stop_frames(rig_err: str) -> int:
    """The number of STOP frames the fake rig reports it received."""
    match = re.search(r"(\d+) stop frames", rig_err)
    assert match, rig_err
    return int(match.group(1))


def stop_rig(proc) -> str:
    proc.terminate()
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:  # pragma: no cover - a hung rig
        proc.kill()
        _, err = proc.communicate()
    return err


def log_rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def loop_against_rig(rig_flags, loop_flags, log, capsys):
    """Run ``cartpole-lab loop lqr --plant serial:PTY`` against a fresh fake rig.

    Returns the loop's exit code, its stdout and stderr, and the rig's stderr.
    """
    proc, path = start_rig(*rig_flags)
    try:
        argv = ["loop", "lqr", "--plant", f"serial:{path}", "--seconds", "5", "--no-realtime"]
        # simulated time: the link's waits and resends are no deadline misses (docs/loop.md)
        rc = main([*argv, "--log", str(log), *loop_flags])
        captured = capsys.readouterr()
    finally:
        rig_err = stop_rig(proc)
    return rc, captured.out, captured.err, rig_err


@pytest.mark.slow
def test_loop_over_a_lossy_link_recovers(tmp_path, capsys):
    log = tmp_path / "run.csv"
    faults = (
        "--drop-bytes",
        "0.003",
        "--corrupt",
        "0.05",
        "--garbage",
        "0.05",
        "--seed",
        "2",
        "--no-realtime",
    )
    rc, out, _, rig_err = loop_against_rig(
        faults, ("--json", "--timeout", "0.1", "--retries", "10"), log, capsys
    )
    summary = json.loads(out)
    assert rc == 0, summary
    assert summary["steps"] == 250 and summary["fault"] is None and summary["return"] == 250
    link = summary["link"]
    assert link["resends"] > 0 and link["crc_errors"] > 0  # faults happened, and were survived
    rows = log_rows(log)
    assert rows[0][:4] == ["step", "t_s", "x_m", "x_dot_m_s"] and len(rows) == 251
    t = np.array([float(r[1]) for r in rows[1:]])
    np.testing.assert_allclose(np.diff(t), 0.02, atol=1e-5)  # the rig's timestamps: no step lost or doubled
    assert "250 steps" in rig_err and stop_frames(rig_err) >= 1  # resent until acknowledged


@pytest.mark.slow
def test_a_rig_that_goes_silent_fails_safe(tmp_path, capsys):
    log = tmp_path / "run.csv"
    rc, _, err, rig_err = loop_against_rig(
        ("--silent-after", "40", "--no-realtime"), ("--timeout", "0.25", "--retries", "3"), log, capsys
    )
    assert rc == 1
    # two lost steps are tolerated (the rig's watchdog bounds them), the third faults
    assert "did not answer COMMAND seq 43" in err and "3 steps in a row" in err and "zero force sent" in err
    assert "log kept" in err
    assert len(log_rows(log)) == 1 + 42  # the header, the 40 answered steps and the 2 lost ones
    assert stop_frames(rig_err) == 4  # a silent rig never acknowledges: sent 1 + 3 retries


def test_serial_plant_in_process_matches_the_simulation():
    master, slave, path = open_pty()
    rig = FakeRig(SimulatedPlant(), master, LinkFaults())
    stop = threading.Event()
    thread = threading.Thread(target=rig.serve, args=(stop, 0.01), daemon=True)
    thread.start()
    try:
        plant = SerialPlant(path, timeout=0.2)
        start = np.array([0.0, 0.0, 0.05, 0.0])
        result = run_loop(
            load_policy("lqr", action="continuous"),
            plant,
            50,
            2,
            realtime=False,
            initial_state=start,
        )
        plant.close()
        reference = run_loop(
            load_policy("lqr", action="continuous"),
            SimulatedPlant(),
            50,
            2,
            realtime=False,
            initial_state=start,
        )
    finally:
        stop.set()
        thread.join(timeout=5)
        os.close(master)
        os.close(slave)
    assert result.fault is None and result.steps == 100
    # float32 on the wire: the same trajectory to single precision
    np.testing.assert_allclose(result.final_obs, reference.final_obs, atol=1e-4)


def test_unopenable_port_is_a_usage_error(capsys):
    assert main(["loop", "lqr", "--plant", "serial:/dev/does-not-exist", "--seconds", "1"]) == 2
    assert "cannot open serial port" in capsys.readouterr().err


@pytest.mark.slow
def test_lossy_link_with_the_default_link_flags(tmp_path, capsys):
    """The issue's target, shortened: drop 1 % of bytes, corrupt 5 % of frames, 50 Hz in real time,
    no --timeout or --retries. Overruns and the rig's watchdog are not under test (a loaded
    machine): only the link. A second try (another seed) is allowed: on a machine far beyond its
    cores a process may wait over 60 ms for one (three periods: three lost steps in a row)."""
    for attempt in range(2):
        faults = ("--drop-bytes", "0.01", "--corrupt", "0.05", "--seed", str(3 + attempt))
        proc, path = start_rig(*faults, "--watchdog", "2")
        try:
            argv = ["loop", "lqr", "--plant", f"serial:{path}", "--seconds", "5", "--json"]
            rc = main([*argv, "--max-overruns", "100000"])
            summary = json.loads(capsys.readouterr().out)
        finally:
            stop_rig(proc)
        if rc == 0:
            break
    assert rc == 0 and summary["fault"] is None, summary
    assert summary["steps"] == 250 and summary["return"] == 250
    link = summary["link"]
    assert link["crc_errors"] > 0 and link["resends"] > 0 and link["lost_steps"] <= 10


def test_fake_rig_speaks_protocol_2(tmp_path):
    """HELLO, QUERY, STOP latching until RESET, and the watchdog of a real-time fake rig."""
    master, slave, path = open_pty()
    rig = FakeRig(SimulatedPlant(realtime=True), master, LinkFaults(), watchdog=0.2)
    stop = threading.Event()
    thread = threading.Thread(target=rig.serve, args=(stop, 0.01), daemon=True)
    thread.start()
    plant = SerialPlant(path, timeout=0.5, retries=1)
    try:
        info = plant.hello()
        assert info is not None and info["version"] == 2 and info["watchdog_s"] == pytest.approx(0.2)
        plant.reset(np.zeros(4))
        plant.apply(1.0)
        plant.stop()
        with pytest.raises(PlantError, match=r"mode stopped.*STOP latches until RESET"):
            plant.apply(1.0)
        assert plant.query()["mode"] == "stopped"
        plant.reset(np.zeros(4))
        plant.apply(1.0)
        time.sleep(0.5)
        status = plant.query()
        assert status["mode"] == "fault" and status["faults"] == ["watchdog"] and status["force_N"] == 0
        with pytest.raises(PlantError, match="faults: watchdog"):
            plant.apply(1.0)
    finally:
        plant.close()
        stop.set()
        thread.join(timeout=5)
        os.close(master)
        os.close(slave)
