"""The runner: records, resume, failures, kills, and the same records under any parallelism."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cartpole_lab.study import RunStatus, expand, load_study, plan, run_study, store
from cartpole_lab.study.runner import estimated_cost, make_tasks
from tests.study_helpers import MINI, comparable_records, write_study

ROOT = Path(__file__).resolve().parent.parent


def rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open()))


@pytest.mark.slow
def test_records_layout_and_resume(tmp_path: Path) -> None:
    spec = load_study(write_study(tmp_path), allow_import=True)
    runs_dir = tmp_path / "runs"
    events: list[dict] = []
    result = run_study(spec, runs_dir=runs_dir, jobs=1, on_event=events.append)
    assert len(result.completed) == 4 and not result.failed
    directory = runs_dir / "mini"
    manifest = json.loads((directory / "study.json").read_text())
    assert [r["run_id"] for r in manifest["runs"]] == [r.run_id for r in result.runs]
    agent = next(r for r in result.runs if r.method == "search")
    run_dir = directory / agent.run_id
    assert json.loads((run_dir / "config.json").read_text()) == agent.config
    episodes = rows(run_dir / "episodes.csv")
    assert [int(r["episode"]) for r in episodes] == [1, 2, 3, 4, 5, 6]
    assert int(episodes[-1]["env_steps"]) == sum(int(r["length"]) for r in episodes)
    evaluations = rows(run_dir / "evaluations.csv")
    assert [int(r["train_episode"]) for r in evaluations] == [3, 6]
    # periodic evaluations use the selection episodes, disjoint from the final ones
    assert [int(r["episodes"]) for r in evaluations] == [3, 3] and evaluations[0]["seed"] == "2000000"
    final = rows(run_dir / "final.csv")
    assert len(final) == 100 and {r["condition"] for r in final} == {"variant"}
    assert {r["checkpoint"] for r in final} == {"last"} and final[0]["seed"] == "1000000"
    assert (run_dir / "model" / "weights.json").is_file()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["training"]["episodes"] == 6
    assert summary["final"]["variant"]["episodes"] == 100
    assert summary["final"]["variant"]["mean_return"] == pytest.approx(
        sum(float(r["return"]) for r in final) / 100
    )
    types = {e["type"] for e in events}
    assert {
        "study_started",
        "run_started",
        "episode",
        "evaluation",
        "run_finished",
        "study_finished",
    } <= types

    again = run_study(spec, runs_dir=runs_dir, jobs=1)
    assert again.completed == [] and len(again.skipped) == 4

    # A run directory without summary.json is rerun (from scratch); complete ones are not.
    (run_dir / "summary.json").unlink()
    (run_dir / "leftover.tmp").write_text("half a file")
    assert plan(spec, runs_dir)[1][agent.run_id] is RunStatus.INCOMPLETE
    third = run_study(spec, runs_dir=runs_dir, jobs=1)
    assert third.completed == [agent.run_id] and len(third.skipped) == 3
    assert not (run_dir / "leftover.tmp").exists()
    assert comparable_records(directory)[agent.run_id]["episodes.csv"] == [
        {k: v for k, v in r.items() if k != "wall_seconds"} for r in episodes
    ]

    # A changed hyper-parameter gives the agent's runs new ids: they run, the controller's do not.
    text = MINI.replace(
        'trainer = "tests.study_plugins:RANDOM_SEARCH"',
        'trainer = "tests.study_plugins:RANDOM_SEARCH"\nnoise = 0.25',
    )
    changed = run_study(load_study(write_study(tmp_path, text), allow_import=True), runs_dir=runs_dir, jobs=1)
    assert len(changed.completed) == 2 and all(r.startswith("search-") for r in changed.completed)
    assert len(changed.skipped) == 2 and all(r.startswith("lqr-") for r in changed.skipped)
    assert store.stale_run_dirs(directory, [r.run_id for r in changed.runs]) == sorted(
        r.run_id for r in result.runs if r.method == "search"
    )


def test_a_kill_between_two_files_never_looks_complete(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    spec = load_study(write_study(tmp_path), allow_import=True)
    run = expand(spec)[0]
    outcome = store.RunOutcome(
        run.run_id, run.config, files={"final.csv": b"x\n"}, summary={"status": "complete"}
    )
    real = store.atomic_write_bytes
    written: list[str] = []

    def dies_after_config(path: Path, data: bytes) -> None:
        if written:
            raise KeyboardInterrupt  # the process is killed while writing the second file
        written.append(path.name)
        real(path, data)

    monkeypatch.setattr(store, "atomic_write_bytes", dies_after_config)
    run_dir = tmp_path / "runs" / "mini" / run.run_id
    with pytest.raises(KeyboardInterrupt):
        store.commit_run(run_dir, outcome)
    assert written == ["config.json"]
    assert store.run_status(run_dir) is RunStatus.INCOMPLETE
    assert [p.name for p in run_dir.iterdir()] == ["config.json"]  # no temporary file left either


def _start_cli(study: Path, runs_dir: Path) -> subprocess.Popen:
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
    cmd += ["--runs-dir", str(runs_dir), "--no-progress", "--no-report"]
    return subprocess.Popen(
        cmd,
        env=env,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        # a shell's background job inherits SIGINT ignored: Ctrl-C must reach it as from a terminal
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["ctrl-c", "sigkill"])
def test_killing_the_runner_loses_only_the_run_in_flight(tmp_path: Path, sig: signal.Signals) -> None:
    marker = tmp_path / "started"
    text = MINI.replace("seeds = 2", "seeds = 1").replace(
        'trainer = "tests.study_plugins:RANDOM_SEARCH"',
        f'trainer = "tests.study_plugins:RANDOM_SEARCH"\nstarted_marker = "{marker}"\nsleep = 1.0',
    )
    # a quick run with the larger budget, so that it goes first (longest first) and completes
    text += '[[methods]]\nname = "first"\nkind = "agent"\ntrainer = "tests.study_plugins:RANDOM_SEARCH"\n'
    text += "training = { episodes = 12 }\n"
    study = write_study(tmp_path, text)
    runs_dir = tmp_path / "runs"
    proc = _start_cli(study, runs_dir)
    try:
        deadline = time.monotonic() + 60
        while not marker.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the agent run never started"
            time.sleep(0.05)
        os.killpg(proc.pid, sig)  # the whole process group, as a terminal's Ctrl-C or a kill -9 would
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    spec = load_study(study, allow_import=True)
    runs, status = plan(spec, runs_dir)
    in_flight = marker.read_text()
    complete = [run.run_id for run in runs if status[run.run_id] is RunStatus.COMPLETE]
    for run_id in complete:  # what is marked complete is complete
        assert (runs_dir / "mini" / run_id / "final.csv").is_file()
    # the quick run came first; the run in flight is lost, unless (on a loaded machine) it
    # finished before the signal took effect: then it is complete, nothing is lost, and the run
    # after it (one job: runs go one at a time) may have finished too
    first = next(run.run_id for run in runs if run.method == "first")
    assert first in complete
    if status[in_flight] is not RunStatus.COMPLETE:
        assert complete == [first]
    result = run_study(spec, runs_dir=runs_dir, jobs=1)
    assert sorted(result.completed) == sorted(run.run_id for run in runs if run.run_id not in complete)
    assert len(result.skipped) == len(complete) and not result.failed


@pytest.mark.slow
def test_failed_runs_are_recorded_and_the_study_goes_on(tmp_path: Path) -> None:
    text = (
        MINI.replace("seeds = 2", "seeds = 1")
        + """
