"""Declared targets (``[[report.targets]]``), the cost table and the README's target, beat-the-teacher and
"what to use" lines, on the synthetic records of :mod:`tests.report_synthetic` (known values there)."""

from __future__ import annotations

import copy
import csv
import json
import math
from pathlib import Path

import pytest

from cartpole_lab.cli import main
from cartpole_lab.report import build_report, load_study_records
from cartpole_lab.report.analysis import analyse
from cartpole_lab.report.cost import cost_rows, what_to_use
from cartpole_lab.report.digests import load_digest
from cartpole_lab.report.readme import END, START, beat_the_teacher_sentence, headline_markdown
from cartpole_lab.report.targets import evaluate_targets
from cartpole_lab.study.expand import expand
from cartpole_lab.study.spec import StudySpecError, parse_study
from tests.report_synthetic import STUDY, TEACHER_STEPS, reseal, write_synthetic_study
from tests.test_report_teacher import STUDY as TEACH
from tests.test_report_teacher import write_teacher_study

BASE = {
    "name": "x",
    "seeds": 3,
    "methods": [
        {"name": "a", "kind": "agent", "trainer": "ddqn"},
        {"name": "b", "kind": "agent", "trainer": "ddqn", "variants": ["v"]},
        {"name": "c", "kind": "controller", "policy": "lqr"},
    ],
    "variants": [{"name": "v"}, {"name": "w"}],
    "quick": {"methods": ["c"]},
}
TARGET = {"name": "t", "method": "b", "measure": "greedy_steps", "statistic": "median", "at_most": 15000}

WALL_PER_EVAL = {"ddqn": 4.0, "ddqn-hc": 10.0, "hc": 1.0, "ddqn-report": 1.0}
"""Synthetic wall clock: evaluation ``k`` of a method is at ``k * WALL_PER_EVAL[method] + 1`` s."""


def _with(*targets: dict) -> dict:
    data = copy.deepcopy(BASE)
    data["report"] = {"targets": list(targets)}
    return data


def test_targets_validate_and_leave_run_ids_alone():
    plain = parse_study(copy.deepcopy(BASE))
    spec = parse_study(_with(TARGET, {**TARGET, "method": "a", "variant": "w", "statistic": "iqm"}))
    assert [r.run_id for r in expand(spec)] == [r.run_id for r in expand(plain)]
    assert spec.report.targets[1].variant == "w" and spec.report.targets[0].at_most == 15000
    assert spec.resolved(quick=True).report.targets == []  # quick keeps only "c"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"measure": "greedy_stepz"}, "report.targets[0].measure: expected one of 'greedy_steps'"),
        ({"colour": 1}, "report.targets[0].colour: unknown key"),
        ({"method": "zz"}, "report.targets[0].method: unknown method 'zz'"),
        ({"at_least": 3}, "report.targets[0].at_most: give exactly one of at_most and at_least"),
        ({"statistic": "count_at_least"}, "report.targets[0].value: statistic 'count_at_least' needs"),
        ({"statistic": "median", "value": 3}, "report.targets[0].value: only the count and fraction"),
        ({"method": "a"}, "report.targets[0].variant: method 'a' runs on 2 variants"),
        ({"variant": "w"}, "report.targets[0].variant: method 'b' does not run on 'w'"),
    ],
)
def test_a_bad_target_is_one_line_naming_its_path(change, message):
    with pytest.raises(StudySpecError) as err:
        parse_study(_with({**TARGET, **change}))
    assert str(err.value).startswith(f"<study>: {message}") and "\n" not in str(err.value)


def _add_wall_clock(runs: Path) -> None:
    """Give every agent run's evaluations a ``wall_seconds`` column (see :data:`WALL_PER_EVAL`)."""
    for path in (runs / STUDY).glob("*/evaluations.csv"):
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
        if len(rows) < 2:
            continue
        method = json.loads((path.parent / "config.json").read_text())["method"]
        rows[0].append("wall_seconds")
        for k, row in enumerate(rows[1:]):
            row.append(str(k * WALL_PER_EVAL[method] + 1.0))
        with path.open("w", newline="") as fh:
            csv.writer(fh, lineterminator="\n").writerows(rows)
    reseal(runs)


