"""Controllers on the cartpole_lab environments."""

import numpy as np
import pytest

from cartpole_lab import evaluate, load_policy
from cartpole_lab.analysis import ObservationRecorder


@pytest.mark.slow
@pytest.mark.parametrize(
    ("env_id", "action", "forces"),
    [
        ("cartpole_lab/SwingUpContinuous-v0", "continuous", None),
        ("cartpole_lab/SwingUp-v0", "discrete", (-10.0, 0.0, 10.0)),
    ],
)
def test_energy_lqr_swings_up_and_holds_on_the_swingup_envs(env_id, action, forces):
    policy = ObservationRecorder(load_policy("energy-lqr", action=action, forces=forces))
    result = evaluate(policy, env_id, episodes=8, seed=100)
    assert np.all(result.truncated) and not result.terminated.any()  # cart on the track throughout
    last = np.stack(policy.last)  # (100, episodes, 4): the last 100 observations
    assert np.all(np.abs(last[:, :, 2]) < 0.2)  # upright to the end
    assert np.all(result.time_to_upright < 5.0)


def test_observation_recorder_keeps_the_last_steps():
    recorder = ObservationRecorder(load_policy("lqr"), keep=3)
    recorder.reset(2)
    for k in range(5):
        recorder.act_batch(np.full((2, 4), 0.01 * k))
    assert len(recorder.last) == 3 and recorder.last[0][0, 0] == 0.02
    with pytest.raises(ValueError, match="keep"):
        ObservationRecorder(load_policy("lqr"), keep=0)
