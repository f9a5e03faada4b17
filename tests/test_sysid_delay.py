"""Issue 25's sysid targets: friction 0.3 without a local minimum, a 40 ms dead time from command-only logs.

Plants the docs do not use (cart 0.9 kg, pole 0.13 kg, half-length 0.42 m, Coulomb friction 0.3),
logs made by ``tests/sysid_fixture.py``, every fit from CartPole-v1's constants. The logs are
12 s long (``SECONDS``), the fits take seconds each: all slow. ``benchmarks/sysid_targets.py``
fits the targets' 20 s logs over several seeds.
"""

from __future__ import annotations

import json

import pytest

from cartpole_lab.cli import main
from cartpole_lab.model import CartPoleParams
from cartpole_lab.sysid import identify
from tests.sysid_fixture import make_log, write_fixture

TRUE = CartPoleParams(cart_mass=0.9, pole_mass=0.13, pole_half_length=0.42, cart_friction=0.3)
PHYSICAL = ["cart_mass", "pole_mass", "pole_half_length", "cart_friction"]
SECONDS = 12.0
"""Length of the logs: the targets hold with room to spare at 12 s (the worst parameter error
under 2 %, the limit is 5 %), and a fit costs about half of its cost on the targets' 20 s."""
RIG_LIKE = {"seconds": SECONDS, "amplitude": 4.0, "delay": 2, "noise": 0.01, "log_applied": False}


@pytest.fixture(scope="module")
def rig_log(tmp_path_factory):
    """The rig-like log (command only, noise 0.01, a 40 ms dead time), read by two tests."""
    return write_fixture(tmp_path_factory.mktemp("rig") / "rig.csv", TRUE, seed=0, **RIG_LIKE)


@pytest.mark.slow
def test_friction_0_3_is_found_without_a_local_minimum():
    log, _ = make_log(TRUE, seconds=SECONDS, amplitude=4.0, seed=0)
    result = identify(log, PHYSICAL)
    for name in PHYSICAL:
        assert result.estimates[name].value == pytest.approx(getattr(TRUE, name), rel=0.05), name
    assert result.trustworthy, result.problems
    assert [s["segment"] for s in result.stages][:3] == [4, 12, 25]  # the continuation ran


@pytest.mark.slow
def test_a_command_only_log_with_noise_and_a_40_ms_delay(tmp_path, capsys, rig_log):
    path = rig_log
    out = tmp_path / "params.json"
    fit = ",".join([*PHYSICAL, "actuator_delay"])
    assert main(["sysid", str(path), "--fit", fit, "--json", "--strict", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["force_source"] == "command" and data["trustworthy"]
    for name in PHYSICAL:
        assert data["estimates"][name]["value"] == pytest.approx(getattr(TRUE, name), rel=0.05), name
    assert abs(data["estimates"]["actuator_delay"]["value"] - 0.04) <= 0.02 + 1e-9  # within one step
    assert data["actuator"]["actuator_delay"] == pytest.approx(0.04)
    # the noise estimate is the sensor's, not the residuals' by construction
    for channel, value in data["residuals"]["noise_std"].items():
        assert value == pytest.approx(0.01, rel=0.15), channel
    assert CartPoleParams.from_dict(json.loads(out.read_text())).cart_friction == pytest.approx(0.3, rel=0.05)


@pytest.mark.slow
def test_without_the_delay_the_fit_says_it_cannot_be_trusted(capsys, rig_log):
    path = rig_log
    assert main(["sysid", str(path), "--fit", ",".join(PHYSICAL), "--strict"]) == 1
    text = capsys.readouterr().out
    assert "not trustworthy" in text
    (row,) = [line for line in text.splitlines() if "pole_mass" in line and "│" in line]
    assert "NO" in row and "yes" not in row
