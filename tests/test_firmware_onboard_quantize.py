"""Integer networks (int8, q15) and the AVR export on the host compiler: the C agrees with the numpy
reference, the integer law with the float one within a stated tolerance, the too-large check."""

from __future__ import annotations

import ctypes
import itertools
import json

import numpy as np
import pytest

from cartpole_lab.agents import QNetworkPolicy, save_model
from cartpole_lab.agents.results import EpisodeRecord, TrainingResult
from cartpole_lab.cli import main
from cartpole_lab.export import (
    PolicyTooLargeError,
    check_fits,
    compile_c,
    describe_policy,
    export_policy,
    export_sources,
    find_compiler,
    load_compiled,
)
from cartpole_lab.export.avr import FIRMWARE_FLASH_RESERVE, flash_source
from cartpole_lab.export.quantize import quantize_mlp, quantized_actions, quantized_q_values
from cartpole_lab.onboard import calibration_for, initial_states, load_for_board, python_policy, rollout

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler (cc, gcc, clang)")

# |Q_int - Q_float| <= TOLERANCE * max |Q_float| on states the policy visits and on random states in
# their box (measured: int8 <= 3.8 %, q15 <= 0.04 % for the shipped DDQNs)
TOLERANCE = {"int8": 0.06, "q15": 0.002}


def _random_network(sizes, seed=0) -> QNetworkPolicy:
    rng = np.random.default_rng(seed)
    arrays = []
    for a, b in itertools.pairwise(sizes):
        arrays += [
            rng.normal(0, 1 / np.sqrt(a), (a, b)).astype(np.float32),
            rng.normal(0, 0.1, b).astype(np.float32),
        ]
    return QNetworkPolicy(arrays)


@pytest.fixture(scope="module")
def ddqn():
    policy, desc, _plant = load_for_board("models/ddqn-hc-seed0")
    net = python_policy(policy, desc)
    return net, desc, calibration_for("models/ddqn-hc-seed0")


