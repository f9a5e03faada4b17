"""The greedy learning measures on small curves with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_lab.report import measures
from cartpole_lab.report.measures import GreedyCurve


def curve(steps, returns, teacher=0.0) -> GreedyCurve:
    steps = np.asarray(steps, dtype=float)
    return GreedyCurve(steps, steps - teacher, np.arange(steps.size) * 10.0, np.asarray(returns, dtype=float))


def test_tasks_come_from_the_environment_specs() -> None:
    v1 = measures.task_of("CartPole-v1")
    assert (v1.threshold, v1.horizon, v1.max_return, v1.bang_bang) == (475.0, 500, 500.0, True)
    swing = measures.task_of("cartpole_lab/SwingUp-v0")
    assert swing.threshold == 800.0 and swing.horizon == 1000 and not swing.bang_bang  # -F, 0, +F
    assert not measures.task_of("cartpole_lab/BalanceContinuous-v0").bang_bang
    unknown = measures.task_of("nobody/Nothing-v9")
    assert np.isnan(unknown.threshold)


def test_sample_efficiency_charges_the_teacher_and_counts_own_steps() -> None:
    c = curve([5000, 6000, 8000, 9000], [100, 480, 300, 500], teacher=5000)
    eff = measures.sample_efficiency(c, 475)
    assert (eff.steps, eff.own_steps, eff.episodes) == (6000, 1000, 10)
    never = measures.sample_efficiency(c, 501)
    assert never.steps == never.own_steps == np.inf
    assert np.isnan(measures.sample_efficiency(curve([], []), 475).steps)
    # a mean of integers over n episodes counts when it reaches the threshold up to rounding
    assert measures.first_solve(curve([1], [475 - 1e-12]), 475) == 0


def test_stability_and_best_last_gap() -> None:
    c = curve([0, 1, 2, 3, 4, 5], [10, 500, 400, 480, 500, 300])
    assert measures.stability(c, 475) == pytest.approx(2 / 4)  # 400, 480, 500, 300 after the solve
    assert measures.best_last_gap(c) == 200
    assert np.isnan(measures.stability(curve([0, 1], [10, 500]), 475))  # solved at the last evaluation
    assert np.isnan(measures.stability(curve([0, 1], [10, 20]), 475))  # never solved


def test_normalised_auc_is_a_step_function_with_zero_before_the_first_evaluation() -> None:
    c = curve([1000, 3000, 6000], [100, 500, 0])
    # [0, 1000): 0, [1000, 3000): 100, [3000, 4000]: 500 -> (0 + 200,000 + 500,000) / (4000 * 500)
    assert measures.normalised_auc(c, 4000, 500) == pytest.approx(0.35)
    assert np.isnan(measures.normalised_auc(c, 7000, 500))  # the run ended before the budget
    assert measures.normalised_auc(curve([0, 10], [500, 500]), 10, 500) == pytest.approx(1.0)


def test_curve_on_grid_holds_the_last_evaluation_and_is_nan_outside() -> None:
    c = curve([100, 300], [50, 400])
    grid = np.array([0, 100, 200, 300, 400], dtype=float)
    got = measures.curve_on_grid(c, grid)
    assert np.isnan(got[0]) and np.isnan(got[4])
    assert got[1:4].tolist() == [50, 50, 400]
