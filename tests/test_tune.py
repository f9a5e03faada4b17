"""cartpole-lab tune: the search-space TOML, the Optuna study (storage, resume, pruning), report, presets."""

from __future__ import annotations

import json
import time
import tomllib
import warnings

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from optuna.trial import TrialState  # noqa: E402

from cartpole_lab.agents.config import DDQNConfig  # noqa: E402
from cartpole_lab.cli import main  # noqa: E402
from cartpole_lab.tune import (  # noqa: E402
    SpaceError,
    best_trials,
    load_space,
    open_study,
    parse_space,
    save_preset,
    trial_config,
    tune,
    write_report,
)
from cartpole_lab.tune.presets import read_preset_table, toml_value  # noqa: E402
from cartpole_lab.tune.search import make_pruner  # noqa: E402

TINY = """
seeds = [100, 101, 102]
budget = 400
[evaluation]
every = 2
episodes = 2
[objective]
report_every = 200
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
[params.batch_size]
type = "categorical"
choices = [16, 32]
"""


def tiny(**changes) -> dict:
    data = tomllib.loads(TINY)
    data["name"] = "tiny"
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    return data


@pytest.fixture
def space():
    return parse_space(tiny())


def _url(tmp_path, name="t"):
    return f"sqlite:///{tmp_path / name}.db"


def _states(study):
    return [t.state for t in study.get_trials(deepcopy=False)]


# --- the space ------------------------------------------------------------------------------------


def test_shipped_spaces_parse_and_build_their_configs():
    for name in ("stable", "dqfd"):
        space = load_space(name)
        assert space.name == name and len(space.seeds) >= 3
        assert not set(space.seeds) & set(range(10))  # disjoint from the studies' seeds 0-9
        cfg = space.base_config()
        assert cfg.max_env_steps == space.budget and not cfg.stop_on_solved
    assert load_space("dqfd").teacher == "lqr"


def test_space_file_name_is_the_default_name(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(TINY)
    assert load_space(path).name == "mine"


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"seeds": [100, 101]}, "at least 3 seeds"),
        ({"seeds": [100, 100, 101]}, "distinct"),
        ({"colour": "red"}, "colour"),
        ({"params": {"lr": {"type": "float", "low": 3e-3, "high": 1e-4}}}, "low <= high"),
        ({"params": {"lr": {"type": "float", "low": 0.0, "high": 1e-3, "log": True}}}, "low > 0"),
        (
            {"params": {"learning_rate": {"type": "float", "low": 1e-4, "high": 1e-3}}},
            "not a DDQNConfig field",
        ),
        ({"params": {"episodes": {"type": "int", "low": 10, "high": 20}}}, "not tunable"),
        ({"params": {"lr": {"type": "float", "low": 1e-4}}}, "expected low and high"),
        ({"params": {"lr": {"type": "float", "low": 1e-4, "high": 1e-3, "spread": 2}}}, "spread"),
        ({"params": {"loss": {"type": "categorical"}}}, "choices"),
        ({"params": {"lr": {"type": "float", "low": -1.0, "high": 1e-3}}}, "lr"),
        ({"base": {"lrr": 1e-3}}, "base.lrr"),
        ({"base": {"max_env_steps": 5}}, "base.max_env_steps"),
        ({"base": {"lr": -1.0}}, "lr"),
        ({"params": {}}, "at least one parameter"),
        ({"budget": None}, "budget"),
    ],
)
def test_space_errors_name_the_problem(changes, words):
    with pytest.raises(SpaceError) as exc:
        parse_space(tiny(**changes), source="s.toml")
    text = str(exc.value)
    assert text.startswith("s.toml") and words in text
    assert "\n" not in text


