import itertools
import json

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.analysis import (
    CARTPOLE_FALL_ANGLE,
    SuccessCriteria,
    max_recoverable_angle,
    region_of_attraction,
    simulate,
)
from cartpole_lab.cli import main

CARTPOLE = SuccessCriteria(steps=500, track_limit=2.4, fall_angle=CARTPOLE_FALL_ANGLE, settle_angle=0.05)


@pytest.mark.parametrize("action", ["discrete", "continuous"])
def test_lqr_roa_contains_cartpole_v1_reset_distribution(action):
    policy = load_policy("lqr", action=action)
    corners = np.array(list(itertools.product([-0.05, 0.05], repeat=4)))
    inside = np.random.default_rng(0).uniform(-0.05, 0.05, size=(500, 4))
    r = simulate(policy, np.vstack([corners, inside]), CARTPOLE.steps)
    assert np.all(CARTPOLE.judge(r))
    # the map over (theta, theta_dot) covers the box, and the test can fail outside it
    roa = region_of_attraction(
        policy, thetas=np.linspace(-0.05, 0.05, 5), theta_dots=np.linspace(-0.05, 0.05, 5), criteria=CARTPOLE
    )
    assert roa.success.all()
    far = region_of_attraction(policy, thetas=np.array([0.0, 1.0]), theta_dots=np.zeros(1))
    np.testing.assert_array_equal(far.success, [[True, False]])


def test_lqr_extent_at_rest():
    a_cont = max_recoverable_angle(load_policy("lqr", action="continuous"), resolution=0.01)
    a_bang = max_recoverable_angle(load_policy("lqr"), resolution=0.01)
    assert 0.45 < a_bang <= a_cont < 0.7


def test_map_shape_and_criteria():
    roa = region_of_attraction(
        load_policy("pid"), thetas=np.linspace(-0.8, 0.8, 9), theta_dots=np.linspace(-2, 2, 5)
    )
    assert roa.success.shape == (5, 9)
    assert roa.success[2, 4] and not roa.success[0, 0]
    assert 0 < roa.fraction < 1
    with pytest.raises(ValueError, match="steps"):
        SuccessCriteria(steps=0)
    with pytest.raises(ValueError, match="action"):
        region_of_attraction(object(), action="bogus", thetas=np.zeros(1), theta_dots=np.zeros(1))


@pytest.mark.slow
def test_cli_writes_png_and_data(tmp_path, capsys):
    out = tmp_path / "roa"
    code = main(["roa", "lqr", "--out", str(out), "--n-theta", "7", "--n-theta-dot", "5", "--steps", "100"])
    assert code == 0
    assert "recovered" in capsys.readouterr().out
    data = np.load(out / "roa.npz")
    assert data["success"].shape == (5, 7)
    summary = json.loads((out / "roa.json").read_text())
    assert summary["criteria"]["steps"] == 100 and 0 < summary["fraction"] <= 1
    assert (out / "roa.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["roa", "no-such-policy", "--out", str(out)]) == 2
