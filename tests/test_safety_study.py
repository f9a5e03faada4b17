"""studies/safety.toml charges an intervention enough for the learner to learn to avoid it.

Behind a filter, an action the filter changes does not end the episode: the penalty is all the
learner learns from. At 0.1 a step (a tenth of the step's reward, against Q-values of about
1 / (1 - gamma) = 100) the rate did not fall (docs/safety.md, "The penalty"); the study charges the
largest change the filter can make (a discrete flip, or a continuous force moved across the whole
range) at least the largest reward of a step."""

from __future__ import annotations

from pathlib import Path

from cartpole_lab.safety import SafetyConfig
from cartpole_lab.study import load_study

STUDY = Path(__file__).resolve().parent.parent / "studies" / "safety.toml"


def test_every_filtered_variant_charges_a_full_change_at_least_a_steps_reward() -> None:
    spec = load_study(STUDY)
    filtered = 0
    for variant in spec.variants:
        config = SafetyConfig.coerce(variant.options["safety"])
        if config.filter == "none":
            continue
        filtered += 1
        full_change = 2.0 if config.penalty_scale == "change" else 1.0  # |dF| / force_max of a flip
        assert config.penalty * full_change >= 1.0, variant.name
    assert filtered == 6
