import json

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.analysis import robustness as rb
from cartpole_lab.cli import main

BALANCE = rb.BALANCE_CRITERIA


@pytest.mark.slow
def test_mismatch_sweep_lqr_and_mismatch_matters():
    starts = rb.balance_starts(10, np.random.default_rng(0))
    rates = rb.mismatch_sweep(load_policy("lqr"), starts, BALANCE, factors=(0.5, 1.0, 1.5))
    assert set(rates) == set(rb.MISMATCH_FIELDS)
    assert all(np.all(r == 1.0) for r in rates.values())
    # the plant really changes: PID with continuous force loses a cart 50 % heavier than its model
    pid = rb.mismatch_sweep(
        load_policy("pid", action="continuous"), starts, BALANCE, fields=["cart_mass"], factors=(1.0, 1.5)
    )
    assert pid["cart_mass"][0] == 1.0 and pid["cart_mass"][1] < 0.5
    with pytest.raises(ValueError, match="fields"):
        rb.mismatch_sweep(load_policy("lqr"), starts, BALANCE, fields=["gravity"])


def test_noise_and_push_sweeps_degrade():
    starts = rb.balance_starts(20, np.random.default_rng(1))
    policy = load_policy("lqr", action="continuous")
    noise = rb.noise_sweep(policy, starts, BALANCE, [0.0, 60.0], np.random.default_rng(2))
    assert noise[0] == 1.0 and noise[1] < 0.5
    pushes = rb.push_sweep(policy, starts, BALANCE, [0.0, 5.0])
    assert pushes[0] == 1.0 and pushes[1] == 0.0


@pytest.mark.slow
def test_swingup_recovers_from_a_push():
    starts = rb.hanging_starts(6, np.random.default_rng(3))
    crit = rb.SwingUpCriteria()
    policy = load_policy("energy-lqr", action="continuous")
    rates = rb.push_sweep(policy, starts, crit, [3.0, 4.0], at_step=300)
    assert np.all(rates == 1.0)  # knocked over, it swings up again


@pytest.mark.slow
def test_random_mismatch_and_criteria_validation():
    starts = rb.balance_starts(8, np.random.default_rng(4))
    assert rb.random_mismatch(load_policy("lqr"), starts, BALANCE, np.random.default_rng(5)) == 1.0
    with pytest.raises(ValueError, match="spread"):
        rb.random_mismatch(load_policy("lqr"), starts, BALANCE, np.random.default_rng(5), spread=1.0)
    with pytest.raises(ValueError, match="hold_steps"):
        rb.SwingUpCriteria(steps=10, hold_steps=20)


@pytest.mark.slow
def test_cli_json(capsys):
    assert main(["robustness", "lqr", "--episodes", "3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["noise"][0] == 1.0 and len(data["mismatch"]["pole_mass"]) == len(rb.DEFAULT_FACTORS)
