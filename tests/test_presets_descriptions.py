"""Every shipped preset's description quotes only numbers of the committed report it names, and
its name claims nothing its report does not show (a renamed preset answers to its old name, warning)."""

import json
import warnings
from pathlib import Path

import pytest

from cartpole_lab.agents import DDQNConfig
from cartpole_lab.agents.flat_names import DeprecatedNameWarning
from cartpole_lab.agents.presets import (
    NOT_MEASURED,
    DeprecatedPresetWarning,
    Preset,
    deprecated_presets,
    description_numbers,
    description_problems,
    get_preset,
    known_presets,
    load_presets,
    name_problems,
    saved_name,
)
from cartpole_lab.report.digests import load_digest

CHECKOUT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sorted(load_presets()))
def test_shipped_description_quotes_its_report(name):
    preset = load_presets()[name]
    assert description_problems(preset, CHECKOUT) == []


@pytest.mark.parametrize("name", sorted(load_presets()))
def test_shipped_name_claims_only_what_its_report_shows(name):
    assert name_problems(load_presets()[name], CHECKOUT) == []


def test_the_tuned_fast_preset_says_it_does_not_stay_solved():
    fast = load_presets()["fast-reach"]
    assert fast.report == "report/stability" and fast.method == "stable"
    assert "does not stay solved" in fast.description and "stays solved." not in fast.description
    # its stability and last checkpoint are the ones its report's headline row gives
    digest = load_digest(CHECKOUT / fast.report)
    [row] = [r for r in digest["headline"] if r["method"] == fast.method]
    numbers = description_numbers(fast.description)
    assert f"{row['stability']:.2f}" in numbers and f"{row['final_last']:.1f}" in numbers
    [cost] = [r for r in digest["cost"] if r["method"] == fast.method]
    assert cost["stays_solved"] is False  # why it may not be called stable
    # under its old name it would be refused
    old = Preset("stable", fast.description, fast.source, report=fast.report, method=fast.method)
    assert name_problems(old, CHECKOUT) == [
        "stable: the name claims keeping, but in report/stability stable does not stay solved"
    ]


def test_the_old_name_still_resolves_with_a_warning_and_runs_record_it():
    assert "stable" not in known_presets() and deprecated_presets() == {"stable": "fast-reach"}
    with pytest.warns(DeprecatedPresetWarning, match="'stable' is deprecated: it is named 'fast-reach'"):
        old = get_preset("stable")
    assert old == get_preset("fast-reach")
    assert issubclass(DeprecatedPresetWarning, DeprecatedNameWarning)  # one filter silences both
    with pytest.warns(DeprecatedPresetWarning):
        assert DDQNConfig.preset("stable") == DDQNConfig.preset("fast-reach")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        get_preset("fast-reach")  # the new name: no warning
    # the saved form of this release is the old name, so the ids of runs on disk do not change
    assert saved_name("fast-reach") == saved_name("stable") == "stable"
    assert saved_name("dqfd") == "dqfd" and saved_name("nope") == "nope"


def _dir(root, name):
    (root / name).mkdir()
    return root / name


def test_a_study_naming_the_new_name_keeps_the_run_ids_of_the_old(tmp_path):
    from cartpole_lab.study import expand, load_study
    from tests.study_helpers import write_study

    text = """
name = "renamed"
seeds = 1
[training]
episodes = 3
[[methods]]
name = "fast"
kind = "agent"
trainer = "ddqn"
preset = "{}"
[[variants]]
name = "nominal"
"""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new name: no warning
        new = [
            r.run_id
            for r in expand(
                load_study(write_study(_dir(tmp_path, "a"), text.format("fast-reach"), "renamed"))
            )
        ]
    with pytest.warns(DeprecatedPresetWarning):
        old = [
            r.run_id
            for r in expand(load_study(write_study(_dir(tmp_path, "b"), text.format("stable"), "renamed")))
        ]
    assert new == old


