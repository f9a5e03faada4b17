"""The budget and cost measures on synthetic records: one declared AUC budget, a teacher costlier than the
budget never scored as a zero, unsolved seeds counted as the worst, headline rows per variant where
the methods' variant sets differ, and the env steps the selection evaluations spent."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab.report import build_report, load_study_records
from cartpole_lab.report.analysis import analyse, declared_auc_budget
from cartpole_lab.report.claims import evaluate_questions
from cartpole_lab.report.cost import cost_rows
from cartpole_lab.report.layout import cost_blocks, headline_table
from cartpole_lab.report.tables import headline_rows, improvement_table, runs_table
from cartpole_lab.study.expand import expand
from cartpole_lab.study.spec import StudySpecError, parse_study
from tests.report_synthetic import STUDY, reseal, write_synthetic_study

TEACHER = 2000
"""The hybrid's teacher cost in the study below (the synthetic study's 5,000 moved down)."""
SHORTEST = 900
"""hc's last evaluation: the shortest run (the old budget rule would have taken it)."""


def _rewrite(path: Path, change) -> None:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    for r in rows:
        change(r)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def write_budget_study(runs: Path) -> Path:
    """The synthetic study with hc's evaluations ending at step 900 and ddqn-hc's teacher at 2,000."""
    root = write_synthetic_study(runs)
    shift = 5000 - TEACHER
    for d in root.iterdir():
        if not (d / "config.json").exists():
            continue
        method = json.loads((d / "config.json").read_text())["method"]
        if method == "hc":

            def short(r):
                r["env_steps"] = str(int(r["eval_index"]) * SHORTEST // 6)

            _rewrite(d / "evaluations.csv", short)
        elif method == "ddqn-hc":

            def cheaper(r):
                r["env_steps"] = str(int(r["env_steps"]) - shift)
                r["teacher_steps"] = str(TEACHER)

            _rewrite(d / "evaluations.csv", cheaper)
            _rewrite(d / "episodes.csv", cheaper)
    reseal(root)
    return root


def _spec(path: Path, budget: int | None) -> Path:
    text = f'name = "{STUDY}"\nseeds = 5\n'
    for name, kind in (
        ("hc", 'trainer = "hill-climbing"'),
        ("ddqn", 'trainer = "ddqn"'),
        ("ddqn-hc", 'trainer = "ddqn"'),
    ):
        text += f'[[methods]]\nname = "{name}"\nkind = "agent"\n{kind}\n'
    text += '[[variants]]\nname = "nominal"\n'
    if budget is not None:
        text += f"[report]\nauc_budget_steps = {budget}\n"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_declared_budget_and_no_zero_verdict_for_a_costly_teacher(tmp_path):
    # the shortest run ends at step 900, the hybrid's teacher costs 2,000 steps
    write_budget_study(tmp_path / "runs")
    spec = _spec(tmp_path / "synth.toml", 20_000)
    report = build_report(spec, tmp_path / "runs", tmp_path / "report", figures=False)
    digest = json.loads((report.directory / "report.json").read_text())
    assert digest["auc_budget"]["steps"] == 20_000 and digest["auc_budget"]["source"] == "declared"
    text = report.markdown.read_text()
    assert "20,000 env steps (declared: [report] auc_budget_steps)" in text
    with (report.directory / "tables" / "sample_efficiency.csv").open() as fh:
        eff = {r["method"]: r for r in csv.DictReader(fh)}
    assert {float(r["auc_budget_steps"]) for r in eff.values()} == {20_000}  # one budget for all
    # the hybrid's area over 20,000 steps: 0 while the teacher runs, then 500 -> 18,000 / 20,000
    assert float(eff["ddqn-hc"]["auc_iqm"]) == pytest.approx(18_000 / 20_000)
    # hc ended at 900: its last evaluation (50) holds to the budget
    assert float(eff["hc"]["auc_iqm"]) == pytest.approx(0.1)
    analysis = analyse(load_study_records(STUDY, tmp_path / "runs"), auc_budget_steps=20_000)
    poi = [r for r in improvement_table(analysis) if r["measure"] == "area under the greedy curve"]
    [hybrid] = [r for r in poi if r["x"] == "ddqn-hc"]
    assert hybrid["verdict"] == "held" and hybrid["p_improvement"] == 1.0
    [question] = [c for c in report.questions if "area under the greedy curve" in c.claim]
    assert question.verdict == "held" and question.estimate.value == 1.0  # not a zero that loses


@pytest.mark.slow
def test_a_teacher_costlier_than_the_budget_is_reported_as_such(tmp_path):
    write_budget_study(tmp_path / "runs")
    records = load_study_records(STUDY, tmp_path / "runs")
    analysis = analyse(records, auc_budget_steps=1500)
    g = analysis.group("ddqn-hc", "nominal")
    assert np.isnan(g.values("auc")).all()  # NaN, never 0
    assert g.auc_status == f"teacher cost {TEACHER:,} > budget 1,500"
    area = "area under the greedy curve"
    [row] = [r for r in improvement_table(analysis) if r["x"] == "ddqn-hc" and r["measure"] == area]
    assert row["verdict"] == f"not compared: ddqn-hc: teacher cost {TEACHER:,} > budget 1,500"
    assert math.isnan(row["p_improvement"])
    # the question on the area says so too (outside the Holm family), never "did not hold" on a zero
    [question] = [c for c in evaluate_questions(analysis) if "area under the greedy curve" in c.claim]
    assert question.verdict == "not compared" and not question.in_family
    assert question.evidence == f"not compared: ddqn-hc: teacher cost {TEACHER:,} > budget 1,500"
    runs = [r for r in runs_table(analysis) if r["method"] == "ddqn-hc" and r["status"] == "complete"]
    assert all(math.isnan(r["auc"]) and r["auc_status"].startswith("teacher cost") for r in runs)
    head = {r["method"]: r for r in headline_rows(analysis)}
    assert math.isnan(head["ddqn-hc"]["auc"]) and head["ddqn-hc"]["auc_status"].startswith("teacher cost")
    first = records.select("ddqn-hc", "nominal")[0].evaluations  # one seed's teacher costs 500 more
    first["env_steps"], first["teacher_steps"] = first["env_steps"] + 500, first["teacher_steps"] + 500
    g = analyse(records, auc_budget_steps=1500).group("ddqn-hc", "nominal")
    assert g.auc_status == f"teacher cost {TEACHER:,} to {TEACHER + 500:,} > budget 1,500"


@pytest.mark.slow
def test_default_budget_is_the_learners_training_budget(tmp_path):
    write_budget_study(tmp_path / "runs")
    records = load_study_records(STUDY, tmp_path / "runs")
    for run in records.runs:
        if run.kind == "agent" and run.method != "hc":  # hill climbing has an episode budget only
            run.config["training"] = {
                "episodes": 300,
                "max_env_steps": 60_000 if run.method == "ddqn" else 50_000,
            }
    budget = analyse(records).budget
    assert (budget.steps, budget.source) == (50_000, "training budget")  # the smallest declared
    assert "smallest training.max_env_steps" in budget.rule
    # the shortest run (hc, 900 steps) does not set it
    assert analyse(records).group("hc", "nominal").values("auc") == pytest.approx([0.1] * 5)


def test_declared_budget_is_part_of_the_spec_and_leaves_run_ids_alone():
    base = {
        "name": "x",
        "seeds": 2,
        "methods": [{"name": "a", "kind": "agent", "trainer": "ddqn"}],
        "variants": [{"name": "v"}],
    }
    with_budget = parse_study({**base, "report": {"auc_budget_steps": 50_000}})
    assert with_budget.report.auc_budget_steps == 50_000
    assert [r.run_id for r in expand(with_budget)] == [r.run_id for r in expand(parse_study(base))]
    with pytest.raises(StudySpecError, match=r"report\.auc_budget_steps: expected a positive integer"):
        parse_study({**base, "report": {"auc_budget_steps": 1.5}})


def test_declared_budget_is_validated_and_quick_reports_use_the_default():
    assert declared_auc_budget({"report": {"auc_budget_steps": 50_000}}) == 50_000
    assert declared_auc_budget({"report": {"auc_budget_steps": 50_000}}, quick=True) is None
    assert declared_auc_budget({}) is None
    for bad, why in (
        (0, "number"),
        (-5, "number"),
        (2.5, "integer"),
        (float("inf"), "integer"),
        ("50000", "integer"),
    ):
        with pytest.raises(StudySpecError, match=f"report.auc_budget_steps: expected a positive {why}"):
            declared_auc_budget({"report": {"auc_budget_steps": bad}})


@pytest.mark.slow
def test_unsolved_seeds_count_as_the_worst(tmp_path):
    write_synthetic_study(tmp_path / "runs")
    records = load_study_records(STUDY, tmp_path / "runs")
    for run in records.select("ddqn", "nominal")[:2]:  # two of ddqn's four complete seeds never solve
        run.evaluations = {**run.evaluations, "mean_return": np.full(7, 50.0)}
    analysis = analyse(records)
    head = {r["method"]: r for r in headline_rows(analysis)}["ddqn"]
    assert (head["solved"], head["seeds"]) == (2, 4)
    # steps [35,000, 35,000, inf, inf]: an inf in the middle half, so "not reached" (not 35,000)
    assert head["greedy_steps"] == math.inf
    # stability [2/3, 2/3, 0, 0]: IQM 1/3 (not 2/3 over the two seeds that solved)
    assert head["stability"] == pytest.approx(1 / 3)
    table = headline_table([head], "iqm")
    assert table.rows[0][2].startswith("not reached") and "(2/4 solved)" in table.rows[0][2]
    assert "never solved = not reached" in table.header[2]
    cost = {r["method"]: r for r in cost_rows(analysis)}["ddqn"]
    assert cost["steps_iqm"] == math.inf and cost["stability_iqm"] == pytest.approx(1 / 3)


def _copy_variant(root: Path, variant: str, skip: tuple[str, ...] = ()) -> None:
    (root / "study.json").unlink()
    for run in list(root.iterdir()):
        config = json.loads((run / "config.json").read_text())
        if config["method"] in skip:
            continue
        twin = root / run.name.replace("-nominal-", f"-{variant}-")
        shutil.copytree(run, twin)
        (twin / "config.json").write_text(json.dumps({**config, "variant": variant}))
    reseal(root)


@pytest.mark.slow
def test_headline_is_per_variant_when_the_variant_sets_differ(tmp_path):
    root = write_synthetic_study(tmp_path / "runs")
    _copy_variant(root, "heavy", skip=("ddqn-hc",))  # ddqn-hc ran on nominal only
    analysis = analyse(load_study_records(STUDY, tmp_path / "runs"))
    rows = headline_rows(analysis)
    assert {(r["method"], r["variant"]) for r in rows} == {
        (m, v) for m in ("hc", "ddqn", "ddqn-report", "lqr") for v in ("heavy", "nominal")
    } | {("ddqn-hc", "nominal")}
    assert all(r["variants"] == [r["variant"]] for r in rows)
    hc = [r for r in rows if r["method"] == "hc"]
    assert [r["runs"] for r in hc] == [5, 5]  # not one pool of 10 beside ddqn-hc's 5
    table = headline_table(rows, "iqm")
    assert table.header[:2] == ("method", "variant")


@pytest.mark.slow
def test_cost_shows_the_selection_evaluations_env_steps(tmp_path):
    root = write_synthetic_study(tmp_path / "runs")
    for d in root.glob("*/evaluations.csv"):
        method = json.loads((d.parent / "config.json").read_text())["method"]
        if method == "ddqn":  # recorded by the trainer (evaluations.csv's eval_env_steps column)
            _rewrite(d, lambda r: r.update(eval_env_steps="5000", mean_length="300.0"))
        elif method == "ddqn-hc":  # older records: mean length x episodes
            _rewrite(d, lambda r: r.update(mean_length="200.0"))
    reseal(root)
    records = load_study_records(STUDY, tmp_path / "runs")
    analysis = analyse(records)
    cost = {r["method"]: r for r in cost_rows(analysis)}
    assert cost["ddqn"]["eval_env_steps_iqm"] == 35_000 and cost["ddqn"]["eval_env_steps_total"] == 4 * 35_000
    assert cost["ddqn-hc"]["eval_env_steps_iqm"] == 7 * 200 * 10  # 10 episodes per evaluation
    assert math.isnan(cost["hc"]["eval_env_steps_iqm"]) and cost["hc"]["eval_env_steps_recorded"] == 0
    assert cost["ddqn"]["train_env_steps_iqm"] == 110_000  # beside it, the steps it trained
    runs = {(r["method"], r["seed"]): r for r in runs_table(analysis)}
    assert runs[("ddqn", 0)]["eval_env_steps"] == 35_000 and math.isnan(runs[("hc", 0)]["eval_env_steps"])
    table = cost_blocks(list(cost.values()))[1]
    by_method = {row[0]: row for row in table.rows}
    assert table.header[-1].startswith("selection-evaluation env steps per run")
    assert by_method["ddqn"][-1] == "35,000 [35,000, 35,000]" and by_method["hc"][-1] == "not recorded"
