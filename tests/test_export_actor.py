"""The deterministic actors of SB3 SAC, TD3 and PPO (continuous) exported to C and ONNX.

The models are trained here with Stable-Baselines3 for a few hundred steps and saved in the
project's SB3 format (tests/actor_models.py); the exports must give SB3's own deterministic
action (``model.predict(obs, deterministic=True)``) on 10,000 random states.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.agents.peers import SB3Policy
from cartpole_lab.export import (
    ExportError,
    OnnxPolicy,
    describe_policy,
    export_policy,
    find_compiler,
    load_compiled,
)
from tests.actor_models import save_model, sb3_model

pytest.importorskip("stable_baselines3", reason="SB3 is not installed (the 'peers' extra)")

ALGOS = ("SAC", "TD3", "PPO")
FORCE_TOLERANCE = 1e-4
"""N: the float32 C / ONNX force against SB3's float32 torch force (measured: below 1e-5 N)."""

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no system C compiler (cc/gcc/clang) on PATH")


def needs_onnx() -> None:
    pytest.importorskip("onnx", reason="onnx is not installed (the 'export' extra)")
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (the 'export' extra)")


def random_states(seed: int, n: int = 10_000) -> np.ndarray:
    """Half near upright, half over the whole circle and fast, as float32 (what the C sees)."""
    rng = np.random.default_rng(seed)
    wide = rng.uniform([-2.4, -3.0, -np.pi, -6.0], [2.4, 3.0, np.pi, 6.0], size=(n, 4))
    wide[: n // 2] *= 0.05
    return wide.astype(np.float32)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """``{algo: saved model path}``: SAC, TD3 and PPO trained 300 steps on balance-continuous."""
    root = tmp_path_factory.mktemp("actors")
    return {algo: save_model(sb3_model(algo), algo, root / algo.lower()) for algo in ALGOS}


def sb3_forces(policy, states: np.ndarray) -> np.ndarray:
    """SB3's deterministic action, N, for ``states`` (N, 4)."""
    return np.asarray(policy.net.predict(states, deterministic=True)[0], dtype=np.float64)[:, 0]


def spread(policy: SB3Policy, states: np.ndarray) -> SB3Policy:
    """``policy`` with its mean layer re-scaled and re-centred so that, on ``states``, its forces
    spread over the whole range and reach the bounds (a briefly trained or untrained actor's
    forces are small or one-sided): the layer's output gets median 0 and std 2 (before a tanh)
    or 10 N (a clipped PPO mean)."""
    import torch

    net = policy.net
    if hasattr(net, "action_net"):
        head, target = net.action_net, 2.0 if net.squash_output else 10.0
    else:
        linears = [m for m in torch.nn.Sequential(net.actor.mu).modules() if isinstance(m, torch.nn.Linear)]
        head, target = linears[-1], 2.0
    seen = []
    hook = head.register_forward_hook(lambda module, inputs, output: seen.append(inputs[0].detach()))
    sb3_forces(policy, states)
    hook.remove()
    with torch.no_grad():
        pre = (seen[0] @ head.weight.T)[:, 0].double().numpy()
        scale = target / float(np.std(pre))
        head.weight.mul_(scale)
        head.bias.fill_(-scale * float(np.median(pre)))
    return policy


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("algo", ALGOS)
def test_c_export_agrees_with_sb3(tmp_path, models, algo):
    export_policy(models[algo], "c", tmp_path)
    compiled = load_compiled(tmp_path)
    assert not compiled.discrete and not compiled.stateful
    states = random_states(1)
    trained = load_policy(models[algo])
    np.testing.assert_allclose(
        compiled.act_sequence(states), sb3_forces(trained, states), rtol=0, atol=FORCE_TOLERANCE
    )
    policy = spread(load_policy(models[algo]), states)  # forces over the whole range, the bounds reached
    export_policy(policy, "c", tmp_path / "spread")
    expected = sb3_forces(policy, states)
    got = load_compiled(tmp_path / "spread").act_sequence(states)
    np.testing.assert_allclose(got, expected, rtol=0, atol=FORCE_TOLERANCE)
    assert np.std(expected) > 4.0
    assert np.mean(np.abs(expected) > 9.9) > 0.01  # the bounds are reached (tanh / clip)
    assert np.all(np.abs(expected) <= 10.0)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize(
    ("algo", "hyperparams"),
    [
        ("TD3", {}),  # SB3's (and the zoo's) 4-400-300-1, untrained
        ("PPO", {}),  # 4-64-64-1, tanh
        ("SAC", {"use_sde": True}),  # the gSDE mean, clipped to +-2 before the tanh
        ("PPO", {"use_sde": True, "policy_kwargs": {"squash_output": True}}),  # a squashed PPO
        ("PPO", {"policy_kwargs": {"activation_fn": __import__("torch").nn.ReLU, "net_arch": [32]}}),
    ],
    ids=["td3-default", "ppo-default", "sac-gsde", "ppo-squashed", "ppo-relu"],
)
def test_c_export_of_other_architectures(tmp_path, algo, hyperparams):
    states = random_states(3, 2000)
    policy = spread(SB3Policy(sb3_model(algo, hyperparams=hyperparams, steps=0).policy, algo), states)
    desc = describe_policy(policy)
    assert desc["law"]["type"] == "actor" and desc["output"] == "force"
    if "use_sde" in hyperparams and algo == "SAC":
        assert desc["law"]["clip_mean"] == 2.0
    export_policy(policy, "c", tmp_path)
    got = load_compiled(tmp_path).act_sequence(states)
    expected = sb3_forces(policy, states)
    np.testing.assert_allclose(got, expected, rtol=0, atol=FORCE_TOLERANCE)
    assert np.std(expected) > 3.0


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGOS)
def test_onnx_export_agrees_with_sb3_and_onnxruntime(tmp_path, models, algo):
    needs_onnx()
    import onnx

    states = random_states(2)
    policy = spread(load_policy(models[algo]), states)
    (path,) = export_policy(policy, "onnx", tmp_path)  # checked against the law at export
    runtime = OnnxPolicy(path)
    assert runtime.continuous
    expected = sb3_forces(policy, states)
    np.testing.assert_allclose(runtime.act_batch(states), expected, rtol=0, atol=FORCE_TOLERANCE)
    assert runtime.act(states[0]) == pytest.approx(expected[0], abs=FORCE_TOLERANCE)
    bad = states[:8].copy()
    bad[np.arange(8), np.arange(8) % 4] = [np.nan, np.inf, -np.inf, np.nan, np.inf, np.nan, -np.inf, np.inf]
    out = runtime.run(np.vstack([bad, states[:2]]))
    np.testing.assert_array_equal(out["force"][:8, 0], 0.0)
    assert out["invalid_input"].tolist() == [True] * 8 + [False] * 2
    assert out["force"][8:, 0] == pytest.approx(expected[:2], abs=FORCE_TOLERANCE)
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props["cartpole_policy_hash"] == describe_policy(policy)["hash"]


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("algo", ALGOS)
def test_c_actor_gives_zero_force_and_the_flag_on_non_finite_input(tmp_path, models, algo):
    export_policy(models[algo], "c", tmp_path)
    compiled = load_compiled(tmp_path)
    finite = np.array([0.1, -0.2, 0.05, 0.3], dtype=np.float32)
    good = compiled.act(finite)
    assert compiled.flags == 0 and good != 0.0
    for bad in (np.nan, np.inf, -np.inf):
        for i in range(4):
            obs = finite.copy()
            obs[i] = bad
            assert compiled.act(obs) == 0.0
    assert compiled.flags == 1  # CARTPOLE_POLICY_INVALID_INPUT, sticky until the reset
    assert compiled.act(finite) == good
    compiled.reset()
    assert compiled.flags == 0
    huge = np.array([3e38, -3e38, 3e38, -3e38], dtype=np.float32)  # finite, but the sums overflow
    force = compiled.act(huge)
    assert np.isfinite(force) and abs(force) <= 10.0


