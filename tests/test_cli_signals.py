"""Every long-running command stops when asked: SIGINT exits 130, SIGTERM 143, promptly, in one line.

Each command runs in a subprocess under a probe that prints ``BUSY`` once the main thread is
inside the command's work (a frame of the named function is on its stack: the MPC's plan, the
trainer's update, the rig's serve loop); the signal is sent right then, so the test measures the
stop of a running command, not of one still importing or building its controller. Every
command is tested, and both signals on the commands that handle them on their own
(:data:`BOTH_SIGNALS`).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import cartpole_lab

REPO = Path(cartpole_lab.__file__).resolve().parents[1]

PROBE = r"""
import sys, threading, time
path, function = sys.argv[1].split(":")
main_id = threading.main_thread().ident

def watch():
    while True:
        frame = sys._current_frames().get(main_id)
        while frame is not None:
            code = frame.f_code
            if code.co_name == function and code.co_filename.replace("\\", "/").endswith(path):
                print("BUSY", flush=True)
                return
            frame = frame.f_back
        time.sleep(0.02)

threading.Thread(target=watch, daemon=True).start()
sys.argv = ["cartpole-lab", *sys.argv[2:]]
from cartpole_lab.cli import main
sys.exit(main())
"""

STOP_SECONDS = 5.0
"""How long a command may take to exit after the signal (it takes well under a second alone;
the margin is for a loaded test machine)."""

STUDY = """
name = "long"
seeds = 1
[training]
episodes = 100000
[[methods]]
name = "ddqn"
kind = "agent"
trainer = "ddqn"
[[variants]]
name = "nominal"
"""

COMMANDS = {
    "eval-mpc": ("controllers/mpc.py:plan", ["eval", "mpc", "--env", "balance", "--episodes", "2000"]),
    "roa-mpc": ("controllers/mpc.py:plan", ["roa", "mpc", "--n-theta", "41", "--out", "{tmp}/roa"]),
    "robustness-mpc": ("controllers/mpc.py:plan", ["robustness", "mpc", "--episodes", "500"]),
    "loop-mpc": ("controllers/mpc.py:plan", ["loop", "mpc", "--no-realtime", "--seconds", "3000",
                                              "--max-overruns", "1000000"]),
    "loop-realtime": ("rig/loop.py:run_loop", ["loop", "lqr", "--seconds", "3000"]),
    "train": ("agents/ddqn.py:update", ["train", "ddqn", "--no-progress", "--episodes", "100000",
                                        "--out", "{tmp}/m"]),
    "tune": ("agents/ddqn.py:update", ["tune", str(REPO / "studies/tune/stable.toml"), "--trials", "5",
                                   "--storage", "sqlite:///{tmp}/t.db"]),
    "fake-rig": ("rig/fake_rig.py:serve", ["fake-rig", "--pty"]),
    "study-run": ("study/runner.py:wait", ["study", "run", "{tmp}/long.toml", "--runs-dir", "{tmp}/runs"]),
}  # fmt: skip


def _run_and_signal(tmp_path: Path, case: str, signum: int) -> tuple[int, str, float]:
    target, argv = COMMANDS[case]
    (tmp_path / "long.toml").write_text(STUDY)
    words = [w.replace("{tmp}", str(tmp_path)) for w in argv]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-c", PROBE, target, *words],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell's background job ignores SIGINT; this command must see it as a terminal's Ctrl-C
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.strip() == "BUSY":
                break
        else:
            pytest.fail(f"{case} ended before its work began: {proc.wait()} {proc.stderr.read()}")  # type: ignore[union-attr]
        time.sleep(0.5)  # well inside the work
        start = time.monotonic()
        proc.send_signal(signum)
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{case} still running 60 s after signal {signum}")
        return proc.returncode, err, time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


BOTH_SIGNALS = ("eval-mpc", "fake-rig", "study-run")
"""The commands tested with both signals: those with a stop of their own, where the two signals
take different paths (the MPC's deferred handlers call each signal's own handler after the solve;
the fake rig's handlers record the signal and :func:`~cartpole_lab.cli.raise_for_signal` maps
it), and the study run, which stops its worker processes while the interruption unwinds (a
SIGTERM exit once raced with that teardown). The other commands stop through the handlers of
:func:`cartpole_lab.cli.main` alone (SIGTERM raises ``Terminated``, SIGINT Python's
``KeyboardInterrupt``), the same for every command: each runs with one of the two, alternating."""

ONE_SIGNAL = {
    "roa-mpc": signal.SIGTERM,
    "robustness-mpc": signal.SIGINT,
    "loop-mpc": signal.SIGTERM,
    "loop-realtime": signal.SIGINT,
    "train": signal.SIGINT,
    "tune": signal.SIGTERM,
}

CASES = sorted(
    [(case, signum) for case in BOTH_SIGNALS for signum in (signal.SIGINT, signal.SIGTERM)]
    + list(ONE_SIGNAL.items())
)


def test_every_command_and_both_signals_are_covered():
    assert {case for case, _ in CASES} == set(COMMANDS)
    assert {signum for _, signum in CASES} == {signal.SIGINT, signal.SIGTERM}
    assert set(BOTH_SIGNALS).isdisjoint(ONE_SIGNAL)


@pytest.mark.slow
@pytest.mark.parametrize(("case", "signum"), CASES, ids=[f"{c}-{signal.Signals(s).name}" for c, s in CASES])
def test_a_running_command_stops_on_a_signal_with_its_exit_code(tmp_path, case, signum):
    code, err, seconds = _run_and_signal(tmp_path, case, signum)
    expected = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}[signum]
    assert (code, seconds < STOP_SECONDS) == (expected[0], True), (code, seconds, err)
    assert f"cartpole-lab: {expected[1]}" in err
    assert "Traceback" not in err, err
