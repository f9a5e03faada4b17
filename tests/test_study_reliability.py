"""Reliability of the runner: records are verified, runs are claimed, workers die with the driver."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cartpole_lab.cli import main
from cartpole_lab.study import RunStatus, load_study, plan, run_study, store
from cartpole_lab.study.runner import BrokenRecordsError
from tests.study_helpers import MINI, write_study

ROOT = Path(__file__).resolve().parent.parent

CONTROLLERS = """
name = "ctl"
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


@pytest.fixture
def done_study(tmp_path: Path) -> tuple[Path, Path]:
    study = write_study(tmp_path, CONTROLLERS, name="ctl")
    runs_dir = tmp_path / "runs"
    result = run_study(load_study(study, allow_import=True), runs_dir=runs_dir, jobs=1)
    assert len(result.completed) == 2
    return study, runs_dir


def _first_run(study: Path, runs_dir: Path) -> Path:
    runs, _ = plan(load_study(study, allow_import=True), runs_dir)
    return runs_dir / "ctl" / runs[0].run_id


@pytest.mark.slow
def test_the_completion_marker_checksums_what_it_vouches_for(done_study: tuple[Path, Path]) -> None:
    study, runs_dir = done_study
    run_dir = _first_run(study, runs_dir)
    summary = json.loads((run_dir / store.SUMMARY).read_text())
    assert set(summary["checksums"]) == {"config.json", "episodes.csv", "final.csv"} | (
        {"evaluations.csv"} if (run_dir / "evaluations.csv").exists() else set()
    )
    assert store.verify_run(run_dir) == []
    assert summary["final"]  # the report's keys are still there


@pytest.mark.slow
@pytest.mark.parametrize(
    "damage",
    ["garbage", "empty-object", "deleted-final", "changed-config", "changed-final"],
)
def test_damaged_records_are_reported_and_redone(done_study: tuple[Path, Path], damage: str) -> None:
    study, runs_dir = done_study
    run_dir = _first_run(study, runs_dir)
    if damage == "garbage":
        (run_dir / store.SUMMARY).write_text("garbage{{{")
    elif damage == "empty-object":
        (run_dir / store.SUMMARY).write_text("{}")
    elif damage == "deleted-final":
        (run_dir / store.FINAL).unlink()
    elif damage == "changed-config":
        config = json.loads((run_dir / store.CONFIG).read_text())
        config["seed"] = 99
        (run_dir / store.CONFIG).write_text(json.dumps(config))
    else:
        (run_dir / store.FINAL).write_text((run_dir / store.FINAL).read_text().replace("500.0", "499.0", 1))
    spec = load_study(study, allow_import=True)
    _, status = plan(spec, runs_dir)
    assert status[run_dir.name] is RunStatus.BROKEN
    problems = store.verify_run(run_dir)
    assert problems and str(run_dir) in problems[0]
    with pytest.raises(BrokenRecordsError, match=run_dir.name):
        run_study(spec, runs_dir=runs_dir, jobs=1, redo_broken=False)
    result = run_study(spec, runs_dir=runs_dir, jobs=1)
    assert list(result.broken) == [run_dir.name] and result.completed == [run_dir.name]
    assert len(result.skipped) == 1
    assert plan(spec, runs_dir)[1][run_dir.name] is RunStatus.COMPLETE


@pytest.mark.slow
def test_study_status_names_the_broken_file(done_study: tuple[Path, Path], capsys) -> None:
    study, runs_dir = done_study
    run_dir = _first_run(study, runs_dir)
    (run_dir / store.SUMMARY).write_text("garbage{{{")
    assert main(["study", "status", "--allow-import", str(study), "--runs-dir", str(runs_dir)]) == 0
    out = capsys.readouterr().out
    assert "1 broken" in out and f"{run_dir / store.SUMMARY}: unreadable" in out
    code = main(
        [
            "study",
            "run",
            "--allow-import",
            str(study),
            "--runs-dir",
            str(runs_dir),
            "--no-redo",
            "--no-report",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "do not verify" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_a_claimed_run_is_not_claimed_twice(tmp_path: Path) -> None:
    first = store.RunClaim.try_take(tmp_path, "run-a")
    assert first is not None
    code = (
        "import sys; from pathlib import Path; from cartpole_lab.study.store import RunClaim; "
        "c = RunClaim.try_take(Path(sys.argv[1]), 'run-a'); c and c.release(); "
        "sys.exit(0 if c is None else 1)"
    )
    held = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=ROOT, timeout=120)
    assert held.returncode == 0  # another process sees the claim
    first.release()
    free = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=ROOT, timeout=120)
    assert free.returncode == 1
    assert not (tmp_path / store.CLAIMS_DIR).exists()  # the last release leaves nothing behind


