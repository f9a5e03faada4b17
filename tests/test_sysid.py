"""System identification: symbolic parameters, recovery from loop-schema logs, identifiability, CLI."""

import json

import numpy as np
import pytest

from cartpole_lab.cli import main
from cartpole_lab.controllers import LQRController
from cartpole_lab.model import INTEGRATORS, CartPoleParams, parametric_step_function, step
from cartpole_lab.sysid import LOG_COLUMNS, actuator_response, identify, read_log
from tests.sysid_fixture import make_log, write_fixture

TRUE = CartPoleParams(cart_mass=1.2, pole_mass=0.15, pole_half_length=0.4)
"""The plant of the fixtures: 20 %, 50 % and -20 % off CartPole-v1's, where every fit starts."""


@pytest.fixture(scope="module")
def plain_log():
    """8 s: every assertion on its fit holds with room to spare (the worst error 0.6 %, chi²/dof
    1.00, the noise within 5 %); ``benchmarks/sysid_targets.py`` fits the 20 s logs of the targets."""
    return make_log(TRUE, seconds=8.0, amplitude=4.0, seed=0)[0]


@pytest.fixture(scope="module")
def plain_fit(plain_log):
    """The default fit of ``plain_log`` (read by two tests; a fit takes seconds)."""
    return identify(plain_log)  # starts from CartPole-v1's constants


@pytest.fixture(scope="module")
def lagged_log():
    """A rig-like log: the actuator has gain 0.8 and a 30 ms lag, and only the command is logged.

    6 s: the null direction's weights come out equal to 1e-12, the gain, lag and length within 0.2 %."""
    return make_log(TRUE, seconds=6.0, amplitude=4.0, seed=1, gain=0.8, lag=0.03, log_applied=False)[0]


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_symbolic_parameters_give_the_numeric_step(integrator):
    names = ["gravity", "cart_mass", "pole_mass", "pole_half_length", "cart_friction", "pole_friction"]
    rng = np.random.default_rng(0)
    base = CartPoleParams(integrator=integrator)
    f = parametric_step_function(base, names)
    for _ in range(5):
        theta = rng.uniform([9.0, 0.5, 0.05, 0.2, 0.0, 0.0], [10.0, 2.0, 0.5, 1.0, 0.1, 0.05])
        s, u = rng.normal(size=4), rng.uniform(-10, 10)
        expected = step(s, u, base.replace(**dict(zip(names, theta, strict=True))))
        np.testing.assert_allclose(np.asarray(f(s, u, theta)).ravel(), expected, rtol=1e-12, atol=1e-12)


def test_fixture_log_has_the_loop_schema(tmp_path):
    path = write_fixture(tmp_path / "run.csv", TRUE, seconds=2.0)
    assert path.read_text().splitlines()[0].split(",") == list(LOG_COLUMNS)
    log = read_log(path)
    assert len(log) == 100 and log.dt == pytest.approx(0.02)
    assert np.ptp(log.force_cmd) > 4.0  # the PRBS is in the command


@pytest.mark.slow
def test_recovers_masses_and_length_within_3_percent(plain_fit):
    result = plain_fit
    assert result.converged and result.identifiable
    for name, est in result.estimates.items():
        true = getattr(TRUE, name)
        assert est.value == pytest.approx(true, rel=0.03), name
        assert abs(est.value - true) < 4 * est.std, name  # the standard errors are not overconfident
        assert est.std < 0.03 * true
    assert abs(result.chi2_dof - 1.0) < 0.1
    # the noise estimate finds the fixture's sensor noise (quantisation included)
    np.testing.assert_allclose(result.noise_std[[1, 3]], [5e-3, 1e-2], rtol=0.1)
    assert result.to_params() == TRUE.replace(**{n: e.value for n, e in result.estimates.items()})


@pytest.mark.slow
def test_recovers_friction_within_3_percent():
    true = TRUE.replace(cart_friction=0.01)
    log, _ = make_log(true, seconds=6.0, amplitude=4.0, seed=0)  # within 0.6 % at 6 s (0.8 % at 12 s)
    result = identify(log, ["cart_mass", "pole_mass", "pole_half_length", "cart_friction"])
    for name, est in result.estimates.items():
        assert est.value == pytest.approx(getattr(true, name), rel=0.03), name


@pytest.mark.slow
def test_a_missing_friction_shows_in_the_residuals(plain_fit):
    true = TRUE.replace(cart_friction=0.02)
    log, _ = make_log(true, seconds=6.0, amplitude=4.0, seed=0)  # chi²/dof 4.1 on 12-step segments
    good = plain_fit
    wrong = identify(log)  # friction not in the model
    assert good.trustworthy
    # the model error builds up over longer segments: the continuation says so, --strict refuses it
    assert not wrong.trustworthy
    assert any("builds up over time" in p for p in wrong.problems)


