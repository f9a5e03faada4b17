"""The "who wins on each plant" table and the beat-the-teacher target, on synthetic run records.

Study ``teach``: plants ``fail`` / ``fail2`` / ``hold`` with the controller ``lqr`` (the teacher),
plain ``ddqn`` and the LQR-taught ``hyb`` trained on each, and ``dr`` (domain randomised) trained
on variant ``rand`` (no teacher there), evaluated under conditions named like the plants. Every
final episode of seed ``s`` returns ``value + s``; learners' best checkpoint is ``best + s``.
Some tests add a second controller ``lqrd`` (``lqr-delay``, no teacher) and a failing plant
``fail3`` without a taught learner.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab.report import build_report, load_study_records
from cartpole_lab.report.analysis import analyse
from cartpole_lab.report.readme import beat_the_teacher_sentence
from cartpole_lab.report.stats import iqm
from cartpole_lab.report.teacher import beat_the_teacher, teacher_rows, win_lines
from cartpole_lab.study import store
from cartpole_lab.study.store import EPISODE_COLUMNS, EVALUATION_COLUMNS, FINAL_COLUMNS
from tests.report_synthetic import write_synthetic_study

STUDY = "teach"
PREFILL = 10
DEMO_STEPS = {"fail": 300, "fail2": 170, "hold": 5000, "fail3": 0}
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
    store.seal_run(d, {"status": "complete"})
    return run_id


def write_teacher_study(runs_dir: Path, values: dict = VALUES, seeds: int = 10) -> Path:
    root = Path(runs_dir) / STUDY
    ids = []
    configs = {
        "lqr": {"kind": "controller", "policy": "lqr", "options": {}},
        "lqrd": {"kind": "controller", "policy": "lqr-delay", "options": {}},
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


@pytest.mark.slow
def test_who_wins_gives_the_last_checkpoint_and_the_comparisons(tmp_path):
    rows = _rows(tmp_path)
    expect = iqm(np.arange(10.0))
    fail = {r["method"]: r for r in rows if r["variant"] == "fail"}
    hyb = fail["hyb"]
    assert hyb["p_improvement_last"] == 1.0 and hyb["verdict_last"] == "held"
    assert hyb["margin_last"] == pytest.approx(280.0) and hyb["final_episodes_last"] == 100
    # beside the untaught learner (plain ddqn on the same plant, not dr trained elsewhere)
    assert hyb["untaught"] == "ddqn"
    assert hyb["untaught_last_iqm"] == pytest.approx(40 + expect)
    assert hyb["untaught_score_iqm"] == pytest.approx(50 + expect)
    assert hyb["p_vs_untaught"] == 1.0 and hyb["p_vs_untaught_last"] == 1.0
    # ... and the best controller (here the teacher, the only controller)
    assert hyb["best_controller"] == "lqr" and hyb["best_controller_iqm"] == pytest.approx(100 + expect)
    assert hyb["p_vs_controller_last"] == 1.0
    assert fail["ddqn"]["untaught"] == "" and np.isnan(fail["ddqn"]["p_vs_untaught"])
    fail2 = {r["method"]: r for r in rows if r["variant"] == "fail2"}
    assert fail2["hyb"]["p_vs_untaught_last"] == 0.0  # ddqn 240 beats hyb 140 on every seed
    assert [m for m, r in fail2.items() if r["winner"]] == ["ddqn"]
    assert [m for m, r in fail2.items() if r["winner_best"]] == ["ddqn"]


@pytest.mark.slow
def test_beat_the_teacher_not_met_says_why(tmp_path):
    rows = _rows(tmp_path)
    answer = beat_the_teacher(rows)
    assert answer.plants == ["fail", "fail2"]  # hold's teacher mean is 494.5
    assert answer.tried == ["fail", "fail2"] and answer.not_tried == []
    assert answer.won_last == {"fail": "hyb"} and answer.won_best == {"fail": "hyb"}
    assert not answer.met_last and not answer.met_best
    # plain ddqn beats the teacher on fail2, but it is not taught by it
    why = answer.reasons["fail2"]
    assert "hyb" in why and "17.0 steps" in why and "2,170 env steps" in why and "not met" in answer.text
    assert "last checkpoint" in why and "on the best checkpoint hyb does not" in why
    assert "on the last checkpoint on 1 of 2 tried (fail: hyb)" in answer.text
    line, best = win_lines(answer)  # the last checkpoint first
    assert best.startswith("fail, best checkpoint: hyb IQM 404.5")
    assert line.startswith("fail, last checkpoint: hyb IQM 384.5 against the teacher lqr's 104.5")
    assert (
        "untaught ddqn IQM 44.5, P(taught better than untaught) = 1.00 [1.00, 1.00] (the teaching helped)"
        in line
    )
    assert "best controller lqr IQM 104.5" in line


@pytest.mark.slow
def test_beat_the_teacher_met_on_two_plants_and_needs_the_protocol(tmp_path):
    values = {m: dict(v) for m, v in VALUES.items()}
    values["hyb"]["fail2"] = (260.0, 270.0)
    answer = beat_the_teacher(_rows(tmp_path, values))
    assert answer.won_last == {"fail": "hyb", "fail2": "hyb"} and answer.met_last and answer.met_best
    assert "on the last checkpoint **met**" in answer.text and "on the best checkpoint **met**" in answer.text
    few = beat_the_teacher(_rows(tmp_path / "few", values, seeds=5))
    assert few.won_last == {"fail": "hyb", "fail2": "hyb"} and not few.met_last and "protocol" in few.text


def _variant_values() -> dict:
    """VALUES with hyb winning on fail2 on its best checkpoint only, plain ddqn better than hyb on
    fail, a second controller lqrd (500 on fail), and a failing plant fail3 without a taught learner."""
    values = {m: dict(v) for m, v in VALUES.items()}
    values["hyb"]["fail2"] = (150.0, 270.0)
    values["ddqn"]["fail"] = (420.0, 430.0)
    values["lqr"]["fail3"] = (50.0, None)
    values["ddqn"]["fail3"] = (60.0, 70.0)
    values["lqrd"] = {
        "fail": (500.0, None),
        "fail2": (480.0, None),
        "hold": (495.0, None),
        "fail3": (400.0, None),
    }
    return values


@pytest.mark.slow
def test_beat_the_teacher_best_checkpoint_only_win_and_plants_not_tried(tmp_path):
    answer = beat_the_teacher(_rows(tmp_path, _variant_values()))
    assert answer.plants == ["fail", "fail2", "fail3"]
    assert answer.tried == ["fail", "fail2"] and answer.not_tried == ["fail3"]
    assert answer.won_best == {"fail": "hyb", "fail2": "hyb"} and answer.won_last == {"fail": "hyb"}
    assert answer.met_best and not answer.met_last
    assert "tried on 2 of them (not tried: fail3)" in answer.text
    assert "on the last checkpoint **not met**, on the best checkpoint **met**" in answer.text
    assert "does not hold for the policy training ends with" in answer.text
    assert "no learner taught by lqr ran here" in answer.reasons["fail3"]
    lines = win_lines(answer)
    assert [x.split(":")[0] for x in lines] == [
        "fail, last checkpoint",
        "fail, best checkpoint",
        "fail2, best checkpoint",
    ]
    # untaught ddqn (420 + s) beats hyb (380 + s) on every seed: the teaching is not what wins
    assert "P(taught better than untaught) = 0.00 [0.00, 0.00] (the untaught learner is better)" in lines[0]
    # the best controller is lqrd (500), not the teacher
    assert "best controller lqrd IQM 504.5, P(taught better than lqrd) = 0.00" in lines[0]
    [entry] = [p for p in answer.failing_plants if p["plant"] == "fail2"]
    assert entry["best"]["won"] and not entry["last"]["won"] and entry["best_controller"] == "lqrd"
    [entry] = [p for p in answer.failing_plants if p["plant"] == "fail3"]
    assert not entry["tried"] and entry["last"] == {"learner": "", "won": False}


@pytest.mark.slow
def test_readme_sentence_gives_both_checkpoints_and_the_comparisons(tmp_path):
    write_teacher_study(tmp_path / "runs", _variant_values())
    report = build_report(STUDY, tmp_path / "runs", tmp_path / "report", figures=False)
    digest = json.loads((report.directory / "report.json").read_text())
    m = digest["beat_the_teacher"]
    assert m["won_last"] == {"fail": "hyb"} and m["won_best"] == {"fail": "hyb", "fail2": "hyb"}
    assert m["met_last"] is False and m["met_best"] is True and m["not_tried"] == ["fail3"]
    sentence = beat_the_teacher_sentence(digest)
    assert sentence.count(". ") <= 1 and sentence.endswith(".")  # at most two sentences
    assert sentence.startswith(
        "Beat the teacher (a taught learner beats the teacher on 2 plants where the teacher fails) not "
        "reached on the last checkpoint (1 of 2 plants tried), reached on the best (2 of 2); 2 of 3 "
        "failing plants tried (fail3: no taught learner)."
    )
    assert "fail (last and best checkpoints): hyb IQM 384.5 vs lqr 104.5" in sentence
    assert "untaught ddqn 424.5 (P(taught better) 0.00 [0.00, 0.00])" in sentence
    assert "best controller lqrd 504.5" in sentence
    # a best-checkpoint-only win says so
    assert "fail2 (best checkpoint only): hyb IQM 274.5 vs lqr 204.5" in sentence
    text = report.markdown.read_text()
    assert "Did the teaching matter?" in text and "fail2, best checkpoint: hyb" in text


@pytest.mark.slow
def test_report_has_the_section_only_with_a_teacher(tmp_path):
    write_teacher_study(tmp_path / "runs")
    report = build_report(STUDY, tmp_path / "runs", tmp_path / "report", figures=False)
    text = report.markdown.read_text()
    assert "## Who wins on each plant" in text and "### Beat the teacher where it fails" in text
    assert "fail2: no taught learner beats the teacher" in text
    assert (report.directory / "tables" / "who_wins.csv").exists()
    digest = json.loads((report.directory / "report.json").read_text())
    assert (
        digest["beat_the_teacher"]["won_last"] == {"fail": "hyb"}
        and digest["beat_the_teacher"]["met_last"] is False
    )
    assert (
        digest["beat_the_teacher"]["tried"] == ["fail", "fail2"]
        and digest["beat_the_teacher"]["failing_plants"][0]["last"]["won"]
    )
    # the synthetic seed-report study: its hybrid's teacher (hill climbing) is no controller method
    write_synthetic_study(tmp_path / "runs2")
    other = build_report("synth", tmp_path / "runs2", tmp_path / "report2", figures=False)
    assert "Who wins" not in other.markdown.read_text() and "beat_the_teacher" not in json.loads(
        (other.directory / "report.json").read_text()
    )
