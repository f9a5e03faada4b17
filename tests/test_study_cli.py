"""``cartpole-lab study run|status|list|check``."""

from __future__ import annotations

from pathlib import Path

import pytest

from cartpole_lab.cli import main
from tests.study_helpers import write_study

STUDY = """
name = "clistudy"
seeds = 1
[evaluation]
final_episodes = 100
[[methods]]
name = "lqr"
kind = "controller"
policy = "lqr"
[[methods]]
name = "crash"
kind = "agent"
trainer = "tests.study_plugins:RANDOM_SEARCH"
fail_at = 1
training = { episodes = 2 }
[[variants]]
name = "nominal"
[quick]
evaluation = { final_episodes = 5 }
"""


@pytest.mark.slow
def test_run_status_list_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    studies = tmp_path / "studies"
    studies.mkdir()
    write_study(studies, STUDY, "clistudy")
    write_study(
        studies,
        STUDY.replace('policy = "lqr"', 'policy = "mpc-not-yet"').replace("clistudy", "later"),
        "later",
    )
    (studies / "broken.toml").write_text('name = "broken"\nseeds = "x"\n')
    common = ["--studies-dir", str(studies), "--runs-dir", str(tmp_path / "runs")]

    assert main(["study", "status", "--allow-import", "clistudy", *common]) == 0
    out = capsys.readouterr().out
    assert "2 runs: 0 done, 0 failed, 0 incomplete, 2 missing" in out

    assert (
        main(
            ["study", "run", "--allow-import", "clistudy", "--quick", "--jobs", "1", "--no-progress", *common]
        )
        == 1
    )
    out = capsys.readouterr().out
    assert "1 run(s) done, 0 already complete, 1 failed" in out
    assert "RuntimeError: planned failure at episode 1" in out

    assert main(["study", "status", "--allow-import", "clistudy", "--quick", *common]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "2 runs: 1 done, 1 failed, 0 incomplete, 0 missing" in lines[0]
    assert any(
        line.split()[0] == "done" and "lqr-nominal-s0-" in line and "mean return 500.0" in line
        for line in lines
    )
    assert any(line.split()[0] == "FAILED" and "RuntimeError: planned failure" in line for line in lines)

    assert main(["study", "list", "--studies-dir", str(studies), "--runs-dir", str(tmp_path / "runs")]) == 0
    out = capsys.readouterr().out
    assert "broken" in out and "INVALID: seeds: expected a list" in out
    assert "clistudy" in out and "runnable" in out
    assert "later" in out and "not runnable yet: methods[0].policy: unknown controller 'mpc-not-yet'" in out

    assert main(["study", "check", "--allow-import", "clistudy", *common]) == 0
    assert "= 2 runs" in capsys.readouterr().out
    assert main(["study", "run", "--allow-import", "later", *common]) == 2
    assert "methods[0].policy: unknown controller 'mpc-not-yet'" in capsys.readouterr().err
    assert not (tmp_path / "runs" / "later").exists()  # nothing ran
