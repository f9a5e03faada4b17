"""Study specs: validation messages name the bad key and what was expected."""

from __future__ import annotations

from pathlib import Path

import pytest

from cartpole_lab.study import StudySpecError, check_study, load_study, parse_study
from cartpole_lab.study.preflight import preflight

STUDIES = Path(__file__).resolve().parent.parent / "studies"

BASE = """
name = "demo"
seeds = 2
[[methods]]
name = "lqr"
kind = "controller"
policy = "lqr"
[[methods]]
name = "search"
kind = "agent"
trainer = "tests.study_plugins:RANDOM_SEARCH"
noise = 0.3
[[variants]]
name = "nominal"
"""


def problems(text: str, tmp_path: Path, quick: bool = False) -> list[str]:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(StudySpecError) as info:
        load_study(path, quick=quick, allow_import=True)
    assert str(path) in str(info.value)
    return info.value.problems


def test_valid_spec_and_defaults(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE)
    spec = load_study(path, allow_import=True)
    assert spec.seeds == [0, 1]
    assert spec.methods[1].options == {"noise": 0.3}
    assert spec.evaluation.final_episodes == 100
    assert spec.training.episodes == 300
    assert check_study(spec) == []


def test_bad_type_names_path_and_expectation(tmp_path: Path) -> None:
    text = BASE.replace('name = "nominal"', 'name = "nominal"\n[evaluation]\nevery = "often"')
    assert problems(text, tmp_path) == ['evaluation.every: expected a positive integer, got "often"']
    text = BASE.replace("seeds = 2", 'seeds = "ten"')
    assert problems(text, tmp_path) == ['seeds: expected a list, got "ten"']
    text = BASE + "params = { pole_mass = -0.5 }\n"
    assert problems(text, tmp_path) == ["variants[0].params.pole_mass: expected a positive number, got -0.5"]


def test_hyper_parameter_error_comes_from_the_agents_config(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE.replace("noise = 0.3", 'noise = "fast"'))
    spec = load_study(path, allow_import=True)  # the runner's keys are fine: the trainer's config decides
    with pytest.raises(StudySpecError) as info:
        preflight(spec, str(path))
    assert info.value.problems == ['methods[1].noise: expected a positive number, got "fast"']
    path.write_text(BASE.replace("noise = 0.3", "nosie = 0.3"))
    assert check_study(load_study(path, allow_import=True)) == ["methods[1].nosie: unknown key"]


def test_controller_options_are_checked_by_the_controller(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE.replace('policy = "lqr"', 'policy = "lqr"\nr = -1.0\nqq = 3'))
    assert check_study(load_study(path, allow_import=True)) == [
        "methods[0].qq: unknown option of controller 'lqr'"
    ]
    path.write_text(BASE.replace('policy = "lqr"', 'policy = "lqr"\nr = -1.0'))
    assert check_study(load_study(path, allow_import=True)) == [
        "methods[0].r: expected a positive number, got -1.0"
    ]


def test_unknown_key(tmp_path: Path) -> None:
    text = BASE.replace(
        'name = "nominal"', 'name = "nominal"\nparams = { pole_lenght = 1.0 }\n[training]\nepisodez = 3'
    )
    assert problems(text, tmp_path) == [
        "variants[0].params.pole_lenght: unknown key",
        "training.episodez: unknown key",
    ]


def test_missing_key(tmp_path: Path) -> None:
    text = BASE.replace('kind = "controller"\n', "")
    assert problems(text, tmp_path) == [
        "methods[0].kind: missing required key (expected one of 'controller', 'agent', 'sb3')"
    ]
    text = BASE.replace('policy = "lqr"\n', "")
    assert problems(text, tmp_path) == ["methods[0].policy: missing required key"]
    assert problems(BASE.replace('name = "demo"\n', ""), tmp_path) == ["name: missing required key"]


