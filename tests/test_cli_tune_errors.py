"""``tune`` keeps the 0/1/2 promise: a storage or env it cannot use is a one-line error (exit 2)
naming the URL, the file or the env, before any trial runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from cartpole_lab.cli import main

ROOT = Path(__file__).resolve().parent.parent
SPACE = ROOT / "studies" / "tune" / "stable.toml"


def _one_line_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "internal error" not in err and "Traceback" not in err, err
    return err


@pytest.mark.slow
@pytest.mark.parametrize(
    ("storage", "words"),
    [
        ("bogus://x", ["'bogus://x'", "cannot open the study storage"]),
        ("not a url", ["'not a url'", "Could not parse"]),
        ("sqlite:///{tmp}/corrupt.db", ["{tmp}/corrupt.db", "not an SQLite database"]),
        ("sqlite:///{tmp}/corrupt.db/inside.db", ["{tmp}/corrupt.db/inside.db", "cannot create or open"]),
        ("sqlite:///{tmp}", ["{tmp}", "not a regular file"]),
        ("postgresql://user@127.0.0.1:1/db", ["postgresql://user@127.0.0.1:1/db", "driver"]),
    ],
    ids=["scheme", "unparsable", "corrupt", "unwritable", "directory", "driver"],
)
def test_a_storage_that_cannot_be_opened_is_named(tmp_path, capsys, storage, words):
    (tmp_path / "corrupt.db").write_bytes(b"this is not sqlite" * 100)
    url = storage.replace("{tmp}", str(tmp_path))
    for trials in ("0", "1"):
        err = _one_line_error(capsys, ["tune", str(SPACE), "--trials", trials, "--storage", url])
        for word in words:
            assert word.replace("{tmp}", str(tmp_path)) in err, err


@pytest.mark.slow
def test_an_unknown_env_is_refused_before_any_trial(tmp_path, capsys):
    space = tmp_path / "badenv.toml"
    space.write_text(SPACE.read_text().replace('env = "CartPole-v1"', 'env = "no-such-env"'))
    assert 'env = "no-such-env"' in space.read_text()
    err = _one_line_error(
        capsys, ["tune", str(space), "--trials", "1", "--storage", f"sqlite:///{tmp_path}/t.db"]
    )
    assert "'no-such-env'" in err and "not a registered environment" in err
    assert not (tmp_path / "t.db").exists()