@pytest.mark.slow
@needs_cc
def test_header_and_description_of_an_actor(tmp_path, models):
    export_policy(models["SAC"], "c", tmp_path)
    header = (tmp_path / "cartpole_policy.h").read_text()
    meta = json.loads((models["SAC"] / "metadata.json").read_text())
    assert meta["sha256"] in header and "Source method: sb3" in header
    proto = "float cartpole_policy_force(cartpole_policy_state *st, const float obs[CARTPOLE_POLICY_N_OBS]);"
    assert proto in header and "#define CARTPOLE_POLICY_N_OBS 4 " in header
    assert "#define CARTPOLE_POLICY_DISCRETE 0" in header and "#define CARTPOLE_POLICY_STATEFUL 0" in header
    assert (
        "#define CARTPOLE_POLICY_DT 0.02f" in header and "#define CARTPOLE_POLICY_PERIOD_US 20000UL" in header
    )
    assert "SB3 SAC deterministic actor: MLP 4-64-64-1 (relu hidden)" in header
    assert "force limit 10 N" in header
    (path,) = export_policy(models["TD3"], "json", tmp_path / "json")
    law = json.loads(path.read_text())["law"]
    assert law["type"] == "actor" and law["algo"] == "TD3" and law["squash"] == "tanh"
    assert (law["low"], law["high"]) == (-10.0, 10.0)
    ppo = json.loads(export_policy(models["PPO"], "json", tmp_path / "ppo")[0].read_text())["law"]
    assert ppo["squash"] == "clip" and ppo["activations"] == ["tanh", "tanh"]


@pytest.mark.slow
def test_the_force_limit_and_rate_come_from_the_training_env(tmp_path):
    kwargs = {"params": {"force_mag": 20.0, "dt": 0.01}}
    model = sb3_model("TD3", env_kwargs=kwargs, steps=0)
    path = save_model(model, "TD3", tmp_path / "td3", env_kwargs=kwargs)
    (out,) = export_policy(path, "json", tmp_path / "json")
    desc = json.loads(out.read_text())
    assert (desc["law"]["low"], desc["law"]["high"], desc["law"]["force_mag"]) == (-20.0, 20.0, 20.0)
    assert desc["dt"] == 0.01


@pytest.mark.slow
def test_unexportable_sb3_policies_are_refused_in_one_line(tmp_path, capsys):
    from cartpole_lab.cli import main

    dqn = sb3_model("DQN", env="balance", hyperparams={"learning_starts": 10, "buffer_size": 100}, steps=0)
    with pytest.raises(ExportError, match="discrete action space"):
        describe_policy(SB3Policy(dqn.policy, "DQN"))
    path = save_model(dqn, "DQN", tmp_path / "dqn", env="balance", hyperparams={"buffer_size": 100})
    assert main(["export", str(path), "--format", "c", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and "not exportable" in err and "sb3-dqn" in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    elu = {"policy_kwargs": {"activation_fn": __import__("torch").nn.ELU}}
    with pytest.raises(ExportError, match="ELU"):
        describe_policy(SB3Policy(sb3_model("PPO", hyperparams=elu, steps=0).policy, "PPO"))
    trig = sb3_model("SAC", env="swingup-continuous", env_kwargs={"observation": "trig"}, steps=0)
    with pytest.raises(ExportError, match="observes"):
        describe_policy(SB3Policy(trig.policy, "SAC"))
