"""The README's Findings, the report index and the records' staleness."""

import json
import random
import subprocess

import pytest

from cartpole_lab.provenance import TRAINING_CODE_PATHS, records_staleness
from cartpole_lab.report import build_report, digests
from cartpole_lab.report.readme import END, MAX_FINDINGS, START, findings, headline_markdown, update_readme
from tests.report_synthetic import STUDY, write_synthetic_study


def _git(repo, *args):
    return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, check=True).stdout.strip()


def _commit(repo, path, text):
    f = repo / path
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(text)
    _git(repo, "add", path)
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", f"change {path}")
    return _git(repo, "rev-parse", "HEAD")


@pytest.fixture
def repo(tmp_path):
    r = tmp_path / "repo"
    r.mkdir()
    _git(r, "init", "-q")
    return r


@pytest.mark.slow
def test_staleness_counts_only_training_code_commits_since_the_records(repo):
    made = _commit(repo, "cartpole_lab/agents/ddqn.py", "a = 1\n")
    assert records_staleness(made, repo) == {
        "records_commit": made,
        "training_code_commits_since": 0,
        "training_code_changed_files": [],
        "records_stale_text": "records current",
    }
    _commit(repo, "docs/report.md", "words\n")  # not training code
    _commit(repo, "cartpole_lab/report/layout.py", "x = 1\n")  # the report's code: not training code
    assert records_staleness(made + "+dirty", repo)["training_code_commits_since"] == 0
    _commit(repo, "cartpole_lab/envs/single.py", "b = 1\n")
    _commit(repo, "cartpole_lab/evaluation.py", "c = 1\n")
    _commit(repo, "cartpole_lab/agents/ddqn.py", "a = 2\n")
    _commit(repo, "cartpole_lab/study/best.py", "d = 1\n")  # export-best: no run executes it
    stale = records_staleness(made, repo)
    assert stale["training_code_commits_since"] == 3
    assert stale["records_stale_text"] == (
        f"records made by {made[:12]}, training code changed since in 3 commits "
        "(agents/ddqn.py, envs/single.py, evaluation.py)"
    )
    assert {"cartpole_lab/agents", "cartpole_lab/envs", "cartpole_lab/study"} <= set(TRAINING_CODE_PATHS)
    # a commit git does not know, no commit at all, no checkout: unknown, never "current"
    assert (
        records_staleness("0123456789abcdef0123456789abcdef01234567", repo)["training_code_commits_since"]
        is None
    )
    assert records_staleness("not recorded", repo)["training_code_commits_since"] is None
    outside = repo.parent / "plain"
    outside.mkdir()
    assert "unknown" in records_staleness(made, outside)["records_stale_text"]


@pytest.mark.slow
def test_build_writes_the_staleness_into_provenance_and_the_header(tmp_path, monkeypatch):
    write_synthetic_study(tmp_path / "runs")
    manifest = tmp_path / "runs" / STUDY / "study.json"
    data = json.loads(manifest.read_text())
    data["git_commit"] = "abcdef1234567890"
    manifest.write_text(json.dumps(data))
    seen = []

    def fake(version, path=None):
        seen.append(version)
        return {
            "records_commit": version,
            "training_code_commits_since": 7,
            "records_stale_text": f"records made by {version[:12]}, training code changed since in 7 commits",
        }

    monkeypatch.setattr(digests, "records_staleness", fake)
    report = build_report(STUDY, tmp_path / "runs", tmp_path / "report", figures=False)
    prov = json.loads((report.directory / "report.json").read_text())["provenance"]
    assert set(seen) == {"abcdef1234567890"}  # the build asks, and the index it rewrites asks again
    assert prov["records_code_version"] == "abcdef1234567890"
    assert prov["training_code_commits_since"] == 7
    header = report.markdown.read_text().split("## ")[0]
    assert "records made by abcdef123456, training code changed since in 7 commits" in header


def _digest(name, **parts):
    d = {"name": name, "description": f"study {name}", "provenance": {"statistic": "iqm"}, "runs": {}}
    d.update(parts)
    return d


def _target(name, met, measure="greedy_steps", method="m", measured="1/10 seeds"):
    return {"target": name, "met": met, "measure": measure, "method": method, "measured_text": measured}


ROWS = [
    {
        "method": "m",
        "trained": True,
        "seeds": 10,
        "stability": 0.42,
        "final_last": 296.2,
        "final_best": 500.0,
    },
    {"method": "lqr", "trained": False, "final_last": 500.0},
]


def test_findings_are_capped_ranked_breadth_first_and_deterministic():
    digests = [
        _digest(
            f"s{i:02d}",
            targets=[_target("fast", True), _target("keeps", False, measure="stability")],
            claims=[{"verdict": "held"}, {"verdict": "inconclusive"}],
            headline=ROWS,
        )
        for i in range(8)
    ]
    got = findings(digests)
    assert MAX_FINDINGS == 12  # at most twelve lines
    assert len(got) == MAX_FINDINGS
    # every study's first finding (its targets) before any study's second
    assert [f.study for f in got[:8]] == [f"s{i:02d}" for i in range(8)]
    assert all(f.kind == 0 for f in got[:8]) and all(f.kind == 2 for f in got[8:])
    shuffled = digests[:]
    random.Random(3).shuffle(shuffled)
    assert [f.markdown() for f in findings(shuffled)] == [f.markdown() for f in got]
    assert len(findings(digests, limit=3)) == 3