[[methods]]
name = "crash"
kind = "agent"
trainer = "tests.study_plugins:RANDOM_SEARCH"
fail_at = 2
[[methods]]
name = "diverge"
kind = "agent"
trainer = "tests.study_plugins:ENSEMBLE"
nan_at = 3
"""
    )
    spec = load_study(write_study(tmp_path, text), allow_import=True)
    runs_dir = tmp_path / "runs"
    result = run_study(spec, runs_dir=runs_dir, jobs=2)
    by_method = {r.method: r.run_id for r in result.runs}
    assert sorted(result.completed) == sorted([by_method["lqr"], by_method["search"]])
    assert set(result.failed) == {by_method["crash"], by_method["diverge"]}
    crash = json.loads((runs_dir / "mini" / by_method["crash"] / "error.json").read_text())
    assert crash["error"]["type"] == "RuntimeError"
    assert crash["error"]["message"] == "planned failure at episode 2"
    assert "planned failure" in crash["error"]["traceback"] and "Traceback" in crash["error"]["traceback"]
    diverge_dir = runs_dir / "mini" / by_method["diverge"]
    diverge = json.loads((diverge_dir / "error.json").read_text())
    assert diverge["error"]["type"] == "TrainingDiverged"
    assert diverge["error"]["message"] == "episode 3: loss is nan"
    assert not (diverge_dir / "summary.json").exists()
    assert [r["episode"] for r in rows(diverge_dir / "episodes.csv")] == ["1", "2", "3"]  # kept for diagnosis
    again = run_study(spec, runs_dir=runs_dir, jobs=1)  # failed runs are retried, complete ones skipped
    assert set(again.failed) == set(result.failed) and len(again.skipped) == 2


@pytest.mark.slow
def test_a_dead_worker_fails_its_runs_and_the_study_goes_on(tmp_path: Path) -> None:
    text = (
        MINI.replace("seeds = 2", "seeds = 1")
        + """
