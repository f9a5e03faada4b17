"""Export policies for a lab: dependency-free C99, ONNX (networks) and a JSON description.

::

    from cartpole_lab.export import export_policy
    export_policy("lqr", "c", "out/lqr", action="continuous")   # out/lqr/cartpole_policy.{h,c}

Every format is written from :func:`describe_policy`, the policy's own parameters (gains,
weights) as data with a hash: nothing is traced. See ``docs/hardware.md``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from cartpole_lab._version import __version__
from cartpole_lab.export.avr import BOARDS, TARGETS, PolicyTooLargeError, check_fits, export_sources
from cartpole_lab.export.c_code import HEADER_NAME, SOURCE_NAME, c_sources
from cartpole_lab.export.compiled import CompiledPolicy, compile_c, find_compiler, load_compiled
from cartpole_lab.export.describe import describe_policy, description_hash, training_dt
from cartpole_lab.export.errors import ExportError
from cartpole_lab.export.onnx_export import ONNX_NAME, OnnxPolicy, export_onnx
from cartpole_lab.policies import load_policy

FORMATS = ("c", "onnx", "json")
JSON_NAME = "cartpole_policy.json"

__all__ = [
    "BOARDS",
    "FORMATS",
    "HEADER_NAME",
    "JSON_NAME",
    "ONNX_NAME",
    "SOURCE_NAME",
    "TARGETS",
    "CompiledPolicy",
    "ExportError",
    "OnnxPolicy",
    "PolicyTooLargeError",
    "c_sources",
    "check_fits",
    "compile_c",
    "describe_policy",
    "description_hash",
    "export_onnx",
    "export_policy",
    "export_sources",
    "find_compiler",
    "load_compiled",
    "policy_source",
    "training_dt",
]


def policy_source(name_or_path: str | Path) -> dict[str, Any]:
    """Identity of a named controller or a saved model (its metadata's method, weights hash and
    training ``dt``)."""

    source: dict[str, Any] = {"name": str(name_or_path), "package_version": __version__}
    path = Path(name_or_path)
    meta_path = path / "metadata.json"
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        source["name"] = path.name
        source["path"] = str(name_or_path)
        for key in ("method", "seed", "env_id"):
            if key in meta:
                source[key] = meta[key]
        if "sha256" in meta:
            source["weights_sha256"] = meta["sha256"]
        source["dt"] = training_dt(meta)
    return source


def export_policy(
    policy: Any,
    fmt: str,
    out: str | Path,
    *,
    source: dict[str, Any] | None = None,
    target: str = "host",
    board: str = "uno",
    quantize: str | None = None,
    calibration: Any = None,
    **load_kwargs: Any,
) -> list[Path]:
    """Export ``policy`` in format ``fmt`` into directory ``out`` (created); returns the files written.

    Parameters
    ----------
    policy : str, Path or Policy
        A registered name or saved-model path (loaded with :func:`cartpole_lab.load_policy` and
        ``load_kwargs``), or a policy object.
    fmt : {"c", "onnx", "json"}
        ``c``: ``cartpole_policy.h`` and ``cartpole_policy.c``; ``onnx``: ``cartpole_policy.onnx``
        (networks only); ``json``: ``cartpole_policy.json`` (the description).
    source : dict, optional
        Identity of the policy (default: from the name or path via :func:`policy_source`).
    target : {"host", "avr"}
        ``c``: ``avr`` puts the weights in flash (``PROGMEM``) and checks the policy fits
        ``board`` (:data:`BOARDS`; :func:`check_fits`).
    quantize : {"int8", "q15"}, optional
        ``c``, networks: integer weights and arithmetic (:mod:`cartpole_lab.export.quantize`),
        their ranges set by the observations ``calibration`` (``(N, inputs)``; see
        :func:`cartpole_lab.onboard.calibration_inputs`).

    Raises
    ------
    ExportError
        The policy has no explicit law, or the format does not apply to it.
    PolicyTooLargeError
        ``target="avr"``: the policy does not fit the board's flash or RAM budget.
    """
    if fmt not in FORMATS:
        raise ExportError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt != "c" and (target != "host" or quantize is not None):
        raise ExportError(f"--target avr and --quantize: C only (--format c), not {fmt}")
    if isinstance(policy, (str, Path)):
        source = source or policy_source(policy)
        policy = load_policy(policy, **load_kwargs)
    desc = describe_policy(policy, source)
    directory = Path(out)
    directory.mkdir(parents=True, exist_ok=True)
    if fmt == "onnx":
        return [export_onnx(desc, directory)]
    if fmt == "json":
        path = directory / JSON_NAME
        path.write_text(json.dumps(desc, indent=2) + "\n")
        return [path]
    sources, qlaw = export_sources(desc, target=target, quantize=quantize, calibration=calibration)
    if target == "avr":
        check_fits(desc, board, qlaw)
    written = []
    for name, text in sources.items():
        (directory / name).write_text(text)
        written.append(directory / name)
    return written
