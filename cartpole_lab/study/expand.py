"""Expand a study into runs: methods x variants x seeds, each with a resolved config and an id.

A run's config holds everything that decides its results, with every default filled in (full
physical parameters, budgets, evaluation seeds), and nothing that does not (study name, wall
clock, how runs are scheduled). Its id is a readable slug plus a short hash of the config's
canonical JSON, so a changed config is a new run and an unchanged one is found again on disk.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

from cartpole_lab.errors import StudyFileError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.study.spec import EnvSpec, StudySpec
from cartpole_lab.study.trainers import get_trainer

CONFIG_SCHEMA = 1
"""Version of the resolved-config layout (part of the hash: a new layout reruns everything)."""

HASH_LENGTH = 8


@dataclass(frozen=True)
class Run:
    """One run of a study: a method on a variant with a seed."""

    run_id: str
    method: str
    kind: str
    variant: str
    seed: int
    config: dict[str, Any]
    ensemble: bool = False
    """The method allows training its seeds together (agents whose trainer supports it)."""

    @property
    def group_key(self) -> tuple[str, str] | None:
        """Runs with the same key may be trained together as one ensemble (``None``: alone)."""
        return (self.method, self.variant) if self.ensemble else None


def canonical_json(data: Any) -> str:
    """Key-sorted, compact JSON without NaN: the text a run's hash is taken of."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)


def config_hash(config: dict[str, Any]) -> str:
    """First :data:`HASH_LENGTH` hex digits of the SHA-256 of :func:`canonical_json`."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()[:HASH_LENGTH]


def run_id_for(config: dict[str, Any]) -> str:
    """``<method>-<variant>-s<seed>-<hash>``."""
    return f"{config['method']}-{config['variant']}-s{config['seed']}-{config_hash(config)}"


def resolve_env(env: EnvSpec) -> dict[str, Any]:
    """The environment of a variant or condition with full physical parameters."""
    params = env.params if env.params is not None else CartPoleParams()
    design = env.design_params if env.design_params is not None else params
    return {
        "id": env.env,
        "params": params.to_dict(),
        "design_params": design.to_dict(),
        "options": dict(env.options),
    }


CONTROLLER_SEED_STRIDE = 10_000
"""Distance between the final-evaluation episode seeds of a controller's consecutive run seeds."""


def final_evaluation_seed(base: int, kind: str, seed: int) -> int:
    """First episode seed of a run's final evaluation (episode ``i`` uses ``first + i``).

    Agents: ``base`` for every run seed — a paired design, every trained policy is judged on the
    same episodes. Controllers: ``base + 10_000 * seed`` — a controller has no training randomness,
    so its run seeds differ only by the episodes they are evaluated on; on the same episodes they
    would be exact copies, and a confidence interval over them would claim a certainty that no
    data supports.
    """
    return base + CONTROLLER_SEED_STRIDE * seed if kind == "controller" else base


MAX_RUNS = 100_000
"""The most runs a study may expand into (methods x variants x seeds)."""


def count_runs(spec: StudySpec) -> int:
    """How many runs :func:`expand` gives, computed without expanding."""
    total = 0
    for method in spec.methods:
        variants = sum(method.variants is None or v.name in method.variants for v in spec.variants)
        total += variants * len(method.seeds if method.seeds is not None else spec.seeds)
    return total


def resolve_options(method: Any, allow_import: bool = False) -> dict[str, Any]:
    """A method's options as they will run: an agent trainer's ``resolve`` hook applied (the
    ``ddqn`` trainer fills in a ``preset``'s values), so the run's config records what ran. The
    method's ``evaluation = { stop_threshold = ... }`` joins the options as ``eval_stop_threshold``
    (the flat saved form, so a study written either way has the same run ids). A ``module:attr``
    trainer is resolved only with ``allow_import`` (the study's :attr:`~StudySpec.allow_import`)."""
    options: dict[str, Any] = method.options
    if method.kind != "agent":
        return options
    if method.evaluation.stop_threshold is not None:
        options = {**options, "eval_stop_threshold": method.evaluation.stop_threshold}
    try:
        entry = get_trainer(method.trainer, allow_import=allow_import)
    except ValueError:  # preflight reports an unknown trainer (or a refused import)
        return options
    resolve = getattr(entry, "resolve", None)
    if resolve is None:
        return options
    resolved: dict[str, Any] = resolve(options)
    return resolved


def expand(spec: StudySpec) -> list[Run]:
    """All runs of ``spec`` (already resolved for quick if wanted), method-major order.

    Raises ``ValueError`` past :data:`MAX_RUNS` runs (before expanding anything).
    """
    n = count_runs(spec)
    if n > MAX_RUNS:
        raise StudyFileError(f"study {spec.name}: {n} runs, more than the {MAX_RUNS} a study may have")
    runs = []
    resolved = [(c.methods, {"name": c.name, **resolve_env(c)}) for c in spec.evaluation.conditions]
    for method_index, method in enumerate(spec.methods):
        conditions = [c for names, c in resolved if names is None or method.name in names]
        for variant in spec.variants:
            if method.variants is not None and variant.name not in method.variants:
                continue
            env = resolve_env(variant)
            for seed in method.seeds if method.seeds is not None else spec.seeds:
                config: dict[str, Any] = {
                    "schema": CONFIG_SCHEMA,
                    "method": method.name,
                    "kind": method.kind,
                    "variant": variant.name,
                    "seed": seed,
                    "env": env,
                    "options": resolve_options(method, spec.allow_import),
                }
                evaluation: dict[str, Any] = {
                    "final_episodes": spec.evaluation.final_episodes,
                    "seed": final_evaluation_seed(spec.evaluation.seed, method.kind, seed),
                    "conditions": conditions,
                }
                if method.kind == "controller":
                    config.update(policy=method.policy, action=method.action, forces=method.forces)
                else:
                    training = spec.training.model_dump()
                    training.update(method.training.model_dump(exclude_none=True))
                    config.update(training=training, shaping=dict(variant.shaping))
                    if method.kind == "sb3":
                        config.update(algo=method.algo)
                    else:
                        config.update(trainer=method.trainer)
                    own_every = method.evaluation.every if method.kind == "agent" else None
                    evaluation.update(
                        every=own_every or spec.evaluation.every,
                        episodes=spec.evaluation.episodes,
                        selection_seed=spec.evaluation.selection_seed,
                    )
                    if spec.evaluation.every_steps:  # only when set: older run ids stay as they were
                        evaluation["every_steps"] = spec.evaluation.every_steps
                config["evaluation"] = evaluation
                try:
                    config = json.loads(canonical_json(config))  # plain JSON types only
                except ValueError:  # a NaN or an infinity, say in an option no check has seen yet
                    raise StudyFileError(
                        f"methods[{method_index}] ({method.name!r}) on variant {variant.name!r}: "
                        "a value is not a finite number (nan or inf); run `cartpole-lab study check` "
                        "for the option at fault"
                    ) from None
                runs.append(
                    Run(
                        run_id=run_id_for(config),
                        method=method.name,
                        kind=method.kind,
                        variant=variant.name,
                        seed=seed,
                        config=config,
                        ensemble=method.kind == "agent" and method.ensemble,
                    )
                )
    return runs
