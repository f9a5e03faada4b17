"""Registration of the environments with Gymnasium, and their short names."""

from __future__ import annotations

import gymnasium as gym

from cartpole_lab.envs import balance, swingup
from cartpole_lab.errors import ConfigError
from cartpole_lab.safety.wrappers import with_safety
from cartpole_lab.shaping import with_shaping

# The registered entry points: the env classes, also taking ``shaping=`` and ``shaping_options=``
# (see cartpole_lab.shaping.apply_shaping) and ``safety=`` (cartpole_lab.safety.apply_safety), so
# that ``gym.make(id, shaping="lyapunov")`` and ``gym.make_vec(id, n, safety={"filter": "mpsf"})``
# return shaped / filtered environments.
BalanceEnv = with_safety(with_shaping(balance.BalanceEnv))
BalanceVectorEnv = with_safety(with_shaping(balance.BalanceVectorEnv))
BalanceContinuousEnv = with_safety(with_shaping(balance.BalanceContinuousEnv))
BalanceContinuousVectorEnv = with_safety(with_shaping(balance.BalanceContinuousVectorEnv))
SwingUpEnv = with_safety(with_shaping(swingup.SwingUpEnv))
SwingUpVectorEnv = with_safety(with_shaping(swingup.SwingUpVectorEnv))
SwingUpContinuousEnv = with_safety(with_shaping(swingup.SwingUpContinuousEnv))
SwingUpContinuousVectorEnv = with_safety(with_shaping(swingup.SwingUpContinuousVectorEnv))

ENV_IDS: dict[str, str] = {
    "balance": "cartpole_lab/Balance-v0",
    "balance-continuous": "cartpole_lab/BalanceContinuous-v0",
    "swingup": "cartpole_lab/SwingUp-v0",
    "swingup-continuous": "cartpole_lab/SwingUpContinuous-v0",
}
"""Short names (as the CLI accepts them) and the Gymnasium ids they stand for."""

DEFAULT_ENV_ID = ENV_IDS["balance"]
"""The environment agents train on by default: the project's balance task (CartPole-v1's dynamics)."""

_SPECS = (
    ("balance", "BalanceEnv", "BalanceVectorEnv", balance.HORIZON, 475.0),
    ("balance-continuous", "BalanceContinuousEnv", "BalanceContinuousVectorEnv", balance.HORIZON, 475.0),
    ("swingup", "SwingUpEnv", "SwingUpVectorEnv", swingup.HORIZON, swingup.REWARD_THRESHOLD),
    (
        "swingup-continuous",
        "SwingUpContinuousEnv",
        "SwingUpContinuousVectorEnv",
        swingup.HORIZON,
        swingup.REWARD_THRESHOLD,
    ),
)


def register_envs() -> None:
    """Register every ``cartpole_lab/...`` id (idempotent)."""
    for short, single, vector, horizon, threshold in _SPECS:
        env_id = ENV_IDS[short]
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=f"{__name__}:{single}",
            vector_entry_point=f"{__name__}:{vector}",
            max_episode_steps=horizon,
            reward_threshold=threshold,
        )


def resolve_env_id(name: str) -> str:
    """The Gymnasium id for a short name (``"swingup"``) or an id; unknown names raise ``ValueError``."""
    register_envs()
    key = name.strip()
    if key.lower() in ENV_IDS:
        return ENV_IDS[key.lower()]
    if key in gym.registry:
        return key
    known = ", ".join(list(ENV_IDS) + list(ENV_IDS.values()))
    raise ConfigError(f"unknown environment {name!r}; known are {known} (or any Gymnasium id)")
