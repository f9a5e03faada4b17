"""Velocity from encoders: EncoderPlant, the estimators, their C, the native loop, the rate check, bounds."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.cli import main
from cartpole_lab.controllers import LQRController
from cartpole_lab.export import find_compiler
from cartpole_lab.model import CartPoleParams, linearize_discrete
from cartpole_lab.rig import SimulatedPlant, run_loop
from cartpole_lab.rig.estimation import (
    EncoderPlant,
    FilteredDifference,
    KalmanEstimator,
    estimator_c_sources,
    make_estimator,
)
from cartpole_lab.rig.plant import Reading

COUNTS = (1000.0, 1800.0 / math.pi)  # 1 mm, 0.1 degree
needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def test_encoder_plant_reports_whole_counts_and_no_velocities():
    plant = EncoderPlant(SimulatedPlant(), *COUNTS)
    reading = plant.reset(np.array([0.12345, 0.3, 0.0123, -0.2]))
    x, x_dot, theta, theta_dot = reading.obs
    assert x == pytest.approx(0.123) and math.isnan(x_dot) and math.isnan(theta_dot)
    assert theta * COUNTS[1] == pytest.approx(round(0.0123 * COUNTS[1]))
    assert plant.x_resolution == pytest.approx(1e-3)
    with pytest.raises(ValueError, match="counts_per_m"):
        EncoderPlant(SimulatedPlant(), 0.0, 1.0)


def test_the_loop_needs_an_estimator_where_velocities_are_not_measured():
    plant = EncoderPlant(SimulatedPlant(), *COUNTS)
    result = run_loop(load_policy("lqr", action="continuous"), plant, 50, 1, realtime=False)
    assert result.fault is not None and "use an estimator" in result.fault


def test_filtered_difference_of_a_ramp():
    est = FilteredDifference(0.02, math.inf)
    est.reset(0.0, 0.0)
    for k in range(1, 10):
        s = est.update(0.01 * k, -0.02 * k, 0.0)
    np.testing.assert_allclose(s, [0.09, 0.5, -0.18, -1.0])
    low = FilteredDifference(0.02, 5.0)
    low.reset(0.0, 0.0)
    first = low.update(0.01, 0.0, 0.0)
    assert 0 < first[1] < 0.5  # filtered: part of the way to 0.5 m/s


def test_kalman_tracks_the_linear_model_from_counts():
    params = CartPoleParams()
    sys = linearize_discrete(params)
    a, b = np.asarray(sys.A), np.asarray(sys.B).ravel()
    kf = KalmanEstimator(params, 1 / COUNTS[0], 1 / COUNTS[1])
    raw = FilteredDifference(params.dt, math.inf)
    k_lqr = LQRController(params).K[0]
    rng = np.random.default_rng(2)
    s = np.array([0.0, 0.2, 0.05, -0.1])
    kf.reset(0.0, 0.05)
    raw.reset(0.0, 0.05)
    errors, raw_errors = [], []
    for k in range(500):
        u = float(-k_lqr @ s) + float(rng.normal(0, 1.0))  # the filter is told the force it applied
        s = a @ s + b * u
        z = np.round(s[[0, 2]] * COUNTS) / COUNTS
        est = kf.update(float(z[0]), float(z[1]), u)
        diff = raw.update(float(z[0]), float(z[1]), u)
        if k > 50:
            errors.append(est - s)
            raw_errors.append(diff - s)
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    raw_rms = np.sqrt(np.mean(np.square(raw_errors), axis=0))
    assert rms[1] < 0.02 and rms[3] < 0.02  # velocities within 2 cm/s and 0.02 rad/s
    assert rms[1] < raw_rms[1] and rms[3] < raw_rms[3]  # better than the raw difference of counts
    with pytest.raises(ValueError, match="resolution or a sensor noise"):
        KalmanEstimator(params, 0.0, 0.0)
    with pytest.raises(ValueError, match="estimator"):
        make_estimator("crystal-ball", params, 1e-3, 1e-3)


@pytest.mark.parametrize("kind", ["kalman", "diff"])
def test_the_loop_balances_from_counts(kind):
    nominal = CartPoleParams()
    plant = EncoderPlant(SimulatedPlant(nominal, seed=3), *COUNTS)
    est = make_estimator(kind, nominal, 1 / COUNTS[0], 1 / COUNTS[1])
    seen = []
    result = run_loop(
        load_policy("lqr", action="continuous"),
        plant,
        50,
        4,
        realtime=False,
        estimator=est,
        on_step=lambda k, obs, force: seen.append((k, obs.copy(), force)),
    )
    assert result.fault is None and result.episode_return == 200
    assert [k for k, _, _ in seen] == list(range(200))
    assert all(np.all(np.isfinite(obs)) for _, obs, _ in seen)  # measured positions, estimated velocities


@needs_cc
@pytest.mark.parametrize("kind", ["kalman", "diff"])
def test_the_c_estimator_equals_the_python_one_and_is_reentrant(tmp_path, kind):
    from cartpole_lab.rig.native import CompiledEstimator

    params = CartPoleParams()
    py = make_estimator(kind, params, 1 / COUNTS[0], 1 / COUNTS[1])
    c1 = CompiledEstimator(make_estimator(kind, params, 1 / COUNTS[0], 1 / COUNTS[1]), cache_dir=tmp_path)
    c2 = CompiledEstimator(make_estimator(kind, params, 1 / COUNTS[0], 1 / COUNTS[1]), cache_dir=tmp_path)
    rng = np.random.default_rng(0)
    py.reset(0.001, -0.002)
    c1.reset(0.001, -0.002)
    c2.reset(0.5, 0.5)
    for _ in range(100):
        z = np.round(rng.normal(0, 0.02, 2) * COUNTS) / COUNTS
        u = float(rng.uniform(-5, 5))
        expected = py.update(float(z[0]), float(z[1]), u)
        c2.update(0.3, 0.3, 1.0)  # another struct, interleaved: no shared state
        np.testing.assert_allclose(c1.update(float(z[0]), float(z[1]), u), expected, atol=2e-4, rtol=1e-4)
    sources = estimator_c_sources(py)
    assert "static " not in sources["cartpole_estimator.c"].replace("static const", "")  # no mutable statics
    assert "typedef struct" in sources["cartpole_estimator.h"]


@needs_cc
def test_native_policy_acts_as_the_python_one(tmp_path):
    from cartpole_lab.rig.native import compiled_policy

    py = load_policy("lqr", action="continuous")
    native = compiled_policy(py, cache_dir=tmp_path)
    again = compiled_policy(py, cache_dir=tmp_path)  # cached: the same library file
    assert again.compiled.lib._name == native.compiled.lib._name
    native.reset(1)
    for obs in np.random.default_rng(1).normal(0, 0.05, (50, 4)):
        assert native.act(obs) == pytest.approx(float(np.asarray(py.act(obs)).ravel()[0]), abs=1e-4)
    with pytest.raises(ValueError, match="one plant"):
        native.reset(4)


class _FastRig:
    """A plant whose timestamps advance five loop periods per step (a rig at another rate)."""

    def __init__(self) -> None:
        self.sim = SimulatedPlant()
        self.k = 0

    def reset(self, state=None):
        self.k = 0
        return Reading(0.0, self.sim.reset(state).obs)

    def read(self):
        return Reading(self.k * 0.1, self.sim.read().obs)

    def apply(self, force):
        self.k += 1
        return self.sim.apply(force)

    def stop(self):
        self.sim.stop()

    def close(self):
        pass


def test_a_rig_at_another_rate_is_detected():
    result = run_loop(load_policy("lqr", action="continuous"), _FastRig(), 50, 2, realtime=False)
    assert result.fault is not None and "another rate" in result.fault and "0.1 s per step" in result.fault


@pytest.mark.slow
def test_loop_cli_encoder_estimator_and_bounds(capsys):
    argv = ["loop", "lqr", "--no-realtime", "--seconds", "2", "--encoder", "1000,572.9578", "--json"]
    assert main([*argv, "--estimator", "kalman"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["estimator"] == "kalman" and out["fault"] is None
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["estimator"] == "diff"  # the default with --encoder
    assert main(["loop", "lqr", "--no-realtime", "--seconds", "1e12"]) == 2
    assert "--seconds: expected at most 86,400 (one day)" in capsys.readouterr().err
    assert main(["loop", "lqr", "--no-realtime", "--rate", "10000", "--seconds", "2000"]) == 2
    assert "more than the" in capsys.readouterr().err  # 2e7 steps: within a day, but too many
    assert main(["loop", "lqr", "--rate", "1e6", "--seconds", "1"]) == 2
    assert main(["loop", "lqr", "--spin", "50", "--seconds", "1"]) == 2
    assert main(["loop", "lqr", "--encoder", "1000", "--seconds", "1"]) == 2


@needs_cc
def test_export_writes_the_estimator_beside_the_policy(tmp_path, capsys):
    import subprocess

    out = tmp_path / "law"
    argv = ["export", "lqr", "--format", "c", "--action", "continuous", "--out", str(out)]
    assert main([*argv, "--estimator", "kalman", "--encoder", "1000,572.9578"]) == 0
    assert {p.name for p in out.iterdir()} >= {"cartpole_estimator.h", "cartpole_estimator.c"}
    cmd = [find_compiler(), "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-c"]
    proc = subprocess.run([*cmd, str(out / "cartpole_estimator.c"), "-o", str(tmp_path / "e.o")], check=False)
    assert proc.returncode == 0
    assert main([*argv, "--format", "json", "--estimator", "diff"]) == 2
    assert main([*argv, "--estimator", "kalman", "--encoder", "0,1"]) == 2
