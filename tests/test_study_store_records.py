"""Records that cannot be forged unnoticed, judged by one function for status, resume and report.

The forgeries are the ones issue 27's hostile trial made: a valid-JSON edit of a summary's mean
return (trusted by ``study status`` and kept on resume), an edited ``final.csv`` with its checksum
recomputed (trusted), and ``report`` building on runs that ``status`` calls broken.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from cartpole_lab.cli import main
from cartpole_lab.report import load_study_records
from cartpole_lab.study import RunStatus, load_study, plan, run_study, store

STUDY = """
name = "rec"
seeds = 2
[evaluation]
final_episodes = 100
[[methods]]
name = "lqr"
kind = "controller"
policy = "lqr"
[[variants]]
name = "nominal"
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A study run once; each test copies its records (never edits these)."""
    root = tmp_path_factory.mktemp("records")
    study = root / "rec.toml"
    study.write_text(STUDY)
    result = run_study(load_study(study), runs_dir=root / "runs", jobs=1)
    assert len(result.completed) == 2 and not result.failed
    return study, root / "runs"


@pytest.fixture
def runs(recorded: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path, Path]:
    study, source = recorded
    copy = tmp_path / "runs"
    shutil.copytree(source, copy)
    first = sorted(p for p in (copy / "rec").iterdir() if p.is_dir() and not p.name.startswith("."))[0]
    return study, copy, first


def _edit_summary(run_dir: Path, change: Callable[[dict[str, Any]], object]) -> None:
    summary = json.loads((run_dir / store.SUMMARY).read_text())
    change(summary)
    (run_dir / store.SUMMARY).write_text(json.dumps(summary, indent=2))


def _status(study: Path, runs_dir: Path, run_dir: Path) -> RunStatus:
    return plan(load_study(study), runs_dir)[1][run_dir.name]


@pytest.mark.slow
def test_the_summary_is_covered_by_its_record_checksum(runs: tuple[Path, Path, Path]) -> None:
    study, runs_dir, run_dir = runs
    summary = json.loads((run_dir / store.SUMMARY).read_text())
    assert summary[store.RECORD_CHECKSUM] == store.record_checksum(summary)
    assert not store.is_legacy_record(run_dir) and store.verify_run(run_dir) == []

    def forge(s: dict[str, Any]) -> None:
        s["training_note"] = "edited"  # any key, even one nothing reads

    _edit_summary(run_dir, forge)
    assert store.verify_run(run_dir) == [
        f"{run_dir / store.SUMMARY}: changed since the run completed (its record SHA-256 differs)"
    ]
    assert _status(study, runs_dir, run_dir) is RunStatus.BROKEN


@pytest.mark.slow
def test_a_forged_mean_return_is_broken_for_status_resume_and_report(
    runs: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    study, runs_dir, run_dir = runs
    true_mean = json.loads((run_dir / store.SUMMARY).read_text())["final"]["variant"]["mean_return"]

    def forge(s: dict[str, Any]) -> None:  # 500 -> 123, and every hash recomputed but final.csv's agreement
        s["final"]["variant"]["mean_return"] = 123.0
        s[store.RECORD_CHECKSUM] = store.record_checksum(s)

    _edit_summary(run_dir, forge)
    problems = store.verify_run(run_dir)
    assert len(problems) == 1 and "final.variant.mean_return 123 disagrees with final.csv" in problems[0]
    assert _status(study, runs_dir, run_dir) is RunStatus.BROKEN
    assert main(["study", "status", str(study), "--runs-dir", str(runs_dir)]) == 0
    assert "BROKEN" in capsys.readouterr().out

    # the text only (no figures: nothing here reads them); --out stays last (``elsewhere`` below)
    report = ["report", str(study), "--runs-dir", str(runs_dir), "--no-figures"]
    report += ["--out", str(tmp_path / "report")]
    assert main(report) == 2
    err = capsys.readouterr().err
    assert "1 run(s) have records that do not verify" in err and run_dir.name in err
    assert not (tmp_path / "report").exists()
    assert main([*report, "--allow-broken"]) == 0
    out = capsys.readouterr().out
    assert f"BROKEN (left out, marked in the report): {run_dir.name}" in out
    index = (tmp_path / "report" / "rec" / "index.md").read_text()
    assert "BROKEN" in index and run_dir.name in index
    digest = json.loads((tmp_path / "report" / "rec" / "report.json").read_text())
    assert digest["runs"]["broken"] == 1 and digest["runs"]["complete"] == 1
    records = load_study_records("rec", runs_dir)
    assert [r.run_id for r in records.broken] == [run_dir.name] and len(records.complete) == 1

    result = run_study(load_study(study), runs_dir=runs_dir, jobs=1)  # resume redoes the forged run
    assert list(result.broken) == [run_dir.name] and result.completed == [run_dir.name]
    summary = json.loads((run_dir / store.SUMMARY).read_text())
    assert summary["final"]["variant"]["mean_return"] == true_mean
    assert main(report) == 0  # a report it made itself is rebuilt in place
    capsys.readouterr()
    foreign = tmp_path / "foreign" / "rec"
    foreign.mkdir(parents=True)
    (foreign / "notes.txt").write_text("mine\n")
    elsewhere = [*report[:-1], str(tmp_path / "foreign")]
    assert main(elsewhere) == 2
    assert "rec: exists and is not empty; give --force" in capsys.readouterr().err
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]


@pytest.mark.slow
def test_an_edited_final_csv_with_its_checksum_recomputed_is_broken(runs: tuple[Path, Path, Path]) -> None:
    study, runs_dir, run_dir = runs
    path = run_dir / store.FINAL
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    rows[0]["return"] = "1.0"
    path.write_bytes(store.csv_bytes(rows, store.FINAL_COLUMNS))

    def recompute_file_checksum(s: dict[str, Any]) -> None:
        s["checksums"][store.FINAL] = store.sha256_hex(path.read_bytes())

    _edit_summary(run_dir, recompute_file_checksum)
    problems = store.verify_run(run_dir)
    assert any("record SHA-256 differs" in p for p in problems), problems
    _edit_summary(run_dir, lambda s: s.update({store.RECORD_CHECKSUM: store.record_checksum(s)}))
    problems = store.verify_run(run_dir)  # every hash recomputed: final.csv no longer bears it out
    assert len(problems) == 1 and "disagrees with final.csv" in problems[0], problems
    assert _status(study, runs_dir, run_dir) is RunStatus.BROKEN


@pytest.mark.slow
def test_legacy_records_without_the_record_checksum_still_load(
    runs: tuple[Path, Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    study, runs_dir, run_dir = runs
    _edit_summary(run_dir, lambda s: s.pop(store.RECORD_CHECKSUM))  # as main wrote them before
    assert store.is_legacy_record(run_dir) and store.verify_run(run_dir) == []
    assert _status(study, runs_dir, run_dir) is RunStatus.COMPLETE
    assert load_study_records("rec", runs_dir).complete[0].run_id == run_dir.name
    assert main(["study", "status", str(study), "--runs-dir", str(runs_dir)]) == 0
    assert "1 done run(s) have legacy records" in capsys.readouterr().out
    (run_dir / store.EPISODES).write_text("forged\n")  # a legacy run's files are still checksummed
    assert _status(study, runs_dir, run_dir) is RunStatus.BROKEN


@pytest.mark.slow
def test_comparable_records_ignore_the_record_checksum(runs: tuple[Path, Path, Path]) -> None:
    _, runs_dir, run_dir = runs
    before = store.comparable_records(runs_dir / "rec")
    _edit_summary(run_dir, lambda s: s.pop(store.RECORD_CHECKSUM))
    assert store.comparable_records(runs_dir / "rec") == before  # legacy and new records compare equal


def test_seal_run_checksums_records_written_by_hand(tmp_path: Path) -> None:
    run_dir = tmp_path / "m-v-s0-00000000"
    run_dir.mkdir()
    (run_dir / store.CONFIG).write_text(json.dumps({"method": "m", "seed": 0}))
    (run_dir / store.FINAL).write_text("condition,checkpoint,return\nvariant,last,5.0\nvariant,last,7.0\n")
    sealed = store.seal_run(run_dir, {"final": {"variant": {"mean_return": 6.0}}})
    assert sealed["status"] == "complete" and set(sealed["checksums"]) == {store.CONFIG, store.FINAL}
    assert store.verify_run(run_dir) == []
    store.seal_run(run_dir, {"final": {"variant": {"mean_return": 6.5}}})
    assert "disagrees" in store.verify_run(run_dir)[0]


def test_commit_run_refuses_a_directory_that_is_not_a_run_id(tmp_path: Path) -> None:
    outcome = store.RunOutcome("x", {}, summary={})
    with pytest.raises(ValueError, match=r"run id '\.\.'"):
        store.commit_run(tmp_path / "a" / "..", outcome)
    assert tmp_path.is_dir()