def test_each_finding_has_its_number_its_caveat_and_its_link():
    d = _digest(
        "stab",
        targets=[
            _target("m: median steps <= 15,000", True, measured="11,032"),
            _target("m: best-checkpoint final IQM 500", True, measure="final_best", measured="500"),
            _target("m: stays solved", False, measure="stability", measured="0/10 seeds"),
        ],
        claims=[{"verdict": "held"}, {"verdict": "did not hold"}],
        questions=[{"verdict": "inconclusive"}],
        headline=ROWS,
    )
    lines = [f.markdown() for f in findings([d], link_prefix="report")]
    target, claims = lines
    assert target.startswith("**[stab](report/stab/index.md)**: Targets: 2 of 3 met; missed: m: stays solved")
    assert "measured 0/10 seeds" in target
    assert (
        "m: best-checkpoint final IQM 500 is met by the best checkpoint only (last checkpoint 296.2)"
        in target
    )
    assert "10 seeds per method and variant" in target
    assert "Claims of the project report: 1 held, 1 did not hold, 0 inconclusive" in claims
    assert "our questions: 0 held, 0 did not hold, 1 inconclusive" in claims
    assert "3 comparisons, no multiple-comparison correction" in claims
    # a correction the verdict rows carry is named instead
    d["claims"] = [
        {"verdict": "held", "correction": "Holm", "p_value": 0.001},
        {"verdict": "did not hold", "correction": "Holm", "p_value": float("nan")},
    ]
    [_, claims] = [f.markdown() for f in findings([d])]
    # the question of this digest has no p-value: 1 test of 3 rows
    assert "1 test, verdicts after Holm multiple-comparison correction per table" in claims
    assert "(2 rows without a test: range checks or not compared)" in claims


def test_who_wins_finding_has_no_caveat_of_its_own():
    plants = [
        {
            "plant": "p",
            "last": {},
            "best": {"won": True, "learner": "m", "learner_score": 400.0},
            "teacher": "lqr",
            "teacher_score": 100.0,
        }
    ]
    answer = {
        "met_last": False,
        "met_best": False,
        "plants": ["p", "q"],
        "tried": ["p"],
        "won_last": {},
        "won_best": {"p": "m"},
        "failing_plants": plants,
    }
    [f] = findings([_digest("t", beat_the_teacher=answer)])
    assert f.kind == 1 and f.text.startswith("Beat the teacher (a taught learner")
    assert "p (best checkpoint only): m IQM 400.0" in f.text
    assert f.caveat == ""
    assert findings([_digest("t", moonshot=answer)]) == []  # the old key is not read


def test_what_to_use_carries_the_keeping_of_the_method_it_names():
    cost = [
        {"method": "m", "variant": "v", "seeds": 10, "solved": 10, "steps_iqm": 1000.0, "steps_max": 2000.0},
        {"method": "lqr", "variant": "v", "seeds": 10, "solved": 0, "steps_iqm": float("nan")},
    ]
    [f] = findings([_digest("c", cost=cost, headline=ROWS)])
    assert f.text.startswith("What to use:") and " m " in f.text
    assert "m: stability 0.42, last checkpoint 296.2 against best 500.0" in f.caveat


@pytest.mark.slow
def test_readme_block_is_the_findings_and_the_index_has_the_tables(tmp_path, capsys):
    from cartpole_lab.cli import main

    write_synthetic_study(tmp_path / "runs")
    build_report(STUDY, tmp_path / "runs", tmp_path / "report", figures=False)
    readme = tmp_path / "README.md"
    readme.write_text(f"# P\n\n{START}\nSTALE-TEXT\n{END}\n")
    assert main(["report", "--readme", str(readme), "--out", str(tmp_path / "report")]) == 0
    block = readme.read_text().split(START)[1].split(END)[0]
    assert "|---|" not in block and "STALE-TEXT" not in block  # no table in the README
    bullets = [line for line in block.splitlines() if line.startswith("- ")]
    assert 1 <= len(bullets) <= MAX_FINDINGS
    assert all(f"[{STUDY}](report/{STUDY}/index.md)" in line for line in bullets)
    assert "[report/README.md](report/README.md)" in block
    index = (tmp_path / "report" / "README.md").read_text()
    assert f"### {STUDY}" in index and "| ddqn-hc | 5 | 5,000 [5,000, 5,000] (5/5 solved)" in index
    assert "records' commit not recorded: staleness unknown" in index  # the synthetic manifest has none
    assert headline_markdown(tmp_path / "report") in readme.read_text()
    update_readme(readme, tmp_path / "report")
    assert readme.read_text().count(START) == 1
