"""Saving and loading trained agents: safe formats only (no pickle), with a metadata sidecar.

A saved model is a directory::

    models/NAME/
        metadata.json        method, format, hyper-parameters, seed, environment, training
                             summary, package version, and the SHA-256 of the weights file(s)
        model.safetensors    DDQN: tensors W0, b0, W1, b1, ... (float32; W_i of shape (in, out))
        weights.json         hill climbing: {"W": [[...], ...]} (obs_dim x n_actions)
        best.safetensors     DDQN best checkpoint (same layout), when an evaluation ran
        best_weights.json    hill-climbing best checkpoint (same layout), when an evaluation ran
        records.jsonl        the training records (episodes and evaluations), one JSON per line

``metadata["observation"]`` is ``{"history_actions": k, "action_values": [...]}`` for a model
trained on the action-history observation (``null`` otherwise); the loaders then wrap the policy
in :class:`~cartpole_lab.envs.history.HistoryPolicy`, so it acts on a plain environment.

The weights files are the last checkpoint; ``metadata["best"]`` (``file``, ``sha256`` and the
``evaluation`` record that selected it) describes the best one, ``null`` when none was kept.
:func:`cartpole_lab.load_policy` ("models/NAME", ``checkpoint="last"`` or ``"best"``) picks the
loader from ``metadata["method"]``. A missing, corrupted or mismatched file raises
:class:`cartpole_lab.policies.PolicyLoadError`.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.agents.greedy import LinearPolicy, QNetworkPolicy
from cartpole_lab.agents.records import TrainingResult
from cartpole_lab.controllers.base import Policy
from cartpole_lab.envs.history import METADATA_KEY, observation_metadata, wrap_saved_policy
from cartpole_lab.policies import PolicyLoadError

FORMAT_VERSION = 1
DDQN_FILE = "model.safetensors"
LINEAR_FILE = "weights.json"
BEST_FILES = {DDQN_FILE: "best.safetensors", LINEAR_FILE: "best_weights.json"}
CHECKPOINTS = ("last", "best")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_model(result: TrainingResult, path: str | Path, extra: dict[str, Any] | None = None) -> Path:
    """Save a trained policy and its metadata sidecar into directory ``path`` (created).

    Parameters
    ----------
    result : TrainingResult
        From :func:`train_ddqn`, :func:`train_ddqn_ensemble` or :func:`train_hill_climbing`.
    path : str or Path
        The model directory, conventionally ``models/NAME``.
    extra : dict, optional
        More metadata (e.g. the command line that trained it).
    """
    from cartpole_lab import __version__

    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    file, arch = _write_policy(result.policy, out, last=True)
    best = None
    best_path = out / BEST_FILES[file]
    if result.best_policy is not None:
        best_file, best_arch = _write_policy(result.best_policy, out, last=False)
        if best_arch != arch:
            raise ValueError(f"result.best_policy: architecture {best_arch} differs from the last {arch}")
        evaluation = result.best_evaluation.to_dict() if result.best_evaluation is not None else None
        best = {"file": best_file, "sha256": _sha256(out / best_file), "evaluation": evaluation}
    elif best_path.exists():  # a stale best checkpoint of an earlier save would not match
        best_path.unlink()
    meta = {
        "method": result.method,
        "format_version": FORMAT_VERSION,
        "file": file,
        "sha256": _sha256(out / file),
        "best": best,
        "architecture": arch,
        "seed": result.seed,
        "env_id": result.env_id,
        "env_kwargs": result.env_kwargs,
        METADATA_KEY: observation_metadata(result.env_id, result.env_kwargs),
        "teacher": result.teacher,
        "config": result.config,
        "summary": result.summary(),
        "package_version": __version__,
        **(extra or {}),
    }
    lines = "".join(json.dumps(r) + "\n" for r in result.records())
    _atomic_write(out / "records.jsonl", lines.encode())
    _atomic_write(out / "metadata.json", (json.dumps(meta, indent=2) + "\n").encode())
    return out


def _write_policy(policy: Policy | None, out: Path, last: bool) -> tuple[str, dict[str, Any]]:
    """Write ``policy``'s weights (last or best checkpoint); returns the file name and architecture."""
    which = "result.policy" if last else "result.best_policy"
    if isinstance(policy, QNetworkPolicy):
        from safetensors.numpy import save

        tensors = {}
        for i in range(0, len(policy.weights), 2):
            tensors[f"W{i // 2}"] = policy.weights[i]
            tensors[f"b{i // 2}"] = policy.weights[i + 1]
        file = DDQN_FILE if last else BEST_FILES[DDQN_FILE]
        _atomic_write(out / file, save(tensors))
        return file, {"sizes": list(policy.sizes), "activation": "relu"}
    if isinstance(policy, LinearPolicy):
        file = LINEAR_FILE if last else BEST_FILES[LINEAR_FILE]
        _atomic_write(out / file, json.dumps({"W": policy.weights.tolist()}).encode())
        return file, {"shape": list(policy.weights.shape)}
    raise ValueError(f"{which}: cannot save a {type(policy).__name__}")


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata sidecar of a saved model directory."""
    meta_path = Path(path) / "metadata.json"
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise PolicyLoadError(f"{path}: no metadata.json (not a saved model)") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyLoadError(f"{meta_path}: unreadable metadata ({exc})") from exc
    if not isinstance(meta, dict):
        raise PolicyLoadError(f"{meta_path}: expected a JSON object")
    return meta


def _weights_file(path: Path, meta: dict[str, Any], expected: str, checkpoint: str = "last") -> Path:
    if checkpoint not in CHECKPOINTS:
        raise ValueError(f"checkpoint: expected one of {', '.join(CHECKPOINTS)}, got {checkpoint!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise PolicyLoadError(
            f"{path}: format_version {meta.get('format_version')!r} (this version reads {FORMAT_VERSION})"
        )
    entry = meta
    if checkpoint == "best":
        entry = meta.get("best")
        if not isinstance(entry, dict):
            raise PolicyLoadError(
                f"{path}: saved without a best checkpoint (no greedy evaluation during training); "
                "use checkpoint='last'"
            )
        expected = BEST_FILES[expected]
    file = path / str(entry.get("file", expected))
    if not file.is_file():
        raise PolicyLoadError(f"{path}: weights file {file.name} is missing")
    digest = entry.get("sha256")
    if digest is not None and _sha256(file) != digest:
        raise PolicyLoadError(f"{file}: corrupted (SHA-256 does not match metadata.json)")
    return file


def _check_action(path: Path, kwargs: dict[str, Any]) -> None:
    if kwargs.get("action", "discrete") != "discrete":
        raise PolicyLoadError(f"{path}: a trained agent acts on the discrete task (action='discrete')")


def load_ddqn(path: str | Path, checkpoint: str = "last", **kwargs: Any) -> Policy:
    """Load a saved DDQN model as a :class:`QNetworkPolicy`.

    ``checkpoint``: ``"last"`` (the weights at the end of training) or ``"best"`` (those of the
    greedy evaluation with the highest mean return; :class:`PolicyLoadError` if none was saved).
    """
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    path = Path(path)
    _check_action(path, kwargs)
    meta = read_metadata(path)
    file = _weights_file(path, meta, DDQN_FILE, checkpoint)
    try:
        tensors = load_file(str(file))
    except (SafetensorError, OSError, ValueError) as exc:
        raise PolicyLoadError(f"{file}: not a readable safetensors file ({exc})") from exc
    n = len(tensors) // 2
    try:
        weights = [tensors[f"{kind}{i}"] for i in range(n) for kind in ("W", "b")]
        policy = QNetworkPolicy(weights)
    except (KeyError, ValueError) as exc:
        raise PolicyLoadError(f"{file}: unexpected tensors ({exc})") from exc
    sizes = meta.get("architecture", {}).get("sizes")
    if sizes is not None and list(policy.sizes) != list(sizes):
        raise PolicyLoadError(f"{path}: weights have sizes {list(policy.sizes)}, metadata says {sizes}")
    return wrap_saved_policy(policy, meta)


def load_linear(path: str | Path, checkpoint: str = "last", **kwargs: Any) -> Policy:
    """Load a saved hill-climbing model as a :class:`LinearPolicy` (``checkpoint`` as :func:`load_ddqn`)."""
    path = Path(path)
    _check_action(path, kwargs)
    meta = read_metadata(path)
    file = _weights_file(path, meta, LINEAR_FILE, checkpoint)
    try:
        w = np.asarray(json.loads(file.read_text())["W"], dtype=np.float64)
        policy = LinearPolicy(w)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise PolicyLoadError(f"{file}: unreadable linear weights ({exc})") from exc
    shape = meta.get("architecture", {}).get("shape")
    if shape is not None and list(w.shape) != list(shape):
        raise PolicyLoadError(f"{path}: weights have shape {list(w.shape)}, metadata says {shape}")
    return wrap_saved_policy(policy, meta)
