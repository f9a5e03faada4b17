"""Claims of the seed report and our questions: whose methods a claim is tested on, the
Holm correction of each table, every seed compared, hill climbing on its training returns, and one
shaping claim on the declared primary shaping. Records are built in memory with known values."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cartpole_lab.agents.presets import preset_config
from cartpole_lab.report.analysis import StudyAnalysis, analyse
from cartpole_lab.report.build import primary_shaping
from cartpole_lab.report.claims import (
    ALPHA,
    HC_THRESHOLD,
    SHAPING_NOTE,
    ClaimResult,
    compare_values,
    correct,
    correction_summary,
    evaluate_claims,
    evaluate_questions,
    holm,
    is_seed_report_method,
    mann_whitney_p,
    on_seed_report_setup,
    report_hc_converged,
    seed_values,
    signed_rank_p,
)
from cartpole_lab.report.loader import RunRecord, StudyRecords
from cartpole_lab.study.spec import StudySpecError, parse_study

EVALS = 11
"""Greedy evaluations at training episodes 0, 10, ..., 100."""


def make_run(
    method: str,
    seed: int,
    trainer: str = "ddqn",
    options: dict[str, Any] | None = None,
    variant: str = "cartpole-v1",
    env: dict[str, Any] | None = None,
    shaping: dict[str, Any] | None = None,
    returns: np.ndarray | None = None,
    greedy: np.ndarray | None = None,
    final: float = 300.0,
    kind: str = "agent",
) -> RunRecord:
    """One complete run: training returns (length = return), greedy curve, final episodes."""
    r = np.full(100, 50.0) if returns is None else np.asarray(returns, dtype=float)
    steps = np.cumsum(r)
    g = np.full(EVALS, 100.0) if greedy is None else np.asarray(greedy, dtype=float)
    at = np.r_[0.0, steps[np.arange(1, EVALS) * (r.size // (EVALS - 1)) - 1]]
    config: dict[str, Any] = {
        "method": method,
        "variant": variant,
        "seed": seed,
        "kind": kind,
        "env": env or {"id": "CartPole-v1"},
        "options": dict(options or {}),
        "shaping": dict(shaping or {}),
    }
    if kind == "agent":
        config["trainer"] = trainer
    else:
        config["policy"] = trainer
    return RunRecord(
        run_id=f"{method}-{variant}-s{seed}",
        path=Path("."),
        method=method,
        variant=variant,
        seed=seed,
        kind=kind,
        status="complete",
        config=config,
        episodes={"episode": np.arange(1, r.size + 1.0), "return": r, "length": r, "env_steps": steps}
        if kind == "agent"
        else {},
        evaluations={
            "train_episode": np.arange(EVALS) * 10.0,
            "env_steps": at,
            "mean_return": g,
            "teacher_steps": np.zeros(EVALS),
        }
        if kind == "agent"
        else {},
        final={"variant": {"return": np.full(10, final)}},
        final_best={"variant": {"return": np.full(10, final)}} if kind == "agent" else {},
    )


def study(runs: list[RunRecord]) -> StudyAnalysis:
    return analyse(StudyRecords("claims", Path("."), runs))


def group(runs: list[RunRecord]):
    [g] = study(runs).groups
    return g


# --- which methods are the seed report's --------------------------------------------------------


@pytest.mark.parametrize(
    ("trainer", "options", "expected"),
    [
        ("ddqn", {}, True),  # the DDQNConfig defaults are the seed report's values
        ("ddqn", {"preset": "seed-report", "stop_on_solved": False}, True),
        ("ddqn", {"hidden": [64, 64], "lr": 1e-3, "buffer_size": 10_000, "epsilon_decay": 0.995}, True),
        (
            "ddqn",
            {"epsilon_decay_per_update": True, "truncation_as_terminal": True},
            True,
        ),  # as in the report
        ("ddqn", {"double": False}, True),  # the traditional DQN it compares DDQN with
        ("ddqn", {"preset": "stable", "hidden": [128, 128]}, False),
        ("ddqn", {"epsilon_start": 0.023}, False),
        ("ddqn", {"loss": "huber"}, False),
        ("ddqn", {"teacher": "hill-climbing", "prefill_episodes": 50}, True),  # its hybrid
        (
            "ddqn",
            {
                "teacher": "hill-climbing",
                "prefill_episodes": 50,
                "teacher_options": {"initial_noise": 0.01, "episodes_per_candidate": 1},
            },
            True,
        ),
        (
            "ddqn",
            {"teacher": "hill-climbing", "prefill_episodes": 50, "teacher_options": {"max_noise": 5.0}},
            False,
        ),
        ("ddqn", {"teacher": "lqr", "prefill_episodes": 50}, False),
        ("ddqn", {"teacher": "hill-climbing", "prefill_episodes": 50, "pretrain_steps": 2000}, False),
        (
            "ddqn",
            {"preset": "dqfd", **preset_config("dqfd"), "teacher": "hill-climbing"},
            False,
        ),  # peers' dqfd-hc
        ("ddqn", {"teacher": "lqr", "guided_steps": 250}, False),
        (
            "hill-climbing",
            {"initial_noise": 0.01, "solved_threshold": 180.0, "episodes_per_candidate": 5},
            True,
        ),
        ("hill-climbing", {"episodes_per_candidate": 1, "short_window_solved": True}, True),
        ("hill-climbing", {"initial_noise": 0.1}, False),
    ],
)
def test_seed_report_method_rule(trainer, options, expected):
    assert is_seed_report_method(group([make_run("m", 0, trainer, options)])) is expected


def test_seed_report_setup_is_cartpole_v1_nominal_and_unshaped():
    assert on_seed_report_setup(group([make_run("m", 0)]))
    assert on_seed_report_setup(group([make_run("m", 0, env={"id": "cartpole_lab/Balance-v0"})]))
    heavy = {"id": "cartpole_lab/Balance-v0", "params": {"masscart": 1.5}}
    assert not on_seed_report_setup(group([make_run("m", 0, env=heavy)]))
    latency = {"id": "cartpole_lab/Balance-v0", "options": {"latency_steps": 4}}
    assert not on_seed_report_setup(group([make_run("m", 0, env=latency)]))
    shaped = group([make_run("m", 0, shaping={"name": "lyapunov"})])
    assert not on_seed_report_setup(shaped) and on_seed_report_setup(shaped, shaping_allowed=True)


def _pair(x_opts: dict[str, Any], y_opts: dict[str, Any], n: int = 10) -> list[RunRecord]:
    """A hybrid ``x`` that solves at evaluation 1 and stays, a DDQN ``y`` that never solves."""
    runs = []
    for s in range(n):
        runs.append(
            make_run("x", s, options=x_opts, greedy=np.full(EVALS, 500.0), returns=np.full(100, 400.0))
        )
        runs.append(
            make_run("y", s, options=y_opts, greedy=np.full(EVALS, 100.0), returns=np.full(100, 20.0))
        )
    return runs


@pytest.mark.slow
def test_hybrid_claims_only_on_the_reports_own_methods():
    # The report's hybrid against the report's DDQN: claims (and not among our stability questions).
    a = study(_pair({"teacher": "hill-climbing", "prefill_episodes": 50}, {}))
    claims = evaluate_claims(a)
    assert any(c.claim.startswith("x has a higher mean training return over the first 50") for c in claims)
    assert all(c.section for c in claims)
    assert not any("more stable" in c.claim for c in evaluate_questions(a))
    # peers: dqfd-hc (the dqfd preset, epsilon from 0.023, pretraining) against ddqn-stable: none of
    # the report's claims; the comparisons are our questions.
    dqfd_hc = {"preset": "dqfd", **preset_config("dqfd"), "teacher": "hill-climbing"}
    stable = {"preset": "stable", **preset_config("fast-reach")}  # as runs record it
    a = study(_pair(dqfd_hc, stable))
    assert evaluate_claims(a) == []
    questions = {c.claim for c in evaluate_questions(a)}
    assert "x is more stable than y (greedy evaluations after a first solve)" in questions
    assert "x reaches greedy 475 in fewer env steps, teacher charged than y" in questions


def test_claims_off_the_reports_setup_are_not_tested():
    heavy = {"id": "cartpole_lab/Balance-v0", "params": {"masscart": 1.5}}
    runs = _pair({"teacher": "hill-climbing", "prefill_episodes": 50}, {})
    for r in runs:
        r.config["env"] = heavy
    assert evaluate_claims(study(runs)) == []


# --- p-values and the Holm correction --------------------------------------------------------------


def test_holm_is_the_step_down_adjustment():
    adjusted = holm([0.01, 0.04, np.nan, 0.03, 0.5])
    # four in the family: 4 x 0.01, then max(3 x 0.03, .), 2 x 0.04, 1 x 0.5
    np.testing.assert_allclose(adjusted, [0.04, 0.09, np.nan, 0.09, 0.5])
    assert holm([0.9, 0.8]).max() <= 1.0


def test_p_values_are_scipys():
    from scipy import stats

    a, b = np.arange(10.0), np.arange(10.0) + 3.5
    assert mann_whitney_p(a, b) == pytest.approx(stats.mannwhitneyu(a, b).pvalue)
    assert mann_whitney_p(np.full(5, np.inf), np.full(5, np.inf)) == 1.0  # nobody solved: no evidence
    x = np.array([0.2, 0.6, 0.7, 0.9, 0.8, 0.65])
    assert signed_rank_p(x, 0.5) == pytest.approx(stats.wilcoxon(x - 0.5).pvalue)
    assert signed_rank_p(np.full(4, 0.5), 0.5) == 1.0


def _chance_table(rng: np.random.Generator, k: int = 30, n: int = 10) -> list[ClaimResult]:
    """``k`` comparisons of two methods drawn from the same distribution, each written the way its
    PoI points (so every comparison significant by chance reads "held")."""
    out = []
    for i in range(k):
        a, b = rng.normal(size=n), rng.normal(size=n)
        if np.mean(a[:, None] > b[None, :]) < 0.5:
            a, b = b, a
        res = compare_values(f"comparison {i}", "v", a, b, True, seed=i)
        assert res is not None
        out.append(res)
    return out


@pytest.mark.slow
def test_thirty_chance_comparisons_hold_none_after_holm():
    """A claims table with 30 chance-level comparisons yields no "held" after correction."""
    held_before = 0
    for table in range(5):
        raw = _chance_table(np.random.default_rng(table))
        held_before += sum(c.verdict == "held" for c in raw)
        corrected = correct(raw)
        assert len(corrected) == 30 and all((c.n_x, c.n_y) == (10, 10) for c in corrected)
        assert not [c for c in corrected if c.verdict == "held"]
        assert [c.verdict_uncorrected for c in corrected] == [c.verdict for c in raw]
        changed = sum(c.verdict == "held" for c in raw)
        assert sum(c.changed for c in corrected) == changed
        assert correction_summary(corrected) == (
            f"Holm correction over 30 comparisons at family-wise level {ALPHA:g}: {changed} "
            f"verdict{'s' if changed != 1 else ''} changed from held/did not hold to inconclusive."
        )
    # the uncorrected CI rule alone would have reported claims held (the test can fail without Holm)
    assert held_before >= 3


@pytest.mark.slow
def test_real_effects_survive_the_correction():
    rng = np.random.default_rng(7)
    raw = _chance_table(rng, k=25)
    for i in range(5):
        a, b = rng.normal(size=10) + 10.0, rng.normal(size=10)
        raw.append(compare_values(f"real {i}", "v", a, b, True, seed=i))
    corrected = correct(raw)
    assert [c.verdict for c in corrected[25:]] == ["held"] * 5
    assert all(c.p_holm < ALPHA for c in corrected[25:])
    assert all(c.verdict != "held" for c in corrected[:25])


def test_level_claims_outside_the_family_keep_their_verdict():
    tested = compare_values("c", "v", np.zeros(10), np.ones(10), True, seed=0)
    printed = ClaimResult("printed", "v", "held", "", tested.estimate)  # no p-value: a range check
    corrected = correct([tested, printed])
    assert corrected[1].verdict == "held" and not corrected[1].in_family
    assert "1 without a test" in correction_summary(corrected)


# --- every seed counts ---------------------------------------------------------------------------


def test_every_seed_is_compared_unsolved_as_the_worst():
    never = np.full(EVALS, 100.0)
    stays = np.full(EVALS, 500.0)
    runs = [
        make_run(
            "x",
            s,
            options={"teacher": "hill-climbing", "prefill_episodes": 50},
            greedy=stays if s < 7 else never,
        )
        for s in range(10)
    ]
    runs += [make_run("y", s, greedy=np.r_[100.0, 500.0, np.full(EVALS - 2, 100.0)]) for s in range(9)]
    a = study(runs)
    x = a.group("x", "cartpole-v1")
    np.testing.assert_array_equal(seed_values(x, "stability"), [1.0] * 7 + [0.0] * 3)
    np.testing.assert_array_equal(x.values("stability"), seed_values(x, "stability"))  # the measure too
    [stable] = [c for c in evaluate_claims(a) if "more stable" in c.claim]
    assert (stable.n_x, stable.n_y) == (10, 9)
    # 7 of x's seeds at 1 beat all 9 of y's at 0; x's 3 unsolved seeds tie them
    assert stable.estimate.value == pytest.approx((7 * 9 + 0.5 * 3 * 9) / 90)
    assert "n = 10 vs 9 seeds" in stable.evidence and "stability 0" in stable.note
    [steps] = [c for c in evaluate_questions(a) if "fewer env steps, teacher charged" in c.claim]
    assert (steps.n_x, steps.n_y) == (10, 9) and "solved 7/10 vs 9/9" in steps.evidence


# --- hill climbing on its own training returns -----------------------------------------------------


def _hc_study(share: float, n: int = 10) -> StudyAnalysis:
    """The report's hill climbing as it ran (one episode per candidate): ``share`` of each seed's
    100 training returns at 200, the others at 20; a corrected twin whose final return is 500."""
    k = round(share * 100)
    runs = []
    for s in range(n):
        r = np.r_[np.full(100 - k, 20.0), np.full(k, 200.0)]
        runs.append(make_run("hc-report", s, "hill-climbing", {"episodes_per_candidate": 1}, returns=r))
        runs.append(make_run("hc", s, "hill-climbing", {}, returns=np.full(100, 20.0), final=500.0))
    return study(runs)


@pytest.mark.slow
def test_hc_180_is_tested_on_the_training_returns_of_the_report_hill_climbing():
    claims = evaluate_claims(_hc_study(0.8))
    [c] = [c for c in claims if c.section == "5.1 Hill Climbing Only"]
    assert c.claim.startswith("hc-report (hill climbing, as in the report)")
    assert c.estimate.value == pytest.approx(0.8) and c.n_x == 10
    assert c.verdict == "held"  # 10 seeds at 0.8 > 0.5: signed-rank p = 2 / 2**10, alone in its family
    assert "ever reached 180: 10/10" in c.evidence
    assert "stopping test" in c.evidence and "frequently" in c.note
    # the corrected learner's final greedy return (500 here) is not what it is tested on
    low = evaluate_claims(_hc_study(0.2))
    [c] = [c for c in low if c.section == "5.1 Hill Climbing Only"]
    assert c.verdict == "did not hold" and c.estimate.value == pytest.approx(0.2)


def test_report_hc_stopping_test_takes_short_windows_as_its_code():
    assert report_hc_converged(np.array([200.0]))  # the mean of one episode, as the report's code
    assert not report_hc_converged(np.full(300, HC_THRESHOLD - 1))
    assert report_hc_converged(np.r_[np.full(100, 100.0), np.full(100, 300.0)])


# --- shaping: one claim per measure on the primary shaping --------------------------------------------


def _shaping_study() -> StudyAnalysis:
    runs = []
    env = {"id": "cartpole_lab/Balance-v0"}
    for variant, shaping in (
        ("none", {}),
        ("lyapunov", {"name": "lyapunov"}),
        ("energy", {"name": "energy"}),
    ):
        for method, opts in (("ddqn", {}), ("ddqn-hc", {"teacher": "hill-climbing", "prefill_episodes": 50})):
            for s in range(4):
                runs.append(make_run(method, s, options=opts, variant=variant, env=env, shaping=shaping))
    return study(runs)


@pytest.mark.slow
def test_shaping_is_one_claim_per_measure_on_the_primary_shaping():
    a = _shaping_study()
    claims = [c for c in evaluate_claims(a, primary_shaping="lyapunov") if c.section.startswith("1 ")]
    # two measures (convergence speed in its units, stability) x the report's two learners
    assert len(claims) == 4
    assert all("primary shaping lyapunov" in c.claim for c in claims)
    assert all(c.note == SHAPING_NOTE.format(primary="lyapunov") and "defect 6" in c.note for c in claims)
    assert sum("training episodes" in c.claim for c in claims) == 2
    assert not any("energy" in c.claim for c in evaluate_claims(a, primary_shaping="lyapunov"))
    assert not [c for c in evaluate_claims(a) if c.section.startswith("1 ")]  # none declared: no claim
    questions = [c.claim for c in evaluate_questions(a, primary_shaping="lyapunov")]
    assert sum("with energy shaping (exploratory)" in q for q in questions) == 6
    assert sum("with lyapunov shaping (primary)" in q for q in questions) == 6


def test_primary_shaping_is_declared_in_the_spec():
    spec = {
        "name": "s",
        "seeds": 1,
        "evaluation": {"final_episodes": 100},
        "methods": [{"name": "ddqn", "kind": "agent", "trainer": "ddqn"}],
        "variants": [{"name": "none"}, {"name": "lyapunov", "shaping": {"name": "lyapunov"}}],
        "report": {"primary_shaping": "lyapunov"},
    }
    assert parse_study(spec).report.primary_shaping == "lyapunov"
    assert primary_shaping(spec) == "lyapunov" and primary_shaping({}) is None
    with pytest.raises(StudySpecError, match="primary_shaping"):
        parse_study({**spec, "report": {"primary_shaping": "barrier"}})


def test_shipped_shaping_study_declares_lyapunov():
    from cartpole_lab.study.spec import load_study

    path = Path(__file__).resolve().parents[1] / "studies" / "shaping.toml"
    assert load_study(path).report.primary_shaping == "lyapunov"
