"""The objectives of ``cartpole-lab tune`` by name, on hand-built evaluation histories."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from scipy.stats import trim_mean

from cartpole_lab.agents.results import EvaluationRecord
from cartpole_lab.cli import main
from cartpole_lab.report.measures import GreedyCurve, normalised_auc
from cartpole_lab.tune import SpaceError, parse_space
from cartpole_lab.tune.objective import curve_of, trial_value
from cartpole_lab.tune.objectives import (
    KEEPING_MIN_SEEDS,
    intermediate_scores,
    known_objectives,
    seed_scores,
    window_mean,
)

MAX = 500.0


def curve(steps, returns) -> GreedyCurve:
    s = np.asarray(steps, dtype=float)
    return GreedyCurve(s, s, np.arange(s.size, dtype=float), np.asarray(returns, dtype=float))


def scores(c: GreedyCurve, budget: float) -> dict[str, float]:
    return {name: seed_scores(name, [c], budget, MAX)[0] for name in known_objectives()}


def test_the_objectives_are_named():
    assert known_objectives() == ("auc", "last-half", "last", "reach-keep", "speed-keep")


def test_evenly_spaced_evaluations():
    # 0 until 1,000 steps, then 500 for 2,000 steps, then 100: B = 4,000
    c = curve([0, 1000, 2000, 3000, 4000], [0, 500, 500, 100, 100])
    got = scores(c, 4000)
    assert got["auc"] == pytest.approx((0 + 500 + 500 + 100) * 1000 / (4000 * MAX))  # 0.55
    assert got["last-half"] == pytest.approx((500 + 100) * 1000 / (2000 * MAX))  # 0.6
    assert got["last"] == pytest.approx(100 / MAX)
    assert got["reach-keep"] == pytest.approx((0.55 + 0.6) / 2)
    first_half = window_mean(c, 0, 2000, MAX)  # 0.5
    assert got["reach-keep"] == pytest.approx(0.25 * first_half + 0.75 * got["last-half"])


def test_uneven_evaluations_and_a_final_one_past_the_budget():
    # the run ended at 4,120 steps (the episode that crossed the budget) and was evaluated there
    c = curve([0, 1500, 3100, 4120], [100, 400, 500, 300])
    got = scores(c, 4000)
    assert got["auc"] == pytest.approx((100 * 1500 + 400 * 1600 + 500 * 900) / (4000 * MAX))  # 0.62
    assert got["last-half"] == pytest.approx((400 * 1100 + 500 * 900) / (2000 * MAX))  # 0.89
    assert got["last"] == pytest.approx(300 / MAX)  # the last checkpoint, evaluated when training ended
    assert got["reach-keep"] == pytest.approx((0.62 + 0.89) / 2)


def test_keeping_objectives_prefer_the_seed_that_keeps():
    steps = np.arange(0, 4001, 500)
    fast_then_lost = curve(steps, [0] + [500] * 6 + [50] * 2)  # 500 from 500 to 3,500, then 50
    slower_kept = curve(steps, [0] * 3 + [500] * 6)  # 500 from 1,500 on
    fast, kept = scores(fast_then_lost, 4000), scores(slower_kept, 4000)
    assert fast["auc"] == pytest.approx(0.7625) and kept["auc"] == pytest.approx(0.625)
    assert fast["auc"] > kept["auc"]  # the area alone rewards the early solve that is lost
    for name in ("last-half", "last", "reach-keep"):
        assert kept[name] > fast[name], name
    assert kept["last-half"] == kept["last"] == 1.0
    assert fast["reach-keep"] == pytest.approx((0.7625 + 0.775) / 2)


def test_speed_keep_is_the_speed_of_the_first_solve_times_the_share_kept():
    # 475 (95% of 500) first reached at 1,000 of B = 4,000 steps, then 4 evaluations: 3 still there
    c = curve([0, 500, 1000, 1500, 2000, 3000, 4000], [0, 474, 480, 500, 300, 500, 475])
    assert scores(c, 4000)["speed-keep"] == pytest.approx((1 - 1000 / 4000) * 3 / 4)
    kept = curve([0, 1000, 2000, 3000, 4000], [0, 480, 500, 500, 500])
    assert scores(kept, 4000)["speed-keep"] == pytest.approx(0.75)
    # reaching at the same step but losing it scores lower; reaching later and keeping it, lower too
    lost = curve([0, 1000, 2000, 3000, 4000], [0, 480, 500, 100, 100])
    later = curve([0, 1000, 2000, 3000, 4000], [0, 300, 480, 500, 500])
    assert scores(lost, 4000)["speed-keep"] == pytest.approx(0.75 * 1 / 3)
    assert scores(later, 4000)["speed-keep"] == pytest.approx(0.5)
    # never at 475 (474 is below it): 0, however high the area; a first solve at the last evaluation keeps 1
    assert scores(curve([0, 1000, 2000], [474, 474, 474]), 2000)["speed-keep"] == 0.0
    assert scores(curve([0, 1000, 2000], [0, 0, 500]), 4000)["speed-keep"] == pytest.approx(0.5)
    # a final evaluation past the budget counts as reaching at the budget (speed 0)
    assert scores(curve([0, 4120], [0, 500]), 4000)["speed-keep"] == 0.0
    # the intermediate value at 2,000: the first solve at 1,000 of 2,000, 1 of 2 later evaluations kept
    assert intermediate_scores("speed-keep", [c], 2000, MAX) == pytest.approx([0.5 * 1 / 2])


def test_window_mean_over_the_budget_is_the_reports_area():
    rng = np.random.default_rng(0)
    for _ in range(20):
        steps = np.sort(rng.choice(np.arange(0, 6000, 37), size=rng.integers(1, 12), replace=False))
        c = curve(steps, rng.uniform(0, MAX, steps.size))
        budget = float(rng.integers(1000, 7000))
        assert window_mean(c, 0, budget, MAX) == pytest.approx(normalised_auc(c, budget, MAX))


def test_intermediate_values_are_the_score_as_if_the_budget_ended_there():
    c = curve([0, 1000, 2000, 3000, 4000], [0, 500, 500, 100, 100])
    late = curve([2500, 3500], [500, 500])  # a teacher's charged steps: nothing before 2,500
    at = {name: intermediate_scores(name, [c, late], 2000, MAX) for name in known_objectives()}
    assert at["auc"] == pytest.approx([0.5, 0.0])
    assert at["last-half"] == pytest.approx([1.0, 0.0])  # over [1,000, 2,000]
    assert at["last"] == pytest.approx([1.0, 0.0])  # the evaluation at 2,000, not the later ones
    assert at["reach-keep"] == pytest.approx([0.75, 0.0])
    # at the budget it is the objective (the final evaluation past it aside)
    for name in known_objectives():
        assert intermediate_scores(name, [c], 4000, MAX) == pytest.approx(seed_scores(name, [c], 4000, MAX))


SPACE = """
name = "k"
seeds = [100, 101, 102, 103, 104]
budget = 4000
[objective]
name = "last-half"
[params.lr]
type = "float"
low = 1e-4
high = 1e-3
"""


def _records(steps, returns) -> list[EvaluationRecord]:
    return [
        EvaluationRecord(0, int(s), 0, float(r), 0.0, float(r), float(r), 10, 3_000_000, 0.0)
        for s, r in zip(steps, returns, strict=True)
    ]


def test_a_trial_value_is_the_statistic_over_the_seeds():
    space = parse_space(tomllib.loads(SPACE))
    steps = [0, 1000, 2000, 3000, 4000]
    levels = [0, 100, 250, 400, 500]  # seed i holds levels[i] over the last half
    records = [_records(steps, [0, 500, level, level, level]) for level in levels]
    halves = np.array(levels) / MAX
    assert [seed_scores("last-half", [curve_of(r)], 4000, MAX)[0] for r in records] == pytest.approx(halves)
    assert trial_value(space, records, MAX) == pytest.approx(trim_mean(halves, 0.25))  # the middle three
    assert trial_value(space, records, MAX) == pytest.approx(np.mean(halves[1:4]))
    median = parse_space({**tomllib.loads(SPACE), "objective": {"name": "last", "statistic": "median"}})
    assert trial_value(median, records, MAX) == pytest.approx(250 / MAX)


def test_a_keeping_objective_needs_five_seeds_and_an_unknown_one_is_named():
    data = tomllib.loads(SPACE)
    with pytest.raises(SpaceError, match=f"needs at least {KEEPING_MIN_SEEDS} seeds, got 3"):
        parse_space({**data, "seeds": [100, 101, 102]})
    with pytest.raises(
        SpaceError, match=r"unknown objective 'keep' \(known: auc, last-half, last, reach-keep, speed-keep\)"
    ):
        parse_space({**data, "objective": {"name": "keep"}})
    auc = parse_space({**data, "seeds": [100, 101, 102], "objective": {}})
    assert auc.objective.name == "auc"  # the default, on 3 seeds as before
    with pytest.raises(ValueError, match="needs at least 5 seeds"):
        auc.with_objective("reach-keep")
    assert parse_space(data).with_objective("last").objective.name == "last"


def test_a_space_without_an_objective_name_keeps_its_stored_record():
    from cartpole_lab.tune.search import space_record

    data = tomllib.loads(SPACE)
    legacy = parse_space({**data, "seeds": [100, 101, 102], "objective": {}})
    assert "name" not in json.loads(space_record(legacy))["objective"]  # studies stored before resume
    assert json.loads(space_record(parse_space(data)))["objective"]["name"] == "last-half"


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (
            ["--objective", "nope"],
            "unknown objective 'nope' (known: auc, last-half, last, reach-keep, speed-keep)",
        ),
        (["--objective", "last"], "the keeping objective 'last' needs at least 5 seeds, got 3"),
        (
            ["--save-preset", "stays-solved"],
            "--save-preset stays-solved: a name that claims keeping needs a keeping objective",
        ),
    ],
)
def test_cli_objective_errors_are_one_line_exit_2(tmp_path, capsys, argv, words):
    pytest.importorskip("optuna")
    space = tmp_path / "three.toml"
    space.write_text(SPACE.replace("103, 104", "").replace(", ]", "]").replace('name = "last-half"', ""))
    code = main(["tune", str(space), "--trials", "0", "--storage", f"sqlite:///{tmp_path}/s.db", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and words in err[0], err


TINY5 = """
seeds = [100, 101, 102, 103, 104]
budget = 300
[evaluation]
every = 2
episodes = 2
[objective]
report_every = 150
[sampler]
seed = 3
n_startup_trials = 2
[pruner]
kind = "none"
[base]
hidden = [16]
[params.lr]
type = "float"
low = 1e-4
high = 3e-3
log = true
"""


@pytest.mark.slow
def test_the_cli_records_the_objective_in_the_study_and_its_report(tmp_path, capsys):
    optuna = pytest.importorskip("optuna")
    space = tmp_path / "tiny5.toml"
    space.write_text(TINY5)
    url = f"sqlite:///{tmp_path}/t.db"
    argv = ["tune", str(space), "--trials", "1", "--objective", "last", "--storage", url]
    assert main([*argv, "--report", "--report-dir", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "study tiny5-last" in out and "objective last (iqm over 5 seeds)" in out
    study = optuna.load_study(study_name="tiny5-last", storage=url)
    assert study.user_attrs["objective"]["name"] == "last"
    assert study.user_attrs["objective"]["seeds"] == [100, 101, 102, 103, 104]
    (trial,) = study.trials
    assert trial.user_attrs["objective"] == "last"
    lasts = np.array(trial.user_attrs["last_return"]) / MAX
    assert trial.user_attrs["scores"] == pytest.approx(lasts, abs=1e-6)
    assert trial.value == pytest.approx(trim_mean(lasts, 0.25), abs=1e-6)
    report = tmp_path / "r" / "tiny5-last"
    assert "Objective `last`: the IQM over the 5 seeds" in (report / "index.md").read_text()
    assert json.loads((report / "best.json").read_text())["objective"]["name"] == "last"
    # the space's own objective under its own study name: another study, not a clash
    assert main(["tune", str(space), "--trials", "0", "--storage", url]) == 0
    assert "study tiny5 " in capsys.readouterr().out


def test_the_shipped_keeping_space_uses_a_keeping_objective_on_fresh_seeds():
    from cartpole_lab.tune import load_space

    space = load_space("keeping")
    assert space.objective.name == "reach-keep" and len(space.seeds) >= KEEPING_MIN_SEEDS
    others = {s for name in ("stable", "stable-wide", "dqfd") for s in load_space(name).seeds}
    assert not set(space.seeds) & (set(range(10)) | others)  # neither the studies' nor earlier tuning's
    cfg = space.base_config()
    assert cfg.max_env_steps == space.budget == 50_000 and not cfg.stop_on_solved
    assert space.pruner.n_warmup_steps >= space.budget // 2  # keeping is decided in the second half


def test_the_shipped_speed_keep_space_starts_from_nstep5_ema_on_fresh_seeds():
    from cartpole_lab.agents import DDQNConfig
    from cartpole_lab.tune import load_space

    space = load_space("speed-keep")
    assert space.objective.name == "speed-keep" and len(space.seeds) >= 8
    others = {s for name in ("stable", "stable-wide", "dqfd", "keeping") for s in load_space(name).seeds}
    assert not set(space.seeds) & (set(range(10)) | others)  # neither the studies' nor earlier tuning's
    cfg = space.base_config()
    assert cfg.max_env_steps == space.budget == 50_000 and not cfg.stop_on_solved
    preset = DDQNConfig.preset("nstep5-ema")
    assert (cfg.n_step, cfg.dueling, cfg.acting_weights, cfg.lr) == (5, True, "ema", preset.lr)
    assert cfg.evaluation.every_steps == 1000 and cfg.evaluation.episodes == 10  # the study's protocol