def test_toml_syntax_error_gives_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    for text, line in (('name = "x"\nseeds = [1,\nfoo = 3\n', 3), ('name = "x"\n\n[evaluation\n', 3)):
        path.write_text(text)
        with pytest.raises(StudySpecError) as info:
            load_study(path, allow_import=True)
        assert str(info.value).startswith(f"{path}:{line}: invalid TOML: ")
        assert "\n" not in str(info.value)


def test_full_study_needs_100_final_episodes_quick_does_not(tmp_path: Path) -> None:
    text = BASE + "[evaluation]\nfinal_episodes = 20\n"
    assert problems(text, tmp_path) == [
        "evaluation.final_episodes: expected at least 100 episodes (fewer only under [quick]), got 20"
    ]
    quick = BASE + '[quick]\nseeds = [5]\nmethods = ["search"]\nevaluation = { final_episodes = 7 }\n'
    quick += "training = { episodes = 4 }\noverrides = { search = { noise = 0.1 } }\n"
    path = tmp_path / "q.toml"
    path.write_text(quick)
    spec = load_study(path, quick=True, allow_import=True)
    assert spec.is_quick and spec.seeds == [5] and [m.name for m in spec.methods] == ["search"]
    assert spec.evaluation.final_episodes == 7 and spec.training.episodes == 4
    assert spec.methods[0].options == {"noise": 0.1}
    assert load_study(path, allow_import=True).seeds == [0, 1]


def test_is_quick_cannot_be_set_in_the_file(tmp_path: Path) -> None:
    assert problems("is_quick = true\n" + BASE, tmp_path)[0] == "is_quick: unknown key"


def test_quick_names_must_exist(tmp_path: Path) -> None:
    assert problems(BASE + '[quick]\nmethods = ["dqn"]\n', tmp_path) == [
        "quick.methods: unknown method 'dqn' (methods: lqr, search)"
    ]


def test_unknown_controller_and_trainer_fail_before_running() -> None:
    spec = parse_study(
        {
            "name": "x",
            "methods": [
                {"name": "a", "kind": "controller", "policy": "no-such-controller"},
                {"name": "b", "kind": "agent", "trainer": "no-such-trainer"},
            ],
            "variants": [{"name": "v"}],
        },
        allow_import=True,
    )
    found = check_study(spec)
    assert found[0].startswith("methods[0].policy: unknown controller 'no-such-controller' (known: ")
    assert found[1].startswith("methods[1].trainer: unknown trainer 'no-such-trainer'")
    with pytest.raises(StudySpecError):
        preflight(spec)


def test_bad_environment_fails_before_running() -> None:
    spec = parse_study(
        {
            "name": "x",
            "methods": [{"name": "a", "kind": "controller", "policy": "lqr"}],
            "variants": [{"name": "v", "env": "NoSuchEnv-v9"}, {"name": "w", "params": {"pole_mass": 0.2}}],
        },
        allow_import=True,
    )
    found = check_study(spec)
    assert found[0] == "variants[0].env: unknown environment 'NoSuchEnv-v9' (not registered with Gymnasium)"
    assert "use cartpole_lab/Balance-v0" in found[1]


@pytest.mark.parametrize("path", sorted(STUDIES.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_studies_validate(path: Path) -> None:
    spec = load_study(path, allow_import=True)
    assert spec.name == path.stem
    assert load_study(path, quick=True, allow_import=True).is_quick


@pytest.mark.slow
def test_baselines_runs_today() -> None:
    assert check_study(load_study(STUDIES / "baselines.toml", allow_import=True)) == []


def test_selection_episodes_must_not_overlap_the_final_ones(tmp_path: Path) -> None:
    text = BASE + "[evaluation]\nseed = 100\nselection_seed = 150\nfinal_episodes = 100\nepisodes = 10\n"
    found = problems(text, tmp_path)
    assert any("selection_seed" in p and "overlap" in p for p in found)
    ok = BASE + "[evaluation]\nseed = 100\nselection_seed = 200\nfinal_episodes = 100\nepisodes = 10\n"
    (tmp_path / "ok.toml").write_text(ok)
    assert load_study(tmp_path / "ok.toml", allow_import=True).evaluation.selection_seed == 200
