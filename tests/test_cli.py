import json

import pytest

from cartpole_lab.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "linearize" in capsys.readouterr().out


def test_linearize_json(capsys):
    code, out, _ = run(capsys, "linearize", "--json")
    assert code == 0
    data = json.loads(out)
    assert abs(data["A"][3][2] - 15.77561) < 1e-5
    assert len(data["lqr"]["K"]) == 4
    code, out, _ = run(capsys, "linearize")
    assert code == 0 and "closed-loop poles" in out


def test_linearize_params_and_discrete(capsys):
    code, out, _ = run(capsys, "linearize", "--discrete", "--param", "pole_mass=0.2", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["time"] == "discrete" and data["params"]["pole_mass"] == 0.2
    assert all(abs(complex(*z)) < 1 for z in data["lqr"]["closed_loop_poles"])


@pytest.mark.slow
def test_eval_json(capsys):
    code, out, _ = run(capsys, "eval", "lqr", "--episodes", "5", "--seed", "3", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["episodes"] == 5 and data["mean_return"] == 500.0 and data["steps_per_second"] > 0


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["eval", "nope"], "unknown policy 'nope'"),
        (["eval", "lqr", "--episodes", "many"], "--episodes"),
        (["eval", "lqr", "--episodes", "0"], "--episodes"),
        (["eval", "lqr", "--seed", "-1"], "--seed"),
        (["linearize", "--param", "pole_mass=-1"], "pole_mass"),
        (["linearize", "--param", "pole_mass=x"], "pole_mass"),
        (["linearize", "--param", "wheels=4"], "wheels"),
        (["linearize", "--bogus"], "--bogus"),
        (["frobnicate"], "frobnicate"),
    ],
)
def test_user_errors_exit_2_one_line(capsys, argv, needle):
    code, _, err = run(capsys, *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err


def test_policies_lists_registered_names(capsys):
    code, out, _ = run(capsys, "policies")
    assert code == 0 and "lqr" in out and "energy-lqr" in out
    code, out, _ = run(capsys, "policies", "--json")
    from cartpole_lab import known_policies

    assert json.loads(out) == known_policies()
