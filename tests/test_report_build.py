import csv
import json
import re
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from cartpole_lab.cli import main
from cartpole_lab.report import build_report, load_study_records
from cartpole_lab.report.document import referenced_files
from cartpole_lab.report.stats import iqm
from tests.report_synthetic import (
    BEST_BONUS,
    ERROR_MESSAGE,
    FINAL,
    SEEDS,
    STUDY,
    TEACHER_STEPS,
    reseal,
    write_synthetic_study,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    write_synthetic_study(root / "runs")
    report = build_report(STUDY, root / "runs", root / "report", animation=False)
    return root, report


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_records_loader_reads_the_runner_layout(tmp_path):
    write_synthetic_study(tmp_path / "runs")
    (tmp_path / "runs" / STUDY / "hc-nominal-s9-deadbeef").mkdir()
    (tmp_path / "runs" / STUDY / "hc-nominal-s9-deadbeef" / "config.json").write_text(
        json.dumps({"method": "hc", "variant": "nominal", "seed": 9, "kind": "agent"})
    )
    # The manifest lists the current runs: a stray directory of an older config is skipped...
    records = load_study_records(STUDY, tmp_path / "runs")
    assert len(records.runs) == 25 and not records.incomplete
    # ...and without a manifest, a run without summary or error is incomplete.
    (tmp_path / "runs" / STUDY / "study.json").unlink()
    records = load_study_records(STUDY, tmp_path / "runs")
    assert [r.run_id for r in records.incomplete] == ["hc-nominal-s9-deadbeef"]
    [failed] = records.failed
    assert failed.method == "ddqn" and failed.seed == 4 and ERROR_MESSAGE in failed.error
    run = records.select("ddqn-hc", "nominal")[2]
    assert run.seed == 2 and run.final_mean == FINAL["ddqn-hc"] + 20
    assert run.train_steps[0] == TEACHER_STEPS + 500
    assert run.conditions == {"heavy": FINAL["ddqn-hc"] + 20 - 100}
    assert run.control_effort == 4.0
    assert run.evaluations["train_episode"].tolist() == [0, 50, 100, 150, 200, 250, 300]
    assert run.final_best_mean == FINAL["ddqn-hc"] + 20 + BEST_BONUS
    with pytest.raises(FileNotFoundError, match="no run records"):
        load_study_records("nope", tmp_path / "runs")


@pytest.mark.slow
def test_tables_show_exactly_the_known_values(built):
    _, report = built
    tables = report.directory / "tables"
    final = {r["method"]: r for r in read_csv(tables / "final_performance.csv")}
    for method, base in FINAL.items():
        seeds = [s for s in SEEDS if not (method == "ddqn" and s == 4)]
        assert int(final[method]["runs"]) == len(seeds)
        assert float(final[method]["last_iqm"]) == pytest.approx(iqm([base + 10 * s for s in seeds]))
        if method != "lqr":  # agents: the best checkpoint, on the same final episodes
            expected = iqm([base + 10 * s + BEST_BONUS for s in seeds])
            assert float(final[method]["best_iqm"]) == pytest.approx(expected)
    assert final["lqr"]["best_iqm"] == "nan"
    assert float(final["hc"]["last_iqm"]) == 170.0
    assert final["ddqn"]["failed"] == "1"

    # Greedy sample efficiency: teacher steps charged, and own steps only.
    eff = {r["method"]: r for r in read_csv(tables / "sample_efficiency.csv")}
    assert eff["ddqn-hc"]["solved"] == "5" and float(eff["ddqn-hc"]["steps_iqm"]) == TEACHER_STEPS
    assert float(eff["ddqn-hc"]["own_steps_iqm"]) == 0.0 and float(eff["ddqn-hc"]["episodes_iqm"]) == 0
    assert eff["ddqn"]["solved"] == "4" and float(eff["ddqn"]["steps_iqm"]) == 35_000
    assert float(eff["ddqn"]["own_steps_iqm"]) == 35_000 and float(eff["ddqn"]["episodes_iqm"]) == 150
    # a seed that never solved counts as inf steps ("not reached"), never as dropped
    assert eff["hc"]["solved"] == "0" and float(eff["hc"]["steps_iqm"]) == float("inf")
    assert float(eff["hc"]["median_steps_all_seeds"]) == float("inf")
    # No declared budget and no step budget: the median of the corrected learners' final env steps
    # (hc 15,000 x 5, ddqn 110,000 x 4, ddqn-hc 155,000 x 5), the same for every method.
    assert float(eff["ddqn"]["auc_budget_steps"]) == 110_000
    assert {r["auc_budget_source"] for r in eff.values()} == {"median final env steps"}
    assert float(eff["ddqn"]["auc_iqm"]) == pytest.approx(33_050_000 / (110_000 * 500))
    assert float(eff["ddqn-hc"]["auc_iqm"]) == pytest.approx(105_000 / 110_000)  # 0 while the teacher runs
    assert float(eff["hc"]["auc_iqm"]) == pytest.approx(0.1)  # ended at 15,000: its last evaluation holds
    assert float(eff["ddqn-hc"]["first_eval_iqm"]) == 500 and float(eff["ddqn"]["first_eval_iqm"]) == 10
    assert "lqr" not in eff  # controllers are not trained

    stab = {r["method"]: r for r in read_csv(tables / "stability.csv")}
    assert float(stab["ddqn"]["stability_iqm"]) == pytest.approx(2 / 3)
    assert stab["ddqn"]["seeds_measured"] == "4" and stab["ddqn"]["seeds_stability_ge_0.9"] == "0"
    assert float(stab["ddqn-hc"]["stability_iqm"]) == 1.0 and stab["hc"]["seeds_solved"] == "0"
    assert (
        float(stab["hc"]["stability_iqm"]) == 0.0 and stab["hc"]["seeds_measured"] == "5"
    )  # never solved: 0
    assert float(stab["ddqn"]["best_last_gap_iqm"]) == 0.0

    # Secondary: the training-return criteria (full 100-episode windows).
    train = {r["method"]: r for r in read_csv(tables / "training_returns.csv")}
    assert train["ddqn-hc"]["solved_195"] == "5" and float(train["ddqn-hc"]["steps_195_iqm"]) == 55_000
    assert float(train["ddqn"]["steps_195_iqm"]) == 22_000 and float(train["ddqn"]["steps_475_iqm"]) == 57_000
    assert float(train["ddqn"]["episodes_195_iqm"]) == 124
    assert train["hc"]["solved_475"] == "0"

    robust = {r["method"]: r for r in read_csv(tables / "robustness.csv")}
    assert float(robust["lqr"]["return_iqm"]) == pytest.approx(
        iqm([FINAL["lqr"] + 10 * s - 100 for s in SEEDS])
    )
    # CartPole-v1 has two actions: |F| is the force magnitude at every step, so no effort table.
    assert not (tables / "control_effort.csv").exists()

    runs = read_csv(tables / "runs.csv")
    assert len(runs) == 25
    [failed] = [r for r in runs if r["status"] == "failed"]
    assert failed["method"] == "ddqn" and failed["seed"] == "4" and ERROR_MESSAGE in failed["error"]

    markdown = report.markdown.read_text()
    assert "470.0 [" in markdown  # ddqn-hc's final IQM
    assert (
        "35,000 [35,000, 35,000] (4/4 solved)" in markdown and "5,000 [5,000, 5,000] (5/5 solved)" in markdown
    )
    assert "(4/4 solved)" in markdown and "(0/5 solved)" in markdown
    assert "accuracy (/500)" not in markdown and "mean abs force" not in markdown


@pytest.mark.slow
def test_claims_are_computed_from_the_records(built):
    _, report = built
    uncorrected = {c.claim: c.verdict_uncorrected for c in report.claims}
    # The seed report's convergence claim in its own units (training episodes to 195) and in steps.
    convergence = "ddqn-hc reaches the report's solved criterion (195) in fewer training episodes than ddqn"
    assert uncorrected[convergence] == "held"  # 100 episodes against 124
    steps_claim = "ddqn-hc reaches the report's solved criterion (195) in fewer env steps, teacher charged"
    assert uncorrected[f"{steps_claim} than ddqn"] == "did not hold"  # 55,000 against 22,000
    stable = "ddqn-hc is more stable than ddqn (greedy evaluations after the first solve)"
    assert uncorrected[stable] == "held"
    # The Holm correction over the table's 7 tests. 5 seeds against 4, each side constant:
    # the smallest Mann-Whitney p is 0.0072 and 7 x 0.0072 > 0.05, so no verdict survives it.
    tested = [c for c in report.claims if c.in_family]
    assert len(tested) == 7
    by_claim = {c.claim: c for c in report.claims}
    for claim in (convergence, f"{steps_claim} than ddqn", stable):
        c = by_claim[claim]
        assert (c.n_x, c.n_y) == (5, 4)  # every complete seed of each side, none dropped
        assert c.p_value == pytest.approx(0.00721, abs=1e-4)
        assert c.p_holm == pytest.approx(7 * c.p_value)
        assert c.verdict == "inconclusive" and c.changed
    claim = next(c for c in report.claims if c.claim.startswith("ddqn-hc reaches the report's solved"))
    assert claim.section.startswith("5.3") and "solved" in claim.words
    # The printed accuracies belong to the as-in-the-report methods; the synthetic study has one (DDQN).
    # A range check, not a test: outside the family, its verdict unchanged.
    [accuracy] = [c for c in report.claims if "overall training accuracy" in c.claim]
    assert accuracy.claim.startswith("ddqn-report") and "80.74%" in accuracy.claim
    assert accuracy.verdict == "did not hold" and "per-seed range 10.0% to 10.0%" in accuracy.evidence
    assert not accuracy.in_family
    # Five questions: 5 x 0.0072 < 0.05, so they keep their verdicts.
    questions = {c.claim: c.verdict for c in report.questions}
    assert questions["ddqn-hc reaches greedy 475 in fewer env steps, teacher charged than ddqn"] == "held"
    assert questions["ddqn-hc ends with a higher final greedy return than ddqn (best checkpoint)"] == "held"
    rows = read_csv(report.directory / "tables" / "claims.csv")
    assert [r["verdict"] for r in rows] == [c.verdict for c in report.claims]
    assert [r["verdict_uncorrected"] for r in rows] == [c.verdict_uncorrected for c in report.claims]
    assert [r["section"] for r in rows] == [c.section for c in report.claims]
    assert [(r["n_x"], r["n_y"]) for r in rows] == [(str(c.n_x), str(c.n_y)) for c in report.claims]
    markdown = report.markdown.read_text()
    assert "## Claims of the project report" in markdown and "## Our questions" in markdown
    changed = sum(c.changed for c in report.claims)
    assert (
        f"Holm correction over 7 comparisons at family-wise level 0.05: {changed} verdicts changed"
        in markdown
    )
    assert "Holm correction over 5 comparisons at family-wise level 0.05: 0 verdicts changed" in markdown


@pytest.mark.slow
def test_hybrid_against_its_teacher(tmp_path):
    from cartpole_lab.report.analysis import analyse
    from cartpole_lab.report.claims import evaluate_questions

    write_synthetic_study(tmp_path / "runs", teacher="lqr")
    questions = evaluate_questions(analyse(load_study_records(STUDY, tmp_path / "runs")))
    last = next(c for c in questions if "surpasses its teacher" in c.claim and "last" in c.claim)
    assert last.claim == "ddqn-hc surpasses its teacher lqr (final greedy return, last checkpoint)"
    # Hybrid 450 + 10 s against LQR 460 + 10 s: 6 wins and 4 ties of 25 pairs.
    assert last.estimate.value == pytest.approx(8 / 25)
    best = next(c for c in questions if "surpasses its teacher" in c.claim and "best" in c.claim)
    # Best checkpoint 470 + 10 s against 460 + 10 s: 15 wins and 4 ties of 25 pairs.
    assert best.estimate.value == pytest.approx(17 / 25)


@pytest.mark.slow
def test_every_figure_is_a_valid_image(built):
    _, report = built
    names = {f.name for f in report.figures}
    for expected in (
        "greedy_curves",
        "sample_efficiency",
        "stability",
        "final_performance",
        "probability_of_improvement",
        "training_curves",
        "robustness_heatmap",
        "defects",
    ):
        assert expected in names
    assert "control_effort" not in names  # bang-bang task
    for fig in report.figures:
        assert fig.files == (f"figures/{fig.name}.png",)  # text first: one PNG per figure
        path = report.directory / fig.png
        assert path.stat().st_size > 1000, path
        assert path.read_bytes()[:8] == PNG_MAGIC
        image = matplotlib.image.imread(path)
        assert image.shape[0] > 100 and image.shape[1] > 100
        assert np.ptp(image[..., :3]) > 0  # not a blank canvas
    assert report.html is None and not (report.directory / "index.html").exists()


@pytest.mark.slow
def test_rebuild_of_the_same_records_gives_the_same_files(built, tmp_path):
    root, report = built
    again = build_report(STUDY, root / "runs", tmp_path / "again", animation=False)
    for path in sorted(report.directory.rglob("*")):
        if path.is_file() and path.name != "report.json":
            twin = again.directory / path.relative_to(report.directory)
            assert twin.read_bytes() == path.read_bytes(), path.name


@pytest.mark.slow  # builds the report twice (2.6 CPU-s): over the fast tier's budget
def test_without_figures_the_text_and_tables_are_the_same_and_say_so(built, tmp_path):
    root, report = built
    text_only = build_report(STUDY, root / "runs", tmp_path / "text", figures=False)
    assert text_only.figures == [] and not (text_only.directory / "figures").exists()
    markdown = text_only.markdown.read_text()
    assert "Not drawn: this report was built with `--no-figures`" in markdown
    assert ".png" not in markdown
    for path in sorted((report.directory / "tables").rglob("*.csv")):  # the numbers do not depend on drawing
        twin = text_only.directory / path.relative_to(report.directory)
        assert twin.read_bytes() == path.read_bytes(), path.name
    drawn = report.markdown.read_text()
    assert "Not drawn" not in drawn and drawn.count(".png") >= len(report.figures) > 0


@pytest.mark.slow
def test_html_is_built_on_demand_and_references_only_existing_files(built, tmp_path):
    root, _ = built
    report = build_report(STUDY, root / "runs", tmp_path / "html", animation=False, html=True)
    page = report.html.read_text()
    targets = referenced_files(page)
    assert targets, "the page links its CSV and SVG files"
    for target in targets:
        assert (report.directory / target).is_file(), target
    assert page.count("data:image/png;base64,") == len(report.figures)
    assert all(len(f.files) == 2 for f in report.figures)  # PNG and SVG
    assert ERROR_MESSAGE in page and "ddqn-nominal-s4" in page
    markdown = report.markdown.read_text()
    for link in re.findall(r"\]\(([^)]+)\)", markdown):
        assert (report.directory / link).is_file(), link


@pytest.mark.slow
def test_report_states_provenance_and_index(built):
    root, report = built
    markdown = report.markdown.read_text()
    for needle in ("Study spec", "records written by code version", "report.json", "1 failed"):
        assert needle in markdown
    assert "Date:" not in markdown  # build date and timings live in report.json only
    digest = json.loads((report.directory / "report.json").read_text())
    prov = digest["provenance"]
    assert prov["study_wall_seconds"] == 100 and prov["compute_seconds"] == 48.0
    assert {"date", "machine", "code_version", "report_seconds"} <= set(prov)
    index = (root / "report" / "README.md").read_text()
    assert f"[{STUDY}]({STUDY}/index.md)" in index
    assert "## Headline" in index and "470.0 [" in index and "ddqn-report" in index


@pytest.mark.slow
def test_cli_quick_report_from_spec_file(tmp_path, capsys):
    write_synthetic_study(tmp_path / "runs" / "_quick", with_failure=False)
    spec = tmp_path / "synth.toml"
    spec.write_text(
        'name = "synth"\ndescription = "Synthetic records."\nseeds = 5\n'
        '[[methods]]\nname = "lqr"\nkind = "controller"\npolicy = "lqr"\n'
        '[[methods]]\nname = "hc"\nkind = "agent"\ntrainer = "hill-climbing"\n'
        '[[variants]]\nname = "nominal"\n'
    )
    out_dir = tmp_path / "out"
    argv = ["report", str(spec), "--runs-dir", str(tmp_path / "runs"), "--out", str(out_dir), "--quick"]
    code = main([*argv, "--no-animation", "--no-figures", "--statistic", "median"])  # reads the text only
    out = capsys.readouterr().out
    assert code == 0, out
    assert "report synth: 25 complete runs, 0 failed" in out
    # Quick reports go to OUT/_quick (git-ignored), with their own index.
    markdown = (out_dir / "_quick" / "synth" / "index.md").read_text()
    assert (out_dir / "_quick" / "README.md").is_file() and not (out_dir / "README.md").exists()
    assert "(quick)" in markdown and "Synthetic records." in markdown
    assert 'policy = "lqr"' in markdown  # the spec, verbatim
    assert "MEDIAN over every seed, never solved = not reached [95% CI]" in markdown
    # The spec's method order comes first.
    assert markdown.index("| lqr |") < markdown.index("| hc |") < markdown.index("| ddqn |")
    code = main(["report", "missing-study", "--runs-dir", str(tmp_path / "runs"), "--out", str(out_dir)])
    assert code == 2 and "no run records" in capsys.readouterr().err


@pytest.mark.slow
def test_several_variants_are_strata_and_panels(tmp_path):
    import shutil

    from cartpole_lab.report.analysis import analyse
    from cartpole_lab.report.figures import greedy_curves_figure
    from cartpole_lab.report.tables import headline_rows

    root = write_synthetic_study(tmp_path / "runs")
    (root / "study.json").unlink()
    for run in list(root.iterdir()):
        twin = root / run.name.replace("-nominal-", "-heavy-")
        shutil.copytree(run, twin)
        config = json.loads((twin / "config.json").read_text())
        (twin / "config.json").write_text(json.dumps({**config, "variant": "heavy"}))
    reseal(root)
    analysis = analyse(load_study_records(STUDY, tmp_path / "runs"))
    assert analysis.variants == ["heavy", "nominal"]
    head = {r["method"]: r for r in headline_rows(analysis)}
    # Every method ran on both variants: pooled (stratified bootstrap), 10 runs, the same IQM as one.
    assert head["hc"]["variant"] == "pooled" and head["hc"]["variants"] == ["heavy", "nominal"]
    assert head["hc"]["runs"] == 10 and head["hc"]["final_last"] == pytest.approx(170.0)
    assert head["ddqn"]["runs"] == 8 and head["ddqn"]["failed"] == 2
    assert head["ddqn-hc"]["solved"] == 10 and head["ddqn-hc"]["greedy_steps"] == TEACHER_STEPS
    assert head["ddqn"]["stability"] == pytest.approx(2 / 3)
    fig = greedy_curves_figure(analysis, tmp_path / "out")
    wide = matplotlib.image.imread(tmp_path / "out" / fig.png)
    assert wide.shape[1] > 2.5 * wide.shape[0]  # the variants' panels side by side


@pytest.mark.slow
def test_readme_headline_block_is_generated_from_the_digests(built, tmp_path, capsys):
    from cartpole_lab.report.readme import END, START

    root, _ = built
    readme = root / "README.md"
    readme.write_text(f"# Project\n\nintro\n\n{START}\nstale text\n{END}\n\nafter\n")
    code = main(["report", "--readme", str(readme), "--out", str(root / "report")])
    assert code == 0, capsys.readouterr().err
    text = readme.read_text()
    assert "stale text" not in text and text.startswith("# Project") and text.endswith("after\n")
    block = text.split(START)[1].split(END)[0]
    assert "[synth](report/synth/index.md)" in block
    # the README's block is the findings; the headline tables are in report/README.md
    assert "| ddqn-hc |" not in block
    index = (root / "report" / "README.md").read_text()
    row = "| ddqn-hc | 5 | 5,000 [5,000, 5,000] (5/5 solved) | 0 [0, 0] | 1.00 [1.00, 1.00] | 470.0 ["
    assert row in index
    assert "| lqr | 5 | — (not trained) |" in index
    assert main(["report", "--readme", str(readme), "--out", str(root / "report")]) == 0
    assert readme.read_text() == text  # idempotent
    readme.write_text("# no markers\n")
    assert main(["report", "--readme", str(readme), "--out", str(root / "report")]) == 2
    assert "expected one line" in capsys.readouterr().err


def test_a_run_that_stops_before_the_budget_keeps_its_final_policy(tmp_path):
    from cartpole_lab.report.analysis import analyse

    write_synthetic_study(tmp_path / "runs")
    records = load_study_records(STUDY, tmp_path / "runs")
    for run in records.select("ddqn-report", "nominal"):  # as if it had stopped at its 195 rule
        run.evaluations = {k: v[:2] for k, v in run.evaluations.items()}
    analysis = analyse(records)
    assert analysis.budget.steps == 110_000  # not ddqn-report's 2,500, not hc's 15,000
    # its last evaluation (50) holds from step 2,500 to the budget: 50 / 500, not n/a and not 0
    assert analysis.group("ddqn-report", "nominal").values("auc") == pytest.approx([0.1] * 5)
    assert analysis.group("ddqn", "nominal").values("auc") == pytest.approx([33_050_000 / 55e6] * 4)


def test_code_version_is_dirty_only_for_code_changes(tmp_path):
    import subprocess

    from cartpole_lab.provenance import code_version

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "cartpole_lab").mkdir()
    (tmp_path / "cartpole_lab" / "code.py").write_text("x = 1\n")
    (tmp_path / "report").mkdir()
    (tmp_path / "report" / "report.json").write_text("{}\n")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = code_version(tmp_path)
    assert len(clean) == 40 and not clean.endswith("+dirty")
    (tmp_path / "report" / "report.json").write_text('{"built": 1}\n')  # a report being rebuilt
    assert code_version(tmp_path) == clean
    (tmp_path / "cartpole_lab" / "code.py").write_text("x = 2\n")
    assert code_version(tmp_path) == clean + "+dirty"


@pytest.mark.slow
def test_a_build_that_fails_leaves_the_previous_report_as_it_was(built, tmp_path, monkeypatch):
    root, _ = built
    out = tmp_path / "out"
    first = build_report(STUDY, root / "runs", out, figures=False)
    before = {p.relative_to(out): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}

    def fail(*args, **kwargs):
        raise RuntimeError("the disk went away")

    monkeypatch.setattr("cartpole_lab.report.build.write_digest", fail)  # the last file a build writes
    with pytest.raises(RuntimeError, match="disk went away"):  # this build would add the figures
        build_report(STUDY, root / "runs", out, figures=True)
    after = {p.relative_to(out): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    assert after == before and first.markdown.is_file()
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []  # no staging left behind
