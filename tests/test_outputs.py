"""Outputs: nothing existing is overwritten without --force, no partial files, no escaping names.

Each CLI case is a failure the hostile trial of issue 27 found (a shipped model replaced, a model's
metadata.json overwritten, an empty path writing into the current directory, a 0-byte leftover, a
tune report written outside its root); the unit tests pin :mod:`cartpole_lab.outputs`.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import pytest

from cartpole_lab.cli import main
from cartpole_lab.errors import ConfigError
from cartpole_lab.outputs import (
    OutputExistsError,
    atomic_write_bytes,
    check_target,
    child_path,
    enclosing_model_dir,
    safe_name,
    staged_dir,
    staged_file,
)

MODELS = Path(__file__).resolve().parents[1] / "models"


def _digests(directory: Path) -> dict[str, str]:
    return {
        p.relative_to(directory).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def model(tmp_path: Path) -> Path:
    """A copy of the shipped hill-climbing model (the tests never touch models/ itself)."""
    copy = tmp_path / "models" / "hc-seed0"
    shutil.copytree(MODELS / "hc-seed0", copy)
    return copy


def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.rglob("*") if ".tmp" in p.name)


# --- the module --------------------------------------------------------------------------------


def test_check_target_refuses_models_files_and_non_empty_directories(tmp_path: Path, model: Path) -> None:
    with pytest.raises(OutputExistsError, match="is a saved model directory; give --force"):
        check_target(model, kind="dir")
    with pytest.raises(OutputExistsError, match=f"lies in the saved model directory {model}"):
        check_target(model / "metadata.json", flag="--log")
    with pytest.raises(OutputExistsError, match="lies in the saved model directory"):
        check_target(model / "new" / "x.csv")  # a new file inside a model is refused too
    existing = tmp_path / "a.csv"
    existing.write_text("x\n")
    with pytest.raises(OutputExistsError, match=r"--save .*a\.csv: exists; give --force"):
        check_target(existing, flag="--save")
    full = tmp_path / "full"
    full.mkdir()
    (full / "other.txt").write_text("mine\n")
    with pytest.raises(OutputExistsError, match="exists and is not empty"):
        check_target(full, kind="dir")
    (full / "report.json").write_text("{}")
    assert check_target(full, kind="dir", owned_by="report.json") == full  # its own output
    assert check_target(model, kind="dir", force=True) == model
    assert check_target(tmp_path / "empty-to-be", kind="dir") == tmp_path / "empty-to-be"
    for empty in ("", "  ", None):
        with pytest.raises(ConfigError, match="--out: expected a path, got an empty string"):
            check_target(empty)
    with pytest.raises(ConfigError, match="is not a directory"):
        check_target(existing / "below")
    assert enclosing_model_dir(model / "a" / "b") == model
    assert enclosing_model_dir(tmp_path) is None
    (tmp_path / "project").mkdir()
    (tmp_path / "project" / "metadata.json").write_text('{"title": "not a model"}')
    assert enclosing_model_dir(tmp_path / "project" / "out.csv") is None


def test_staged_file_leaves_nothing_behind_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    target.write_text("old\n")
    with pytest.raises(OSError, match="disk full"):
        with staged_file(target) as tmp:
            tmp.write_text("half")
            raise OSError(28, "disk full")
    assert target.read_text() == "old\n" and _leftovers(tmp_path) == []
    with pytest.raises(KeyboardInterrupt):
        with staged_file(tmp_path / "log.csv", keep_on=(KeyboardInterrupt,)) as tmp:
            tmp.write_text("step\n1\n")
            raise KeyboardInterrupt
    assert (tmp_path / "log.csv").read_text() == "step\n1\n"  # a stopped live log is kept
    atomic_write_bytes(target, b"new\n")
    assert target.read_bytes() == b"new\n" and _leftovers(tmp_path) == []
    with staged_file(tmp_path / "movie.gif") as tmp:
        assert tmp.suffix == ".gif" and tmp.parent == tmp_path  # writers that pick a format by it


def test_staged_dir_replaces_a_model_whole_and_merges_elsewhere(tmp_path: Path, model: Path) -> None:
    before = _digests(model)
    with pytest.raises(RuntimeError):
        with staged_dir(model, replace=True) as tmp:
            (tmp / "metadata.json").write_text("{}")
            raise RuntimeError("training failed")
    assert _digests(model) == before and _leftovers(tmp_path) == []
    with staged_dir(model, replace=True) as tmp:
        (tmp / "metadata.json").write_text("{}\n")
    assert sorted(p.name for p in model.iterdir()) == ["metadata.json"]  # no stale file of the old one
    shared = tmp_path / "firmware"
    shared.mkdir()
    (shared / "main.c").write_text("int main;\n")
    with staged_dir(shared) as tmp:
        (tmp / "cartpole_policy.c").write_text("/* new */\n")
    assert sorted(p.name for p in shared.iterdir()) == ["cartpole_policy.c", "main.c"]
    with staged_dir(tmp_path / "fresh") as tmp:
        (tmp / "a").write_text("a")
    assert (tmp_path / "fresh" / "a").is_file()
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "fresh").stat().st_mode & 0o777 == 0o777 & ~umask  # not mkdtemp's 0700
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_names_are_one_safe_path_component(tmp_path: Path) -> None:
    for good in ("seed_report", "ddqn-hc.v2", "a+b", "X1"):
        assert safe_name(good) == good
    for bad in ("../../etc", "..", ".hidden", "a/b", "", "a b", "é", "x" * 65, "/abs"):
        with pytest.raises(ConfigError, match="no path separators"):
            safe_name(bad, "--study-name")
    assert child_path(tmp_path, "study") == tmp_path / "study"
    (tmp_path / "link").symlink_to(tmp_path.parent)
    with pytest.raises(ConfigError, match="leaves"):
        child_path(tmp_path, "link")


# --- the commands ------------------------------------------------------------------------------


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.mark.slow
def test_train_refuses_an_existing_model_without_force(
    model: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _digests(model)
    argv = ["train", "hill-climbing", "--episodes", "2", "--no-progress", "--out", str(model)]
    assert main(argv) == 2
    assert "is a saved model directory; give --force" in _err(capsys)
    assert _digests(model) == before
    assert main(["train", "hill-climbing", "--episodes", "2", "--out", ""]) == 2
    assert "--out: expected a path" in _err(capsys)
    assert main([*argv, "--force"]) == 0
    capsys.readouterr()
    assert _digests(model) != before and (model / "metadata.json").is_file()
    assert _leftovers(model.parent) == []


def test_loop_log_and_sysid_out_never_overwrite_a_models_metadata(
    model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    meta = model / "metadata.json"
    before = meta.read_bytes()
    loop = ["loop", "lqr", "--seconds", "0.1", "--no-realtime"]
    assert main([*loop, "--log", str(meta)]) == 2
    assert "lies in the saved model directory" in _err(capsys)
    assert main(["sysid", str(meta), "--out", str(meta)]) == 2
    assert "lies in the saved model directory" in _err(capsys)
    assert meta.read_bytes() == before
    assert main([*loop, "--log", ""]) == 2
    assert "--log: expected a path" in _err(capsys)
    log = tmp_path / "loop.csv"
    assert main([*loop, "--log", str(log)]) == 0
    out = capsys.readouterr().out
    assert f"log {log}" in out and log.read_text().startswith("step,")
    assert main([*loop, "--log", str(log)]) == 2
    assert "exists; give --force" in _err(capsys)
    assert main([*loop, "--log", str(log), "--force"]) == 0
    capsys.readouterr()
    assert _leftovers(tmp_path) == []


@pytest.mark.slow
def test_export_compare_roa_refuse_empty_and_existing_targets(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["export", "lqr", "--format", "json", "--out", ""]) == 2
    assert "--out: expected a path" in _err(capsys)
    assert main(["compare", "lqr", "--save", ""]) == 2  # was: a live window, the flag ignored
    assert "--save: expected a path" in _err(capsys)
    assert list(tmp_path.iterdir()) == []  # nothing written into the current directory
    out = tmp_path / "exported"
    assert main(["export", "lqr", "--format", "json", "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out / "cartpole_policy.json")
    assert main(["export", "lqr", "--format", "json", "--out", str(out)]) == 2
    assert "exists and is not empty; give --force" in _err(capsys)
    assert main(["export", "lqr", "--format", "json", "--out", str(out), "--force"]) == 0
    capsys.readouterr()
    gif = tmp_path / "a.gif"
    gif.write_bytes(b"GIF89a")
    assert main(["compare", "lqr", "--save", str(gif), "--duration", "0.1"]) == 2
    assert "exists; give --force" in _err(capsys)
    roa = tmp_path / "roa"
    roa.mkdir()
    (roa / "keep.txt").write_text("x")
    small = ["roa", "lqr", "--n-theta", "3", "--n-theta-dot", "3", "--steps", "10", "--out", str(roa)]
    assert main(small) == 2
    assert "exists and is not empty" in _err(capsys)
    assert main([*small, "--force"]) == 0
    assert "roa.json" in capsys.readouterr().out
    assert {"keep.txt", "roa.json", "roa.npz", "roa.png"} <= {p.name for p in roa.iterdir()}
    assert _leftovers(tmp_path) == []


def test_compare_save_leaves_no_empty_file_when_recording_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import cartpole_lab.cli.compare_cmd as compare_cmd

    def full_disk(path: str | Path, frames: object, fps: float) -> Path:
        Path(path).write_bytes(b"")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(compare_cmd, "save_frames", full_disk)
    assert main(["compare", "lqr", "--save", str(tmp_path / "a.gif"), "--duration", "0.1"]) == 1
    capsys.readouterr()
    assert list(tmp_path.iterdir()) == []


def test_tune_study_names_cannot_leave_the_report_root(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # the name is checked first, before Optuna is needed
    code = main(["tune", "ddqn", "--trials", "0", "--study-name", "../../etc", "--report"])
    assert code == 2 and "--study-name '../../etc'" in _err(capsys)
    assert list(tmp_path.iterdir()) == []
