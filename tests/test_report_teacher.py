"""The "who wins on each plant" table and issue 14's moonshot, on synthetic run records.

Study ``teach``: plants ``fail`` / ``fail2`` / ``hold`` with the controller ``lqr`` (the teacher),
plain ``ddqn`` and the LQR-taught ``hyb`` trained on each, and ``dr`` (domain randomised) trained
on variant ``rand`` (no teacher there), evaluated under conditions named like the plants. Every
final episode of seed ``s`` returns ``value + s``; learners' best checkpoint is ``best + s``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab.report import build_report, load_study_records
from cartpole_lab.report.analysis import analyse
from cartpole_lab.report.stats import iqm
from cartpole_lab.report.teacher import moonshot, teacher_rows
from cartpole_lab.study.records import EPISODE_COLUMNS, EVALUATION_COLUMNS, FINAL_COLUMNS
from tests.report_synthetic import write_synthetic_study

STUDY = "teach"
PREFILL = 10
DEMO_STEPS = {"fail": 300, "fail2": 170, "hold": 5000}
"""Teacher steps before the first own step of ``hyb`` (prefill of PREFILL episodes)."""

# (last, best) per method and plant; controllers: (final, None)
VALUES = {
    "lqr": {"fail": (100.0, None), "fail2": (200.0, None), "hold": (490.0, None)},
    "ddqn": {"fail": (40.0, 50.0), "fail2": (240.0, 250.0), "hold": (300.0, 320.0)},
    "hyb": {"fail": (380.0, 400.0), "fail2": (140.0, 150.0), "hold": (470.0, 480.0)},
}
DR = {"fail": 450.0, "fail2": 210.0, "hold": 100.0}
"""Last checkpoint of ``dr`` under each plant's condition."""


