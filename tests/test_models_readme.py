"""The shipped models: ``models/README.md``'s table is generated from their metadata, and each
model records how it was made and a held-out score on seeds its making never evaluated on."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from cartpole_lab import load_policy
from cartpole_lab.evaluation import evaluate

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("make_models", ROOT / "benchmarks" / "make_models.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_models = _script()
NAMES = [n for n in [*make_models.TRAINED, *make_models.EXPORTED] if (ROOT / "models" / n).is_dir()]


def test_the_readme_table_is_the_metadata():
    text = (ROOT / "models" / "README.md").read_text(encoding="utf-8")
    table = text.split(make_models.START + "\n", 1)[1].split(make_models.END, 1)[0]
    assert table == make_models.table_markdown(NAMES)


@pytest.mark.parametrize("name", list(make_models.TRAINED))
def test_trained_models_say_how_they_were_made(name):
    meta = json.loads((ROOT / "models" / name / "metadata.json").read_text())
    made = meta["made_by"]
    assert made["command"] == "cartpole-lab " + " ".join(
        (*make_models.TRAINED[name], "--out", f"models/{name}", "--no-progress")
    )
    assert made["script"] == "benchmarks/make_models.py" and len(made["code_commit"].split("+")[0]) == 40
    held = meta["held_out"]
    assert held["episodes"] == 100 and held["checkpoint"] == "last"
    for first, last in held["disjoint_from"].values():
        assert last < held["seed"] or first >= held["seed"] + held["episodes"]
    assert held["disjoint_from"]["training evaluations"][0] == meta["config"]["eval_seed"]


def test_a_held_out_score_is_reproduced():
    meta = json.loads((ROOT / "models" / "hc-seed0" / "metadata.json").read_text())
    held = meta["held_out"]
    policy = load_policy(ROOT / "models" / "hc-seed0")
    result = evaluate(policy, held["env_id"], held["episodes"], held["seed"], **held["env_kwargs"])
    assert result.summary()["mean_return"] == pytest.approx(held["mean_return"])
