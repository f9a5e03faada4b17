"""What a missed deadline is on the simulated clock (``--no-realtime``): the loop's own computation
(estimator, policy, guard) beyond the period, never the plant's read or command (docs/loop.md)."""

from __future__ import annotations

import time

import numpy as np

from cartpole_lab import load_policy
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.rig import SimulatedPlant, run_loop

LQR = {"action": "continuous"}
RATE = 50  # Hz: a 20 ms period


class _SlowLink(SimulatedPlant):
    """A simulated plant whose every read takes 30 ms of wall time (a slow link, a loaded machine)."""

    def read(self):
        time.sleep(0.03)
        return super().read()


class _SlowPolicy:
    """LQR that computes for 30 ms (CPU time) to decide, or sleeps 30 ms (``sleep``: no computation)."""

    def __init__(self, sleep: bool = False) -> None:
        self.inner = load_policy("lqr", **LQR)
        self.sleep = sleep

    def act(self, obs):
        if self.sleep:
            time.sleep(0.03)
        else:
            end = time.thread_time() + 0.03
            while time.thread_time() < end:
                pass
        return self.inner.act(obs)


def test_a_slow_plant_is_no_deadline_miss_on_the_simulated_clock() -> None:
    plant = _SlowLink(params=CartPoleParams(dt=1.0 / RATE))
    result = run_loop(load_policy("lqr", **LQR), plant, RATE, 0.3, realtime=False)  # default max_overruns 5
    assert result.fault is None and result.steps == 15
    assert result.deadline_misses == 0
    assert result.jitter_p99_ms < 20.0  # the command goes out after the policy's compute alone
    assert result.step_max_ms >= 30.0  # the step's whole wall time is still reported


def test_a_policy_slower_than_the_period_misses_every_deadline_on_the_simulated_clock() -> None:
    plant = SimulatedPlant(params=CartPoleParams(dt=1.0 / RATE))
    result = run_loop(_SlowPolicy(), plant, RATE, 0.3, realtime=False, max_overruns=100)
    assert result.fault is None and result.steps == 15
    assert result.deadline_misses == 15
    # each step starts when the previous one's 30 ms ended: the lateness grows by ~10 ms a step
    assert result.jitter_p99_ms > 100.0


def test_on_the_simulated_clock_a_deadline_counts_computation_not_waiting() -> None:
    """A policy that waits 30 ms (sleeps: what another process's turn on a loaded CPU looks like)
    computes nothing: no miss. The same wait in real time misses (the plant does not wait there)."""
    plant = SimulatedPlant(params=CartPoleParams(dt=1.0 / RATE))
    waiting = run_loop(_SlowPolicy(sleep=True), plant, RATE, 0.2, realtime=False)
    assert waiting.fault is None and waiting.deadline_misses == 0
    live = run_loop(
        _SlowPolicy(sleep=True),
        SimulatedPlant(params=CartPoleParams(dt=1.0 / RATE)),
        RATE,
        0.2,
        max_overruns=100,
    )
    assert live.deadline_misses >= 5


def test_the_simulated_clock_leaves_the_trajectory_as_the_plant_steps_it() -> None:
    start = np.array([0.0, 0.0, 0.05, 0.0])
    slow = run_loop(
        load_policy("lqr", **LQR),
        _SlowLink(params=CartPoleParams(dt=0.02)),
        RATE,
        0.2,
        realtime=False,
        initial_state=start,
    )
    fast = run_loop(
        load_policy("lqr", **LQR), SimulatedPlant(), RATE, 0.2, realtime=False, initial_state=start
    )
    np.testing.assert_allclose(slow.final_obs, fast.final_obs)