def _cli(study: Path, runs_dir: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [
        sys.executable,
        "-m",
        "cartpole_lab.cli",
        "study",
        "run",
        str(study),
        "--allow-import",
        "--jobs",
        "1",
    ]
    cmd += ["--runs-dir", str(runs_dir), "--no-progress", "--no-report", *extra]
    return subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=env,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _slow(seeds: int, marker: Path | None = None, sleep: float = 1.0) -> str:
    extra = f"\nsleep = {sleep}" + (f'\nstarted_marker = "{marker}"' if marker else "")
    return MINI.replace("seeds = 2", f"seeds = {seeds}").replace(
        'trainer = "tests.study_plugins:RANDOM_SEARCH"',
        f'trainer = "tests.study_plugins:RANDOM_SEARCH"{extra}',
    )


@pytest.mark.slow
def test_two_runners_on_one_study_share_the_runs(tmp_path: Path) -> None:
    study = write_study(tmp_path, _slow(3, sleep=1.5))
    runs_dir = tmp_path / "runs"
    procs = [_cli(study, runs_dir), _cli(study, runs_dir)]
    outputs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs
    done = [
        {line.split()[1].rstrip(":") for line in out.splitlines() if line.startswith("done ")}
        for out, _ in outputs
    ]
    runs, status = plan(load_study(study, allow_import=True), runs_dir)
    assert not done[0] & done[1]  # no run was executed twice
    assert done[0] | done[1] == {r.run_id for r in runs}
    assert all(s is RunStatus.COMPLETE for s in status.values())


def _session_pids(sid: int) -> set[int]:
    pids = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[3]) == sid and fields[0] != "Z":  # fields[3]: session id; Z: zombie
            pids.add(int(entry.name))
    return pids


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["sigkill", "sigterm"])
def test_workers_die_with_their_driver(tmp_path: Path, sig: signal.Signals) -> None:
    marker = tmp_path / "started"
    study = write_study(tmp_path, _slow(1, marker, sleep=30.0))
    proc = _cli(study, tmp_path / "runs")
    try:
        deadline = time.monotonic() + 120
        while not marker.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the agent run never started"
            time.sleep(0.05)
        assert len(_session_pids(proc.pid)) >= 2  # the driver and at least one worker
        os.kill(proc.pid, sig)  # the driver alone, not its process group
        _, err = proc.communicate(timeout=60)
        if sig is signal.SIGTERM:
            lines = err.strip().splitlines()
            assert proc.returncode == 143 and lines[0] == "cartpole-lab: terminated", err
            # known: multiprocessing's resource tracker may warn about the pool's semaphores after
            # the driver's fast exit (cli._exit_now); nothing else may follow the one line
            extra = [
                line for line in lines[1:] if "resource_tracker" not in line and "warnings.warn" not in line
            ]
            assert extra == [], err
        deadline = time.monotonic() + 10
        while _session_pids(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _session_pids(proc.pid), "worker processes outlived the driver"
    finally:
        for pid in _session_pids(proc.pid):
            os.kill(pid, signal.SIGKILL)


def test_a_huge_study_is_refused_not_expanded(tmp_path: Path, capsys) -> None:
    study = write_study(tmp_path, CONTROLLERS.replace("seeds = 2", "seeds = 100000000"), name="ctl")
    start = time.monotonic()
    assert main(["study", "check", "--allow-import", str(study)]) == 2
    assert main(["study", "list", "--studies-dir", str(tmp_path), "--runs-dir", str(tmp_path)]) == 0
    assert time.monotonic() - start < 30
    captured = capsys.readouterr()
    assert "at most 10000 seeds" in captured.err and "INVALID" in captured.out


def test_an_unusable_runs_dir_is_one_line(tmp_path: Path, capsys) -> None:
    study = write_study(tmp_path, CONTROLLERS, name="ctl")
    (tmp_path / "file").write_text("")
    code = main(
        ["study", "run", "--allow-import", str(study), "--runs-dir", str(tmp_path / "file"), "--no-report"]
    )
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "not a directory" in err


@pytest.mark.slow
def test_a_runner_waits_for_a_held_run_and_takes_it_over_when_its_holder_dies(
    done_study: tuple[Path, Path],
) -> None:
    study, runs_dir = done_study
    run_dir = _first_run(study, runs_dir)
    (run_dir / store.SUMMARY).unlink()  # to be redone, but another process holds it for a while
    code = (
        "import sys, time; from pathlib import Path; from cartpole_lab.study.store import RunClaim; "
        "c = RunClaim.try_take(Path(sys.argv[1]), sys.argv[2]); print('held', flush=True); time.sleep(2)"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code, str(run_dir.parent), run_dir.name],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        start = time.monotonic()
        result = run_study(load_study(study, allow_import=True), runs_dir=runs_dir, jobs=1)
        assert time.monotonic() - start > 1.0  # it waited for the holder
        assert result.completed == [run_dir.name]  # and then ran it, the holder having died
    finally:
        holder.wait(timeout=60)
