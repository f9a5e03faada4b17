"""benchmarks/RESULTS.md: each section names its commit; study sections are the reports' own."""

import importlib.util
import re
import shlex
from pathlib import Path

import pytest

from cartpole_lab.report import build_report
from tests.report_synthetic import STUDY, write_synthetic_study

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "RESULTS.md"
COMMIT = re.compile(r"\b[0-9a-f]{7,40}\b")


def _study_results():
    spec = importlib.util.spec_from_file_location("study_results", ROOT / "benchmarks" / "study_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sections():
    lines = RESULTS.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if line.startswith(("## ", "### ")):
            yield line, next(x for x in lines[i + 1 :] if x.strip())


@pytest.mark.parametrize("heading,first", list(_sections()), ids=lambda x: x[:40])
def test_every_section_names_its_commit_and_command(heading, first):
    assert COMMIT.search(heading) or COMMIT.search(first), heading
    assert "Command" in first or "Measured with" in first, heading


def _study_commands():
    for line in RESULTS.read_text(encoding="utf-8").splitlines():
        m = re.match(r"Command: `(python benchmarks/study_results\.py [^`]*)`", line)
        if m:
            yield m.group(1), line


@pytest.mark.parametrize("command,line", list(_study_commands()), ids=lambda x: x[:60])
def test_study_sections_are_what_the_script_writes_from_the_committed_report(command, line, monkeypatch):
    sr = _study_results()
    args = shlex.split(command)[2:]
    study = args[0]
    reference = args[args.index("--reference") + 1] if "--reference" in args else None
    monkeypatch.chdir(ROOT)  # the script runs from the checkout and names report/NAME as such
    assert sr.provenance_line(Path("report") / study, command) == line
    assert sr.table(Path("report") / study, reference) in RESULTS.read_text(encoding="utf-8")


@pytest.mark.slow
def test_a_study_section_names_the_report_and_records_commits(tmp_path):
    sr = _study_results()
    write_synthetic_study(tmp_path / "runs")
    built = build_report(STUDY, tmp_path / "runs", tmp_path / "report", figures=False)
    text = sr.section(built.directory, "ddqn", "python benchmarks/study_results.py synth --reference ddqn")
    first = text.splitlines()[2]
    assert first.startswith("Command: `python benchmarks/study_results.py synth --reference ddqn`")
    assert "report built at code_version `" in first and "records_code_version `not recorded`" in first
    assert "| ddqn-hc | 5/5 |" in text and "ratio to ddqn" in text