def test_cli_bad_space_is_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(TINY.replace("seeds = [100, 101, 102]", "seeds = [1]"))
    assert main(["tune", str(path), "--trials", "1", "--storage", _url(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "at least 3 seeds" in err
    assert main(["tune", "no-such-space", "--trials", "1"]) == 2
    assert "studies/tune/no-such-space.toml" in capsys.readouterr().err


# --- the study -------------------------------------------------------------------------------------


@pytest.mark.slow
def test_two_trials_write_the_sqlite_and_resume_adds_trials(tmp_path, space):
    study = tune(space, 2, _url(tmp_path))
    assert (tmp_path / "t.db").is_file()
    assert _states(study) == [TrialState.COMPLETE] * 2
    first = [(t.number, t.params, t.value) for t in study.trials]
    again = tune(space, 3, _url(tmp_path))  # a new process would load the same study
    assert [(t.number, t.params, t.value) for t in again.trials[:2]] == first
    assert len(again.trials) == 3
    assert len(tune(space, 3, _url(tmp_path)).trials) == 3  # already holds 3: runs none


def test_objective_is_the_aggregate_auc_and_the_last_intermediate_value(tmp_path, space):
    (trial,) = tune(space, 1, _url(tmp_path)).trials
    auc = trial.user_attrs["auc"]
    assert len(auc) == 3 and all(0 <= a <= 1 for a in auc)
    assert trial.value == pytest.approx(np.mean(auc), abs=1e-5)  # IQM of 3 values trims none
    assert sorted(trial.intermediate_values) == [200, 400]
    assert trial.intermediate_values[400] == pytest.approx(trial.value)


class _AlwaysPrune(optuna.pruners.BasePruner):
    def prune(self, study, trial) -> bool:
        return True


@pytest.mark.slow
def test_a_pruner_that_always_prunes_prunes_every_trial_at_the_first_checkpoint(tmp_path, space):
    study = tune(space, 2, _url(tmp_path), pruner=_AlwaysPrune())
    assert _states(study) == [TrialState.PRUNED] * 2
    assert all(t.last_step == 200 for t in study.trials)


def test_median_pruner_is_the_default(space):
    data = tiny()
    data["pruner"] = {"n_startup_trials": 4, "n_warmup_steps": 100}
    pruner = make_pruner(parse_space(data))
    assert isinstance(pruner, optuna.pruners.MedianPruner)
    assert pruner._n_startup_trials == 4 and pruner._n_warmup_steps == 100


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Heartbeat of storage:UserWarning")
def test_a_killed_trial_is_failed_and_its_parameters_retried(tmp_path, space):
    study = open_study(space, _url(tmp_path), heartbeat_interval=1, grace_period=1)
    killed = study.ask()
    lr = killed.suggest_float("lr", 1e-4, 3e-3, log=True)
    killed.suggest_categorical("batch_size", [16, 32])
    study._storage.record_heartbeat(killed._trial_id)  # then the process "dies"
    time.sleep(2.2)
    after = tune(space, 1, _url(tmp_path), heartbeat_interval=1, grace_period=1)
    states = _states(after)
    assert states[0] == TrialState.FAIL and states.count(TrialState.COMPLETE) == 1
    (done,) = [t for t in after.trials if t.state == TrialState.COMPLETE]
    assert done.params["lr"] == pytest.approx(lr)  # the retry of the killed trial


@pytest.mark.slow
def test_a_study_refuses_another_space(tmp_path, space):
    tune(space, 0, _url(tmp_path))
    other = parse_space(tiny(budget=800))
    with pytest.raises(ValueError, match="different search space"):
        tune(other, 1, _url(tmp_path))


@pytest.mark.slow
def test_teacher_steps_are_charged(tmp_path):
    data = tiny(teacher="lqr")
    data["base"] = {"hidden": [16], "demo_buffer": True}
    data["budget"] = 800
    data["params"] = {"prefill_episodes": {"type": "int", "low": 1, "high": 1}}
    (trial,) = tune(parse_space(data), 1, _url(tmp_path)).trials
    assert trial.state == TrialState.COMPLETE
    # one LQR episode is 500 charged steps: no evaluation before, so nothing earned by step 200
    assert trial.intermediate_values[200] == 0.0
    assert trial.intermediate_values[800] > 0.0


# --- report and presets ------------------------------------------------------------------------------


@pytest.mark.slow
def test_report_files_name_the_best_trial(tmp_path, space, capsys):
    url = _url(tmp_path)
    args = ["tune", "unused", "--storage", url, "--study-name", "tiny", "--report-dir", str(tmp_path / "rep")]
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    args[1] = str(path)
    assert main([*args, "--trials", "3"]) == 0
    out = capsys.readouterr().out
    assert "3 complete" in out
    study = open_study(space.model_copy(update={"name": "tiny"}), url)
    best = best_trials(study)[0]
    folder = tmp_path / "rep" / "tiny"
    assert main([*args, "--trials", "0", "--report"]) == 0  # the stored study, no new trial
    assert len(open_study(space, url, "tiny").trials) == 3
    index = (folder / "index.md").read_text()
    assert f"Best: trial {best.number} " in index and "3 complete, 0 pruned, 0 failed" in index
    data = json.loads((folder / "best.json").read_text())
    assert data["best"]["number"] == best.number and data["best"]["value"] == best.value
    assert data["best"]["config"]["lr"] == best.params["lr"]
    rows = (folder / "trials.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[0].startswith("number,state,value,lr,batch_size")
    for png in ("optimization_history", "param_importances"):
        assert (folder / "figures" / f"{png}.png").stat().st_size > 1000
        assert f"figures/{png}.png" in index


def test_report_of_an_empty_study(tmp_path, space):
    study = open_study(space, _url(tmp_path))
    folder = write_report(space, study, tmp_path / "rep")
    assert "No complete trial yet." in (folder / "index.md").read_text()
    assert json.loads((folder / "best.json").read_text())["best"] is None


@pytest.mark.slow
def test_save_preset_round_trips_and_keeps_other_tables(tmp_path, space):
    presets = tmp_path / "presets.toml"
    other = '# kept\n[other]\ndescription = "x"\nsource = "hand-set"\n\n[other.config]\nlr = 0.5\n'
    presets.write_text(other)
    study = tune(space, 2, _url(tmp_path))
    best = best_trials(study)[0]
    config = trial_config(space, best)
    assert config == {
        "hidden": [16],
        "lr": best.params["lr"],
        "batch_size": best.params["batch_size"],
        "stop_on_solved": False,  # every trial trained its whole budget: so does the preset
    }
    for _ in range(2):  # saving again replaces the table
        save_preset(
            "tuned", config, description='a "quoted" one', source="tuning study t, trial 1", path=presets
        )
    text = presets.read_text()
    assert text.startswith(other) and text.count("[tuned]") == 1
    table = read_preset_table("tuned", presets)
    assert table["description"] == 'a "quoted" one' and table["source"] == "tuning study t, trial 1"
    cfg = DDQNConfig.from_dict(table["config"])
    assert cfg.lr == best.params["lr"] and cfg.hidden == (16,)
    assert tomllib.loads(text)["other"] == {"description": "x", "source": "hand-set", "config": {"lr": 0.5}}


@pytest.mark.slow
def test_cli_save_preset_creates_the_file(tmp_path, capsys):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    presets = tmp_path / "new" / "presets.toml"
    presets.parent.mkdir()
    argv = ["tune", str(path), "--trials", "1", "--storage", _url(tmp_path), "--save-preset", "mine"]
    assert main([*argv, "--presets-file", str(presets)]) == 0
    table = read_preset_table("mine", presets)
    assert "trial 0" in table["source"] and DDQNConfig.from_dict(table["config"]).hidden == (16,)
    capsys.readouterr()
    empty = ["tune", str(path), "--trials", "0", "--storage", _url(tmp_path, "e"), "--save-preset", "x"]
    assert main(empty) == 2 and "no complete trial" in capsys.readouterr().err


@pytest.mark.parametrize("value", ['a "b" \\ c', "ünï", 1e-4, 0.1, 3, True, [64, 64], ["a", "b"]])
def test_toml_value_round_trips(value):
    assert tomllib.loads(f"v = {toml_value(value)}")["v"] == value


@pytest.mark.slow
def test_parallel_jobs_share_the_storage(tmp_path):
    # half the budget of the others: the test is about the workers and the storage, and each
    # spawned worker pays its imports and its trial
    study = tune(parse_space(tiny(budget=200)), 2, _url(tmp_path), jobs=2)
    trials = study.get_trials(deepcopy=False)
    assert [t.state for t in trials].count(TrialState.COMPLETE) >= 2
    assert len({t.params["lr"] for t in trials}) == len(trials)  # workers seeded apart


@pytest.mark.slow
def test_base_preset_is_used_when_the_config_has_presets(monkeypatch, tmp_path):
    data = tiny()
    data["base"] = {"preset": "p", "hidden": [16]}
    if not hasattr(DDQNConfig, "preset"):
        with pytest.raises(SpaceError, match=r"base\.preset"):
            parse_space(data)

    def fake_preset(cls, name, **overrides):
        assert name == "p"
        return cls.from_dict({"loss": "huber", "stop_on_solved": False, **overrides})

    monkeypatch.setattr(DDQNConfig, "preset", classmethod(fake_preset), raising=False)
    space = parse_space(data)
    assert space.base_config().loss == "huber" and space.base_config().max_env_steps == 400
    (trial,) = tune(space, 1, _url(tmp_path)).trials
    config = trial_config(space, trial)
    assert config["loss"] == "huber" and config["stop_on_solved"] is False  # the preset's own fields
    assert "preset" not in config and "max_env_steps" not in config and config["hidden"] == [16]


def test_save_preset_replaces_a_table_between_others(tmp_path):
    presets = tmp_path / "presets.toml"
    presets.write_text(
        '# header\n\n[seed-report]\ndescription = "d"\nsource = "s"\n\n[seed-report.config]\n\n'
        '[stable]\ndescription = "old"\nsource = "hand-set"\n\n[stable.config]\nlr = 0.1\nloss = "mse"\n\n'
        '[dqfd]\ndescription = "q"\nsource = "hand-set"\n\n[dqfd.config]\ndemo_buffer = true\n'
    )
    before = tomllib.loads(presets.read_text())
    save_preset("stable", {"lr": 0.002, "hidden": [128, 128]}, description="tuned", source="t", path=presets)
    after = tomllib.loads(presets.read_text())
    assert after["stable"] == {
        "description": "tuned",
        "source": "t",
        "config": {"lr": 0.002, "hidden": [128, 128]},
    }
    assert {k: after[k] for k in ("seed-report", "dqfd")} == {k: before[k] for k in ("seed-report", "dqfd")}
    assert presets.read_text().startswith("# header\n")
    with pytest.raises(ValueError, match="preset name"):
        save_preset("a b", {}, description="", source="", path=presets)


@pytest.mark.slow
def test_an_invalid_sampled_combination_fails_its_trial_and_tuning_goes_on(tmp_path):
    # learning_starts < batch_size 32 is refused by DDQNConfig: that trial fails, the others run
    data = tiny()
    data["base"]["batch_size"] = 16
    data["params"] = {
        "batch_size": {"type": "categorical", "choices": [16, 32]},
        "learning_starts": {"type": "int", "low": 16, "high": 24},
    }
    study = tune(parse_space(data), 3, _url(tmp_path))
    states = _states(study)
    assert TrialState.FAIL in states
    assert states.count(TrialState.COMPLETE) == 3
    failed = [t for t in study.trials if t.state == TrialState.FAIL]
    assert all(t.params["batch_size"] == 32 for t in failed)


def test_save_preset_writes_a_family_as_one_table_not_deprecated_flat_names(tmp_path):
    presets = tmp_path / "presets.toml"
    config = {"lr": 0.001, "target_update": "episode", "target_update_interval": 271, "n_step": 5}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a flat name in the written file would warn when read back
        save_preset("t", config, description="d", source="s", path=presets)
        table = read_preset_table("t", presets)
        cfg = DDQNConfig.from_dict(table["config"])
    assert table["config"]["target"] == {"update": "episode", "interval": 271}
    assert "target_update" not in presets.read_text()
    assert cfg.target.update == "episode" and cfg.target.interval == 271 and cfg.n_step == 5
