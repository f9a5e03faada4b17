"""The predictive filter's cheaper discrete choice (the proposal certified first, alone) picks exactly
what certifying every allowed force would pick, with pushes, a slew limit and latency."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_lab.model import CartPoleParams
from cartpole_lab.safety import PredictiveSafetyFilter, SafetyLimits

PARAMS = CartPoleParams()


def _exhaustive(
    flt: PredictiveSafetyFilter, z: np.ndarray, proposed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The reference: every allowed force certified, the nearest certified one to the proposal."""
    allowed = np.asarray(flt.forces)
    n, k = len(z), len(allowed)
    cand = np.broadcast_to(allowed, (n, k))
    margins = flt.margins(np.repeat(z, k, axis=0), cand.reshape(-1), np.repeat(flt.previous, k)).reshape(n, k)
    safe = margins >= 0.0
    if flt.limits.slew is not None:
        lo, hi = flt.window()
        inside = (cand >= lo[:, None] - 1e-9) & (cand <= hi[:, None] + 1e-9)
        inside[~inside.any(axis=1)] = True
        safe &= inside
    prop = allowed[np.abs(proposed[:, None] - allowed[None, :]).argmin(axis=1)]
    best = cand[np.arange(n), np.where(safe, np.abs(cand - prop[:, None]), np.inf).argmin(axis=1)]
    none = ~safe.any(axis=1)
    return np.where(none, cand[np.arange(n), margins.argmax(axis=1)], best), none


@pytest.mark.parametrize(
    "latency, slew, forces, horizon",
    [
        pytest.param(0, None, (-10.0, 10.0), 150, marks=pytest.mark.slow),
        pytest.param(2, None, (-10.0, 10.0), 150, marks=pytest.mark.slow),
        pytest.param(0, 10.0, (-10.0, -5.0, 0.0, 5.0, 10.0), 150, marks=pytest.mark.slow),
        (0, 10.0, (-10.0, -5.0, 0.0, 5.0, 10.0), 40),
    ],
)
def test_the_proposal_first_choice_is_the_exhaustive_one(latency, slew, forces, horizon) -> None:
    flt = PredictiveSafetyFilter(
        PARAMS,
        SafetyLimits(x_max=1.0, slew=slew),
        latency=latency,
        forces=forces,
        horizon=horizon,
        disturbances=[("pole", 0.3)],
    )
    rng = np.random.default_rng(3)
    n = 64
    flt.reset(n)
    states = rng.uniform([-0.95, -1.5, -0.15, -1.0], [0.95, 1.5, 0.15, 1.0], size=(n, 4))
    choices = 0
    for _ in range(6):  # a few steps: commands in flight and the slew's previous force differ per loop
        proposed = rng.choice(np.asarray(forces), size=n)
        z = flt.loop_states(states)
        expected, expected_fallback = _exhaustive(flt, z, proposed)
        out = flt.filter_batch(states, proposed)
        np.testing.assert_array_equal(out.forces, expected)
        np.testing.assert_array_equal(out.fallback, expected_fallback)
        choices += int(out.intervened.sum())
        states = states + rng.normal(0.0, 0.05, size=states.shape)
    assert choices > 0  # the states reach the cases where the proposal is replaced