[[methods]]
name = "dies"
kind = "agent"
trainer = "tests.study_plugins:RANDOM_SEARCH"
exit_at = 1
[[methods]]
name = "after"
kind = "controller"
policy = "lqr"
"""
    )
    spec = load_study(write_study(tmp_path, text), allow_import=True)
    result = run_study(spec, runs_dir=tmp_path / "runs", jobs=1)
    by_method = {r.method: r.run_id for r in result.runs}
    assert list(result.failed) == [by_method["dies"]]
    assert result.failed[by_method["dies"]].startswith("BrokenProcessPool: the worker died")
    assert sorted(result.completed) == sorted([by_method["lqr"], by_method["search"], by_method["after"]])


def test_tasks_longest_first_and_split_to_finish_together(tmp_path: Path) -> None:
    ensembles = "".join(
        f"""
[[methods]]
name = "{name}"
kind = "agent"
trainer = "tests.study_plugins:ENSEMBLE"
training = {{ episodes = {episodes} }}
"""
        for name, episodes in (("short", 10), ("long", 30), ("middle", 20))
    )
    spec = load_study(write_study(tmp_path, MINI + ensembles), allow_import=True)
    one = make_tasks(expand(spec), jobs=1)
    assert [(t[0].method, len(t)) for t in one] == [
        ("long", 2),
        ("middle", 2),
        ("short", 2),
        ("search", 1),
        ("search", 1),
        ("lqr", 1),
        ("lqr", 1),
    ]
    # Three ensembles on two workers: the cheapest in halves, so that the tasks pair up.
    two = make_tasks(expand(spec), jobs=2)
    assert [(t[0].method, len(t)) for t in two] == [
        ("long", 2),
        ("middle", 2),
        ("short", 1),
        ("short", 1),
        ("search", 1),
        ("search", 1),
        ("lqr", 1),
        ("lqr", 1),
    ]
    assert sorted(r.run_id for t in two for r in t) == sorted(r.run_id for r in expand(spec))
    assert [estimated_cost(t) for t in two] == sorted((estimated_cost(t) for t in two), reverse=True)


@pytest.mark.slow
def test_same_records_with_jobs_1_and_2(tmp_path: Path) -> None:
    text = (
        MINI
        + """
[[methods]]
name = "together"
kind = "agent"
trainer = "tests.study_plugins:ENSEMBLE"
noise = 0.2
"""
    )
    spec = load_study(write_study(tmp_path, text), allow_import=True)
    assert [len(t) for t in make_tasks(expand(spec), jobs=1)] == [2, 1, 1, 1, 1]  # the ensemble first
    assert [len(t) for t in make_tasks(expand(spec), jobs=2)] == [1, 1, 1, 1, 1, 1]
    one = run_study(spec, runs_dir=tmp_path / "one", jobs=1)
    two = run_study(spec, runs_dir=tmp_path / "two", jobs=2)
    assert len(one.completed) == len(two.completed) == 6
    a, b = comparable_records(tmp_path / "one" / "mini"), comparable_records(tmp_path / "two" / "mini")
    assert a == b


@pytest.mark.slow
def test_best_checkpoint_scored_on_the_final_episodes(tmp_path: Path) -> None:
    text = MINI.replace(
        'trainer = "tests.study_plugins:RANDOM_SEARCH"',
        'trainer = "tests.study_plugins:RANDOM_SEARCH"\nkeep_best = true',
    )
    spec = load_study(write_study(tmp_path, text), allow_import=True)
    result = run_study(spec, runs_dir=tmp_path / "runs", jobs=1)
    assert not result.failed
    agent = next(r for r in result.runs if r.method == "search")
    run_dir = tmp_path / "runs" / "mini" / agent.run_id
    final = rows(run_dir / "final.csv")
    last = [r for r in final if r["checkpoint"] == "last"]
    best = [r for r in final if r["checkpoint"] == "best"]
    assert len(last) == len(best) == 100
    assert [r["seed"] for r in best] == [r["seed"] for r in last]  # the same final episodes
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["final_best"]["variant"]["mean_return"] == pytest.approx(
        sum(float(r["return"]) for r in best) / 100
    )
    # controllers have no best checkpoint
    ctrl = next(r for r in result.runs if r.method == "lqr")
    assert {r["checkpoint"] for r in rows(tmp_path / "runs" / "mini" / ctrl.run_id / "final.csv")} == {"last"}
