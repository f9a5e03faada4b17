"""Expansion: methods x variants x seeds, and run ids that change exactly when the config does."""

from __future__ import annotations

import copy
from typing import Any

from cartpole_lab.study import config_hash, expand, parse_study

STUDY: dict[str, Any] = {
    "name": "demo",
    "seeds": 3,
    "methods": [
        {"name": "lqr", "kind": "controller", "policy": "lqr"},
        {"name": "search", "kind": "agent", "trainer": "tests.study_plugins:RANDOM_SEARCH", "noise": 0.3},
    ],
    "variants": [
        {"name": "nominal"},
        {"name": "heavy", "env": "cartpole_lab/Balance-v0", "params": {"pole_mass": 0.2}},
    ],
    "training": {"episodes": 50},
}


def ids(data: dict[str, Any]) -> dict[tuple[str, str, int], str]:
    return {(r.method, r.variant, r.seed): r.run_id for r in expand(parse_study(data))}


def test_expansion_is_the_full_product_in_method_major_order() -> None:
    runs = expand(parse_study(STUDY))
    assert len(runs) == 2 * 2 * 3
    assert [(r.method, r.variant, r.seed) for r in runs[:4]] == [
        ("lqr", "nominal", 0),
        ("lqr", "nominal", 1),
        ("lqr", "nominal", 2),
        ("lqr", "heavy", 0),
    ]
    assert len({r.run_id for r in runs}) == len(runs)
    run = runs[-1]
    assert run.run_id.startswith("search-heavy-s2-") and run.run_id.endswith(config_hash(run.config))
    assert run.config["env"]["params"]["pole_mass"] == 0.2
    assert run.config["env"]["design_params"]["pole_mass"] == 0.2  # designs know the plant by default
    assert run.config["training"] == {"episodes": 50, "max_env_steps": None}
    assert run.config["evaluation"]["seed"] == 1_000_000  # the same evaluation episodes for every run


def test_run_ids_are_stable() -> None:
    assert ids(STUDY) == ids(copy.deepcopy(STUDY))
    explicit = copy.deepcopy(STUDY)
    explicit["variants"][0]["params"] = {"pole_mass": 0.1, "gravity": 9.8}  # CartPole-v1's values
    explicit["description"] = "a description changes nothing"
    assert ids(explicit) == ids(STUDY)


def test_changed_config_changes_exactly_the_affected_ids() -> None:
    before = ids(STUDY)
    changed = copy.deepcopy(STUDY)
    changed["methods"][1]["noise"] = 0.4
    after = ids(changed)
    for key, run_id in before.items():
        assert (after[key] == run_id) == (key[0] == "lqr")
    budget = copy.deepcopy(STUDY)
    budget["training"] = {"episodes": 60}
    after = ids(budget)  # a training budget does not concern controllers
    for key, run_id in before.items():
        assert (after[key] == run_id) == (key[0] == "lqr")
    protocol = copy.deepcopy(STUDY)
    protocol["evaluation"] = {"final_episodes": 200}
    assert not set(ids(protocol).values()) & set(before.values())


def test_design_params_and_per_method_budget() -> None:
    data = copy.deepcopy(STUDY)
    data["variants"][1]["design_params"] = {}
    data["methods"][1]["training"] = {"episodes": 7}
    runs = expand(parse_study(data))
    heavy = next(r for r in runs if r.variant == "heavy")
    assert heavy.config["env"]["design_params"]["pole_mass"] == 0.1
    search = next(r for r in runs if r.method == "search")
    assert search.config["training"]["episodes"] == 7


def test_a_method_can_be_restricted_to_some_variants() -> None:
    data = copy.deepcopy(STUDY)
    data["methods"][1]["variants"] = ["heavy"]
    runs = expand(parse_study(data))
    assert {(r.method, r.variant) for r in runs} == {
        ("lqr", "nominal"),
        ("lqr", "heavy"),
        ("search", "heavy"),
    }
    assert len(runs) == 3 * 3
    unchanged = {r.run_id for r in expand(parse_study(STUDY))}
    assert {r.run_id for r in runs} <= unchanged  # the restriction is not part of any config


def test_a_method_can_run_on_fewer_seeds() -> None:
    data = copy.deepcopy(STUDY)
    data["methods"][0]["seeds"] = [1]
    runs = expand(parse_study(data))
    assert sorted(r.seed for r in runs if r.method == "lqr") == [1, 1]  # one seed, two variants
    assert sorted(r.seed for r in runs if r.method == "search") == [0, 0, 1, 1, 2, 2]
    full = {(r.method, r.variant, r.seed): r.run_id for r in expand(parse_study(STUDY))}
    assert all(full[(r.method, r.variant, r.seed)] == r.run_id for r in runs)  # ids unchanged
    data["quick"] = {"seeds": [0]}
    quick = expand(parse_study(data).resolved(quick=True))
    assert sorted(r.seed for r in quick if r.method == "lqr") == [1, 1]


def test_controller_seeds_evaluate_distinct_episodes_agents_share_them() -> None:
    runs = expand(parse_study(STUDY))
    first = {(r.method, r.variant, r.seed): r.config["evaluation"]["seed"] for r in runs}
    base = parse_study(STUDY).evaluation.seed
    assert [first[("lqr", "nominal", s)] for s in range(3)] == [base, base + 10_000, base + 20_000]
    assert {first[("search", "nominal", s)] for s in range(3)} == {base}


def test_a_condition_can_be_limited_to_some_methods() -> None:
    import pytest

    from cartpole_lab.study import StudySpecError

    heavy = {"name": "heavy", "env": "cartpole_lab/Balance-v0", "params": {"pole_mass": 0.2}}
    data = copy.deepcopy(STUDY)
    data["evaluation"] = {"conditions": [heavy]}
    everyone = ids(data)
    data["evaluation"]["conditions"] = [{**heavy, "methods": ["search"]}]
    runs = {(r.method, r.variant, r.seed): r for r in expand(parse_study(data))}
    assert [c["name"] for c in runs[("search", "nominal", 0)].config["evaluation"]["conditions"]] == ["heavy"]
    assert runs[("lqr", "nominal", 0)].config["evaluation"]["conditions"] == []
    # the methods it still applies to keep their run ids; the others get new ones
    assert runs[("search", "heavy", 1)].run_id == everyone[("search", "heavy", 1)]
    assert runs[("lqr", "heavy", 1)].run_id != everyone[("lqr", "heavy", 1)]
    data["quick"] = {"methods": ["lqr"]}
    quick = parse_study(data).resolved(True)
    assert quick.evaluation.conditions[0].methods == []
    data["evaluation"]["conditions"] = [{**heavy, "methods": ["nope"]}]
    with pytest.raises(StudySpecError, match=r"evaluation.conditions\[0\].methods: unknown method 'nope'"):
        parse_study(data)


def test_a_non_finite_option_is_a_study_file_error_not_an_internal_one(tmp_path) -> None:
    from cartpole_lab.cli import main

    study = tmp_path / "nan.toml"
    study.write_text(
        'name = "s"\n[[methods]]\nname = "a"\nkind = "controller"\npolicy = "lqr"\njunk = nan\n'
        '[[variants]]\nname = "v"\n'
    )
    assert main(["study", "status", str(study), "--runs-dir", str(tmp_path / "runs")]) == 2