def _csv(path: Path, header: list[str], rows: list[list[object]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def _run(root: Path, method: str, variant: str, seed: int, config: dict, finals: dict, demo: int = 0) -> str:
    """One run directory: ``finals`` maps (condition, checkpoint) to the value of every episode."""
    run_id = f"{method}-{variant}-s{seed}-abcd{seed:04d}"
    d = root / run_id
    d.mkdir(parents=True)
    (d / "config.json").write_text(
        json.dumps({"schema": 1, "method": method, "variant": variant, "seed": seed, **config})
    )
    agent = config["kind"] == "agent"
    ep = [[i + 1, demo + 100 * (i + 1), 100.0, 100, False, False, 0.1, 0.5, 0.0, demo] for i in range(20)]
    _csv(d / "episodes.csv", [*EPISODE_COLUMNS, "teacher_steps"], ep if agent else [])
    ev = [
        [k, 10 * k, demo + 1000 * k, 10, 2_000_000, 100.0, 0.0, 100.0, 100.0, 100.0, demo, 0.0]
        for k in range(3)
    ]
    _csv(d / "evaluations.csv", list(EVALUATION_COLUMNS), ev if agent else [])
    rows = []
    for (cond, checkpoint), value in finals.items():
        rows += [[cond, checkpoint, k, 1000 + k, value + seed, int(value), True, False] for k in range(100)]
    _csv(d / "final.csv", list(FINAL_COLUMNS), rows)
    (d / "summary.json").write_text(json.dumps({"status": "complete"}))
    return run_id


def write_teacher_study(runs_dir: Path, values: dict = VALUES, seeds: int = 10) -> Path:
    root = Path(runs_dir) / STUDY
    ids = []
    configs = {
        "lqr": {"kind": "controller", "policy": "lqr", "options": {}},
        "ddqn": {"kind": "agent", "trainer": "ddqn", "options": {}},
        "hyb": {
            "kind": "agent",
            "trainer": "ddqn",
            "options": {"teacher": "lqr", "prefill_episodes": PREFILL},
        },
    }
    for method, plants in values.items():
        for plant, (last, best) in plants.items():
            for s in range(seeds):
                finals = {("variant", "last"): last}
                if best is not None:
                    finals[("variant", "best")] = best
                demo = DEMO_STEPS[plant] if method == "hyb" else 0
                ids.append(_run(root, method, plant, s, configs[method], finals, demo))
    for s in range(seeds):
        finals = {("variant", "last"): 300.0, ("variant", "best"): 320.0}
        finals.update({(plant, "last"): v for plant, v in DR.items()})
        ids.append(_run(root, "dr", "rand", s, configs["ddqn"], finals))
    (root / "study.json").write_text(json.dumps({"schema": 1, "study": STUDY, "runs": ids}))
    return root


def _rows(tmp_path: Path, values: dict = VALUES, seeds: int = 10) -> list[dict]:
    write_teacher_study(tmp_path / "runs", values, seeds)
    return teacher_rows(analyse(load_study_records(STUDY, tmp_path / "runs")))


def _row(rows: list[dict], variant: str, method: str) -> dict:
    [r] = [r for r in rows if r["variant"] == variant and r["method"] == method]
    return r


def test_who_wins_table_scores_each_method_on_each_plant(tmp_path):
    rows = _rows(tmp_path)
    # only the plants with the teacher; the randomised learner appears on each, trained on "rand"
    assert sorted({r["variant"] for r in rows}) == ["fail", "fail2", "hold"]
    expect = iqm(np.arange(10.0))
    fail = {r["method"]: r for r in rows if r["variant"] == "fail"}
    assert list(fail) == ["lqr", "ddqn", "hyb", "dr"]
    assert fail["lqr"]["role"] == "teacher" and fail["lqr"]["teacher_mean"] == pytest.approx(104.5)
    assert fail["hyb"]["score_iqm"] == pytest.approx(400 + expect)  # best checkpoint
    assert fail["hyb"]["last_iqm"] == pytest.approx(380 + expect)
    assert fail["hyb"]["margin"] == pytest.approx(300.0) and fail["hyb"]["taught"]
    assert fail["dr"]["trained_on"] == "rand" and fail["dr"]["score_iqm"] == pytest.approx(450 + expect)
    assert fail["dr"]["final_episodes"] == 100 and not fail["dr"]["taught"]
    assert [m for m, r in fail.items() if r["winner"]] == ["dr"]
    # every run of hyb beats every run of the teacher: P = 1 with a degenerate interval
    assert fail["hyb"]["p_improvement"] == 1.0 and fail["hyb"]["p_improvement_ci_low"] == 1.0
    assert fail["hyb"]["verdict"] == "held" and fail["ddqn"]["verdict"] == "did not hold"
    assert fail["hyb"]["demo_length"] == pytest.approx(DEMO_STEPS["fail"] / PREFILL)
    assert np.isnan(fail["ddqn"]["demo_length"])
    hold = {r["method"]: r for r in rows if r["variant"] == "hold"}
    assert [m for m, r in hold.items() if r["winner"]] == ["lqr"]
    assert hold["hyb"]["margin"] == pytest.approx(-10.0)


def test_moonshot_not_met_says_why(tmp_path):
    rows = _rows(tmp_path)
    answer = moonshot(rows)
    assert answer.plants == ["fail", "fail2"]  # hold's teacher mean is 494.5
    assert answer.won == {"fail": "hyb"} and not answer.met
    # plain ddqn beats the teacher on fail2, but it is not taught by it
    why = answer.reasons["fail2"]
    assert "hyb" in why and "17.0 steps" in why and "2,170 env steps" in why and "not met" in answer.text


def test_moonshot_met_on_two_plants_and_needs_the_protocol(tmp_path):
    values = {m: dict(v) for m, v in VALUES.items()}
    values["hyb"]["fail2"] = (260.0, 270.0)
    answer = moonshot(_rows(tmp_path, values))
    assert answer.won == {"fail": "hyb", "fail2": "hyb"} and answer.met and "**met**" in answer.text
    few = moonshot(_rows(tmp_path / "few", values, seeds=5))
    assert few.won == {"fail": "hyb", "fail2": "hyb"} and not few.met and "protocol" in few.text


def test_report_has_the_section_only_with_a_teacher(tmp_path):
    write_teacher_study(tmp_path / "runs")
    report = build_report(STUDY, tmp_path / "runs", tmp_path / "report")
    text = report.markdown.read_text()
    assert "## Who wins on each plant" in text and "The moonshot (issue 14)" in text
    assert "fail2: no taught learner beats the teacher" in text
    assert (report.directory / "tables" / "who_wins.csv").exists()
    digest = json.loads((report.directory / "report.json").read_text())
    assert digest["moonshot"]["won"] == {"fail": "hyb"} and digest["moonshot"]["met"] is False
    # the synthetic seed-report study: its hybrid's teacher (hill climbing) is no controller method
    write_synthetic_study(tmp_path / "runs2")
    other = build_report("synth", tmp_path / "runs2", tmp_path / "report2")
    assert "Who wins" not in other.markdown.read_text() and "moonshot" not in json.loads(
        (other.directory / "report.json").read_text()
    )
