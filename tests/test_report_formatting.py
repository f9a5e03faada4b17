"""One formatting module (report/formatting.py), one provenance module (cartpole_lab/provenance.py)
and the report laid out one section at a time (report/layout.py)."""

import math
import subprocess

import pytest

from cartpole_lab.provenance import code_version, head_commit
from cartpole_lab.report import build_report
from cartpole_lab.report.formatting import (
    format_amount,
    format_ci,
    format_interval,
    format_number,
    format_p_value,
    format_probability,
    format_steps,
    format_value,
    format_worst_seed,
)
from cartpole_lab.report.layout import SECTIONS, ReportContext
from tests.report_synthetic import STUDY, write_synthetic_study


def test_numbers_read_as_before():
    assert format_value(1234.56) == "1,234.6" and format_value(math.nan) == "n/a"
    assert format_value(math.inf) == "never" and format_value(None) == "" and format_value(3) == "3"
    assert (
        format_number(15000.0) == "15,000" and format_number(0.95) == "0.95" and format_number(None) == "n/a"
    )
    assert format_number(-math.inf) == "none" and format_number(123.45) == "123.5"
    assert format_interval(1234.5, 1000.0, 1500.0) == "1,234.5 [1,000.0, 1,500.0]"
    assert format_interval(1234.5, 1000.0, 1500.0, thousands=False) == "1234.5 [1000.0, 1500.0]"
    assert format_interval(0.5, math.nan, 1.0, 2) == "0.50" and format_interval(math.nan, 0, 1) == "n/a"
    row = {"x": 0.25, "x_ci_low": 0.1, "x_ci_high": 0.4}
    assert format_ci(row, "x", 1, 100.0) == "25.0 [10.0, 40.0]" and format_ci({}, "x") == "n/a"
    assert format_probability(row, "x") == "0.25 [0.10, 0.40]" and format_probability({}, "x") == "n/a"
    steps = {"s": 5000.0, "s_ci_low": 4000.0, "s_ci_high": math.inf}
    assert format_steps(steps, "s") == "5,000 [4,000, not reached]"
    assert format_steps({"s": math.inf, "s_ci_low": math.inf, "s_ci_high": math.inf}, "s") == "not reached"
    assert format_p_value(0.0001) == "< 0.001" and format_p_value(0.01234) == "0.0123"
    assert format_p_value(math.nan) == "—"
    assert format_amount(12345.6) == "12,346" and format_amount(12.34, " s") == "12.3 s"
    assert format_amount(math.inf) == "not reached" and format_worst_seed(math.inf, 0) == "not every seed"


def test_the_runner_and_the_report_ask_git_through_one_module(tmp_path):
    assert head_commit(tmp_path) is None and code_version(tmp_path) == "unknown"

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "cartpole_lab").mkdir()
    (tmp_path / "cartpole_lab" / "code.py").write_text("x = 1\n")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    (tmp_path / "cartpole_lab" / "code.py").write_text("x = 2\n")
    commit = head_commit(tmp_path)
    assert commit is not None and len(commit) == 40  # the manifest's git_commit: never "+dirty"
    assert code_version(tmp_path) == commit + "+dirty"  # the report's code_version says so


@pytest.mark.slow
def test_the_report_is_its_sections_in_order(tmp_path):
    write_synthetic_study(tmp_path / "runs")
    built = build_report(STUDY, tmp_path / "runs", tmp_path / "report", figures=False)
    text = built.markdown.read_text()
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    order = [
        "## Runs that did not complete",
        "## Targets",
        "## Headline",
        "## Cost",
        "## Who wins on each plant",
        "## Claims of the project report",
        "## Our questions",
        "## Figures",
        "## Tables",
        "## Study spec",
    ]
    assert set(headings) <= set(order) and headings == [h for h in order if h in headings]
    assert {
        "## Runs that did not complete",
        "## Headline",
        "## Claims of the project report",
        "## Figures",
    } <= set(headings)
    assert "## Study spec" not in headings  # built by name: no spec text, no section
    assert [section.__name__ for section in SECTIONS][:3] == [
        "header_section",
        "failed_runs_section",
        "targets_section",
    ]
    assert all(callable(section) for section in SECTIONS) and ReportContext.__dataclass_fields__.keys() >= {
        "analysis",
        "spec",
        "figures",
        "provenance",
    }
