import numpy as np
import pytest

from cartpole_lab import evaluate, load_policy
from cartpole_lab.analysis import simulate
from cartpole_lab.controllers import MPCController


@pytest.mark.slow
def test_respects_force_and_track_bounds_on_every_step():
    track = 0.3
    c = MPCController(horizon=25, track_limit=track)
    starts = np.array([[0.0, 0.0, 0.25, 0.0], [-0.2, -0.3, -0.2, -0.5], [0.1, 0.5, 0.1, 0.3]])
    r = simulate(c, starts, 150, record=True)
    assert np.all(np.abs(r.forces) <= c.force_limit)
    assert np.all(np.abs(r.states[:, :, 0]) <= track + 1e-6)
    assert np.abs(r.states[:, :, 0]).max() > track - 1e-3  # the track constraint was active
    assert np.abs(r.forces).max() == pytest.approx(c.force_limit, abs=1e-6)  # so was the force bound
    assert np.all(np.abs(r.final_state[:, 2]) < 0.02)
    # the plan itself obeys the bounds too
    xs, us = c.last_solution
    assert np.all(np.abs(us) <= c.force_limit + 1e-7) and np.all(np.abs(xs[:, 0, 1:]) <= track + 1e-6)


@pytest.mark.slow
def test_lower_force_limit():
    c = MPCController(horizon=20, force_limit=4.0)
    r = simulate(c, np.array([[0.0, 0.0, 0.15, 0.0]]), 100)
    assert r.max_abs_force[0] <= 4.0 and abs(r.final_state[0, 2]) < 0.05


def test_warm_start_is_per_episode_and_reset():
    c = MPCController(horizon=15)
    obs = np.array([[0.0, 0.0, 0.1, 0.0], [0.0, 0.0, -0.1, 0.0]])
    f = c.force_batch(obs)
    assert f[0] > 0 > f[1]
    np.testing.assert_allclose(f[0], -f[1], atol=1e-6)
    assert c._warm.all()
    c.reset(2)
    assert not c._warm.any()


@pytest.mark.slow
def test_balances_cartpole_v1_discrete():
    result = evaluate(load_policy("mpc", horizon=15), "CartPole-v1", episodes=2, seed=0)
    assert np.all(result.lengths == 500)


@pytest.mark.slow
def test_swing_up_mpc():
    c = load_policy("mpc-swingup", action="continuous").controller
    r = simulate(c, np.array([[0.0, 0.0, np.pi - 0.01, 0.0]]), 130, upright_angle=0.1)
    assert r.last_unsettled[0] < 100
    assert r.max_abs_x[0] <= c.track_limit + 1e-6 and r.max_abs_force[0] <= c.force_limit


def test_validation():
    with pytest.raises(ValueError, match="horizon"):
        MPCController(horizon=0)
    with pytest.raises(ValueError, match="force_limit"):
        MPCController(force_limit=20.0)
    with pytest.raises(ValueError, match="angle_cost"):
        MPCController(angle_cost="abs")


# --- the real-time iteration (solver="sqp-rti") ---


@pytest.mark.slow
def test_rti_follows_ipopt_in_closed_loop():
    starts = np.array([[0.0, 0.0, 0.2, 0.0], [0.1, 0.3, -0.15, 0.2]])
    ref = simulate(MPCController(horizon=30), starts, 150, record=True)
    rti = simulate(MPCController(horizon=30, solver="sqp-rti"), starts, 150, record=True)
    np.testing.assert_allclose(rti.forces, ref.forces, atol=1e-3)
    np.testing.assert_allclose(rti.states, ref.states, atol=1e-4)


@pytest.mark.slow
def test_rti_respects_force_and_track_bounds():
    track = 0.3
    c = MPCController(horizon=25, track_limit=track, solver="sqp-rti")
    starts = np.array([[0.0, 0.0, 0.25, 0.0], [-0.2, -0.3, -0.2, -0.5], [0.1, 0.5, 0.1, 0.3]])
    r = simulate(c, starts, 150, record=True)
    assert np.all(np.abs(r.forces) <= c.force_limit)
    assert np.abs(r.forces).max() == pytest.approx(c.force_limit, abs=1e-6)
    assert np.abs(r.states[:, :, 0]).max() <= track + 1e-6
    assert np.abs(r.states[:, :, 0]).max() > track - 1e-2
    assert np.all(np.abs(r.final_state[:, 2]) < 0.02)


@pytest.mark.parametrize("qp_solver", ["daqp", "qrqp"])
def test_rti_qp_solvers_agree(qp_solver):
    obs = np.array([0.05, -0.1, 0.12, 0.3])
    ref = MPCController(horizon=20).force(obs)
    assert MPCController(horizon=20, solver="sqp-rti", qp_solver=qp_solver).force(obs) == pytest.approx(
        ref, abs=1e-4
    )


@pytest.mark.slow
def test_rti_swings_up():
    c = load_policy("mpc-swingup-rti", action="continuous").controller
    assert c.solver == "sqp-rti" and c.horizon == 60
    r = simulate(c, np.array([[0.0, 0.0, np.pi - 0.01, 0.0]]), 130, upright_angle=0.1)
    assert r.last_unsettled[0] < 100
    assert r.max_abs_x[0] <= c.track_limit + 1e-2 and r.max_abs_force[0] <= c.force_limit


def test_rti_validation():
    with pytest.raises(ValueError, match="solver"):
        MPCController(solver="snopt")
    with pytest.raises(ValueError, match="qp_solver"):
        MPCController(solver="sqp-rti", qp_solver="gurobi")
    with pytest.raises(ValueError, match="cold_iterations"):
        MPCController(solver="sqp-rti", cold_iterations=0)
