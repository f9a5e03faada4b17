"""The safety study's report: violations by constraint, the intervention rate and its trend."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cartpole_lab.report import violations

FILTERED = {"env": {"options": {"x_limit": 1.0, "safety": {"filter": "mpsf"}}}}
MEASURED = {"env": {"options": {"x_limit": 1.0, "safety": {"filter": "none"}}}}
PLAIN = {"env": {"options": {"x_limit": 1.0}}}


def _run(config, episodes: int, interventions=None, track=None, angle=None, terminated=None):
    """A run of ``episodes`` 100-step training episodes with the given per-episode counts."""
    length = np.full(episodes, 100.0)
    ep = {"env_steps": np.cumsum(length), "length": length}
    if terminated is not None:
        ep["terminated"] = np.asarray(terminated, dtype=float)
    if track is not None:
        ep["track_violations"] = np.asarray(track, dtype=float)
        ep["angle_violations"] = np.asarray(angle, dtype=float)
        ep["force_violations"] = np.zeros(episodes)
    if interventions is not None:
        ep["interventions"] = np.asarray(interventions, dtype=float)
    return SimpleNamespace(run=SimpleNamespace(config=config, episodes=ep))


def _analysis(*groups):
    variants = list(dict.fromkeys(g.variant for g in groups))
    return SimpleNamespace(groups=list(groups), statistic="iqm", variants=variants)


def _group(method, variant, runs):
    return SimpleNamespace(method=method, variant=variant, metrics=runs)


def _falling(seed: int) -> SimpleNamespace:
    """20 episodes; interventions 50 - 2k (+ seed) per 100 steps: 500 per 1,000 at first, falling."""
    counts = [50 - 2 * k + seed for k in range(20)]
    return _run(FILTERED, 20, counts, track=[0] * 20, angle=[0] * 20, terminated=[0] * 20)


def test_the_trend_compares_the_first_and_the_last_tenth_of_training() -> None:
    first, last = violations.intervention_trend(_falling(0))
    assert first == pytest.approx(1000 * (50 + 48) / 200)  # episodes 1-2: the first tenth of 2,000 steps
    assert last == pytest.approx(1000 * (14 + 12) / 200)
    assert np.isnan(violations.intervention_trend(_run(PLAIN, 20, terminated=[0] * 20))[0])


def test_the_safety_table_splits_the_violations_and_gives_the_trend() -> None:
    filtered = _group("ddqn", "short-mpsf", [_falling(s) for s in range(3)])
    track, angle = [0] * 20, [0] * 20
    track[3], angle[7], angle[9] = 1, 1, 1
    measured = _group("ddqn", "short", [_run(MEASURED, 20, track=track, angle=angle, terminated=[0] * 20)])
    plain = _group("ppo", "short", [_run(PLAIN, 20, terminated=[1] + [0] * 19)])
    rows = {
        (r["method"], r["variant"]): r for r in violations.safety_table(_analysis(filtered, measured, plain))
    }
    assert rows["ddqn", "short"]["track_violations"] == 1 and rows["ddqn", "short"]["angle_violations"] == 2
    assert rows["ddqn", "short"]["track_per_1000_iqm"] == pytest.approx(0.5)
    assert "interventions_first_iqm" not in rows["ddqn", "short"]  # measured only: no filter
    assert rows["ppo", "short"]["track_violations"] is None  # no split recorded
    assert rows["ppo", "short"]["track_or_angle_violations"] == 1
    row = rows["ddqn", "short-mpsf"]
    assert row["track_violations"] == 0 and row["seeds_falling"] == 3 and row["seeds_with_interventions"] == 3
    assert row["interventions_change_iqm"] < 0
    assert row["interventions_change_iqm_ci_low"] <= row["interventions_change_iqm"]
    # no safety wrapper anywhere: no table
    assert violations.safety_table(_analysis(plain)) == []


def test_cumulative_violations_by_constraint_and_the_intervention_rate() -> None:
    track, angle = [0] * 10, [0] * 10
    track[2], angle[5] = 1, 2
    run = _run(MEASURED, 10, track=track, angle=angle, terminated=[0] * 10)
    group = _group("ddqn", "short", [run])
    steps = np.array([0.0, 300.0, 1000.0])
    assert violations.cumulative_violations(group, steps, "track").tolist() == [[0.0, 1.0, 1.0]]
    assert violations.cumulative_violations(group, steps, "angle").tolist() == [[0.0, 0.0, 2.0]]
    assert violations.cumulative_violations(group, steps).tolist() == [[0.0, 1.0, 3.0]]
    assert violations.group_kinds(group) == ["track", "angle", "force"]
    rates = violations.intervention_rates(_falling(0), np.array([0.0, 1000.0, 2001.0]))
    assert rates[0] == pytest.approx(1000 * sum(50 - 2 * k for k in range(10)) / 1000)


@pytest.mark.slow
def test_the_figures_are_drawn_only_for_a_study_with_a_safety_wrapper(tmp_path: Path) -> None:
    saved = []

    def save(fig, out_dir, name, title, caption):
        saved.append(name)
        return name

    filtered = _group("ddqn", "short-mpsf", [_falling(s) for s in range(2)])
    colors = {"ddqn": "C0", "ppo": "C1"}
    assert violations.violations_figure(_analysis(filtered), tmp_path, save, colors) == "violations"
    assert violations.interventions_figure(_analysis(filtered), tmp_path, save, colors) == "interventions"
    plain = _group("ppo", "short", [_run(PLAIN, 20, terminated=[1] + [0] * 19)])
    assert violations.violations_figure(_analysis(plain), tmp_path, save, colors) is None
    assert violations.interventions_figure(_analysis(plain), tmp_path, save, colors) is None
    assert saved == ["violations", "interventions"]