def _states(cal: np.ndarray, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    visited = cal[rng.choice(len(cal), n)]
    box = rng.uniform(cal.min(axis=0), cal.max(axis=0), size=(n, cal.shape[1]))
    return np.concatenate([visited, box])


@pytest.mark.parametrize("scheme", ["int8", "q15"])
def test_integer_law_is_within_tolerance_of_the_float_network(ddqn, scheme):
    net, desc, cal = ddqn
    qlaw = quantize_mlp(desc["law"], scheme, cal)
    x = _states(cal, 500, 1)
    q_float = net.q_values(x).astype(np.float64)
    q_int = quantized_q_values(qlaw, x)
    assert np.max(np.abs(q_int - q_float)) <= TOLERANCE[scheme] * np.max(np.abs(q_float))
    # where the float network prefers an action clearly, the integer law picks the same one
    gap = np.abs(q_float[:, 1] - q_float[:, 0])
    clear = gap > 2 * TOLERANCE[scheme] * np.max(np.abs(q_float))
    assert clear.sum() > 50
    assert np.array_equal(quantized_actions(qlaw, x)[clear], np.argmax(q_float[clear], axis=1))


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("scheme", ["int8", "q15"])
def test_integer_c_computes_what_the_numpy_reference_does(ddqn, scheme, tmp_path):
    _net, desc, cal = ddqn
    sources, qlaw = export_sources(desc, target="avr", quantize=scheme, calibration=cal)
    for name, text in sources.items():
        (tmp_path / name).write_text(text)
    lib = ctypes.CDLL(str(compile_c(tmp_path)))
    x = _states(cal, 200, 2).astype(np.float32)
    q = np.zeros(2, dtype=np.float32)
    state = ctypes.create_string_buffer(64)
    c_q, c_actions = [], []
    for row in x:
        arg = row.ctypes.data_as(ctypes.POINTER(ctypes.c_float))
        lib.cartpole_policy_q_values(arg, q.ctypes.data_as(ctypes.POINTER(ctypes.c_float)))
        c_q.append(q.copy())
        c_actions.append(lib.cartpole_policy_action(state, arg))
    assert np.array_equal(np.asarray(c_actions), quantized_actions(qlaw, x))
    np.testing.assert_allclose(np.asarray(c_q), quantized_q_values(qlaw, x), rtol=1e-6, atol=1e-6)


def test_q15_sums_cannot_overflow():
    net = _random_network((4, 64, 64, 2), seed=3)
    desc = describe_policy(net, {"name": "r"})
    cal = np.random.default_rng(0).uniform(-3, 3, (500, 4))
    qlaw = quantize_mlp(desc["law"], "q15", cal)
    for layer in qlaw["layers"]:
        w = np.abs(np.asarray(layer["W"]))
        assert 32767 * w.sum(axis=0).max() + np.abs(layer["b"]).max() < 2**31
        assert w.max() <= 32767


@pytest.mark.slow
def test_integer_networks_balance_on_the_python_model(ddqn):
    """The int8 and q15 laws of the 500-return DDQN still balance (the numpy reference)."""
    net, desc, cal = ddqn
    initial = initial_states(5, seed=7)
    _, _, plant = load_for_board("models/ddqn-hc-seed0")
    assert rollout(net.act_batch, initial, plant).mean_return == 500
    for scheme in ("int8", "q15"):
        qlaw = quantize_mlp(desc["law"], scheme, cal)
        assert rollout(lambda o, q=qlaw: quantized_actions(q, o), initial, plant).mean_return == 500


@pytest.mark.slow
@needs_cc
def test_avr_export_builds_on_the_host_and_acts_as_the_host_export(tmp_path):
    """--target avr keeps plain const tables where there is no __AVR__: same actions as --target host."""
    for name in ("lqr", "pid"):
        export_policy(name, "c", tmp_path / name / "host", action="discrete")
        export_policy(name, "c", tmp_path / name / "avr", target="avr", action="discrete")
        text = (tmp_path / name / "avr" / "cartpole_policy.c").read_text()
        assert "CP_ROM" in text or name == "pid"
        states = np.random.default_rng(4).uniform(-0.3, 0.3, (300, 4))
        host = load_compiled(tmp_path / name / "host").act_sequence(states)
        avr = load_compiled(tmp_path / name / "avr").act_sequence(states)
        assert np.array_equal(host, avr)


def test_flash_rewrite_reads_every_table_through_pgm_read():
    source = (
        "#include <string.h>\nstatic const float t_W[3] = {\n    1.0f, 2.0f, 3.0f\n};\n"
        "float f(int i) { return t_W[i] + t_W[2 * i + 1]; }\n"
    )
    out = flash_source(source)
    assert "static const float t_W[3] CP_ROM = {" in out
    assert "CP_LDF(t_W[i]) + CP_LDF(t_W[2 * i + 1])" in out
    with pytest.raises(Exception, match="cannot be placed in flash"):
        flash_source(source.replace("t_W[i] +", "*(t_W + i) +"))


def test_a_network_too_large_for_the_uno_is_refused():
    big = describe_policy(_random_network((4, 128, 128, 2)), {"name": "big"})
    with pytest.raises(PolicyTooLargeError) as err:
        check_fits(big, "uno")
    message = str(err.value)
    assert "\n" not in message
    assert "flash" in message and f"{32_256 - FIRMWARE_FLASH_RESERVE:,} B" in message
    assert check_fits(big, "mega2560").flash > 32_256  # the Mega holds it
    small = describe_policy(_random_network((4, 64, 64, 2)), {"name": "small"})
    assert check_fits(small, "uno").tables == 4 * (4 * 64 + 64 + 64 * 64 + 64 + 64 * 2 + 2)


def _saved_network(path, sizes):
    episode = EpisodeRecord(1, 10, 0, 10.0, 10, True, False, 0.1, 0.5, 1.0)
    result = TrainingResult(
        "ddqn", 0, {}, "CartPole-v1", {}, policy=_random_network(sizes), episodes=[episode], evaluations=[]
    )
    save_model(result, path)
    return path


@pytest.mark.slow
def test_cli_refuses_a_policy_too_large_for_the_board(tmp_path, capsys):
    model = _saved_network(tmp_path / "big", (4, 128, 128, 2))
    argv = ["export", str(model), "--format", "c", "--target", "avr", "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "needs 70,440 B of flash" in err and "uno" in err and "19,968 B" in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    assert main([*argv[:-2], "--board", "mega2560", "--out", str(tmp_path / "mega")]) == 0


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["lqr", "--format", "onnx", "--target", "avr"], "C only"),
        (["lqr", "--format", "c", "--board", "uno"], "--board: applies to --target avr"),
        (["lqr", "--format", "c", "--quantize", "int8"], "networks only"),
    ],
)
def test_cli_bad_avr_export_flags(tmp_path, capsys, argv, needle):
    assert main(["export", *argv, "--out", str(tmp_path / "o")]) == 2
    assert needle in capsys.readouterr().err


def test_quantized_export_names_its_scheme(tmp_path):
    model = _saved_network(tmp_path / "m", (4, 16, 16, 2))
    assert (
        main(
            [
                "export",
                str(model),
                "--format",
                "c",
                "--target",
                "avr",
                "--quantize",
                "q15",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 0
    )
    header = (tmp_path / "o" / "cartpole_policy.h").read_text()
    assert "Quantised (q15)" in header and "AVR target" in header
    meta = json.loads((model / "metadata.json").read_text())
    assert meta["architecture"]["sizes"] == [4, 16, 16, 2]
