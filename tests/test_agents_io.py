import json

import numpy as np
import pytest

from cartpole_lab import PolicyLoadError, load_policy
from cartpole_lab.agents import (
    DDQNConfig,
    HillClimbingConfig,
    read_metadata,
    save_model,
    train_ddqn,
    train_hill_climbing,
)
from cartpole_lab.cli import main

OBS = np.random.default_rng(0).normal(size=(300, 4)).astype(np.float32)


@pytest.fixture(scope="module")
def ddqn_result():
    return train_ddqn(DDQNConfig(episodes=3, evaluation={"episodes": 2}), seed=1)


def test_ddqn_save_load_identical_actions(tmp_path, ddqn_result):
    path = save_model(ddqn_result, tmp_path / "ddqn-seed1")
    loaded = load_policy(str(path))
    assert np.array_equal(loaded.act_batch(OBS), ddqn_result.policy.act_batch(OBS))
    assert np.array_equal(loaded.q_values(OBS), ddqn_result.policy.q_values(OBS))
    assert loaded.act(OBS[0]) == ddqn_result.policy.act(OBS[0])
    meta = read_metadata(path)
    assert meta["method"] == "ddqn" and meta["seed"] == 1 and meta["env_id"] == "cartpole_lab/Balance-v0"
    assert meta["config"]["hidden"] == [64, 64] and meta["summary"]["episodes"] == 3
    assert DDQNConfig.from_dict(meta["config"]) == DDQNConfig(episodes=3, evaluation={"episodes": 2})
    assert "package_version" in meta
    records = [json.loads(line) for line in (path / "records.jsonl").read_text().splitlines()]
    assert [r["kind"] for r in records].count("episode") == 3 and records[-1]["kind"] == "evaluation"


def test_hill_climbing_save_load_identical_actions(tmp_path):
    result = train_hill_climbing(HillClimbingConfig(episodes=20), seed=2)
    path = save_model(result, tmp_path / "hc")
    loaded = load_policy(path)
    assert np.array_equal(loaded.act_batch(OBS), result.policy.act_batch(OBS))
    assert json.loads((path / "weights.json").read_text())["W"] == result.policy.weights.tolist()


def test_corrupted_and_mismatched_files_raise_policy_load_error(tmp_path, ddqn_result):
    path = save_model(ddqn_result, tmp_path / "m")
    weights = path / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-5] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(PolicyLoadError, match="corrupted"):
        load_policy(path)
    # Without a checksum, a truncated file is still caught by the reader.
    meta = read_metadata(path)
    meta.pop("sha256")
    (path / "metadata.json").write_text(json.dumps(meta))
    weights.write_bytes(bytes(data[:100]))
    with pytest.raises(PolicyLoadError, match="safetensors"):
        load_policy(path)
    # Architecture in the metadata that the weights do not have.
    path = save_model(ddqn_result, tmp_path / "m2")
    meta = read_metadata(path)
    meta["architecture"]["sizes"] = [4, 32, 2]
    (path / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyLoadError, match="sizes"):
        load_policy(path)
    (path / "metadata.json").write_text("{not json")
    with pytest.raises(PolicyLoadError, match="metadata"):
        load_policy(path)
    (path / "model.safetensors").unlink()
    (path / "metadata.json").write_text(json.dumps({**meta, "method": "ddqn"}))
    with pytest.raises(PolicyLoadError, match="missing"):
        load_policy(path)


@pytest.mark.slow
def test_cli_train_then_eval(tmp_path, capsys):
    out = tmp_path / "hc"
    code = main(["train", "hill-climbing", "--episodes", "20", "--seed", "1", "--out", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 20 and summary["out"] == str(out)
    assert main(["eval", str(out), "--episodes", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 3
    code = main(
        [
            "train",
            "ddqn-lqr",
            "--episodes",
            "1",
            "--prefill-episodes",
            "1",
            "--eval-episodes",
            "1",
            "--out",
            str(tmp_path / "d"),
            "--json",
        ]
    )
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["teacher_steps"] == 500 and summary["env_steps"] > 500
    assert read_metadata(tmp_path / "d")["teacher"] == "lqr"


def test_cli_rejects_options_of_another_method(capsys):
    assert main(["train", "hill-climbing", "--lr", "0.1"]) == 2
    assert "--lr" in capsys.readouterr().err
    assert main(["train", "ddqn", "--prefill-episodes", "3"]) == 2


def _tamper(path, tensors=None, architecture=None):
    """Rewrite a saved DDQN's weights and/or architecture, with its checksum recomputed (a
    forgery the checksum cannot catch)."""
    import hashlib

    from safetensors.numpy import load_file, save_file

    weights = path / "model.safetensors"
    if tensors is not None:
        save_file(tensors(load_file(str(weights))), str(weights))
    meta = read_metadata(path)
    meta["sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    if architecture is not None:
        meta["architecture"] = architecture(meta["architecture"])
    (path / "metadata.json").write_text(json.dumps(meta))


@pytest.mark.parametrize(
    ("tensors", "architecture", "words"),
    [
        (
            lambda t: {k: v.astype(np.int32) for k, v in t.items()},
            None,
            "tensor W0 is int32, expected float32",
        ),
        (lambda t: {**t, "W0": t["W0"] * 1e30, "W1": t["W1"] * 1e30}, None, "overflow to NaN or infinity"),
        (lambda t: {**t, "W9": t["W0"]}, None, "unexpected tensor(s) W9"),
        (lambda t: {k: v for k, v in t.items() if k != "b1"}, None, "missing tensor(s) b1"),
        (None, lambda a: {**a, "activation": "tanh"}, "unknown activation 'tanh'"),
        (None, lambda a: {**a, "dtype": "int8"}, "unknown dtype 'int8'"),
        (None, lambda a: {**a, "sizes": [4, 64, 64, 3]}, "tensor W2 has shape [64, 2]"),
        (None, lambda a: {**a, "sizes": None}, "architecture.sizes"),
    ],
    ids=["int32", "overflow", "extra", "missing", "activation", "dtype", "shape", "no-sizes"],
)
def test_the_loader_refuses_weights_that_do_not_match_their_architecture(
    tmp_path, ddqn_result, tensors, architecture, words
):
    path = save_model(ddqn_result, tmp_path / "m")
    _tamper(path, tensors, architecture)
    with pytest.raises(PolicyLoadError) as info:
        load_policy(path)
    message = str(info.value)
    assert words in message and str(path) in message and "\n" not in message


def test_a_linear_model_that_overflows_is_refused(tmp_path):
    import hashlib

    path = save_model(train_hill_climbing(HillClimbingConfig(episodes=3), seed=0), tmp_path / "hc")
    (path / "weights.json").write_text(json.dumps({"W": [[1e307, -1e307]] * 4}))
    meta = read_metadata(path)
    meta["sha256"] = hashlib.sha256((path / "weights.json").read_bytes()).hexdigest()
    (path / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyLoadError, match="overflow"):
        load_policy(path)
