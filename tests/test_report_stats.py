import numpy as np
import pytest

from cartpole_lab.report import stats


def test_iqm_of_known_data():
    # Sorted: 1 2 3 4 5 6 100 200; the middle half is 3 4 5 6.
    assert stats.iqm([1, 2, 3, 4, 100, 200, 5, 6]) == pytest.approx(4.5)
    assert stats.iqm(np.arange(1, 9, dtype=float)) == pytest.approx(4.5)
    x = np.array([[1.0, 2, 3, 4], [10, 10, 10, 1000]])
    np.testing.assert_allclose(stats.iqm(x, axis=-1), [2.5, 10.0])


def test_interval_contains_true_value_on_easy_case():
    rng = np.random.default_rng(123)
    x = rng.normal(5.0, 1.0, size=200)
    for statistic in ("iqm", "median", "mean"):
        est = stats.aggregate(x, statistic)
        assert est.n == 200
        assert est.low < 5.0 < est.high
        assert est.high - est.low < 0.6
        assert est.low <= est.value <= est.high


def test_interval_is_deterministic_and_degenerate_cases():
    x = [1.0, 2.0, 4.0, 8.0, 16.0]
    assert stats.aggregate(x, seed=3) == stats.aggregate(x, seed=3)
    same = stats.aggregate([7.0] * 6)
    assert (same.value, same.low, same.high) == (7.0, 7.0, 7.0)
    one = stats.aggregate([3.0])
    assert one.value == 3.0 and np.isnan(one.low) and one.n == 1
    assert stats.aggregate([]).n == 0
    assert stats.aggregate([1.0, np.nan, 3.0]).n == 2  # NaN: not measured


def test_stratified_bootstrap_pools_strata():
    a = np.full(6, 10.0)
    b = np.full(6, 20.0)
    est = stats.stratified_aggregate([a, b], "mean")
    # Each stratum is resampled within itself, so the pooled mean cannot move: zero width.
    assert est.value == pytest.approx(15.0)
    assert est.low == pytest.approx(15.0) and est.high == pytest.approx(15.0)
    assert est.n == 12
    # An unstratified bootstrap of the pooled runs would vary.
    assert stats.aggregate(np.r_[a, b], "mean").high > 15.5


def test_probability_of_improvement():
    dominated = stats.probability_of_improvement([10, 11, 12, 13], [1, 2, 3])
    assert (dominated.value, dominated.low, dominated.high) == (1.0, 1.0, 1.0)
    assert stats.verdict(dominated) == "held"
    reverse = stats.probability_of_improvement([1, 2, 3], [10, 11, 12, 13])
    assert reverse.value == 0.0 and stats.verdict(reverse) == "did not hold"
    tie = stats.probability_of_improvement([5, 5, 5], [5, 5, 5])
    assert tie.value == 0.5 and stats.verdict(tie) == "inconclusive"
    # Fewer is better; a seed that never solved (inf) ranks last; ties count one half.
    steps = stats.probability_of_improvement(
        [100, 200, np.inf], [300, np.inf, np.inf], higher_is_better=False
    )
    assert steps.value == pytest.approx(7 / 9)
    rng = np.random.default_rng(0)
    noisy = stats.probability_of_improvement(rng.normal(0, 1, 30), rng.normal(0, 1, 30))
    assert noisy.low < 0.5 < noisy.high and stats.verdict(noisy) == "inconclusive"


def test_curve_band_handles_ragged_runs():
    c = np.array([[1.0, 2.0, 3.0], [1.0, 4.0, np.nan], [1.0, 6.0, np.nan]])
    band = stats.curve_band(c, "mean")
    np.testing.assert_array_equal(band.n, [3, 3, 1])
    np.testing.assert_allclose(band.value, [1.0, 4.0, 3.0])
    assert band.low[0] == band.high[0] == 1.0  # identical runs: zero width
    assert band.low[1] < 4.0 < band.high[1]
    assert np.isnan(band.low[2])  # one run: no interval
    with pytest.raises(ValueError, match="curves"):
        stats.curve_band(np.zeros(3))


def test_solve_needs_full_windows():
    assert stats.solve_episode(np.full(99, 500.0), 195) is None  # fewer than 100 episodes never solve
    assert stats.solve_episode(np.full(100, 500.0), 195) == 99
    r = np.r_[np.zeros(50), np.full(200, 200.0)]
    assert stats.solve_episode(r, 195) == 147  # 98 episodes of 200 in the window: mean 196
    steps = np.cumsum(r) + 1000
    assert stats.steps_to_solve(r, steps, 195) == steps[147]
    assert stats.steps_to_solve(r, steps, 475) == np.inf


class _FakeGroup:
    def __init__(self, method: str, steps: list[float]) -> None:
        self.method, self.variant, self._steps = method, "v", np.asarray(steps, dtype=float)

    def values(self, attr: str, key: str | None = None) -> np.ndarray:
        return self._steps


def test_steps_to_solve_claim_verdicts() -> None:
    from cartpole_lab.report.claims import compare_groups

    inf = np.inf
    both_never = compare_groups(
        "c",
        _FakeGroup("a", [inf] * 5),
        _FakeGroup("b", [inf] * 5),
        "steps_to_solve",
        "475",
        False,
        0,
        solve=True,
    )
    assert both_never.verdict == "inconclusive" and "neither solved" in both_never.evidence
    x_never = compare_groups(
        "c",
        _FakeGroup("a", [inf] * 5),
        _FakeGroup("b", [1e4] * 5),
        "steps_to_solve",
        "475",
        False,
        0,
        solve=True,
    )
    assert x_never.verdict == "did not hold" and "a never solved" in x_never.evidence
    x_faster = compare_groups(
        "c",
        _FakeGroup("a", [1e3, 2e3, 3e3, 4e3, 5e3]),
        _FakeGroup("b", [1e4] * 5),
        "steps_to_solve",
        "475",
        False,
        0,
    )
    assert x_faster.verdict == "held"


def test_a_never_solved_seed_counts_as_infinite_in_the_aggregate() -> None:
    # one rule everywhere, inf steps stay in (NaN, "not measured", is left out)
    inf = np.inf
    est = stats.aggregate([1000.0, 2000.0, inf, inf], "iqm", n_resamples=200)
    assert est.value == inf and est.n == 4 and est.high == inf and not np.isnan(est.low)
    est = stats.aggregate(
        [1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0, 7000.0, inf], "iqm", n_resamples=200
    )
    assert est.value == pytest.approx(4500.0) and est.high == inf  # outside the middle half: finite
    assert stats.aggregate([inf] * 3, "iqm", n_resamples=200).low == inf  # never NaN from inf - inf
    assert stats.aggregate([1.0, np.nan, 3.0], "mean", n_resamples=200).n == 2
