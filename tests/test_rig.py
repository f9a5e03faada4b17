"""Plants, the fixed-rate loop, excitation and the serial frame (in-process, no pty)."""

from __future__ import annotations

import csv
import math
import struct

import numpy as np
import pytest

from cartpole_lab import CartPoleParams, load_policy
from cartpole_lab.model import step
from cartpole_lab.rig import (
    LOG_COLUMNS,
    PRBS,
    Chirp,
    FrameDecoder,
    PlantTimeout,
    RigEffects,
    SimulatedPlant,
    action_to_force,
    crc16_ccitt,
    encode,
    parse_excitation,
    run_loop,
)
from cartpole_lab.rig.frame import COMMAND, STATE
from tests.test_envs_semantics import ALL_EFFECTS  # every effect, dt randomized too

LQR = {"action": "continuous"}
FIXED = LOG_COLUMNS[:11]


def read_log(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


# --- plant --------------------------------------------------------------------------------------
def test_simulated_plant_steps_the_model_exactly():
    plant = SimulatedPlant(seed=3)
    start = np.array([0.1, -0.2, 0.05, 0.3])
    r0 = plant.reset(start)
    np.testing.assert_array_equal(r0.obs, start)
    assert r0.timestamp == 0.0
    applied = plant.apply(2.5)
    assert applied == 2.5
    np.testing.assert_allclose(plant.read().obs, step(start, 2.5), rtol=0, atol=1e-15)
    assert plant.read().timestamp == pytest.approx(0.02)


def test_rig_effects_quantise_lag_dead_band_and_limit():
    rig = RigEffects(
        x_resolution=0.001,
        theta_resolution=2 * math.pi / 4096,
        motor_time_constant=0.05,
        dead_band=0.5,
        force_limit=3.0,
    )
    plant = SimulatedPlant(rig=rig)
    obs = plant.reset(np.array([0.12345, 0.0, 0.0123, 0.0])).obs
    assert obs[0] == pytest.approx(0.123)
    assert obs[2] / rig.theta_resolution == pytest.approx(round(obs[2] / rig.theta_resolution))
    assert plant.apply(0.4) == 0.0  # inside the dead band
    alpha = 1 - math.exp(-0.02 / 0.05)
    assert plant.apply(2.0) == pytest.approx(alpha * 2.0)  # the lag
    forces = [plant.apply(10.0) for _ in range(100)]
    assert max(forces) == pytest.approx(3.0)  # the limit
    with pytest.raises(ValueError, match="dead_band"):
        RigEffects(dead_band=-1)
    with pytest.raises(ValueError, match="unknown key"):
        SimulatedPlant(rig={"backlash": 1})


def test_declared_effects_act_on_the_plant():
    noisy = SimulatedPlant(effects={"sensor_noise": 0.01, "actuator_latency": 2}, seed=0)
    s = np.zeros(4)
    assert not np.array_equal(noisy.reset(s).obs, s)
    assert noisy.apply(5.0) == 0.0 and noisy.apply(5.0) == 0.0 and noisy.apply(5.0) == 5.0
    a = SimulatedPlant(effects={"sensor_noise": 0.01}, seed=7)
    b = SimulatedPlant(effects={"sensor_noise": 0.01}, seed=7)
    np.testing.assert_array_equal(a.reset().obs, b.reset().obs)


# --- loop ---------------------------------------------------------------------------------------
def test_loop_balances_and_logs_the_fixed_columns(tmp_path):
    log = tmp_path / "run.csv"
    result = run_loop(load_policy("lqr", **LQR), SimulatedPlant(seed=1), 50, 30, log=log, realtime=False)
    assert result.fault is None
    assert result.steps == 1500
    assert result.episode_return == 1500
    header, rows = read_log(log)
    assert tuple(header[:11]) == FIXED
    assert len(rows) == 1500
    np.testing.assert_allclose(rows[:, 1], np.arange(1500) * 0.02, atol=1e-9)  # t_s
    np.testing.assert_array_equal(rows[:, 6], rows[:, 7])  # no rig effect: applied == cmd
    # the logged observations follow the model under the logged applied forces
    np.testing.assert_allclose(step(rows[:-1, 2:6], rows[:-1, 7]), rows[1:, 2:6], atol=1e-12)


def test_loop_records_excitation_and_rig_forces(tmp_path):
    log = tmp_path / "run.csv"
    plant = SimulatedPlant(rig={"motor_time_constant": 0.03})
    run_loop(load_policy("lqr", **LQR), plant, 50, 4, log=log, realtime=False, excitation=PRBS(1.5, seed=4))
    _, rows = read_log(log)
    assert set(np.round(np.abs(rows[:, 8]), 9)) == {1.5}
    assert len(set(np.sign(rows[:, 8]))) == 2
    policy_force = rows[:, 6] - rows[:, 8]
    assert np.all(np.abs(policy_force) <= 10.0 + 1e-6)
    assert not np.allclose(rows[:, 6], rows[:, 7])  # the lag shows


def test_loop_refuses_a_sim_plant_at_another_rate():
    with pytest.raises(ValueError, match=r"dt = 0.02 s but the loop's period is 0.01 s"):
        run_loop(load_policy("lqr", **LQR), SimulatedPlant(), 100, 1, realtime=False)


def test_plant_mismatch_is_still_held_by_a_nominal_design():
    plant = SimulatedPlant(CartPoleParams(pole_mass=0.2, pole_half_length=0.7))
    result = run_loop(load_policy("lqr", **LQR), plant, 50, 10, realtime=False)
    assert result.fault is None and result.episode_return == 500


def test_realtime_loop_keeps_its_schedule():
    clock = {"t": 0.0}
    slept = []

    def fake_clock():
        return clock["t"]

    def fake_sleep(s):
        slept.append(s)
        clock["t"] += s

    result = run_loop(load_policy("lqr", **LQR), SimulatedPlant(), 50, 1, clock=fake_clock, sleep=fake_sleep)
    assert result.steps == 50 and result.deadline_misses == 0
    assert sum(slept) == pytest.approx(49 * 0.02)
    assert result.jitter_p99_ms == pytest.approx(0.0, abs=1e-9)


class _SlowPolicy:
    def __init__(self, seconds):
        self.seconds = seconds

    def act(self, obs):  # computes (CPU time): what a deadline counts on the simulated clock
        import time

        end = time.thread_time() + self.seconds
        while time.thread_time() < end:
            pass
        return np.array([0.0])


class _Recorder(SimulatedPlant):
    def __init__(self, fail_at=None, **kw):
        super().__init__(**kw)
        self.commands: list[float] = []
        self.stopped = False
        self.fail_at = fail_at

    def apply(self, force):
        if self.fail_at is not None and len(self.commands) == self.fail_at:
            raise PlantTimeout("no answer")
        self.commands.append(force)
        return super().apply(force)

    def stop(self):
        self.stopped = True
        super().stop()


def test_overruns_fault_with_zero_force_and_log(tmp_path):
    plant = _Recorder(params=CartPoleParams(dt=0.005))
    log = tmp_path / "run.csv"
    result = run_loop(_SlowPolicy(0.01), plant, 200, 5, log=log, realtime=False, max_overruns=3)
    assert result.fault is not None and "deadline misses in a row" in result.fault
    assert result.steps == 3 and result.deadline_misses == 3
    assert plant.stopped
    _, rows = read_log(log)
    assert len(rows) == 3 and rows[:, 10].tolist() == [1, 1, 1]


def test_silent_plant_and_track_faults(tmp_path):
    plant = _Recorder(fail_at=7)
    result = run_loop(load_policy("lqr", **LQR), plant, 50, 5, log=tmp_path / "a.csv", realtime=False)
    assert result.fault.startswith("step 7: plant failed: no answer")
    assert plant.stopped and len(read_log(tmp_path / "a.csv")[1]) == 7
    # a cart pushed off the track by a constant force
    plant = _Recorder()

    class Push:
        def act(self, obs):
            return np.array([10.0])

    result = run_loop(Push(), plant, 50, 30, realtime=False, initial_state=np.zeros(4))
    assert "beyond the track" in result.fault
    assert plant.stopped and 0 < result.steps < 1500


def test_discrete_policies_use_the_forces(tmp_path):
    log = tmp_path / "run.csv"
    result = run_loop(load_policy("models/hc-seed0"), SimulatedPlant(), 50, 2, log=log, realtime=False)
    _, rows = read_log(log)
    assert result.fault is None
    assert set(rows[:, 6]) <= {-10.0, 10.0}


# --- excitation ---------------------------------------------------------------------------------
def test_excitations_are_seeded_and_shaped():
    def sequence(seed):
        prbs = PRBS(2.0, seed=seed, hold=3)
        return [prbs(k, k * 0.02) for k in range(300)]

    a, b = sequence(5), sequence(5)
    assert a == b and set(a) == {-2.0, 2.0}
    assert all(a[3 * i] == a[3 * i + 1] == a[3 * i + 2] for i in range(100))
    assert a != sequence(6)
    chirp = Chirp(1.0, 0.5, 5.0, 10.0)
    values = np.array([chirp(k, k * 0.001) for k in range(10_000)])
    assert np.max(np.abs(values)) == pytest.approx(1.0, abs=1e-3)
    crossings = np.flatnonzero(np.diff(np.sign(values)))
    assert np.diff(crossings)[-1] < np.diff(crossings)[0] / 5  # the frequency rises
    assert isinstance(parse_excitation("chirp:2", 50, 30), Chirp)
    assert parse_excitation("prbs:1:4", 50, 30).hold == 4
    for bad in ("sine:1", "prbs:x", "prbs:-1", "chirp:1:2"):
        with pytest.raises(ValueError):
            parse_excitation(bad, 50, 30)


# --- frame --------------------------------------------------------------------------------------
def test_crc_is_ccitt_false():
    assert crc16_ccitt(b"123456789") == 0x29B1  # the catalogued check value of CRC-16/CCITT-FALSE
    assert crc16_ccitt(b"") == 0xFFFF


def test_frame_layout_byte_by_byte():
    frame = encode(COMMAND, 0x1234, (1.5,))
    assert frame[:2] == b"\xaa\x55"
    assert frame[2] == COMMAND
    assert frame[3:5] == b"\x34\x12"
    assert frame[5] == 4
    assert struct.unpack("<f", frame[6:10])[0] == 1.5
    assert struct.unpack("<H", frame[10:12])[0] == crc16_ccitt(frame[2:10])
    assert len(frame) == 12


def test_decoder_resynchronises_after_garbage_and_corruption():
    rng = np.random.default_rng(0)
    frames = [encode(STATE, i, (i * 0.02, 0.1, -0.2, 0.3, float(i))) for i in range(200)]
    stream = bytearray()
    corrupted = set()
    for i, f in enumerate(frames):
        stream += rng.integers(0, 256, int(rng.integers(0, 12)), dtype=np.uint8).tobytes()  # garbage
        f = bytearray(f)
        if i % 10 == 3:
            f[int(rng.integers(2, len(f)))] ^= 0x10
            corrupted.add(i)
        if i % 17 == 5:
            del f[int(rng.integers(0, len(f)))]  # a dropped byte
            corrupted.add(i)
        stream += f
    decoder = FrameDecoder()
    got = []
    for start in range(0, len(stream), 7):  # arbitrary chunking
        got += decoder.feed(bytes(stream[start : start + 7]))
    seqs = [fr.seq for fr in got]
    expected = [i for i in range(200) if i not in corrupted]
    assert set(expected) <= set(seqs)  # every intact frame came through
    assert set(seqs) <= set(range(200))  # nothing invented
    assert decoder.crc_errors > 0
    good = {fr.seq: fr for fr in got}
    assert good[7].values[4] == 7.0 and good[7].values[1] == pytest.approx(0.1)


def test_swing_up_on_the_loop_counts_upright_steps_after_a_turn():
    policy = load_policy("energy-lqr", action="continuous")
    start = np.array([0.0, 0.0, np.pi, 0.0])
    result = run_loop(
        policy,
        SimulatedPlant(),
        50,
        20,
        realtime=False,
        initial_state=start,
        track_limit=3.0,
    )
    assert result.fault is None
    assert result.episode_return > 400  # swung up within ~10 s and held
    assert abs(np.cos(result.final_obs[2]) - 1.0) < 1e-3


@pytest.mark.slow
def test_realtime_loop_sleeps_to_the_wall_clock_schedule():
    import time

    t0 = time.perf_counter()
    result = run_loop(load_policy("lqr", **LQR), SimulatedPlant(), 50, 0.5, max_overruns=1000)
    elapsed = time.perf_counter() - t0
    assert result.steps == 25 and result.fault is None
    assert elapsed >= 24 * 0.02  # the last step starts at its scheduled time, not before
    assert result.jitter_p50_ms >= 0.0


@pytest.mark.parametrize("effects", [ALL_EFFECTS, {"sensor_noise": 0.01}, {}])
def test_plant_and_balance_env_agree_on_the_declared_effects(effects):
    from cartpole_lab.envs.balance import BalanceContinuousEnv

    params = CartPoleParams(pole_half_length=0.6)
    plant = SimulatedPlant(params, effects, seed=11)
    env = BalanceContinuousEnv(params=params, effects=effects)
    lqr = load_policy("lqr", **LQR)
    forces = np.random.default_rng(5).uniform(-3.0, 3.0, size=150)
    for episode in range(2):  # the second reset continues both noise streams
        obs, info = env.reset(seed=11) if episode == 0 else env.reset()
        reading = plant.reset()
        np.testing.assert_array_equal(plant.state, env.state)
        assert plant.params == env.params  # the same randomized parameters
        np.testing.assert_array_equal(reading.obs.astype(np.float32), obs)
        for k in range(150):
            force = action_to_force(lqr.act(reading.obs), ()) + forces[k]
            force = float(np.float32(np.clip(force, -10.0, 10.0)))  # the env's action is float32
            applied = plant.apply(force)
            reading = plant.read()
            obs, _, _, _, info = env.step(np.array([force], dtype=np.float32))
            assert applied == info["force"], k
            np.testing.assert_array_equal(plant.state, env.state)
            np.testing.assert_array_equal(reading.obs.astype(np.float32), obs)
    if effects:
        assert not np.array_equal(reading.obs, plant.state)  # the effects acted


def test_rig_stages_act_after_the_declared_ones():
    plant = SimulatedPlant(effects={"force_limit": 5.0, "actuator_latency": 1}, rig={"dead_band": 1.0})
    plant.reset(np.zeros(4))
    assert [plant.apply(f) for f in (9.0, 0.5, 3.0, 0.0)] == [0.0, 5.0, 0.0, 3.0]
    plant.apply(4.0)
    plant.stop()  # nothing queued any more
    assert plant.apply(0.0) == 0.0
