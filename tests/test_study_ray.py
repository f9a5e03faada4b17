"""The Ray backend: one quick study on a local Ray instance gives the local backend's records.

Ray takes several seconds to start, so this is the only test that starts it (marker ``ray``:
``pytest -m "not ray"`` skips it).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cartpole_lab.study import load_study, run_study
from tests.study_helpers import comparable_records, write_study

pytestmark = pytest.mark.ray


@pytest.mark.slow
def test_ray_backend_gives_the_same_records_as_the_local_pool(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("ray")
    root = str(Path(__file__).resolve().parent.parent)
    # Ray's workers import tests.study_plugins: they inherit the environment of the Ray instance.
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join([*os.environ.get("PYTHONPATH", "").split(os.pathsep), root])
    )
    spec = load_study(write_study(tmp_path), allow_import=True)
    local = run_study(spec, runs_dir=tmp_path / "local", jobs=1)
    ray_result = run_study(spec, runs_dir=tmp_path / "ray", jobs=2, backend="ray")
    assert not ray_result.failed and sorted(ray_result.completed) == sorted(local.completed)
    assert comparable_records(tmp_path / "ray" / "mini") == comparable_records(tmp_path / "local" / "mini")
