import imageio.v3 as iio
import numpy as np
import pytest

from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.policies import load_policy
from cartpole_lab.report.animation import animate_policies, animate_study
from cartpole_lab.report.loader import load_study_records
from tests.report_synthetic import STUDY, write_synthetic_study


@pytest.fixture(autouse=True)
def _headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")


def test_policies_side_by_side_from_the_same_state(tmp_path):
    policies = {
        "lqr": load_policy("lqr"),
        "lqr-wrong-model": load_policy("lqr", params=CartPoleParams(pole_mass=0.5, pole_half_length=1.0)),
    }
    [gif] = animate_policies(policies, tmp_path / "a.gif", steps=40, mp4=False)
    frames = iio.imread(gif)
    assert frames.ndim == 4 and frames.shape[0] == 21  # the reset frame + every 2nd of 40 steps
    width = frames.shape[2] // 2
    left, right = frames[0, 30:, :width], frames[0, 30:, width:]
    np.testing.assert_array_equal(left, right)  # same initial state, below the name strip
    assert not np.array_equal(frames[-1, 30:, :width], frames[-1, 30:, width:])  # different policies


@pytest.mark.slow
def test_study_animation_names_policies_it_cannot_load(tmp_path):
    write_synthetic_study(tmp_path / "runs")
    records = load_study_records(STUDY, tmp_path / "runs")
    files, note = animate_study(records, tmp_path / "report", steps=10)
    assert [f.name for f in files if f.suffix == ".gif"] == ["policies.gif"]
    assert files[0].is_file() and iio.imread(files[0]).shape[0] == 6
    # The synthetic agents saved no model: they are named as left out, the controller is drawn.
    assert "hc (" in note and "ddqn-hc (" in note and "lqr" not in note
