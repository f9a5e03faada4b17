"""The model against Gymnasium's CartPole-v1 and against first principles."""

import casadi
import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab.model import (
    SCALAR_OPS,
    CartPoleParams,
    derivatives,
    dynamics_function,
    step,
    step_components,
    step_function,
    total_energy,
)


def random_states(rng, n):
    scale = np.array([2.4, 3.0, 0.6, 3.0])
    return rng.uniform(-1, 1, size=(n, 4)) * scale


@pytest.mark.parametrize("integrator", ["euler", "semi-implicit"])
def test_step_equals_gymnasium(integrator):
    rng = np.random.default_rng(0)
    env = gym.make("CartPole-v1").unwrapped
    env.kinematics_integrator = integrator
    params = CartPoleParams(integrator=integrator)
    states = random_states(rng, 2000)
    for action in (0, 1):
        force = params.force_mag if action == 1 else -params.force_mag
        ours = step(states, np.full(len(states), force), params)
        theirs = np.empty_like(states)
        for i, s in enumerate(states):
            env.state = s.copy()
            env.steps_beyond_terminated = None
            env.step(action)
            theirs[i] = env.state
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)
        # the float fast path performs Gymnasium's operations too
        for i in range(0, len(states), 97):
            fast = step_components(tuple(map(float, states[i])), force, params, SCALAR_OPS)
            np.testing.assert_allclose(fast, theirs[i], rtol=0, atol=1e-12)


@pytest.mark.parametrize("integrator", ["euler", "semi-implicit", "rk4"])
def test_numpy_and_casadi_agree(integrator):
    rng = np.random.default_rng(1)
    params = CartPoleParams(integrator=integrator, cart_friction=0.05, pole_friction=0.01)
    f = dynamics_function(params)
    F = step_function(params)
    states = random_states(rng, 200)
    forces = rng.uniform(-10, 10, size=200)
    d_np = derivatives(states, forces, params)
    s_np = step(states, forces, params)
    for i in range(len(states)):
        np.testing.assert_allclose(np.array(f(states[i], forces[i])).ravel(), d_np[i], atol=1e-12)
        np.testing.assert_allclose(np.array(F(states[i], forces[i])).ravel(), s_np[i], atol=1e-12)


def test_batched_shapes_and_broadcasting():
    states = np.zeros((5, 4))
    assert step(states, 1.0).shape == (5, 4)
    assert step(states, np.ones(5)).shape == (5, 4)
    assert step(np.zeros(4), 1.0).shape == (4,)
    with pytest.raises(ValueError, match="state"):
        step(np.zeros(3), 1.0)


@pytest.mark.slow
def test_rk4_conserves_energy_without_force():
    """First principles: with no force and no friction the mechanical energy is constant."""
    params = CartPoleParams(integrator="rk4", dt=0.001)
    rng = np.random.default_rng(2)
    s = np.column_stack([np.zeros(8), rng.uniform(-1, 1, 8), rng.uniform(-3, 3, 8), rng.uniform(-2, 2, 8)])
    e0 = total_energy(s, params)
    for _ in range(2000):  # 2 s of simulated time, including full swings
        s = step(s, np.zeros(len(s)), params)
    np.testing.assert_allclose(total_energy(s, params), e0, rtol=0, atol=1e-8)


@pytest.mark.slow
def test_rk4_converges_to_fourth_order():
    params = CartPoleParams(integrator="rk4")
    s0 = np.array([0.0, 0.5, 2.0, 1.0])

    def simulate(dt, t_end=1.0):
        p = params.replace(dt=dt)
        s = s0.copy()
        for _ in range(round(t_end / dt)):
            s = step(s, 1.0, p)
        return s

    ref = simulate(1e-4)
    e1 = np.abs(simulate(0.02) - ref).max()
    e2 = np.abs(simulate(0.01) - ref).max()
    assert 12 < e1 / e2 < 20  # 2^4 = 16


def test_momentum_conservation_horizontal():
    """No external horizontal force and no friction: total horizontal momentum is constant."""
    params = CartPoleParams(integrator="rk4", dt=0.001)
    s = np.array([0.0, 0.3, 1.0, -2.0])

    def momentum(s):
        m, mc, l = params.pole_mass, params.cart_mass, params.pole_half_length  # noqa: E741
        return mc * s[1] + m * (s[1] + l * np.cos(s[2]) * s[3])

    p0 = momentum(s)
    for _ in range(1000):
        s = step(s, 0.0, params)
    assert abs(momentum(s) - p0) < 1e-9


def test_casadi_symbolic_input_gives_symbolic_output():
    s = casadi.SX.sym("s", 4)
    out = derivatives(s, casadi.SX.sym("u"))
    assert isinstance(out, casadi.SX) and out.shape == (4, 1)