@pytest.mark.slow
def test_actuator_gain_and_masses_are_reported_as_not_identifiable(lagged_log):
    result = identify(lagged_log, ["cart_mass", "pole_mass", "actuator_gain", "actuator_lag"])
    assert result.force_source == "command"
    assert not result.identifiable
    # scaling the masses and the gain together leaves the motion unchanged
    for name in ("cart_mass", "pole_mass", "actuator_gain"):
        assert not result.estimates[name].identifiable and np.isinf(result.estimates[name].std)
    assert result.estimates["actuator_lag"].identifiable
    (combo,) = result.null_directions
    assert set(combo) == {"cart_mass", "pole_mass", "actuator_gain"}
    weights = np.array(list(combo.values()))
    np.testing.assert_allclose(weights / weights[0], 1.0, atol=0.05)  # equal relative changes
    assert result.to_dict()["estimates"]["cart_mass"]["std"] is None


@pytest.mark.slow
def test_actuator_gain_and_lag_through_the_dynamics(lagged_log):
    result = identify(
        lagged_log,
        ["pole_half_length", "actuator_gain", "actuator_lag"],
        initial=TRUE.replace(pole_half_length=0.5),
    )
    assert result.identifiable
    assert result.estimates["actuator_gain"].value == pytest.approx(0.8, rel=0.03)
    assert result.estimates["actuator_lag"].value == pytest.approx(0.03, rel=0.03)
    assert result.estimates["pole_half_length"].value == pytest.approx(0.4, rel=0.03)


@pytest.mark.slow
def test_actuator_fitted_to_a_logged_applied_force():
    log, _ = make_log(TRUE, seconds=4.0, seed=2, gain=0.9, lag=0.05, log_applied=True)
    result = identify(log, ["pole_half_length", "actuator_gain", "actuator_lag"], initial=TRUE)
    assert result.force_source == "applied" and result.actuator_rms < 1e-6
    assert result.actuator() == pytest.approx(
        {"actuator_gain": 0.9, "actuator_lag": 0.05, "actuator_delay": 0.0}, rel=1e-6
    )


def test_actuator_response():
    u = actuator_response([1.0] * 200, 2.0, 0.1, 0.02)
    assert u[0] == pytest.approx(2.0 * (1.0 - np.exp(-0.2)))
    assert u[1] == pytest.approx(u[0] + (1.0 - np.exp(-0.2)) * (2.0 - u[0]))
    assert u[-1] == pytest.approx(2.0, rel=1e-6)
    assert actuator_response([3.0, -1.0], 1.0, 0.0, 0.02) == [3.0, -1.0]


@pytest.mark.slow
def test_validation(plain_log):
    with pytest.raises(ValueError, match="unknown parameter"):
        identify(plain_log, ["pole_colour"])
    with pytest.raises(ValueError, match="segment"):
        identify(plain_log, segment=1)
    with pytest.raises(ValueError, match="noise_std"):
        identify(plain_log, noise_std=[1.0, 2.0])


@pytest.mark.slow
def test_cli_json_out_and_redesign(tmp_path, capsys):
    path = write_fixture(tmp_path / "run.csv", TRUE, seconds=6.0, amplitude=4.0, seed=3)  # 0.2 % off
    out = tmp_path / "params.json"
    argv = ["sysid", str(path), "--fit", "pole_mass,pole_half_length", "--param", "cart_mass=1.2"]
    assert main([*argv, "--json", "--redesign", "lqr", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    fitted = CartPoleParams.from_dict(json.loads(out.read_text()))
    assert fitted.cart_mass == 1.2 and fitted.pole_half_length == pytest.approx(0.4, rel=0.03)
    assert data["params"] == fitted.to_dict()
    assert set(data["estimates"]) == {"pole_mass", "pole_half_length"}
    np.testing.assert_allclose(data["lqr"]["K_identified"], LQRController(fitted).K[0])
    assert not np.allclose(data["lqr"]["K_identified"], data["lqr"]["K_nominal"], rtol=0.01)
    # the text report (of a shorter log: a second fit of the same one would test nothing more)
    short = write_fixture(tmp_path / "short.csv", TRUE, seconds=4.0, amplitude=4.0, seed=3)
    assert main([*argv[:1], str(short), *argv[2:]]) == 0
    text = capsys.readouterr().out
    assert "pole_half_length" in text and "residual RMS" in text


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("step,t_s,x_m\n0,0.0,0.0\n", "missing column"),
        (",".join(LOG_COLUMNS) + "\n0,0,0,0,0,zero,0,0,0,0,0\n", "line 2"),
    ],
)
def test_cli_bad_log_exits_2(tmp_path, capsys, content, needle):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    assert main(["sysid", str(path)]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1


def test_cli_unknown_parameter_exits_2(tmp_path, capsys):
    path = write_fixture(tmp_path / "run.csv", TRUE, seconds=3.0)
    assert main(["sysid", str(path), "--fit", "pole_colour"]) == 2
    assert "pole_colour" in capsys.readouterr().err
    assert main(["sysid", str(tmp_path / "absent.csv")]) == 2