@pytest.fixture(scope="module")
def analysis(tmp_path_factory):
    runs = tmp_path_factory.mktemp("targets") / "runs"
    write_synthetic_study(runs)
    _add_wall_clock(runs)
    return analyse(load_study_records(STUDY, runs))


def _measure(analysis, seeds=None, **target) -> dict:
    spec = {"report": {"targets": [{"name": "t", **target}]}}
    if seeds is not None:
        spec["methods"] = [{"name": target["method"], "seeds": seeds}]
    [result] = evaluate_targets(analysis, spec)
    return result.row()


def test_targets_measure_the_known_values_and_count_the_unsolved(analysis):
    # ddqn: seeds 0..3 reach 475 at env step 35,000; seed 4 failed (counts as never)
    r = _measure(analysis, method="ddqn", measure="greedy_steps", statistic="median", at_most=35000)
    assert r["measured"] == 35000 and r["met"] and r["without_value"] == 1 and r["seeds"] == 5
    r = _measure(analysis, method="ddqn", measure="greedy_steps", statistic="max", at_most=1e9)
    assert math.isinf(r["measured"]) and not r["met"]
    r = _measure(analysis, method="ddqn", measure="greedy_steps", statistic="solved_count", at_least=4)
    assert r["measured"] == 4 and r["met"] and r["measured_text"] == "4/5 seeds"
    r = _measure(
        analysis, method="ddqn", measure="greedy_steps", statistic="solved_count", value=30000, at_least=1
    )
    assert r["measured"] == 0 and not r["met"]
    # a seed the spec names but the records lack counts as never solved, never as dropped
    r = _measure(
        analysis,
        seeds=[0, 1, 2, 3, 4, 5],
        method="ddqn-hc",
        measure="greedy_steps",
        statistic="count_at_most",
        value=TEACHER_STEPS,
        at_least=6,
    )
    assert r["measured"] == 5 and r["seeds"] == 6 and not r["met"]
    # stability after the first solve: ddqn 2/3 on 4 seeds, the failed seed counts as 0
    r = _measure(
        analysis, method="ddqn", measure="stability", statistic="count_at_least", value=0.6, at_least=4
    )
    assert r["measured"] == 4 and r["met"]
    r = _measure(analysis, method="ddqn", measure="stability", statistic="mean", at_least=0.6)
    assert r["measured"] == pytest.approx(4 * (2 / 3) / 5) and not r["met"]
    r = _measure(
        analysis,
        method="ddqn-hc",
        measure="stability",
        statistic="fraction_at_least",
        value=0.95,
        at_least=1.0,
    )
    assert r["measured"] == 1.0 and r["met"]
    # best checkpoint: final + 20 = 470 + 10 s; IQM over seeds 0..4 is 490
    r = _measure(analysis, method="ddqn-hc", measure="final_best", statistic="iqm", at_least=490)
    assert r["measured"] == pytest.approx(490.0) and r["met"]
    r = _measure(analysis, method="ddqn-hc", measure="final_best", statistic="min", at_least=490)
    assert r["measured"] == pytest.approx(470.0) and not r["met"]
    # wall seconds of the first evaluation at 475: ddqn's 4th (k = 3), 3 * 4 + 1
    r = _measure(analysis, method="ddqn", measure="wall_seconds_to_threshold", statistic="median", at_most=13)
    assert r["measured"] == 13.0 and r["met"]


def test_iqm_with_unsolved_seeds_in_the_middle_half_is_infinite(analysis):
    r = _measure(analysis, method="hc", measure="greedy_steps", statistic="iqm", at_most=1e12)
    assert math.isinf(r["measured"]) and not r["met"] and r["without_value"] == 5


