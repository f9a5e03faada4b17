"""Every shipped preset's description quotes only numbers of the committed report it names."""

import json
from pathlib import Path

import pytest

from cartpole_lab.agents.presets import (
    NOT_MEASURED,
    Preset,
    description_numbers,
    description_problems,
    load_presets,
)

CHECKOUT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sorted(load_presets()))
def test_shipped_description_quotes_its_report(name):
    preset = load_presets()[name]
    assert description_problems(preset, CHECKOUT) == []


def test_the_stable_description_says_it_does_not_stay_solved():
    stable = load_presets()["stable"]
    assert stable.report == "report/stability"
    assert "does not stay solved" in stable.description and "stays solved." not in stable.description
    # its stability and last checkpoint are the ones its report's headline row gives
    digest = json.loads((CHECKOUT / stable.report / "report.json").read_text())
    [row] = [r for r in digest["headline"] if r["method"] == "stable"]
    numbers = description_numbers(stable.description)
    assert f"{row['stability']:.2f}" in numbers and f"{row['final_last']:.1f}" in numbers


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
    ok = Preset("p", "at 475 in 10,607 steps (10/10), stability 0.42, last 296.2", "s", report="report/s")
    assert description_problems(ok, tmp_path) == []
    wrong = Preset("p", "stability 0.78, last 296.2, 10,607 steps", "s", report="report/s")
    assert description_problems(wrong, tmp_path) == ["p: 0.78 is not a number of report/s"]
    # the precision written is the precision checked: 296.24 is 296.2 and 296, never 296.3
    assert description_problems(Preset("p", "296 and 296.3", "s", report="report/s"), tmp_path) == [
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
