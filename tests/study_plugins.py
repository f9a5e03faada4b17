"""A small real trainer for the study runner's tests: random search over linear policies.

Used as ``trainer = "tests.study_plugins:RANDOM_SEARCH"`` (the repository root is on
``sys.path`` under pytest, and the workers inherit it). Options ``fail_at`` / ``nan_at`` make a
run raise or report a NaN loss at that episode; ``exit_at`` kills the worker; ``keep_best``
returns the best periodic evaluation's policy as the best checkpoint; ``started_marker`` /
``sleep`` let a test kill the runner mid-run.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from cartpole_lab.study import RunContext, TrainedAgent, TrainerEntry


class RandomSearchConfig(BaseModel):
    """Hyper-parameters of the test trainer."""

    model_config = ConfigDict(extra="forbid")

    noise: float = Field(0.5, gt=0)
    fail_at: int | None = None
    nan_at: int | None = None
    started_marker: str | None = None
    sleep: float = Field(0.0, ge=0)
    exit_at: int | None = None
    keep_best: bool = False


class LinearPolicy:
    """``argmax(obs @ W)``."""

    def __init__(self, w: np.ndarray) -> None:
        self.w = np.asarray(w, dtype=np.float64)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return np.argmax(np.asarray(obs) @ self.w, axis=1)

    def act(self, obs: np.ndarray) -> int:
        return int(np.argmax(np.asarray(obs) @ self.w))


def train(ctx: RunContext) -> TrainedAgent:
    """Keep the best of Gaussian perturbations of the best weights so far."""
    cfg = RandomSearchConfig.model_validate(ctx.options)
    if cfg.started_marker:
        Path(cfg.started_marker).write_text(ctx.run_id)
    if cfg.sleep:
        time.sleep(cfg.sleep)
    rng = np.random.default_rng(ctx.seed)
    env = ctx.make_env()
    best_w = rng.normal(size=(4, 2))
    best_r = -np.inf
    steps = 0
    best_eval, best_policy = -np.inf, None
    begin = time.perf_counter()
    try:
        for episode in range(1, ctx.episodes + 1):
            w = best_w + cfg.noise * rng.normal(size=(4, 2)) if episode > 1 else best_w
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            total, length, term, trunc = 0.0, 0, False, False
            while not (term or trunc):
                obs, reward, term, trunc, _ = env.step(int(np.argmax(obs @ w)))
                total += float(reward)
                length += 1
            steps += length
            if total >= best_r:
                best_w, best_r = w, total
            if cfg.exit_at == episode:
                os._exit(3)  # the worker process dies
            if cfg.fail_at == episode:
                raise RuntimeError(f"planned failure at episode {episode}")
            loss = float("nan") if cfg.nan_at == episode else 1.0 / total
            ctx.log_episode(
                episode,
                steps,
                total,
                length,
                term,
                trunc,
                loss=loss,
                wall_seconds=time.perf_counter() - begin,
            )
            if ctx.evaluation_due(episode):
                result = ctx.evaluate(LinearPolicy(best_w), episode, steps)
                if cfg.keep_best and result.returns.mean() > best_eval:
                    best_eval, best_policy = result.returns.mean(), LinearPolicy(best_w)
    finally:
        env.close()
    (ctx.model_dir / "weights.json").write_text(json.dumps(best_w.tolist()))
    return TrainedAgent(LinearPolicy(best_w), info={"best_return": best_r}, best_policy=best_policy)


def train_ensemble(ctxs: list[RunContext]) -> list[TrainedAgent | BaseException]:
    """Seeds one after the other in one process (each from its own seed only)."""
    out: list[TrainedAgent | BaseException] = []
    for ctx in ctxs:
        try:
            out.append(train(ctx))
        except Exception as exc:
            out.append(exc)
    return out


RANDOM_SEARCH = TrainerEntry("random-search", train, validate=RandomSearchConfig)
ENSEMBLE = TrainerEntry(
    "random-search-ensemble", train, validate=RandomSearchConfig, train_ensemble=train_ensemble
)