def test_cost_rows_and_what_to_use(analysis):
    rows = {r["method"]: r for r in cost_rows(analysis)}
    assert set(rows) == {"ddqn", "ddqn-hc", "hc", "ddqn-report"}  # the controller is not a learner
    hc, dq = rows["ddqn-hc"], rows["ddqn"]
    assert (hc["solved"], hc["seeds"], hc["steps_iqm"]) == (5, 5, TEACHER_STEPS)
    assert hc["steps_max"] == TEACHER_STEPS
    assert hc["wall_to_threshold_iqm"] == 1.0 and hc["training_seconds_iqm"] == 1.5
    assert (dq["solved"], dq["seeds"], dq["steps_iqm"]) == (4, 5, 35000) and math.isinf(dq["steps_max"])
    assert dq["wall_to_threshold_iqm"] == 13.0
    # reaching is weighed with keeping. ddqn-hc's last checkpoint (450 + 10 s, IQM 470) is
    # below 475: it reaches first but does not stay solved, and the same line says so.
    assert hc["stability_iqm"] == 1.0 and hc["final_last_iqm"] == 470.0 and hc["stays_solved"] is False
    assert hc["seeds_at_threshold_last"] == 2 and hc["seeds_kept"] == 2  # 2 of 5 keep it: not 90%
    text = what_to_use(list(rows.values()))
    assert text.startswith("What to use: no method stays solved (90% of the seeds with stability >= 0.9")
    assert (
        "the fastest to reach: ddqn-hc (IQM 5,000 env steps over every seed, 5/5 solved, the last seed by "
        "5,000), 2/5 seeds keep it; stability IQM 1.00, last checkpoint IQM 470.0" in text
    )
    assert "wall seconds" not in text  # ranked among the methods that stay solved only
    # a slower method that stays solved is the one recommended; the faster one is named beside it
    keeps = {
        **dq,
        "method": "keeper",
        "solved": 5,
        "steps_iqm": 40000.0,
        "steps_max": 40000.0,
        "stability_iqm": 0.95,
        "final_last_iqm": 500.0,
        "wall_to_threshold_iqm": 0.5,
        "wall_to_threshold_max": 0.7,
        "seeds_at_threshold_last": 5,
        "seeds_kept": 5,
    }
    text = what_to_use([hc, keeps])
    assert text.startswith(
        "What to use: keeper, the fewest env steps to the threshold (teacher charged) among the methods "
        "that stay solved: keeper (IQM 40,000 env steps over every seed, 5/5 solved, the last seed by 40,000)"
    )
    assert "; ddqn-hc reaches it sooner but does not stay solved: ddqn-hc (IQM 5,000" in text
    assert "fewest wall seconds among those that stay solved: keeper (IQM 0.5 s" in text
    # the fastest one staying solved is recommended as such
    text = what_to_use([{**hc, "seeds_kept": 5}, keeps])
    assert text.startswith("What to use: ddqn-hc, the fewest env steps") and "does not stay" not in text
    # solving every seed alone is not a reason: 9/10 seeds kept in 20,000 steps beats 10/10 in 60,000
    ten = {
        "variant": "v",
        "threshold": 475.0,
        "seeds": 10,
        "stability_iqm": 1.0,
        "final_last_iqm": 500.0,
        "wall_to_threshold_iqm": 1.0,
        "wall_to_threshold_max": 2.0,
    }
    fast = {**ten, "method": "fast", "solved": 9, "steps_iqm": 20000.0, "steps_max": math.inf}
    slow = {**ten, "method": "slow", "solved": 10, "steps_iqm": 60000.0, "steps_max": 90000.0}
    fast["seeds_kept"], slow["seeds_kept"] = 9, 10
    assert what_to_use([slow, fast]).startswith("What to use: fast, the fewest env steps")
    never = {**dq, "steps_iqm": math.inf}
    assert "no method reached the threshold on most of its seeds" in what_to_use([never, rows["hc"]])


SPEC = f"""
name = "{STUDY}"
seeds = 5
description = "Synthetic."
[[methods]]
name = "ddqn"
kind = "agent"
trainer = "ddqn"
[[methods]]
name = "ddqn-hc"
kind = "agent"
trainer = "ddqn"
[[variants]]
name = "nominal"
[[report.targets]]
name = "median greedy steps to 475 <= 15,000"
method = "ddqn"
measure = "greedy_steps"
at_most = 15000
[[report.targets]]
name = "5/5 seeds within 6,000 steps"
method = "ddqn-hc"
measure = "greedy_steps"
statistic = "solved_count"
value = 6000
at_least = 5
"""


