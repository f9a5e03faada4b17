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
:class:`cartpole_lab.errors.PolicyLoadError`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cartpole_lab._version import __version__
from cartpole_lab.agents.greedy import LinearPolicy, QNetworkPolicy
from cartpole_lab.agents.results import TrainingResult
from cartpole_lab.controllers.base import Policy
from cartpole_lab.envs.history import METADATA_KEY, observation_metadata, wrap_saved_policy
from cartpole_lab.envs.registration import register_envs
from cartpole_lab.errors import ConfigError, PolicyLoadError, TrainingDiverged
from cartpole_lab.inputs import InputFileError, check_regular, read_bytes, read_text
from cartpole_lab.policies import env_interface, policy_interface

FORMAT_VERSION = 1
DDQN_FILE = "model.safetensors"
LINEAR_FILE = "weights.json"
BEST_FILES = {DDQN_FILE: "best.safetensors", LINEAR_FILE: "best_weights.json"}
CHECKPOINTS = ("last", "best")
MAX_METADATA_BYTES = 16 * 2**20
"""Largest ``metadata.json`` read (16 MiB; a saved model's is a few kB)."""


def _sha256(path: Path) -> str:
    return hashlib.sha256(read_bytes(path)).hexdigest()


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

    Raises
    ------
    TrainingDiverged
        The weights are not all finite (nothing is written).
    """
    arrays = []
    for policy in (result.policy, result.best_policy):
        weights = getattr(policy, "weights", None)
        arrays += weights if isinstance(weights, list) else [weights] if weights is not None else []
    if not all(np.isfinite(w).all() for w in arrays):
        raise TrainingDiverged(
            f"{result.method} seed {result.seed}: the trained weights contain NaN or infinite values "
            "(the training diverged; try a smaller learning rate); nothing saved"
        )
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
    register_envs()  # the cartpole_lab/ id observation_metadata makes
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
        meta = json.loads(read_text(meta_path, MAX_METADATA_BYTES))
    except FileNotFoundError:
        raise PolicyLoadError(f"{path}: no metadata.json (not a saved model)") from None
    except InputFileError as exc:
        raise PolicyLoadError(str(exc)) from None
    except (OSError, json.JSONDecodeError, RecursionError) as exc:
        raise PolicyLoadError(f"{meta_path}: unreadable metadata ({exc})") from exc
    if not isinstance(meta, dict):
        raise PolicyLoadError(f"{meta_path}: expected a JSON object")
    return meta


def _weights_file(path: Path, meta: dict[str, Any], expected: str, checkpoint: str = "last") -> Path:
    if checkpoint not in CHECKPOINTS:
        raise ConfigError(f"checkpoint: expected one of {', '.join(CHECKPOINTS)}, got {checkpoint!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise PolicyLoadError(
            f"{path}: format_version {meta.get('format_version')!r} (this version reads {FORMAT_VERSION})"
        )
    entry: Any = meta
    if checkpoint == "best":
        entry = meta.get("best")
        if not isinstance(entry, dict):
            raise PolicyLoadError(
                f"{path}: saved without a best checkpoint (no greedy evaluation during training); "
                "use checkpoint='last'"
            )
        expected = BEST_FILES[expected]
    file = path / str(entry.get("file", expected))
    if not file.exists():
        raise PolicyLoadError(f"{path}: weights file {file.name} is missing")
    try:
        check_regular(file)
    except InputFileError as exc:
        raise PolicyLoadError(str(exc)) from None
    digest = entry.get("sha256")
    if not isinstance(digest, str):
        raise PolicyLoadError(
            f"{path}: metadata.json has no 'sha256' of {file.name} (cannot verify the weights)"
        )
    if _sha256(file) != digest:
        raise PolicyLoadError(f"{file}: corrupted (SHA-256 does not match metadata.json)")
    return file


def _declare(policy: Any, path: Path, meta: dict[str, Any]) -> Any:
    """Give a loaded policy its ``source`` and ``interface`` (what it was trained on: the env of
    its metadata; failing that, what its weights' shapes say), and refuse non-finite weights."""
    weights = policy.weights if isinstance(policy.weights, list) else [policy.weights]
    if not all(np.isfinite(w).all() for w in weights):
        raise PolicyLoadError(f"{path}: the weights contain NaN or infinite values (a diverged training?)")
    policy.source = str(path)
    shaped = policy_interface(policy)
    interface = shaped
    env_id = meta.get("env_id")
    kwargs = meta.get("env_kwargs") or {}
    if env_id is not None:
        if not isinstance(env_id, str) or not isinstance(kwargs, dict):
            raise PolicyLoadError(f"{path}: metadata 'env_id' / 'env_kwargs' must be a string and an object")
        register_envs()  # the cartpole_lab/ ids it may name
        try:
            env = gym.make(env_id, **kwargs)
        except (gym.error.Error, ValueError, TypeError) as exc:  # an unknown id, options it refuses:
            # what it was trained on cannot be told, so refuse rather than guess
            text = " ".join(str(exc).split())
            raise PolicyLoadError(
                f"{path}: cannot make the env it was trained on ({env_id!r} with {kwargs}): {text}"
            ) from None
        try:
            interface = env_interface(env)
        finally:
            env.close()
    if (
        shaped is not None
        and interface is not None
        and (
            len(interface.observation or ()) != len(shaped.observation or ())
            or interface.n_actions != shaped.n_actions
        )
    ):
        raise PolicyLoadError(
            f"{path}: the weights take {len(shaped.observation or ())} inputs and give {shaped.n_actions} "
            f"actions, but metadata's env {env_id!r} has {interface.describe()}"
        )
    policy.interface = interface
    return policy


def load_ddqn(path: str | Path, checkpoint: str = "last", **kwargs: Any) -> Policy:
    """Load a saved DDQN model as a :class:`QNetworkPolicy`.

    ``checkpoint``: ``"last"`` (the weights at the end of training) or ``"best"`` (those of the
    greedy evaluation with the highest mean return; :class:`PolicyLoadError` if none was saved).
    """
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    path = Path(path)
    meta = read_metadata(path)
    file = _weights_file(path, meta, DDQN_FILE, checkpoint)
    try:
        tensors = load_file(str(file))
    except (SafetensorError, OSError, ValueError) as exc:
        raise PolicyLoadError(f"{file}: not a readable safetensors file ({exc})") from exc
    arch = _architecture(path, meta)
    sizes = arch.get("sizes")
    if sizes is None or len(sizes) < 2 or min(sizes) < 1:
        raise PolicyLoadError(
            f"{path}: metadata architecture.sizes must list the layer widths (at least 2), got {sizes!r}"
        )
    activation = arch.get("activation", "relu")
    if activation not in ACTIVATIONS:
        raise PolicyLoadError(
            f"{path}: unknown activation {activation!r} in metadata (known: {', '.join(ACTIVATIONS)})"
        )
    dtype = _declared_dtype(path, arch)
    shapes: dict[str, tuple[int, ...]] = {}
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        shapes[f"W{i}"], shapes[f"b{i}"] = (n_in, n_out), (n_out,)
    missing = [name for name in shapes if name not in tensors]
    extra = sorted(set(tensors) - set(shapes))
    if missing:
        raise PolicyLoadError(f"{file}: missing tensor(s) {', '.join(missing)} of architecture sizes {sizes}")
    if extra:
        raise PolicyLoadError(f"{file}: unexpected tensor(s) {', '.join(extra)} (architecture sizes {sizes})")
    for name, shape in shapes.items():
        tensor = tensors[name]
        if tensor.dtype != dtype:
            raise PolicyLoadError(f"{file}: tensor {name} is {tensor.dtype}, expected {dtype}")
        if tuple(tensor.shape) != shape:
            raise PolicyLoadError(
                f"{file}: tensor {name} has shape {list(tensor.shape)}, architecture sizes {sizes} "
                f"say {list(shape)}"
            )
    policy = QNetworkPolicy([tensors[name] for name in shapes])
    if all(np.isfinite(w).all() for w in policy.weights):  # (non-finite ones: refused by _declare)
        _check_probe(file, policy.q_values, sizes[0])
    _check_history(path, meta, sizes[0])
    loaded: Policy = wrap_saved_policy(_declare(policy, path, meta), meta)
    return loaded


ACTIVATIONS = ("relu",)
"""Hidden-layer activations the DDQN loader knows (what :class:`QNetworkPolicy` computes)."""

DTYPES = ("float32",)
"""Tensor dtypes a saved DDQN may declare (``architecture.dtype``; float32 when absent)."""

PROBE_SCALE = 10.0
"""Spread of the probe observations a loaded model must answer finitely (covers the state and
history entries a cart-pole env gives)."""


def _declared_dtype(path: Path, arch: dict[str, Any]) -> np.dtype[Any]:
    name = arch.get("dtype", "float32")
    if name not in DTYPES:
        raise PolicyLoadError(f"{path}: unknown dtype {name!r} in metadata (known: {', '.join(DTYPES)})")
    dtype: np.dtype[Any] = np.dtype(str(name))
    return dtype


def _check_probe(file: Path, forward: Any, inputs: int) -> None:
    """:class:`PolicyLoadError` unless ``forward`` gives finite outputs on a fixed probe batch
    (finite weights can still overflow: ``1e38 * 10`` is infinite in float32)."""
    rng = np.random.default_rng(0)
    probe = np.concatenate([np.zeros((1, inputs)), rng.normal(0.0, PROBE_SCALE, size=(255, inputs))])
    with np.errstate(all="ignore"):
        out = np.asarray(forward(probe.astype(np.float32)))
    if not np.isfinite(out).all():
        raise PolicyLoadError(
            f"{file}: the outputs overflow to NaN or infinity on a probe batch of observations "
            f"(normal, std {PROBE_SCALE:g}): the weights are too large to act with"
        )


def _check_history(path: Path, meta: dict[str, Any], inputs: int) -> None:
    """:class:`PolicyLoadError` unless the metadata's history (``observation``) is one the weights'
    ``inputs`` can take: non-negative lengths of at most :data:`MAX_HISTORY` steps, and
    ``inputs = base * (1 + history_observations) + history_actions`` for a base of at least 1."""
    obs = meta.get(METADATA_KEY)
    if obs is None:
        return
    if not isinstance(obs, dict):
        raise PolicyLoadError(f"{path}: metadata {METADATA_KEY!r} must be a JSON object or null, got {obs!r}")
    k, past = obs.get("history_actions") or 0, obs.get("history_observations") or 0
    for name, value in (("history_actions", k), ("history_observations", past)):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_HISTORY:
            raise PolicyLoadError(
                f"{path}: metadata {METADATA_KEY}.{name} must be an integer in 0..{MAX_HISTORY}, "
                f"got {value!r}"
            )
    if (k or past) and (inputs - k < 1 + past or (inputs - k) % (1 + past)):
        raise PolicyLoadError(
            f"{path}: the weights take {inputs} inputs, which no observation with history_actions={k}, "
            f"history_observations={past} has"
        )


MAX_HISTORY = 1_000
"""Longest history a saved model's metadata may declare (as the command line's ``MAX_HISTORY``)."""


def load_linear(path: str | Path, checkpoint: str = "last", **kwargs: Any) -> Policy:
    """Load a saved hill-climbing model as a :class:`LinearPolicy` (``checkpoint`` as :func:`load_ddqn`)."""
    path = Path(path)
    meta = read_metadata(path)
    file = _weights_file(path, meta, LINEAR_FILE, checkpoint)
    try:
        w = np.asarray(json.loads(read_text(file))["W"], dtype=np.float64)
        policy = LinearPolicy(w)
    except InputFileError as exc:
        raise PolicyLoadError(str(exc)) from None
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError, RecursionError) as exc:
        raise PolicyLoadError(f"{file}: unreadable linear weights ({exc})") from exc
    shape = _architecture(path, meta).get("shape")
    if shape is not None and list(w.shape) != list(shape):
        raise PolicyLoadError(f"{path}: weights have shape {list(w.shape)}, metadata says {shape}")
    if np.isfinite(w).all():
        _check_probe(file, lambda obs: np.asarray(obs, dtype=np.float64) @ w, w.shape[0])
    _check_history(path, meta, w.shape[0])
    loaded: Policy = wrap_saved_policy(_declare(policy, path, meta), meta)
    return loaded


def _architecture(path: Path, meta: dict[str, Any]) -> dict[str, Any]:
    arch = meta.get("architecture", {})
    if not isinstance(arch, dict):
        raise PolicyLoadError(f"{path}: metadata 'architecture' must be a JSON object, got {arch!r}")
    for key in ("sizes", "shape"):
        value = arch.get(key)
        if value is not None and not (isinstance(value, list) and all(isinstance(v, int) for v in value)):
            raise PolicyLoadError(
                f"{path}: metadata architecture.{key} must be a list of integers, got {value!r}"
            )
    return arch
