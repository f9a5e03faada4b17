"""Small SB3 continuous-action models (SAC, TD3, PPO) saved in the project's SB3 format.

Trained directly with Stable-Baselines3 for a few hundred steps on a continuous env and saved
with :func:`cartpole_lab.agents.peers.save_sb3_model`, so that ``load_policy(path)`` loads them
as the trainers' models are loaded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cartpole_lab.agents.peers import SB3Policy, SB3TrainingResult, save_sb3_model
from cartpole_lab.envs.registration import register_envs, resolve_env_id

HYPERPARAMS: dict[str, dict[str, Any]] = {
    "SAC": {"learning_starts": 240, "buffer_size": 1000, "policy_kwargs": {"net_arch": [64, 64]}},
    "TD3": {"learning_starts": 240, "buffer_size": 1000, "policy_kwargs": {"net_arch": [64, 64]}},
    "PPO": {"n_steps": 128, "batch_size": 64, "n_epochs": 2, "policy_kwargs": {"net_arch": [64, 64]}},
}
"""Small networks, short warm-ups: 300 steps (60 gradient steps for SAC and TD3) train in seconds."""


def sb3_model(
    algo: str,
    env: str = "balance-continuous",
    env_kwargs: dict[str, Any] | None = None,
    hyperparams: dict[str, Any] | None = None,
    steps: int = 300,
    seed: int = 0,
) -> Any:
    """An SB3 ``algo`` model on ``env`` trained for ``steps`` steps (0: untrained)."""
    import gymnasium as gym
    import stable_baselines3
    import torch

    register_envs()
    torch.set_num_threads(1)
    cls = getattr(stable_baselines3, algo)
    hp = HYPERPARAMS[algo] if hyperparams is None else hyperparams
    made = gym.make(resolve_env_id(env), **(env_kwargs or {}))
    model = cls("MlpPolicy", made, seed=seed, verbose=0, device="cpu", **hp)
    if steps:
        model.learn(steps)
    return model


def save_model(
    model: Any,
    algo: str,
    path: Path,
    env: str = "balance-continuous",
    env_kwargs: dict[str, Any] | None = None,
    hyperparams: dict[str, Any] | None = None,
) -> Path:
    """Save ``model`` as the trainers do (``method = "sb3"``); ``load_policy(path)`` reads it."""
    hp = {"n_envs": 1, **(HYPERPARAMS[algo] if hyperparams is None else hyperparams)}
    result = SB3TrainingResult(
        method=f"sb3-{algo.lower()}",
        seed=0,
        config={"algo": algo, "hyperparams": hp},
        env_id=resolve_env_id(env),
        env_kwargs=dict(env_kwargs or {}),
        policy=SB3Policy(model.policy, algo),
        model=model,
    )
    return save_sb3_model(result, path)