@pytest.mark.slow
def test_report_and_readme_state_targets_and_cost(tmp_path, capsys):
    write_synthetic_study(tmp_path / "runs")
    _add_wall_clock(tmp_path / "runs")
    spec = tmp_path / f"{STUDY}.toml"
    spec.write_text(SPEC)
    report = build_report(spec, tmp_path / "runs", tmp_path / "report", figures=False)
    text = report.markdown.read_text()
    assert text.index("## Targets") < text.index("## Headline") < text.index("## Cost")
    row = "| ddqn [nominal] | greedy_steps, median | <= 15,000 | 35,000 | **missed** | 1/5 |"
    assert f"| median greedy steps to 475 <= 15,000 {row}" in text
    assert "Wall seconds depend on the machine" in text
    digest = load_digest(report.directory)  # the tables' rows read back from tables/*.csv
    assert [t["met"] for t in digest["targets"]] == [False, True]
    assert {r["method"] for r in digest["cost"]} >= {"ddqn", "ddqn-hc"}
    readme = tmp_path / "README.md"
    readme.write_text(f"# P\n\n{START}\n{END}\n")
    assert main(["report", "--readme", str(readme), "--out", str(tmp_path / "report")]) == 0
    block = readme.read_text().split(START)[1].split(END)[0]
    # the README's block holds one targets finding per study; each target's own line is
    # in the report index (report/README.md)
    assert "Targets: 1 of 2 met; missed: median greedy steps to 475 <= 15,000 — measured 35,000." in block
    assert "**: What to use: no method stays solved" in block
    index = (tmp_path / "report" / "README.md").read_text()
    assert "- Target missed: median greedy steps to 475 <= 15,000 — measured 35,000." in index
    assert "- Target met: 5/5 seeds within 6,000 steps — measured 5/5 seeds." in index
    assert "- What to use: no method stays solved" in index
    assert "the fastest to reach: ddqn-hc (IQM 5,000 env steps over every seed" in index
    assert "Beat the teacher" not in block
    spec.write_text(SPEC.replace('measure = "greedy_steps"\nat_most', 'measure = "steps"\nat_most'))
    assert main(["report", str(spec), "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "r2")]) == 2
    assert "report.targets[0].measure: expected one of" in capsys.readouterr().err


@pytest.mark.slow
def test_readme_beat_the_teacher_sentence_has_the_numbers(tmp_path):
    write_teacher_study(tmp_path / "runs")
    report = build_report(TEACH, tmp_path / "runs", tmp_path / "report", figures=False)
    digest = load_digest(report.directory)
    sentence = beat_the_teacher_sentence(digest)
    # the teacher fails on "fail" (mean 104.5) and "fail2"; hyb wins on "fail" only, on both checkpoints
    head = (
        "Beat the teacher (a taught learner beats the teacher on 2 plants where the teacher fails) not "
        "reached on the last checkpoint (1 of 2 plants tried), not reached on the best (1 of 2); 2 of 2 "
        "failing plants tried."
    )
    assert sentence.startswith(head)
    assert "fail (last and best checkpoints): hyb IQM 384.5 vs lqr 104.5" in sentence
    assert "untaught ddqn 44.5 (P(taught better) 1.00 [1.00, 1.00])" in sentence
    assert "fail2" not in sentence.removeprefix(head)  # no win there
    assert sentence in headline_markdown(tmp_path / "report")


def test_readme_has_no_beat_the_teacher_line_where_the_teacher_fails_nowhere():
    digest = {
        "beat_the_teacher": {
            "met_last": False,
            "met_best": False,
            "plants": [],
            "won_last": {},
            "failing_plants": [],
        }
    }
    assert beat_the_teacher_sentence(digest) == ""
    assert beat_the_teacher_sentence({}) == ""
