"""Exported C and ONNX against the Python policies they came from (10,000 random states)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab import CartPoleParams, load_policy
from cartpole_lab.export import (
    ExportError,
    c_sources,
    describe_policy,
    description_hash,
    export_policy,
    find_compiler,
    load_compiled,
    policy_source,
)

N_STATES = 10_000

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no system C compiler (cc/gcc/clang) on PATH")

CASES = [
    ("lqr", {"action": "discrete"}),
    ("lqr", {"action": "continuous"}),
    ("lqr-continuous", {"action": "continuous"}),
    ("lqr", {"action": "discrete", "forces": (-10.0, 0.0, 10.0)}),
    ("pid", {"action": "discrete"}),
    ("pid", {"action": "continuous"}),
    ("energy-lqr", {"action": "continuous"}),
    ("energy-lqr", {"action": "discrete", "forces": (-10.0, 0.0, 10.0)}),  # sigma-delta
    ("energy-lqr", {"action": "discrete", "modulation": "nearest"}),
    # friction: the generated inverse dynamics takes the Coulomb branch of the model's equations
    (
        "energy-lqr",
        {"action": "continuous", "params": CartPoleParams(cart_friction=0.05, pole_friction=0.002)},
    ),
    ("models/hc-seed0", {}),
    ("models/ddqn-seed0", {}),
]


def random_states(seed: int, n: int = N_STATES) -> np.ndarray:
    """Half near upright (where the catch and the bang-bang sign matter), half over the whole circle."""
    rng = np.random.default_rng(seed)
    wide = rng.uniform([-2.4, -3.0, -np.pi, -6.0], [2.4, 3.0, np.pi, 6.0], size=(n, 4))
    wide[: n // 2] *= 0.03
    rng.shuffle(wide)
    # float32 inputs for both sides: the C policy sees exactly the same observation
    return wide.astype(np.float32).astype(np.float64)


def python_sequence(policy, states: np.ndarray) -> np.ndarray:
    """Outputs of the Python policy for ``states`` fed one at a time (its state carries over)."""
    if hasattr(policy, "reset"):
        policy.reset(1)
    out = []
    for s in states:
        a = policy.act(s)
        out.append(float(np.asarray(a).reshape(-1)[0]))
    return np.asarray(out)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize(("name", "kwargs"), CASES, ids=[f"{n}-{k}" for n, k in CASES])
def test_c_export_agrees_with_python(tmp_path, name, kwargs):
    export_policy(name, "c", tmp_path, **kwargs)
    compiled = load_compiled(tmp_path)
    policy = load_policy(name, **kwargs)
    desc = describe_policy(policy)
    assert compiled.discrete == (desc["output"] == "action")
    assert compiled.stateful == desc["stateful"]
    states = random_states(1)
    expected = python_sequence(policy, states)
    compiled.reset()
    got = compiled.act_sequence(states)
    if compiled.discrete:
        agree = np.mean(got == expected)
        assert agree >= 0.9999, f"{name}: actions agree on {agree:.4%} of {N_STATES} states"
        assert len(np.unique(expected)) > 1  # the states exercise more than one action
    else:
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)
        assert np.std(expected) > 1.0


@needs_cc
def test_c_reset_restarts_the_state(tmp_path):
    export_policy("pid", "c", tmp_path, action="continuous")
    compiled = load_compiled(tmp_path)
    s = np.array([0.5, 0.0, 0.05, 0.0])
    first = [compiled.act(s) for _ in range(20)]
    compiled.reset()
    again = [compiled.act(s) for _ in range(20)]
    assert first == again
    assert first[0] != first[-1]  # the integrators moved the force


@needs_cc
def test_header_documents_identity_and_units(tmp_path):
    export_policy("models/ddqn-seed0", "c", tmp_path)
    header = (tmp_path / "cartpole_policy.h").read_text()
    meta = json.loads(Path("models/ddqn-seed0/metadata.json").read_text())
    desc = describe_policy(load_policy("models/ddqn-seed0"), {"name": "x"})
    assert meta["sha256"] in header
    assert (
        "int cartpole_policy_action(cartpole_policy_state *st, const float obs[CARTPOLE_POLICY_N_OBS]);"
        in header
    )
    assert "#define CARTPOLE_POLICY_N_OBS 4 " in header
    assert "#define CARTPOLE_POLICY_STATEFUL 0" in header and "#define CARTPOLE_POLICY_DT 0.02f" in header
    assert "[x, x_dot, theta, theta_dot]" in header and "rad/s" in header
    assert "4-64-64-2" in header
    assert len(desc["hash"]) == 64
    lqr_dir = tmp_path / "lqr"
    export_policy("lqr", "c", lqr_dir, action="continuous")
    lqr_header = (lqr_dir / "cartpole_policy.h").read_text()
    assert (
        "float cartpole_policy_force(cartpole_policy_state *st, const float obs[CARTPOLE_POLICY_N_OBS]);"
        in lqr_header
    )
    assert "static const float law_K[4]" in (lqr_dir / "cartpole_policy.c").read_text()


def test_json_description_hash_and_parameters(tmp_path):
    (path,) = export_policy("lqr", "json", tmp_path, action="continuous")
    desc = json.loads(path.read_text())
    assert desc["hash"] == description_hash(desc)
    np.testing.assert_allclose(desc["law"]["K"], load_policy("lqr").controller.K[0])
    other = describe_policy(load_policy("lqr", q=(1, 1, 20, 1), action="continuous"), desc["source"])
    assert other["hash"] != desc["hash"]
    # the description alone reproduces the force: F = clip(-K s)
    s = np.array([0.1, -0.2, 0.05, 0.3])
    expected = load_policy("lqr", action="continuous").act(s)[0]
    assert np.clip(-np.dot(desc["law"]["K"], s), -10, 10) == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("name", ["mpc", "random"])
def test_policies_without_an_explicit_law_are_refused(tmp_path, name):
    with pytest.raises(ExportError, match="not exportable"):
        export_policy(name, "c", tmp_path)


@pytest.mark.slow
def test_onnx_is_for_networks_only(tmp_path):
    with pytest.raises(ExportError, match="networks"):
        export_policy("lqr", "onnx", tmp_path)


@pytest.mark.parametrize(
    "name", [pytest.param("models/ddqn-seed0", marks=pytest.mark.slow), "models/hc-seed0"]
)
def test_onnx_export_agrees_with_python(tmp_path, name):
    pytest.importorskip("onnx", reason="onnx is not installed (the 'export' extra)")
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (the 'export' extra)")
    from cartpole_lab.export import OnnxPolicy

    (path,) = export_policy(name, "onnx", tmp_path)
    onnx_policy = OnnxPolicy(path)
    states = random_states(2)
    expected = load_policy(name).act_batch(states)
    got = onnx_policy.act_batch(states)
    assert np.mean(got == expected) >= 0.9999
    import onnx

    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props["cartpole_policy_hash"] == describe_policy(load_policy(name), policy_source(name))["hash"]


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize(
    ("name", "kwargs"), CASES[:1] + CASES[4:], ids=[f"{n}-{k}" for n, k in CASES[:1] + CASES[4:]]
)
def test_c_export_gives_zero_force_and_a_flag_on_non_finite_input(tmp_path, name, kwargs):
    export_policy(name, "c", tmp_path, **kwargs)
    compiled = load_compiled(tmp_path)
    finite = np.array([0.1, -0.2, 0.05, 0.3])
    compiled.reset()
    before = [compiled.act(finite) for _ in range(3)]
    assert compiled.flags == 0
    compiled.reset()
    outputs = [compiled.act(finite)]
    for bad in (np.nan, np.inf, -np.inf):
        for i in range(4):
            obs = finite.copy()
            obs[i] = bad
            outputs.append(compiled.act(obs))
            expected = -1 if compiled.discrete else 0.0  # CARTPOLE_POLICY_NO_ACTION: drive zero force
            assert outputs[-1] == expected, (bad, i, outputs[-1])
    assert compiled.flags == 1  # CARTPOLE_POLICY_INVALID_INPUT, sticky
    outputs += [compiled.act(finite), compiled.act(finite)]
    # the bad observations left the state alone: the finite calls go on as if they had not come
    assert [outputs[0], *outputs[-2:]] == before
    compiled.reset()
    assert compiled.flags == 0


@pytest.mark.slow
@needs_cc
def test_c_state_is_the_callers_two_controllers_interleave(tmp_path):
    export_policy("pid", "c", tmp_path, action="continuous")
    a, b = load_compiled(tmp_path), load_compiled(tmp_path)  # one library, two states
    assert a.lib._handle == b.lib._handle
    sa, sb = np.array([0.5, 0.0, 0.05, 0.0]), np.array([-0.3, 0.1, -0.02, 0.2])
    interleaved = [(a.act(sa), b.act(sb)) for _ in range(20)]
    a.reset()
    b.reset()
    alone_a = [a.act(sa) for _ in range(20)]
    alone_b = [b.act(sb) for _ in range(20)]
    assert [x for x, _ in interleaved] == alone_a and [y for _, y in interleaved] == alone_b
    source = (tmp_path / "cartpole_policy.c").read_text()
    assert "static float pid_" not in source and "static int energy_" not in source  # no file-level state


def test_header_names_the_period(tmp_path):
    export_policy("lqr", "c", tmp_path, action="continuous", params=CartPoleParams(dt=0.01))
    header = (tmp_path / "cartpole_policy.h").read_text()
    assert "#define CARTPOLE_POLICY_DT 0.01f" in header and "#define CARTPOLE_POLICY_RATE_HZ 100.0f" in header
    assert "#define CARTPOLE_POLICY_PERIOD_US 10000UL" in header
    source = (tmp_path / "cartpole_policy.c").read_text()
    assert "static const float law_K[4]" in source and "static float law_K" not in source
    desc = json.loads(export_policy("models/ddqn-seed0", "json", tmp_path / "j")[0].read_text())
    assert desc["dt"] == 0.02 and desc["source"]["dt"] == 0.02


@pytest.mark.slow
def test_loop_refuses_a_model_at_another_rate(capsys):
    from cartpole_lab.cli import main

    argv = ["loop", "models/ddqn-seed0", "--rate", "100", "--seconds", "0.2", "--no-realtime"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "trained at dt = 0.02 s (50 Hz)" in err and "--allow-rate-mismatch" in err
    assert len(err.strip().splitlines()) == 1
    assert main([*argv, "--allow-rate-mismatch"]) in (0, 1)  # runs (whether it balances is its own matter)
    assert "trained at" not in capsys.readouterr().err
    assert main(["loop", "models/ddqn-seed0", "--rate", "50", "--seconds", "0.2", "--no-realtime"]) == 0


@pytest.mark.slow
@needs_cc
def test_c_export_of_a_history_network_reads_and_checks_every_input(tmp_path):
    # the network of a history model (4 state entries and 6 past actions: 10 inputs), as the
    # on-board export writes it (cartpole-lab export refuses the history wrapper itself)
    network = load_policy("models/beat-the-teacher-latency4").policy
    desc = describe_policy(network)
    for filename, text in c_sources(desc).items():
        (tmp_path / filename).write_text(text)
    assert "#define CARTPOLE_POLICY_N_OBS 10" in (tmp_path / "cartpole_policy.h").read_text()
    compiled = load_compiled(tmp_path)
    law = desc["law"]
    assert law["sizes"][0] == 10
    rng = np.random.default_rng(3)
    obs = np.column_stack([rng.normal(0, 0.1, (200, 4)), rng.integers(0, 2, (200, 6))]).astype(np.float32)
    a = obs.astype(np.float64)  # the law in numpy: ReLU layers, then the argmax
    for k, layer in enumerate(law["layers"]):
        a = a @ np.asarray(layer["W"]) + np.asarray(layer["b"])
        a = np.maximum(a, 0.0) if k < len(law["layers"]) - 1 else a
    actions = [compiled.act(o) for o in obs]
    assert np.mean(np.asarray(actions) == np.argmax(a, axis=1)) >= 0.99
    flipped = obs.copy()
    flipped[:, 4:] = 1.0 - flipped[:, 4:]  # the history inputs matter: other past actions, other choices
    assert [compiled.act(o) for o in flipped] != actions
    for i in range(10):  # a NaN anywhere, in the history too, is caught
        bad = obs[0].copy()
        bad[i] = np.nan
        compiled.reset()
        assert compiled.act(bad) == -1 and compiled.flags == 1, i
    with pytest.raises(ValueError, match="10 floats"):
        compiled.act(obs[0][:4])
