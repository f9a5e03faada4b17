"""SB3's SAC and TD3 with a teacher: the few overrides that
:class:`~cartpole_lab.agents.continuous.TeacherAssist` drives.

- :class:`DemoMixReplayBuffer`: SB3's ``ReplayBuffer`` whose minibatches take a fixed number of
  rows from a separate demonstration buffer (RLPD's sampling);
- :func:`pretrain`: gradient steps on the demonstrations before the first own step (the actor
  cloned, the critics fitted to the demonstrations' discounted returns, the targets copied);
- :func:`attach`: puts the prefill into the buffers, pretrains, and registers the behaviour-cloning term as
  a pre-step hook of the actor's optimizer: SB3's own ``train()`` computes and back-propagates
  its actor loss, then, before the optimizer steps, the hook back-propagates
  ``w(t) * mean|Q(s, pi(s))| * mean (pi(s) - a)^2`` on a demonstration minibatch, so the step
  follows the gradient of their sum (TD3+BC's loss) with no copy of SB3's ``train()``;
- :class:`TaughtSAC`, :class:`TaughtTD3`: ``_sample_action`` hands the controls to the teacher
  within an episode's guided horizon (the buffer stores the teacher's action), and
  ``_store_transition`` tells the assist where episodes end.

Imports SB3 (the optional extra ``peers``): :mod:`cartpole_lab.agents.continuous` imports this
module only when a taught run starts.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from cartpole_lab.agents.continuous import demonstration_returns
from cartpole_lab.agents.prefill import TeacherEpisodes

if TYPE_CHECKING:
    from cartpole_lab.agents.continuous import TeacherAssist


class DemoMixReplayBuffer(ReplayBuffer):
    """A replay buffer whose every minibatch holds ``demo_count`` rows of a demonstration buffer.

    Attributes
    ----------
    demos : ReplayBuffer or None
        The demonstrations (:func:`attach` sets it; ``None``: a plain buffer).
    demo_count : int
        Rows of each minibatch drawn from ``demos`` (the rest from the learner's own steps),
        placed last in the batch.
    draws : list of (int, int)
        ``(own rows, demo rows)`` of every minibatch drawn (what the tests check).
    """

    demos: ReplayBuffer | None = None
    demo_count = 0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.draws: list[tuple[int, int]] = []

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:
        """``batch_size - demo_count`` own rows, then ``demo_count`` demonstration rows."""
        k = min(self.demo_count, batch_size) if self.demos is not None else 0
        if k == 0:
            self.draws.append((batch_size, 0))
            return super().sample(batch_size, env)
        assert self.demos is not None
        demo = self.demos.sample(k, env)
        self.draws.append((batch_size - k, k))
        if k == batch_size:
            return demo
        own = super().sample(batch_size - k, env)
        joined: list[Any] = []
        for a, b in zip(own, demo, strict=True):  # a field SB3 leaves empty (None) stays empty
            joined.append(None if a is None or b is None else torch.cat([a, b]))
        return ReplayBufferSamples(*joined)


def _fill(buffer: ReplayBuffer, demos: TeacherEpisodes, scale: Any) -> None:
    """Add the teacher's transitions (actions scaled to [-1, 1]; time limits kept apart from
    termination, as SB3 stores its own: ``handle_timeout_termination``)."""
    for t in range(demos.steps):
        truncated = bool(demos.truncated[t] and not demos.terminated[t])
        buffer.add(
            demos.obs[t][None],
            demos.next_obs[t][None],
            scale(demos.actions[t])[None],
            np.asarray([demos.rewards[t]]),
            np.asarray([demos.terminated[t] or demos.truncated[t]]),
            [{"TimeLimit.truncated": truncated}],
        )


def _demo_buffer(model: Any, demos: TeacherEpisodes) -> ReplayBuffer:
    buffer = ReplayBuffer(
        max(demos.steps, 1),
        model.observation_space,
        model.action_space,
        device=model.device,
        n_envs=1,
        handle_timeout_termination=True,
    )
    _fill(buffer, demos, model.policy.scale_action)
    return buffer


def pretrain(model: Any, assist: TeacherAssist) -> None:
    """``teaching.pretrain_steps`` gradient steps on the demonstrations (no env step).

    Each step draws ``batch_size`` demonstration rows (a generator seeded by the run's seed),
    moves the actor's deterministic action towards the teacher's (squared error, the actor's
    optimizer) and both critics towards the rows' discounted returns
    (:func:`~cartpole_lab.agents.continuous.demonstration_returns`, the critics' optimizer);
    then the target networks are copied from the trained ones. The losses go to
    ``assist.pretrain_losses``.
    """
    demos = assist.demos
    steps = assist.teaching.pretrain_steps
    if demos is None or not steps:
        return
    device = model.device
    obs = torch.as_tensor(demos.obs, dtype=torch.float32, device=device)
    scaled = model.policy.scale_action(demos.actions.reshape(demos.steps, -1))
    actions = torch.as_tensor(scaled, dtype=torch.float32, device=device)
    returns = torch.as_tensor(demonstration_returns(demos, float(model.gamma)), device=device)[:, None]
    rng = np.random.default_rng(assist.seed)
    model.policy.set_training_mode(True)
    for _ in range(steps):
        rows = torch.as_tensor(rng.integers(0, demos.steps, size=model.batch_size), device=device)
        o, a, g = obs[rows], actions[rows], returns[rows]
        actor_loss: Any = F.mse_loss(model.greedy_actions(o), a)
        model.actor.optimizer.zero_grad()
        actor_loss.backward()
        model.actor.optimizer.step()
        critic_loss: Any = torch.stack([F.mse_loss(q, g) for q in model.critic(o, a)]).sum()
        model.critic.optimizer.zero_grad()
        critic_loss.backward()
        model.critic.optimizer.step()
        assist.pretrain_losses.append((float(actor_loss.detach()), float(critic_loss.detach())))
    model.policy.set_training_mode(False)
    model.critic_target.load_state_dict(model.critic.state_dict())
    actor_target = getattr(model, "actor_target", None)  # TD3's
    if actor_target is not None:
        actor_target.load_state_dict(model.actor.state_dict())


def attach(model: Any, assist: TeacherAssist) -> None:
    """Give ``model`` (a :class:`TaughtSAC` / :class:`TaughtTD3`) its teacher: the prefill in
    its buffers, the pretraining (:func:`pretrain`), the BC hook on its actor's optimizer, the
    guide."""
    model.assist = assist
    teaching = assist.teaching
    demos = assist.demos
    if demos is None:
        return
    demo_buffer = _demo_buffer(model, demos)
    if teaching.demo_buffer:
        model.replay_buffer.demos = demo_buffer
        model.replay_buffer.demo_count = round(teaching.demo_fraction * model.batch_size)
    else:
        _fill(model.replay_buffer, demos, model.policy.scale_action)
    pretrain(model, assist)  # before the BC hook: the cloning here is the pretraining's own
    if teaching.bc_weight:
        model.actor.optimizer.register_step_pre_hook(_bc_hook(model, assist, demo_buffer))


def _bc_hook(model: Any, assist: TeacherAssist, demos: ReplayBuffer) -> Any:
    """The actor optimizer's pre-step hook adding TD3+BC's cloning gradient (weight ``w(t)``)."""

    def hook(optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
        weight = assist.bc_weight(int(model.num_timesteps))
        if weight == 0.0:
            return
        with torch.enable_grad():
            data = demos.sample(model.batch_size)
            pi = model.greedy_actions(data.observations)
            with torch.no_grad():  # TD3+BC's lambda = alpha / mean|Q|: BC weighed against the Q term
                q_scale = model.critic.q1_forward(data.observations, pi).abs().mean()
            loss = weight * q_scale * F.mse_loss(pi, data.actions)
            loss.backward()

    return hook


class _Taught:
    """The guide: the teacher acts within an episode's guided horizon (mixed before SAC / TD3)."""

    assist: TeacherAssist | None = None

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)  # type: ignore[misc]
        if self.assist is not None and self.assist.teaching.guided_steps:
            space = self.action_space  # type: ignore[attr-defined]
            action, buffer_action = self.assist.guide(
                self._last_obs,  # type: ignore[attr-defined]
                action,
                buffer_action,
                self.policy.scale_action,  # type: ignore[attr-defined]
                space.low,
                space.high,
            )
        return action, buffer_action

    def _store_transition(self, replay_buffer: Any, buffer_action: Any, *rest: Any) -> None:
        super()._store_transition(replay_buffer, buffer_action, *rest)  # type: ignore[misc]
        if self.assist is not None:
            _new_obs, _reward, dones, _infos = rest
            self.assist.after_step(np.asarray(dones))


class TaughtSAC(_Taught, SAC):
    """SB3's SAC with a teacher (:func:`attach`)."""

    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic actions (scaled to [-1, 1]), differentiable in the actor's weights."""
        actions: torch.Tensor = self.actor(obs, deterministic=True)
        return actions


class TaughtTD3(_Taught, TD3):
    """SB3's TD3 with a teacher (:func:`attach`)."""

    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic actions (scaled to [-1, 1]), differentiable in the actor's weights."""
        actions: torch.Tensor = self.actor(obs)
        return actions


TAUGHT: dict[str, type] = {"SAC": TaughtSAC, "TD3": TaughtTD3}


def taught_class(cls: type) -> type:
    """The taught subclass of SB3's ``SAC`` or ``TD3``."""
    return TAUGHT[cls.__name__]


__all__ = ["TAUGHT", "DemoMixReplayBuffer", "TaughtSAC", "TaughtTD3", "attach", "pretrain", "taught_class"]
