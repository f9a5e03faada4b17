import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab import LQRController, UnknownPolicyError, evaluate, known_policies, load_policy
from cartpole_lab.model import CartPoleParams, linearize, step


def test_gain_stabilizes_linear_models():
    dlqr = LQRController()
    assert np.all(np.abs(dlqr.poles) < 1)
    closed = dlqr.plant.A - dlqr.plant.B @ dlqr.K
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(closed)), np.sort_complex(dlqr.poles))
    clqr = LQRController(discrete=False)
    assert np.all(clqr.poles.real < 0)
    # Riccati: A'P + PA - P B R^-1 B' P + Q = 0
    a, b = linearize().A, linearize().B
    p = clqr.P
    res = a.T @ p + p @ a - p @ b @ np.linalg.inv(clqr.R) @ b.T @ p + clqr.Q
    np.testing.assert_allclose(res, 0, atol=1e-8)
    assert np.all(np.linalg.eigvalsh(dlqr.P) > 0)


def test_force_is_clipped_and_sign_convention():
    c = LQRController()
    obs = np.array([[0, 0, 0.5, 0], [0, 0, -0.5, 0], [0, 0, 1e-4, 0]])
    f = c.force_batch(obs)
    assert f[0] == c.params.force_mag and f[1] == -c.params.force_mag
    assert 0 < f[2] < c.params.force_mag  # pole leans right: push right
    policy = c.discrete()
    np.testing.assert_array_equal(policy.act_batch(obs), [1, 0, 1])
    assert policy.act(obs[1]) == 0
    cont = c.continuous().act(obs[2])
    assert cont.shape == (1,) and cont.dtype == np.float32


def test_angle_wrap():
    c = LQRController()
    a = c.force_batch(np.array([[0, 0, 0.01, 0]]))
    b = c.force_batch(np.array([[0, 0, 0.01 + 2 * np.pi, 0]]))
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_invalid_weights():
    with pytest.raises(ValueError, match="r"):
        LQRController(r=0.0)
    with pytest.raises(ValueError, match="q"):
        LQRController(q=[1, 2, 3])


def test_lyapunov_decreases_along_linear_closed_loop():
    c = LQRController()
    s = np.array([0.1, 0.0, 0.05, 0.0])
    v = []
    for _ in range(50):
        v.append(c.lyapunov(s))
        s = step(s, c.force(s), c.params)
    assert np.all(np.diff(v) < 0)


def test_load_policy_unknown_lists_known():
    assert "lqr" in known_policies()
    with pytest.raises(UnknownPolicyError, match="lqr"):
        load_policy("no-such-controller")
    with pytest.raises(ValueError, match="action"):
        load_policy("lqr", action="sideways")


@pytest.mark.slow
def test_lqr_keeps_gymnasium_cartpole_alive_100_of_100():
    """Acceptance, on Gymnasium's own environment (one env per episode, no vectorization)."""
    policy = load_policy("lqr")
    env = gym.make("CartPole-v1")
    lengths = []
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        steps, terminated, truncated = 0, False, False
        while not (terminated or truncated):
            obs, _, terminated, truncated, _ = env.step(policy.act(obs))
            steps += 1
        assert not terminated, f"seed {seed} fell at step {steps}"
        lengths.append(steps)
    assert lengths == [500] * 100


def test_evaluate_harness_on_gymnasium():
    result = evaluate(load_policy("lqr"), "CartPole-v1", episodes=20, seed=7)
    assert result.episodes == 20 and result.returns.tolist() == [500.0] * 20
    assert result.truncated.all() and not result.terminated.any()
    s = result.summary()
    assert s["mean_return"] == 500 and s["steps"] == 20 * 500


def test_lqr_on_other_parameters():
    p = CartPoleParams(pole_mass=0.5, pole_half_length=1.0, force_mag=20.0)
    c = LQRController(p)
    s = np.tile([0.0, 0.0, 0.15, 0.0], (1, 1))
    for _ in range(300):
        s = step(s, c.force_batch(s), p)
    assert np.abs(s).max() < 1e-2


def test_action_kwargs_follow_the_action_space():
    import gymnasium as gym

    from cartpole_lab.policies import action_kwargs_for

    assert action_kwargs_for(gym.make("CartPole-v1")) == {"action": "discrete"}
    assert action_kwargs_for(gym.make("cartpole_lab/BalanceContinuous-v0")) == {"action": "continuous"}
    swing = action_kwargs_for(gym.make("cartpole_lab/SwingUp-v0", force_mag=20.0))
    assert swing == {"action": "discrete", "forces": (-20.0, 0.0, 20.0)}
    with pytest.raises(ValueError, match="no force adapter"):
        action_kwargs_for(gym.make("Acrobot-v1"))
