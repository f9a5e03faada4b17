"""Ship a study's best learner: pick a complete agent run on a variant by its selection
evaluations, copy its model and score the copy on fresh held-out episodes.

::

    from cartpole_lab.study import load_study
    from cartpole_lab.study.best import export_best
    best = export_best(load_study("studies/beat_the_teacher.toml"), "lat4-noise",
                       "models/beat-the-teacher-latency4")
    best.run_id, best.score, best.held_out["mean_return"]

**Selection** uses the periodic greedy evaluations only (``evaluations.csv``, on the selection
episodes), never the final (test) episodes of ``final.csv`` / ``summary.json``. The candidates are
the complete agent runs on the variant (of one method, or of any) with a model and at least one
evaluation; they are ranked by (:data:`RULES`):

- ``checkpoint="best"``: the best periodic evaluation's mean return (the one that chose the run's
  best checkpoint); ties go to the run that reached it at fewer env steps, then to the higher
  mean of its last :data:`RECENT_EVALUATIONS` evaluations, then to the lower seed;
- ``checkpoint="last"``: the last periodic evaluation's mean return; ties go to the higher mean
  of the last :data:`RECENT_EVALUATIONS` evaluations, then to the lower seed.

The chosen run's ``model/`` directory is copied; with ``checkpoint="best"`` the best weights
become the model's default (last) weights, so ``load_policy(path)`` and ``cartpole-lab eval PATH``
use them without ``--checkpoint best``. The copy is then evaluated on :data:`HELD_OUT_EPISODES`
fresh episodes of the variant's environment whose seeds (:func:`held_out_seed`) are disjoint from
the study's selection and final episodes. ``metadata.json`` gains ``exported_from`` (study, run,
method, variant, seed, checkpoint, the selection rule, every candidate with its selection score,
``final_episodes_used: false``) and ``held_out`` (env, checkpoint, seed, episodes, the seed ranges
it avoids, mean, std, min, max return).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from cartpole_lab.errors import ConfigError, RecordsError
from cartpole_lab.evaluation import evaluate
from cartpole_lab.policies import load_policy
from cartpole_lab.study import store
from cartpole_lab.study.environment import env_kwargs as variant_env_kwargs
from cartpole_lab.study.runner import plan
from cartpole_lab.study.spec import StudySpec

CHECKPOINTS = ("best", "last")

RECENT_EVALUATIONS = 5
"""Evaluations whose mean breaks ties between candidates (the last ones of each run)."""

HELD_OUT_EPISODES = 100
"""Episodes of the held-out evaluation of an exported model."""

HELD_OUT_STRIDE = 1_000_000
"""The held-out episodes start at the first multiple of this above every episode seed in use."""

RULES = {
    "best": (
        "highest best periodic (selection) evaluation mean return; ties: fewer env steps to reach it, "
        f"then higher mean of the last {RECENT_EVALUATIONS} evaluations, then lower seed"
    ),
    "last": (
        "highest last periodic (selection) evaluation mean return; ties: higher mean of the last "
        f"{RECENT_EVALUATIONS} evaluations, then lower seed"
    ),
}
"""How :func:`best_run` ranks candidates, per checkpoint (written into the model's metadata)."""


@dataclass(frozen=True)
class Candidate:
    """One complete agent run considered by :func:`best_run`, scored on its selection evaluations."""

    run_id: str
    method: str
    seed: int
    score: float
    """Selection score: best (``checkpoint="best"``) or last periodic evaluation's mean return."""
    at_env_steps: int
    """Env steps (teacher's included) of the evaluation that gave ``score``."""
    recent_mean: float
    """Mean return of the last :data:`RECENT_EVALUATIONS` periodic evaluations."""
    evaluations: int
    """Periodic evaluations of the run."""


@dataclass(frozen=True)
class BestRun:
    """The run :func:`best_run` picked."""

    run_id: str
    method: str
    variant: str
    seed: int
    checkpoint: str
    score: float
    """Its selection score (:attr:`Candidate.score`); no final (test) episode enters it."""
    model_dir: Path
    candidates: int
    """Complete agent runs with a model and evaluations it was chosen from."""
    ranking: tuple[Candidate, ...] = ()
    """Every candidate, best first."""
    config: Mapping[str, Any] | None = None
    """The chosen run's resolved config (its environment and evaluation protocol)."""
    held_out: Mapping[str, Any] | None = None
    """The exported model's held-out evaluation (:func:`export_best` only)."""

    @property
    def rule(self) -> str:
        """How the candidates were ranked (:data:`RULES`)."""
        return RULES[self.checkpoint]


def selection_evaluations(run_dir: Path) -> list[dict[str, float]]:
    """A run's periodic greedy evaluations (``evaluations.csv``): ``env_steps`` and ``mean_return``
    per row, in order; rows without a finite mean return are left out."""
    path = run_dir / store.EVALUATIONS
    if not path.is_file():
        return []
    out = []
    with path.open(newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            try:
                value, steps = float(row["mean_return"]), float(row.get("env_steps") or 0)
            except (KeyError, TypeError, ValueError):
                continue
            if math.isfinite(value):
                out.append({"env_steps": steps, "mean_return": value})
    return out


def selection_score(
    evaluations: Sequence[Mapping[str, float]], checkpoint: str
) -> tuple[float, int, float] | None:
    """``(score, at_env_steps, recent_mean)`` of a run's evaluations for ``checkpoint`` (see the
    module docstring); ``None`` without evaluations."""
    if not evaluations:
        return None
    returns = [float(e["mean_return"]) for e in evaluations]
    recent = sum(returns[-RECENT_EVALUATIONS:]) / len(returns[-RECENT_EVALUATIONS:])
    if checkpoint == "best":
        i = max(range(len(returns)), key=lambda k: (returns[k], -k))  # the first evaluation at the max
    else:
        i = len(returns) - 1
    return returns[i], int(evaluations[i]["env_steps"]), recent


def _rank_key(c: Candidate, checkpoint: str, order: int) -> tuple[float, ...]:
    steps = float(c.at_env_steps) if checkpoint == "best" else 0.0
    return (-c.score, steps, -c.recent_mean, float(c.seed), float(order))


def best_run(
    spec: StudySpec,
    variant: str,
    runs_dir: str | Path = "runs",
    method: str | None = None,
    checkpoint: str = "best",
) -> BestRun:
    """The complete agent run on ``variant`` (of ``method`` if given) that ranks first on its
    selection evaluations (see the module docstring).

    Raises
    ------
    ValueError
        Unknown variant, method or checkpoint, or no complete agent run with a model and evaluations.
    """
    if checkpoint not in CHECKPOINTS:
        raise ConfigError(f"checkpoint: expected one of {', '.join(CHECKPOINTS)}, got {checkpoint!r}")
    variants = [v.name for v in spec.variants]
    if variant not in variants:
        raise ConfigError(f"variant: unknown variant {variant!r} (variants: {', '.join(variants)})")
    agents = [m.name for m in spec.methods if m.kind == "agent"]
    if method is not None and method not in agents:
        raise ConfigError(
            f"method: no agent method {method!r} (agent methods: {', '.join(agents) or 'none'})"
        )
    directory = store.study_dir(runs_dir, spec.name, spec.is_quick)
    runs, status = plan(spec, runs_dir)
    scored: list[tuple[tuple[float, ...], Candidate, Any]] = []
    for order, run in enumerate(runs):
        if run.kind != "agent" or run.variant != variant or (method is not None and run.method != method):
            continue
        if status[run.run_id] is not store.RunStatus.COMPLETE:
            continue
        run_dir = directory / run.run_id
        if not (run_dir / store.MODEL_DIR / "metadata.json").is_file():
            continue
        evaluations = selection_evaluations(run_dir)
        score = selection_score(evaluations, checkpoint)
        if score is None:
            continue
        c = Candidate(run.run_id, run.method, run.seed, score[0], score[1], score[2], len(evaluations))
        scored.append((_rank_key(c, checkpoint, order), c, run))
    if not scored:
        who = f"method {method!r}" if method else "any agent method"
        raise ConfigError(
            f"no complete run of {who} on variant {variant!r} with a model and periodic evaluations "
            f"in {directory} (run the study first)"
        )
    scored.sort(key=lambda s: s[0])
    _, top, run = scored[0]
    return BestRun(
        run.run_id,
        run.method,
        run.variant,
        run.seed,
        checkpoint,
        top.score,
        directory / run.run_id / store.MODEL_DIR,
        len(scored),
        tuple(c for _, c, _ in scored),
        run.config,
    )


def used_seed_ranges(config: Mapping[str, Any]) -> dict[str, range]:
    """The episode seeds a run's evaluations use: ``selection`` (periodic) and ``final``."""
    ev = config.get("evaluation") or {}
    out: dict[str, range] = {}
    if "seed" in ev:
        first = int(ev["seed"])
        out["final"] = range(first, first + int(ev.get("final_episodes", 0)))
    if "seed" in ev or "selection_seed" in ev:
        first = int(ev.get("selection_seed", ev.get("seed", 0)))
        out["selection"] = range(first, first + int(ev.get("episodes", 0)))
    return out


def held_out_seed(used: Mapping[str, range], episodes: int = HELD_OUT_EPISODES) -> int:
    """First seed of ``episodes`` held-out episodes: the first multiple of :data:`HELD_OUT_STRIDE`
    above every seed in ``used`` (and above 0).

    Raises
    ------
    ValueError
        The held-out seeds overlap a range of ``used`` (a check: cannot happen by construction).
    """
    top = max((r.stop for r in used.values() if len(r)), default=0)
    first = (top // HELD_OUT_STRIDE + 1) * HELD_OUT_STRIDE
    held = range(first, first + episodes)
    for name, r in used.items():
        if len(r) and held.start < r.stop and r.start < held.stop:
            raise ConfigError(f"held-out seeds {held.start}..{held.stop - 1} overlap the {name} seeds")
    return first


def held_out_evaluation(
    model: str | Path,
    env_id: str,
    env_kwargs: Mapping[str, Any],
    used: Mapping[str, range],
    episodes: int = HELD_OUT_EPISODES,
    checkpoint: str = "last",
) -> dict[str, Any]:
    """Greedy evaluation of the saved ``model`` (its default weights, or ``checkpoint="best"``) on
    ``episodes`` fresh episodes of ``env_id`` whose seeds avoid every range of ``used``
    (:func:`held_out_seed`).

    Returns ``{"env_id", "env_kwargs", "checkpoint", "seed", "episodes", "disjoint_from",
    "mean_return", "std_return", "min_return", "max_return"}``; ``disjoint_from`` maps each avoided
    range's name to ``[first, last]``; ``checkpoint`` is the weights file evaluated (``last``: the
    model's default weights).
    """
    seed = held_out_seed(used, episodes)
    policy = load_policy(model, checkpoint=checkpoint)
    result = evaluate(policy, env_id, episodes=episodes, seed=seed, **dict(env_kwargs))
    summary = result.summary()
    return {
        "env_id": env_id,
        "env_kwargs": json.loads(json.dumps(dict(env_kwargs))),
        "checkpoint": checkpoint,
        "seed": seed,
        "episodes": episodes,
        "disjoint_from": {k: [r.start, r.stop - 1] for k, r in used.items() if len(r)},
        **{k: float(summary[k]) for k in ("mean_return", "std_return", "min_return", "max_return")},
    }


def export_best(
    spec: StudySpec,
    variant: str,
    to: str | Path,
    runs_dir: str | Path = "runs",
    method: str | None = None,
    checkpoint: str = "best",
    overwrite: bool = False,
    held_out_episodes: int = HELD_OUT_EPISODES,
) -> BestRun:
    """Copy the model of :func:`best_run` to ``to`` and score the copy on held-out episodes (see
    the module docstring); the returned run carries the held-out evaluation.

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
            raise ConfigError(f"{dest}: exists (give --force to replace it)")
        if not (dest / "metadata.json").is_file():
            raise ConfigError(f"{dest}: exists and is not a saved model directory; not replaced")
    config = best.config or {}
    meta = json.loads((best.model_dir / "metadata.json").read_text(encoding="utf-8"))
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=dest.parent, prefix=f".{dest.name}.") as tmp:
        staged = Path(tmp) / "model"
        shutil.copytree(best.model_dir, staged)
        if checkpoint == "best":
            entry = meta.get("best")
            if not isinstance(entry, Mapping) or not entry.get("file") or "file" not in meta:
                raise RecordsError(f"{best.model_dir}: saved without a best checkpoint")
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
            "selection": {
                "rule": best.rule,
                "episodes": "the periodic greedy evaluations (evaluations.csv, selection episodes)",
                "final_episodes_used": False,
                "score": best.score,
                "candidates": [asdict(c) for c in best.ranking],
            },
        }
        (staged / "metadata.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
        env = config["env"]
        held = held_out_evaluation(
            staged, env["id"], variant_env_kwargs(env), used_seed_ranges(config), held_out_episodes
        )
        held["checkpoint"] = checkpoint  # the copy's default weights are the run's chosen checkpoint
        meta["held_out"] = held
        (staged / "metadata.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
        if dest.exists():
            shutil.rmtree(dest)
        staged.rename(dest)
    return replace(best, held_out=held)
