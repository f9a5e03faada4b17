"""sysid's input checks (issue 27): non-physical logs, non-regular files, no excitation, --out on failure."""

from __future__ import annotations

import os

import numpy as np
import pytest

from cartpole_lab.cli import main
from cartpole_lab.model import CartPoleParams
from cartpole_lab.sysid import (
    LOG_COLUMNS,
    TrajectoryLog,
    actuator_response,
    delay_scan,
    identify,
    read_log,
    write_log,
)
from tests.sysid_fixture import make_log, write_fixture

TRUE = CartPoleParams(cart_mass=1.2, pole_mass=0.15, pole_half_length=0.4)


def _rows(tmp_path, edit):
    """A 3 s fixture log with ``edit(lines)`` applied to its text lines; its path."""
    path = write_fixture(tmp_path / "run.csv", TRUE, seconds=3.0)
    lines = path.read_text().splitlines()
    edit(lines)
    path.write_text("\n".join(lines) + "\n")
    return path


def _set(lines, line_no, column, value):
    cells = lines[line_no - 1].split(",")
    cells[LOG_COLUMNS.index(column)] = value
    lines[line_no - 1] = ",".join(cells)


@pytest.mark.parametrize(
    ("column", "value", "needle"),
    [
        ("x_m", "1e308", "x_m = 1e+308 is out of range"),
        ("theta_dot_rad_s", "nan", "theta_dot_rad_s is nan, not a finite number"),
        ("force_cmd_N", "inf", "force_cmd_N is inf"),
        ("x_dot_m_s", "-1e9", "x_dot_m_s = -1e+09 is out of range"),
        ("t_s", "0.0", "t_s = 0 does not increase"),
    ],
)
def test_non_physical_samples_are_refused_naming_column_and_line(tmp_path, capsys, column, value, needle):
    path = _rows(tmp_path, lambda lines: _set(lines, 7, column, value))
    assert main(["sysid", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "line 7" in err and len(err.splitlines()) == 1


def test_in_memory_logs_are_checked_too():
    log, _ = make_log(TRUE, seconds=1.0)
    obs = log.obs.copy()
    obs[5, 0] = 1e308
    with pytest.raises(ValueError, match="row 5: x_m"):
        TrajectoryLog(t=log.t, obs=obs, force_cmd=log.force_cmd, force_applied=log.force_applied)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_a_device_is_not_read(capsys):
    assert main(["sysid", "/dev/zero"]) == 2
    assert "not a regular file" in capsys.readouterr().err


def test_a_directory_and_binary_files_are_refused(tmp_path, capsys):
    assert main(["sysid", str(tmp_path)]) == 2
    assert "not a regular file" in capsys.readouterr().err
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"\xff\xfe\x00garbage\x00" * 10)
    assert main(["sysid", str(binary)]) == 2
    err = capsys.readouterr().err
    assert str(binary) in err and len(err.strip().splitlines()) == 1


def test_no_excitation_names_the_parameters_and_leaves_no_out_file(tmp_path, capsys):
    log, _ = make_log(TRUE, seconds=3.0)
    flat = TrajectoryLog(
        t=log.t, obs=log.obs, force_cmd=np.full(len(log), 0.5), force_applied=np.full(len(log), 0.5)
    )
    path = tmp_path / "flat.csv"
    write_log(path, flat)
    out = tmp_path / "params.json"
    assert main(["sysid", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no excitation" in err and "cart_mass, pole_mass, pole_half_length" in err
    assert not out.exists() and list(tmp_path.iterdir()) == [path]


def test_out_is_not_written_when_the_log_is_bad(tmp_path):
    path = _rows(tmp_path, lambda lines: _set(lines, 4, "x_m", "1e308"))
    out = tmp_path / "sub" / "params.json"
    assert main(["sysid", str(path), "--out", str(out)]) == 2
    assert not out.exists()
    assert main(["sysid", str(path), "--out", ""]) == 2


def test_actuator_response_with_a_dead_time():
    u = actuator_response([1.0, 2.0, 3.0, 4.0], 1.0, 0.0, 0.02, delay_steps=2)
    assert u == [0.0, 0.0, 1.0, 2.0]


def test_the_delay_scan_finds_the_dead_time():
    log, _ = make_log(TRUE, seconds=6.0, seed=4, delay=3, noise=0.01, log_applied=False)
    profile = delay_scan(log.obs, log.force_cmd, 8)
    assert min(profile, key=profile.__getitem__) == 3
    assert sorted(profile.values())[1] > 3 * profile[3]  # clearly better than the runner-up


def test_identify_refuses_a_delay_only_fit_and_bad_options():
    log, _ = make_log(TRUE, seconds=3.0)
    with pytest.raises(ValueError, match="actuator_delay needs"):
        identify(log, ["actuator_delay"])
    with pytest.raises(ValueError, match="force_source"):
        identify(log, force_source="sideways")
    with pytest.raises(ValueError, match="max_delay"):
        identify(log, ["cart_mass", "actuator_delay"], max_delay=float("nan"))


def test_read_log_round_trip_keeps_line_numbers(tmp_path):
    path = write_fixture(tmp_path / "run.csv", TRUE, seconds=1.0)
    assert len(read_log(path)) == 50
