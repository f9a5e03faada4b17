"""Time reaches the physics: the simulated plant in real time, and a slow controller paying for it."""

from __future__ import annotations

import csv
import time

import numpy as np
import pytest

from cartpole_lab import CartPoleParams, load_policy
from cartpole_lab.model import step
from cartpole_lab.rig import SimulatedPlant, link_defaults, run_loop


class ManualClock:
    """A clock the test moves: ``sleep`` advances it (the loop's and the plant's shared time)."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += max(0.0, seconds)


class SlowPolicy:
    """``policy`` that spends ``delay`` s (on ``sleep``) before each answer."""

    def __init__(self, policy, delay: float, sleep) -> None:
        self.policy, self.delay, self.sleep = policy, delay, sleep

    def reset(self, n: int) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset(n)

    def act(self, obs):
        self.sleep(self.delay)
        return self.policy.act(obs)


def test_realtime_plant_moves_between_calls_with_the_held_force():
    clock = ManualClock()
    plant = SimulatedPlant(realtime=True, clock=clock)
    plant.reset(np.zeros(4))
    plant.apply(5.0)
    assert plant.read().timestamp == 0.0
    clock.sleep(0.1)  # nobody calls: the force keeps acting, 100 ticks of 1 ms
    reading = plant.read()
    assert reading.timestamp == pytest.approx(0.1)
    expected = np.zeros(4)
    for _ in range(100):
        expected = step(expected, 5.0, CartPoleParams(dt=0.001))
    np.testing.assert_allclose(reading.obs, expected, rtol=1e-12)
    clock.sleep(0.05)
    plant.stop()  # the stop applies from now: 50 more ticks at 5 N before it
    clock.sleep(0.05)
    for _ in range(50):
        expected = step(expected, 5.0, CartPoleParams(dt=0.001))
    for _ in range(50):
        expected = step(expected, 0.0, CartPoleParams(dt=0.001))
    np.testing.assert_allclose(plant.read().obs, expected, rtol=1e-12)


def test_realtime_plant_on_schedule_with_one_tick_per_period_is_the_simulated_plant():
    clock = ManualClock()
    realtime = SimulatedPlant(realtime=True, clock=clock, tick=0.02)
    simulated = SimulatedPlant()
    start = np.array([0.0, 0.1, 0.05, -0.1])
    realtime.reset(start)
    simulated.reset(start)
    for k in range(50):
        force = 3.0 * np.sin(k / 5)
        realtime.apply(force)
        simulated.apply(force)
        clock.sleep(0.02)
        np.testing.assert_array_equal(realtime.read().obs, simulated.read().obs)


def test_simulated_time_stays_deterministic():
    """``realtime=False`` (``--no-realtime``): one dt per apply, whatever the wall clock does."""
    start = np.array([0.0, 0.0, 0.05, 0.0])
    runs = []
    for _ in range(2):
        plant = SimulatedPlant(effects={"sensor_noise": 0.01}, seed=4)
        runs.append(
            run_loop(
                load_policy("lqr", action="continuous"), plant, 50, 1, realtime=False, initial_state=start
            )
        )
        time.sleep(0.01)
    assert runs[0].final_obs == runs[1].final_obs


def balance_rms(
    policy_delay: float, clock=None, sleep=None, seconds: float = 10.0, log=None
) -> tuple[float, dict]:
    """RMS pole angle after the first second of a discrete-LQR balance (the balance task's +-10 N)."""
    if clock is None:
        clock, sleep = time.perf_counter, time.sleep
    plant = SimulatedPlant(realtime=True, clock=clock)
    policy = SlowPolicy(load_policy("lqr", action="discrete"), policy_delay, sleep)
    result = run_loop(
        policy,
        plant,
        50,
        seconds,
        realtime=True,
        clock=clock,
        sleep=sleep,
        initial_state=np.array([0.0, 0.0, 0.05, 0.0]),
        max_overruns=10**6,
        log=log,
    )
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t_s"]) for r in rows])
    theta = np.array([float(r["theta_rad"]) for r in rows])
    return float(np.sqrt(np.mean(theta[t > 1.0] ** 2))), result.summary()


def test_a_controller_that_sleeps_30ms_balances_worse_on_a_shared_clock(tmp_path):
    clock = ManualClock()
    fast, fast_summary = balance_rms(0.0, clock, clock.sleep, log=tmp_path / "fast.csv")
    clock = ManualClock()
    slow, slow_summary = balance_rms(0.03, clock, clock.sleep, log=tmp_path / "slow.csv")
    assert fast_summary["fault"] is None and fast_summary["deadline_misses"] == 0
    assert slow_summary["deadline_misses"] == slow_summary["steps"]  # 30 ms of work in a 20 ms period
    assert slow_summary["jitter_p50_ms"] >= 30.0  # jitter counts when the command went out
    assert slow > 2.5 * fast, (slow, fast)


@pytest.mark.slow
def test_a_controller_that_sleeps_30ms_balances_worse_on_the_wall_clock(tmp_path):
    fast, _ = balance_rms(0.0, seconds=3.0, log=tmp_path / "fast.csv")
    slow, summary = balance_rms(0.03, seconds=3.0, log=tmp_path / "slow.csv")
    assert summary["jitter_p50_ms"] >= 30.0
    # the wall clock of a shared machine stalls the fast controller too: a weaker margin than the
    # shared-clock test above, which is exact
    assert slow > 1.5 * fast, (slow, fast)


def test_link_defaults_fit_the_period():
    for rate in (1.0, 10.0, 50.0, 100.0, 200.0, 500.0, 1000.0):
        timeout, retries = link_defaults(rate)
        assert 0.001 <= timeout <= 0.02 and retries >= 2
        if rate <= 100:
            assert timeout <= 0.1 / rate + 1e-12 and (retries + 1) * timeout <= 1.0 / rate + 1e-12
    assert link_defaults(50.0) == (0.002, 9)


def test_a_wall_clock_plant_needs_a_real_time_loop():
    from cartpole_lab.errors import ConfigError

    with pytest.raises(ConfigError, match="wall clock"):
        run_loop(
            load_policy("lqr", action="continuous"), SimulatedPlant(realtime=True), 50, 1, realtime=False
        )
