import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.analysis import simulate
from cartpole_lab.controllers import EnergySwingUpController, ForceController, SigmaDeltaDiscretePolicy
from cartpole_lab.model import CartPoleParams, derivatives, pole_energy
from cartpole_lab.model.inverse import force_for_cart_acceleration

STEPS = 500  # 10 s at dt = 0.02


def hanging_starts(seed, n):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-0.05, 0.05, size=(n, 4))
    s[:, 2] += np.pi
    return s


@pytest.mark.parametrize("margin", [0.0, 0.6])
def test_energy_law_pumps_towards_its_target(margin):
    p = CartPoleParams()
    c = EnergySwingUpController(p, position_gain=0.0, velocity_gain=0.0, energy_margin=margin)
    rng = np.random.default_rng(0)
    s = rng.uniform([-1, -1, -np.pi, -6], [1, 1, np.pi, 6], size=(500, 4))
    force = force_for_cart_acceleration(s, c.swing_acceleration_command(s), p)
    d = derivatives(s, force, p)
    m, l, g = p.pole_mass, p.pole_half_length, p.gravity  # noqa: E741
    e_dot = (4 / 3) * m * l * l * s[:, 3] * d[:, 3] - m * g * l * np.sin(s[:, 2]) * s[:, 3]
    error = pole_energy(s, p) - (2 + margin) * m * g * l
    # dE/dt has the sign that drives E to its target (never the other way)
    assert np.all(e_dot * error <= 1e-12)
    assert np.mean(e_dot * error < -1e-6) > 0.9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_swings_up_and_holds_from_hanging(seed):
    policy = load_policy("energy-lqr", action="continuous")
    r = simulate(policy, hanging_starts(seed, 4), STEPS, upright_angle=0.1)
    assert np.all(r.last_unsettled < STEPS - 100)  # upright for (at least) the last 2 s
    assert np.all(r.max_abs_x < 2.4)
    assert np.all(np.abs(r.final_state) < [0.1, 0.1, 0.01, 0.05])
    assert np.all(r.max_abs_force <= 10.0)
    assert policy.controller.catching.all()


def test_exact_hanging_rest_is_kicked():
    c = EnergySwingUpController()
    r = simulate(c, np.array([[0.0, 0.0, np.pi, 0.0]]), STEPS, upright_angle=0.1)
    assert r.last_unsettled[0] < STEPS - 100


@pytest.mark.parametrize("forces", [(-10.0, 10.0), (-10.0, 0.0, 10.0)])
def test_discrete_versions_swing_up(forces):
    policy = load_policy("energy-lqr", forces=forces)
    assert isinstance(policy, SigmaDeltaDiscretePolicy)
    r = simulate(policy, hanging_starts(5, 8), STEPS, upright_angle=0.2)
    assert np.all(r.last_unsettled < STEPS - 50)
    assert np.all(r.max_abs_x < 2.4)
    assert set(np.unique(np.abs(policy.forces))) <= {0.0, 10.0}


def test_plain_rounding_to_three_forces_loses_the_cart_terms():
    # the reason for sigma-delta modulation: nearest rounding to {-F, 0, F} often fails
    nearest = EnergySwingUpController(modulation="nearest").discrete((-10.0, 0.0, 10.0))
    r = simulate(nearest, hanging_starts(0, 40), STEPS, upright_angle=0.2)
    assert np.mean(r.last_unsettled < STEPS) < 0.9


class _ModeRecorder(ForceController):
    def __init__(self, controller):
        super().__init__(controller.params)
        self.controller = controller
        self.modes = []

    def reset(self, n=1):
        self.controller.reset(n)
        self.modes = []

    def force_batch(self, obs):
        u = self.controller.force_batch(obs)
        self.modes.append(self.controller.catching.copy())
        return u


def _switches(controller, noise, seed=1):
    rec = _ModeRecorder(controller)
    start = np.tile([0.0, 0.0, np.pi, 0.0], (20, 1))
    simulate(rec, start, STEPS, obs_noise_std=noise, rng=np.random.default_rng(seed))
    return np.abs(np.diff(np.array(rec.modes, dtype=int), axis=0)).sum(axis=0)


@pytest.mark.slow
def test_hysteresis_prevents_chattering():
    c = EnergySwingUpController()
    # synthetic: V(s) oscillates around catch_level; with hysteresis the mode flips only once
    base = np.array([0.0, 0.0, 0.0, 1.0])
    unit = base / np.sqrt(c.lqr.lyapunov(base))
    levels = c.catch_level * np.array([1.05, 0.95, 1.05, 0.95, 1.05, 0.95, 1.05])
    c.reset(1)
    modes = [bool(c.update_mode((unit * np.sqrt(v))[None, :])[0]) for v in levels]
    assert modes == [False, True, True, True, True, True, True]
    bare = EnergySwingUpController(release_level=c.catch_level * 1.0001)
    bare.reset(1)
    modes = [bool(bare.update_mode((unit * np.sqrt(v))[None, :])[0]) for v in levels]
    assert modes == [False, True, False, True, False, True, False]
    # closed loop under sensor noise: one switch per episode with hysteresis, chattering without
    noise = (0.02, 0.05, 0.02, 0.1)
    assert np.all(_switches(EnergySwingUpController(catch_level=200, release_level=1000), noise) == 1)
    assert _switches(EnergySwingUpController(catch_level=200, release_level=200.0001), noise).max() > 1


def test_validation():
    with pytest.raises(ValueError, match="release_level"):
        EnergySwingUpController(catch_level=10, release_level=5)
    with pytest.raises(ValueError, match="energy_gain"):
        EnergySwingUpController(energy_gain=0)
    with pytest.raises(ValueError, match="modulation"):
        EnergySwingUpController(modulation="pwm")
