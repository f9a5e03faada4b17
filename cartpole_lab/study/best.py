"""Ship a study's best learner: pick the best complete agent run on a variant and copy its model.

::

    from cartpole_lab.study import load_study
    from cartpole_lab.study.best import export_best
    best = export_best(load_study("studies/beat_the_teacher.toml"), "lat4-noise",
                       "models/beat-the-teacher-latency4")
    best.run_id, best.score

The run is the complete agent run on the variant (of one method, or of any) with the highest mean
final return of the chosen checkpoint on its own environment (``summary.json``: ``final_best`` for
``"best"``, ``final.variant`` for ``"last"``; ties go to the first in expansion order). Its
``model/`` directory is copied; with ``checkpoint="best"`` the best weights become the model's
default (last) weights, so ``load_policy(path)`` and ``cartpole-lab eval PATH`` use them without
``--checkpoint best``. ``metadata.json`` gains ``exported_from`` (study, run, method, variant,
seed, checkpoint, score); the observation wrapper (history) is restored from the metadata as for
any saved model.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cartpole_lab.study import records
from cartpole_lab.study.runner import plan
from cartpole_lab.study.spec import OWN_CONDITION, StudySpec

CHECKPOINTS = ("best", "last")


@dataclass(frozen=True)
class BestRun:
    """The run :func:`best_run` picked."""

    run_id: str
    method: str
    variant: str
    seed: int
    checkpoint: str
    score: float
    """Mean final return of ``checkpoint`` on the run's own environment."""
    model_dir: Path
    candidates: int
    """Complete agent runs it was chosen from."""


def _score(summary: Mapping[str, Any], checkpoint: str) -> float | None:
    stats = (
        summary.get("final_best") if checkpoint == "best" else (summary.get("final") or {}).get(OWN_CONDITION)
    )
    if isinstance(stats, Mapping) and OWN_CONDITION in stats and isinstance(stats[OWN_CONDITION], Mapping):
        stats = stats[OWN_CONDITION]  # final_best may be keyed by condition like final
    value = stats.get("mean_return") if isinstance(stats, Mapping) else None
    return float(value) if isinstance(value, (int, float)) else None


def best_run(
    spec: StudySpec,
    variant: str,
    runs_dir: str | Path = "runs",
    method: str | None = None,
    checkpoint: str = "best",
) -> BestRun:
    """The complete agent run on ``variant`` (of ``method`` if given) with the best final return.

    Raises
    ------
    ValueError
        Unknown variant, method or checkpoint, or no complete agent run with a model and a score.
    """
    if checkpoint not in CHECKPOINTS:
        raise ValueError(f"checkpoint: expected one of {', '.join(CHECKPOINTS)}, got {checkpoint!r}")
    variants = [v.name for v in spec.variants]
    if variant not in variants:
        raise ValueError(f"variant: unknown variant {variant!r} (variants: {', '.join(variants)})")
    agents = [m.name for m in spec.methods if m.kind == "agent"]
    if method is not None and method not in agents:
        raise ValueError(f"method: no agent method {method!r} (agent methods: {', '.join(agents) or 'none'})")
    directory = records.study_dir(runs_dir, spec.name, spec.is_quick)
    runs, status = plan(spec, runs_dir)
    best: tuple[float, Any] | None = None
    count = 0
    for run in runs:
        if run.kind != "agent" or run.variant != variant or (method is not None and run.method != method):
            continue
        if status[run.run_id] is not records.RunStatus.COMPLETE:
            continue
        run_dir = directory / run.run_id
        score = _score(records.read_json(run_dir / records.SUMMARY), checkpoint)
        if score is None or not (run_dir / records.MODEL_DIR / "metadata.json").is_file():
            continue
        count += 1
        if best is None or score > best[0]:
            best = (score, run)
    if best is None:
        who = f"method {method!r}" if method else "any agent method"
        raise ValueError(
            f"no complete run of {who} on variant {variant!r} with a model and a {checkpoint} checkpoint "
            f"score in {directory} (run the study first)"
        )
    score, run = best
    return BestRun(
        run.run_id, run.method, run.variant, run.seed, checkpoint, score,
        directory / run.run_id / records.MODEL_DIR, count,
    )  # fmt: skip


def export_best(
    spec: StudySpec,
    variant: str,
    to: str | Path,
    runs_dir: str | Path = "runs",
    method: str | None = None,
    checkpoint: str = "best",
    overwrite: bool = False,
) -> BestRun:
    """Copy the model of :func:`best_run` to ``to`` (see the module docstring).

    Raises
    ------
    ValueError
        As :func:`best_run`; the chosen model has no best checkpoint; ``to`` exists and is not
        ``overwrite``-able (only a saved model directory is replaced).
    """
    best = best_run(spec, variant, runs_dir, method, checkpoint)
    dest = Path(to)
    if dest.exists():
        if not overwrite:
            raise ValueError(f"{dest}: exists (give --force to replace it)")
        if not (dest / "metadata.json").is_file():
            raise ValueError(f"{dest}: exists and is not a saved model directory; not replaced")
    meta = json.loads((best.model_dir / "metadata.json").read_text(encoding="utf-8"))
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=dest.parent, prefix=f".{dest.name}.") as tmp:
        staged = Path(tmp) / "model"
        shutil.copytree(best.model_dir, staged)
        if checkpoint == "best":
            entry = meta.get("best")
            if not isinstance(entry, Mapping) or not entry.get("file") or "file" not in meta:
                raise ValueError(f"{best.model_dir}: saved without a best checkpoint")
            shutil.copyfile(staged / str(entry["file"]), staged / str(meta["file"]))
            meta["sha256"] = entry["sha256"]
        meta["exported_from"] = {
            "study": spec.name,
            "quick": spec.is_quick,
            "run_id": best.run_id,
            "method": best.method,
            "variant": best.variant,
            "seed": best.seed,
            "checkpoint": checkpoint,
            "mean_final_return": best.score,
            "candidates": best.candidates,
        }
        (staged / "metadata.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
        if dest.exists():
            shutil.rmtree(dest)
        staged.rename(dest)
    return best
