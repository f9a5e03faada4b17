"""benchmarks/same_records.py: the same records pass, a changed number or a missing run fails."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "same_records.py"


@pytest.fixture(scope="module")
def same_records():
    spec = importlib.util.spec_from_file_location("same_records", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _study(root: Path, name: str = "demo") -> Path:
    run = root / "_quick" / name / "lqr-s0-abc"
    (run / "model").mkdir(parents=True)
    (run / "final.csv").write_text("episode,return,wall_seconds\n0,500.0,0.1\n")
    (run / "summary.json").write_text('{"final": {"mean_return": 500.0}, "wall_seconds": 1.0}')
    (run / "model" / "model.safetensors").write_bytes(b"\x00\x01")
    return run


def test_same_records_apart_from_wall_clock(tmp_path, same_records, capsys):
    _study(tmp_path / "a")
    run = _study(tmp_path / "b")
    (run / "final.csv").write_text("episode,return,wall_seconds\n0,500.0,9.9\n")
    assert same_records.main([str(tmp_path / "a"), str(tmp_path / "b"), "--quick", "demo"]) == 0
    assert "demo: 1 runs, the same records" in capsys.readouterr().out


def test_a_changed_number_weight_or_run_id_differs(tmp_path, same_records, capsys):
    _study(tmp_path / "a")
    run = _study(tmp_path / "b")
    (run / "final.csv").write_text("episode,return,wall_seconds\n0,499.0,0.1\n")
    (run / "model" / "model.safetensors").write_bytes(b"\x00\x02")
    assert same_records.main([str(tmp_path / "a"), str(tmp_path / "b"), "--quick"]) == 1
    out = capsys.readouterr().out
    assert "lqr-s0-abc/final.csv: differs" in out and "lqr-s0-abc/model/model.safetensors: differs" in out
    shutil.move(run, run.with_name("lqr-s0-def"))
    assert same_records.main([str(tmp_path / "a"), str(tmp_path / "b"), "--quick"]) == 1
    assert "run only in" in capsys.readouterr().out