def test_a_name_that_claims_keeping_needs_a_report_that_shows_it(tmp_path):
    d = tmp_path / "report" / "k"
    d.mkdir(parents=True)
    rows = [{"method": "keeps", "stays_solved": True}, {"method": "drops", "stays_solved": False}]
    (d / "report.json").write_text(json.dumps({"cost": rows}))
    ok = Preset("stable-x", "d", "s", report="report/k", method="keeps")
    assert name_problems(ok, tmp_path) == []
    assert name_problems(Preset("fast", "d", "s"), tmp_path) == []  # claims nothing
    assert name_problems(Preset("keeps-it", "d", "s", report="report/k", method="drops"), tmp_path) == [
        "keeps-it: the name claims keeping, but in report/k drops does not stay solved"
    ]
    assert "name the report and method" in name_problems(Preset("stays", "d", "s"), tmp_path)[0]
    assert (
        "no stays-solved verdict"
        in name_problems(Preset("stable", "d", "s", report="report/k", method="other"), tmp_path)[0]
    )


def test_a_description_names_its_report(tmp_path):
    _report(tmp_path)
    silent = Preset("p", "at 475 in 10,607 steps (10/10)", "s", report="report/s")
    assert description_problems(silent, tmp_path) == ["p: the description does not name its report report/s"]


def test_numbers_are_parsed_as_written():
    text = "IQM 10,607 env steps on 10/10 seeds, stability 0.42, CartPole-v1, jsrl-16, 2,000 and 296.2."
    assert description_numbers(text) == ["10,607", "10", "10", "0.42", "16", "2,000", "296.2"]


def _report(tmp_path):
    d = tmp_path / "report" / "s"
    (d / "tables").mkdir(parents=True)
    (d / "report.json").write_text(json.dumps({"headline": [{"stability": 0.41699, "final_last": 296.24}]}))
    (d / "tables" / "cost.csv").write_text("method,steps_iqm\nstable,10606.83\n")
    (d / "index.md").write_text("| stable | 10/10 seeds | 475 |\n")
    return d


def test_a_number_not_in_the_report_is_a_problem(tmp_path):
    _report(tmp_path)
    ok = Preset(
        "p", "in report/s: 475 in 10,607 steps (10/10), stability 0.42, last 296.2", "s", report="report/s"
    )
    assert description_problems(ok, tmp_path) == []
    wrong = Preset("p", "in report/s stability 0.78, last 296.2, 10,607 steps", "s", report="report/s")
    assert description_problems(wrong, tmp_path) == ["p: 0.78 is not a number of report/s"]
    # the precision written is the precision checked: 296.24 is 296.2 and 296, never 296.3
    assert description_problems(Preset("p", "report/s: 296 and 296.3", "s", report="report/s"), tmp_path) == [
        "p: 296.3 is not a number of report/s"
    ]
    assert description_problems(Preset("p", "words only", "s", report="report/s"), tmp_path)
    missing = Preset("p", "0.42", "s", report="report/none")
    assert "no report.json" in description_problems(missing, tmp_path)[0]


def test_without_a_report_the_description_says_so_and_quotes_nothing(tmp_path):
    assert description_problems(Preset("p", f"hand-set; {NOT_MEASURED}", "s"), tmp_path) == []
    assert description_problems(Preset("p", "learns fast and stays solved", "s"), tmp_path)
    quoting = Preset("p", f"{NOT_MEASURED}, stability 0.9", "s")
    assert description_problems(quoting, tmp_path) == ["p: no report, yet the description quotes 0.9"]


def test_the_report_key_is_read_and_checked(tmp_path):
    path = tmp_path / "presets.toml"
    path.write_text('[x]\ndescription = "d"\nsource = "s"\nreport = "report/s"\n[x.config]\nlr = 0.01\n')
    assert load_presets(path)["x"].report == "report/s"
    path.write_text('[x]\ndescription = "d"\nsource = "s"\nreport = 3\n')
    with pytest.raises(ValueError, match=r"x\.report: expected a string"):
        load_presets(path)
    path.write_text('[x]\ndescription = "d"\nsource = "s"\ndeprecated_names = "y"\n')
    with pytest.raises(ValueError, match=r"x\.deprecated_names: expected a list"):
        load_presets(path)
    path.write_text(
        '[x]\ndescription = "d"\nsource = "s"\n'
        '[y]\ndescription = "d"\nsource = "s"\ndeprecated_names = ["x"]\n'
    )
    with pytest.raises(ValueError, match=r"y\.deprecated_names: 'x' is already a name"):
        load_presets(path)
