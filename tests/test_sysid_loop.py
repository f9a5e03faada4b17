"""Identification end to end: logs of ``cartpole-lab loop`` on a simulated plant, read by ``sysid``."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.cli import main
from cartpole_lab.controllers import LQRController
from cartpole_lab.model import CartPoleParams
from cartpole_lab.rig import PRBS, SimulatedPlant, run_loop
from cartpole_lab.rig import loop as rig_loop
from cartpole_lab.sysid import LOG_COLUMNS, read_log, write_log

TRUE = {"cart_mass": 1.2, "pole_mass": 0.15, "pole_half_length": 0.4}
"""The plant: 20 %, 50 % and -20 % off CartPole-v1's constants, on which the LQR is designed."""

THETA_COUNT = 2 * math.pi / 4096  # a 12-bit pole encoder


def test_one_log_schema_written_by_the_loop_read_by_sysid(tmp_path):
    assert LOG_COLUMNS is rig_loop.LOG_COLUMNS
    path = tmp_path / "run.csv"
    plant = SimulatedPlant(rig={"motor_time_constant": 0.03}, effects={"sensor_noise": 0.001}, seed=2)
    result = run_loop(
        load_policy("lqr", action="continuous"), plant, 50, 2, log=path, realtime=False, excitation=PRBS(2.0)
    )
    assert result.fault is None
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == LOG_COLUMNS
    log = read_log(path)
    assert len(log) == len(rows) == 100 and log.dt == pytest.approx(0.02)
    np.testing.assert_array_equal(log.obs[:, 2], [float(r["theta_rad"]) for r in rows])
    np.testing.assert_array_equal(log.force_cmd, [float(r["force_cmd_N"]) for r in rows])
    np.testing.assert_array_equal(log.force_applied, [float(r["force_applied_N"]) for r in rows])
    assert log.applied_logged  # the motor lag shows in the applied force
    # and what sysid writes, the loop's schema too: every column, readable again
    again = tmp_path / "again.csv"
    write_log(again, log)
    with again.open(newline="") as fh:
        header, *body = list(csv.reader(fh))
    assert tuple(header) == LOG_COLUMNS and {len(r) for r in body} == {len(LOG_COLUMNS)}
    np.testing.assert_array_equal(read_log(again).obs, log.obs)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("extra", "rig_extra"),
    [
        ({}, []),
        # Coulomb cart friction and a 30 ms motor lag (the applied force is logged: no lag to fit)
        ({"cart_friction": 0.01}, ["--param=motor_time_constant=0.03"]),
    ],
    ids=["frictionless", "cart-friction"],
)
def test_loop_logs_identify_the_plant_within_3_percent(tmp_path, capsys, extra, rig_extra):
    """End to end: ``loop ... --excite prbs`` on a noisy, quantised plant, then ``sysid``.

    The PRBS holds each level 3 steps (``prbs:6:3``): with friction, a level per step makes the
    cart's velocity change sign about twice as often, and the pole mass came out 5-7 % off on
    some seeds (``docs/sysid.md``).
    """
    true = {**TRUE, **extra}
    log = tmp_path / "run.csv"
    plant = [f"--param={name}={value}" for name, value in true.items()]
    rig = [
        "--param=sensor_noise=0.002",
        "--param=x_resolution=0.0001",
        f"--param=theta_resolution={THETA_COUNT!r}",
        *rig_extra,
    ]
    # 6 s (300 steps): the worst error 2.0 % (the pole mass, with friction), the noise within 5 %
    argv = ["loop", "lqr", "--plant", "sim", "--no-realtime", "--seconds", "6", "--excite", "prbs:6:3"]
    assert main([*argv, *plant, *rig, "--log", str(log), "--json"]) == 0
    run = json.loads(capsys.readouterr().out)
    assert run["fault"] is None and run["steps"] == 300
    theta = read_log(log).obs[:, 2]
    np.testing.assert_allclose(theta / THETA_COUNT, np.round(theta / THETA_COUNT), atol=1e-6)  # quantised

    fit = ",".join(true)
    assert main(["sysid", str(log), "--fit", fit, "--json", "--redesign", "lqr"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["converged"] and out["identifiable"]
    assert out["force_source"] == ("applied" if rig_extra else "command")
    for name, value in true.items():
        assert out["estimates"][name]["value"] == pytest.approx(value, rel=0.03), name
        assert out["estimates"][name]["initial"] == getattr(CartPoleParams(), name)  # started off
    # the noise estimate sees the sensor noise of the velocity channels
    assert out["residuals"]["noise_std"]["x_dot"] == pytest.approx(0.002, rel=0.15)
    # the redesign: the gain of the identified model, not the nominal one
    identified = CartPoleParams.from_dict(out["params"])
    np.testing.assert_allclose(out["lqr"]["K_identified"], LQRController(identified).K[0])
    np.testing.assert_allclose(out["lqr"]["K_nominal"], LQRController(CartPoleParams()).K[0])
    assert not np.allclose(out["lqr"]["K_identified"], out["lqr"]["K_nominal"], rtol=0.01)
