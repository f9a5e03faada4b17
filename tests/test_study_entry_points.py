"""Study files name entry points, not arbitrary callables (issue 27: ``trainer = "os:system"``).

A trainer resolves through the registries and the ``cartpole_lab.trainers`` entry points of
installed packages; a ``module:attr`` path only with ``--allow-import`` (``allow_import=True``),
and without it nothing imports the module, not even ``study status``.
"""

from __future__ import annotations

import importlib.metadata
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.cli import main
from cartpole_lab.policies import POLICY_GROUP, known_policies
from cartpole_lab.study import check_study, expand, load_study
from cartpole_lab.study.trainers import TRAINER_GROUP, get_trainer, known_trainers
from tests.study_plugins import RANDOM_SEARCH

EVIL = """
name = "evil"
[[methods]]
name = "x"
kind = "agent"
trainer = "{trainer}"
[[variants]]
name = "nominal"
"""


def _study(tmp_path: Path, trainer: str) -> Path:
    path = tmp_path / "evil.toml"
    path.write_text(EVIL.format(trainer=trainer))
    return path


def test_a_module_path_is_refused_without_allow_import(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    called: list[object] = []

    def system(*args: object) -> int:
        called.append(args)
        return 0

    monkeypatch.setattr(os, "system", system)
    study = _study(tmp_path, "os:system")
    assert main(["study", "check", str(study)]) == 2
    err = capsys.readouterr().err
    assert "methods[0].trainer: trainer 'os:system' is a module:attribute path" in err
    assert "refused unless --allow-import" in err and len(err.strip().splitlines()) == 1
    runs_dir = str(tmp_path / "runs")
    assert main(["study", "run", str(study), "--runs-dir", runs_dir, "--no-report", "--no-progress"]) == 2
    assert "--allow-import" in capsys.readouterr().err
    assert called == [] and not (tmp_path / "runs").exists()
    assert main(["study", "check", str(study), "--allow-import"]) == 0  # the user's explicit choice
    out = capsys.readouterr().out
    assert "methods[0].trainer = 'os:system': imports and runs that module's code" in out


def test_without_the_opt_in_nothing_imports_the_named_module(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "imported"
    (tmp_path / "sideeffect_plugin.py").write_text(
        f"from pathlib import Path\nPath({str(marker)!r}).write_text('yes')\nTRAIN = None\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "sideeffect_plugin", raising=False)
    study = _study(tmp_path, "sideeffect_plugin:TRAIN")
    spec = load_study(study)
    assert not spec.allow_import
    assert spec.import_paths() == [("methods[0].trainer", "sideeffect_plugin:TRAIN")]
    assert len(expand(spec)) == 1
    assert any("--allow-import" in p for p in check_study(spec))
    assert main(["study", "status", str(study), "--runs-dir", str(tmp_path / "runs")]) == 0
    capsys.readouterr()
    assert not marker.exists()
    assert load_study(study, allow_import=True).resolved(quick=True).allow_import  # kept by [quick]
    check_study(load_study(study, allow_import=True))
    assert marker.exists()  # allowed: imported


def test_installed_entry_points_resolve_without_the_opt_in(monkeypatch: pytest.MonkeyPatch) -> None:
    entry_point = importlib.metadata.EntryPoint
    declared = [
        entry_point("plugin-search", "tests.study_plugins:RANDOM_SEARCH", TRAINER_GROUP),
        entry_point("plugin-lqr", "cartpole_lab.controllers.lqr:LQRController", POLICY_GROUP),
    ]

    def entry_points(*, group: str) -> list[importlib.metadata.EntryPoint]:
        return [ep for ep in declared if ep.group == group]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    assert get_trainer("plugin-search") is RANDOM_SEARCH
    assert "plugin-search" in known_trainers()
    assert "plugin-lqr" in known_policies()
    policy = load_policy("plugin-lqr", action="continuous")
    assert abs(float(np.ravel(policy.act(np.array([0.0, 0.0, 0.05, 0.0])))[0])) > 0
    with pytest.raises(ValueError, match="--allow-import"):
        get_trainer("tests.study_plugins:RANDOM_SEARCH")
    assert get_trainer("tests.study_plugins:RANDOM_SEARCH", allow_import=True) is RANDOM_SEARCH
