"""The greedy learning measures on small curves with known answers."""

from __future__ import annotations

from pathlib import Path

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
    # an unsolved seed counts as the worst, never as dropped
    assert measures.stability(curve([0, 1], [10, 20]), 475) == 0.0  # never solved
    # solved at its last evaluation: the final evaluation of the same policy decides; unknown without it
    assert measures.stability(curve([0, 1], [10, 500]), 475, final_return=490.0) == 1.0
    assert measures.stability(curve([0, 1], [10, 500]), 475, final_return=300.0) == 0.0
    assert np.isnan(measures.stability(curve([0, 1], [10, 500]), 475))
    assert np.isnan(measures.stability(curve([0, 1], [10, 20]), np.nan))  # a task without a threshold


def test_normalised_auc_is_a_step_function_with_zero_before_the_first_evaluation() -> None:
    c = curve([1000, 3000, 6000], [100, 500, 0])
    # [0, 1000): 0, [1000, 3000): 100, [3000, 4000]: 500 -> (0 + 200,000 + 500,000) / (4000 * 500)
    assert measures.normalised_auc(c, 4000, 500) == pytest.approx(0.35)
    assert measures.normalised_auc(curve([0, 10], [500, 500]), 10, 500) == pytest.approx(1.0)


def test_a_run_that_ends_before_the_budget_holds_its_last_evaluation() -> None:
    c = curve([1000, 3000, 6000], [100, 500, 0])
    # [1000, 3000): 100, [3000, 6000): 500, [6000, 8000]: 0 (the last evaluation, held)
    assert measures.normalised_auc(c, 8000, 500) == pytest.approx((200_000 + 1_500_000) / (8000 * 500))
    held = curve([0, 900], [100, 500])  # e.g. hill climbing, done after 900 steps
    assert measures.normalised_auc(held, 10_000, 500) == pytest.approx((100 * 900 + 500 * 9100) / 5e6)
    assert measures.auc_status(held, 10_000) == ""


def test_a_teacher_that_costs_more_than_the_budget_has_no_area_and_says_why() -> None:
    taught = curve([2000, 3000], [500, 500], teacher=2000)  # the first own step comes after 2,000
    assert measures.teacher_cost(taught) == 2000
    # the curve is 0 before its first evaluation; the report gives such a run no area (see auc_status)
    assert measures.normalised_auc(taught, 900, 500) == 0.0
    assert measures.auc_status(taught, 900) == "teacher cost 2,000 > budget 900"
    assert measures.normalised_auc(taught, 20_000, 500) == pytest.approx(18_000 / 20_000)
    late = curve([1200, 3000], [500, 500])
    assert measures.auc_status(late, 900) == "first greedy evaluation at 1,200 > budget 900"


def test_evaluation_env_steps_recorded_estimated_or_not_recorded() -> None:
    from cartpole_lab.report.loader import RunRecord

    def run(**cols) -> RunRecord:
        ev = {"mean_return": np.array([10.0, 20.0]), **{k: np.asarray(v, float) for k, v in cols.items()}}
        return RunRecord("r", Path("."), "m", "v", 0, "agent", "complete", evaluations=ev)

    assert measures.evaluation_env_steps(run(eval_env_steps=[100, 250])) == 350
    # older records: mean length x episodes
    assert measures.evaluation_env_steps(run(mean_length=[10.0, 25.0], episodes=[10, 10])) == 350
    # a 0 (the record's default) is not a measurement: the estimate stands in for it
    both = run(eval_env_steps=[100, 0], mean_length=[10.0, 25.0], episodes=[10, 10])
    assert measures.evaluation_env_steps(both) == 350
    assert np.isnan(measures.evaluation_env_steps(run()))  # not recorded
    assert np.isnan(measures.evaluation_env_steps(run(eval_env_steps=[100, np.nan])))


def test_curve_on_grid_holds_the_last_evaluation_and_is_nan_outside() -> None:
    c = curve([100, 300], [50, 400])
    grid = np.array([0, 100, 200, 300, 400], dtype=float)
    got = measures.curve_on_grid(c, grid)
    assert np.isnan(got[0]) and np.isnan(got[4])
    assert got[1:4].tolist() == [50, 50, 400]
