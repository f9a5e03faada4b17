"""DDQNConfig's nested families (evaluation, target, guidance) and their flat names, kept for one release."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest
from pydantic import ValidationError

from cartpole_lab.agents import DDQNConfig
from cartpole_lab.agents.build import build_run
from cartpole_lab.agents.config import (
    REMEDY_DEFAULTS,
    EvaluationConfig,
    GuidanceConfig,
    TargetConfig,
    flat_fields,
)
from cartpole_lab.agents.flat_names import FLAT_NAMES, DeprecatedNameWarning, flatten_names, nest_names
from cartpole_lab.cli import main
from cartpole_lab.study import check_study, expand, load_study, parse_study
from cartpole_lab.study.agent_trainers import validate_ddqn
from cartpole_lab.validation import validation_messages

FLAT = {
    "target_update": "periodic",
    "target_update_interval": 85,
    "tau": 0.01,
    "eval_every": 3,
    "eval_every_steps": 700,
    "eval_episodes": 7,
    "final_eval": False,
    "eval_seed": 12,
    "eval_stop_threshold": 475.0,
    "guided_steps": 30,
    "guided_schedule": "performance",
    "guided_episodes": 40,
    "guided_stages": 3,
    "guided_threshold": 400.0,
}
"""Every flat name, each with a value other than its default."""

NESTED = {
    "target": {"update": "periodic", "interval": 85, "tau": 0.01},
    "evaluation": {
        "every": 3,
        "every_steps": 700,
        "episodes": 7,
        "final": False,
        "seed": 12,
        "stop_threshold": 475.0,
    },
    "guidance": {"steps": 30, "schedule": "performance", "episodes": 40, "stages": 3, "threshold": 400.0},
}


def test_every_flat_name_is_mapped_and_differs_from_its_default():
    assert set(FLAT) == set(FLAT_NAMES)
    defaults = DDQNConfig().to_dict()
    assert all(defaults[name] != value for name, value in FLAT.items())


def test_nested_and_flat_spellings_give_equal_configs():
    with pytest.warns(DeprecationWarning):
        flat = DDQNConfig(**FLAT)
    nested = DDQNConfig(**NESTED)
    assert flat == nested
    assert nested.target == TargetConfig(update="periodic", interval=85, tau=0.01)
    assert nested.evaluation.stop_threshold == 475.0 and nested.evaluation.every_steps == 700
    assert nested.guidance == GuidanceConfig(
        steps=30, schedule="performance", episodes=40, stages=3, threshold=400
    )
    assert DDQNConfig(evaluation=EvaluationConfig(every=3)).evaluation.every == 3  # a family's config itself
    assert nest_names(FLAT) == NESTED and flatten_names(NESTED) == FLAT


@pytest.mark.parametrize(("flat", "nested"), [(k, ".".join(v)) for k, v in FLAT_NAMES.items()])
def test_a_flat_name_warns_naming_its_new_key(flat, nested):
    family, key = nested.split(".")
    with pytest.warns(DeprecatedNameWarning) as caught:
        DDQNConfig(**{flat: FLAT[flat]})
    (warning,) = caught
    assert issubclass(warning.category, DeprecationWarning)
    message = str(warning.message)
    assert message.startswith(f"{flat} is deprecated: use {nested} (")
    assert f"{family} = {{ {key} = ... }}" in message  # how a study file, a preset or a tune space writes it


def test_replace_and_preset_accept_both_spellings():
    cfg = DDQNConfig()
    assert cfg.replace(target={"interval": 7}).target == TargetConfig(interval=7)  # only the keys named
    with pytest.warns(DeprecationWarning, match="use target.tau"):
        assert cfg.replace(tau=0.5).target.tau == 0.5
    with pytest.warns(DeprecationWarning, match="use guidance.stages"):
        flat = DDQNConfig.preset("jsrl", guided_stages=2)
    assert flat == DDQNConfig.preset("jsrl", guidance={"stages": 2})
    assert flat.guidance.steps == 250  # the preset's other guidance keys are kept


def test_the_saved_form_stays_flat_and_loads_silently():
    cfg = DDQNConfig(**NESTED)
    saved = cfg.to_dict()
    assert {k: saved[k] for k in FLAT} == FLAT and not set(saved) & {"evaluation", "target", "guidance"}
    # the 0.1 field order; the stability remedies (off) are not written, so saved forms stay as they were
    assert list(saved) == [name for name, _, _ in flat_fields(DDQNConfig) if name not in REMEDY_DEFAULTS]
    with_remedies = cfg.replace(n_step=3, acting_weights="ema").to_dict()
    assert with_remedies["n_step"] == 3 and with_remedies["acting_weights"] == "ema"
    assert "dueling" not in with_remedies and DDQNConfig.from_dict(with_remedies).n_step == 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert DDQNConfig.from_dict(saved) == cfg
        assert DDQNConfig.from_dict({"target": {"tau": 0.01}}).target.tau == 0.01
        assert DDQNConfig.preset("fast-reach").target.interval == 85  # the shipped presets are nested
        build_run("ddqn", options={"eval_every": 2, "guided_steps": 0})  # the CLI's flags: no warning


def test_a_key_given_both_ways_is_refused():
    with (
        pytest.raises(ValueError, match=r"given twice: eval_every and evaluation\.every"),
        pytest.warns(DeprecationWarning),
    ):
        DDQNConfig(eval_every=2, evaluation={"every": 3})


def test_a_bad_nested_value_is_located_on_its_nested_path():
    with pytest.raises(ValidationError) as caught:
        DDQNConfig(target={"interval": 0})
    assert [e["loc"] for e in caught.value.errors()] == [("target", "interval")]
    assert validation_messages(caught.value) == ["target.interval: expected a positive number, got 0"]
    with pytest.raises(ValidationError) as caught:
        DDQNConfig(guidance={"steps": 5, "schedule": "performance"}, evaluation={"every": 0})
    assert [e["loc"] for e in caught.value.errors()] == [("guidance", "schedule")]  # the check across fields
    with pytest.raises(ValidationError) as in_study:
        validate_ddqn({"target": {"interval": 0}})
    assert validation_messages(in_study.value, prefix="methods[0]") == [
        "methods[0].target.interval: expected a positive number, got 0"
    ]
    with pytest.raises(ValidationError) as owned:
        validate_ddqn({"evaluation": {"episodes": 3}})
    (line,) = validation_messages(owned.value, prefix="methods[0]")
    expected = "methods[0].evaluation.episodes: set by the study's [evaluation] episodes, not by the method"
    assert line == expected
    with pytest.raises(ValidationError) as unknown:
        validate_ddqn({"guidance": {"horizon": 3}})
    assert [e["loc"] for e in unknown.value.errors()] == [("guidance", "horizon")]
    with pytest.raises(ValidationError) as flat, pytest.warns(DeprecationWarning):
        validate_ddqn({"target_update_interval": 0})
    assert [e["loc"] for e in flat.value.errors()] == [("target_update_interval",)]  # as the study wrote it


def _study(method: dict) -> dict:
    return {
        "name": "spelling",
        "seeds": 1,
        "methods": [{"name": "ddqn", "kind": "agent", "trainer": "ddqn", **method}],
        "variants": [{"name": "nominal"}],
        "training": {"episodes": 2},
    }


def test_a_study_with_flat_names_loads_with_the_warning_and_the_same_run_id():
    flat_method = {"target_update": "periodic", "target_update_interval": 50, "eval_stop_threshold": 475.0}
    nested_method = {
        "target": {"update": "periodic", "interval": 50},
        "evaluation": {"stop_threshold": 475.0},
    }
    flat_spec, nested_spec = parse_study(_study(flat_method)), parse_study(_study(nested_method))
    with pytest.warns(DeprecationWarning) as caught:
        assert check_study(flat_spec) == []
    messages = {str(w.message).split(" (")[0] for w in caught}
    assert messages == {
        "target_update is deprecated: use target.update",
        "target_update_interval is deprecated: use target.interval",
        "eval_stop_threshold is deprecated: use evaluation.stop_threshold",
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_study(nested_spec) == []
    (flat_run,), (nested_run,) = expand(flat_spec), expand(nested_spec)
    assert flat_run.run_id == nested_run.run_id
    assert nested_run.config["options"] == flat_method  # the run config keeps the flat form


def test_evaluation_stop_threshold_is_only_a_ddqn_key():
    data = _study({})
    data["methods"][0]["trainer"] = "hill-climbing"
    data["methods"][0]["evaluation"] = {"stop_threshold": 100.0}
    assert check_study(parse_study(data)) == [
        "methods[0].evaluation.stop_threshold: only a ddqn method stops on evaluations"
    ]


SHIPPED_STUDIES = sorted((Path(__file__).parents[1] / "studies").glob("*.toml"))


@pytest.mark.parametrize("path", SHIPPED_STUDIES, ids=lambda p: p.stem)
def test_the_shipped_studies_use_the_new_keys(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        for quick in (False, True):
            spec = load_study(path, quick=quick)
            for method in spec.methods:
                if method.kind == "agent" and method.trainer == "ddqn":
                    validate_ddqn(method.options)


def test_the_cli_reports_a_study_files_flat_name_and_keeps_its_flat_flags(tmp_path, capsys):
    study = tmp_path / "flat.toml"
    study.write_text(
        'name = "flat"\nseeds = 1\n[training]\nepisodes = 2\n[[variants]]\nname = "nominal"\n'
        '[[methods]]\nname = "ddqn"\nkind = "agent"\ntrainer = "ddqn"\ntarget_update = "periodic"\n'
    )
    with pytest.warns(DeprecationWarning, match=r"target_update is deprecated: use target\.update"):
        assert main(["study", "check", str(study)]) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        out = tmp_path / "m"
        argv = ["train", "ddqn", "--episodes", "1", "--eval-every", "1", "--eval-episodes", "1"]
        assert main([*argv, "--target-update", "soft", "--no-progress", "--out", str(out)]) == 0
    saved = json.loads((out / "metadata.json").read_text())["config"]
    assert saved["eval_every"] == 1 and saved["eval_episodes"] == 1 and saved["target_update"] == "soft"
