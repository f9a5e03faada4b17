"""The deterministic actor of a Stable-Baselines3 continuous policy as an exportable law.

:func:`actor_law` reads the greedy action of an SB3 policy with a ``Box`` action space out of
its network, as plain data (the ``law`` of :func:`~cartpole_lab.export.describe_policy`,
``type = "actor"``):

- SAC: the latent MLP, the mean layer (clipped to ``+-clip_mean`` when trained with gSDE),
  ``tanh``, scaled from ``[-1, 1]`` to the action bounds;
- TD3: the actor MLP, ``tanh``, scaled to the bounds;
- PPO (and A2C) with a Gaussian policy: the policy MLP and the mean layer (the Gaussian's mode),
  clipped to the bounds (``tanh`` and scaled, as SAC, where it squashes its output).

The bounds are the training env's action space, ``Box(-force_mag, force_mag)``: the force
limit. Observations enter the network as they are (the project's SB3 path trains on the raw
observation, without ``VecNormalize``). :func:`actor_forces` evaluates the law in float64 (the
reference the ONNX graph is checked against).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_lab.agents.peers import SB3Policy
from cartpole_lab.controllers.base import STATE_OBSERVATION
from cartpole_lab.export.errors import ExportError

ACTIVATIONS = ("relu", "tanh")
"""Hidden-layer activations the C and ONNX writers implement (SB3's ``activation_fn``)."""


class ActorExportError(ExportError):
    """The SB3 policy's network is not one the exporters can write (the message says why)."""


def is_sb3_policy(policy: Any) -> bool:
    """Whether ``policy`` is a :class:`cartpole_lab.agents.peers.SB3Policy` (without importing SB3)."""
    return isinstance(policy, SB3Policy)


def _floats(a: Any) -> list[Any]:
    values: list[Any] = np.asarray(a, dtype=np.float64).tolist()
    return values


def _flatten(modules: Any) -> list[Any]:
    import torch

    out: list[Any] = []
    for module in modules:
        if isinstance(module, torch.nn.Sequential):
            out += _flatten(module)
        else:
            out.append(module)
    return out


def _check_extractor(extractor: Any, name: str) -> None:
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if not isinstance(extractor, FlattenExtractor):
        raise ActorExportError(
            f"{name}: not exportable: its features extractor is {type(extractor).__name__} "
            "(the exporters take SB3's MlpPolicy, a FlattenExtractor)"
        )


def _parts(net: Any, name: str) -> tuple[list[Any], str, float | None]:
    """``(modules up to the mean, squash, clip_mean)`` of an SB3 continuous policy network."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    if isinstance(net, SACPolicy):
        _check_extractor(net.actor.features_extractor, name)
        head = _flatten([net.actor.mu])
        clip_mean = None
        if head and isinstance(head[-1], torch.nn.Hardtanh):
            clip_mean = float(head[-1].max_val)
            head = head[:-1]
        return _flatten(net.actor.latent_pi) + head, "tanh", clip_mean
    if isinstance(net, TD3Policy):
        _check_extractor(net.actor.features_extractor, name)
        modules = _flatten(net.actor.mu)
        if not modules or not isinstance(modules[-1], torch.nn.Tanh):
            raise ActorExportError(f"{name}: not exportable: the TD3 actor does not end in tanh")
        return modules[:-1], "tanh", None
    if isinstance(net, ActorCriticPolicy):
        extractor = net.features_extractor if net.share_features_extractor else net.pi_features_extractor
        _check_extractor(extractor, name)
        modules = _flatten(net.mlp_extractor.policy_net) + _flatten([net.action_net])
        return modules, "tanh" if net.squash_output else "clip", None
    raise ActorExportError(
        f"{name}: not exportable: {type(net).__name__} is not a SAC, TD3 or PPO/A2C policy network"
    )


def _layers(modules: list[Any], name: str) -> tuple[list[dict[str, Any]], list[str]]:
    import torch

    layers: list[dict[str, Any]] = []
    activations: list[str] = []
    kinds = {torch.nn.ReLU: "relu", torch.nn.Tanh: "tanh"}
    for module in modules:
        if isinstance(module, torch.nn.Linear):
            if len(layers) > len(activations):
                activations.append("identity")
            w = module.weight.detach().cpu().double().numpy()
            b = module.bias.detach().cpu().double().numpy() if module.bias is not None else np.zeros(len(w))
            layers.append({"W": _floats(w.T), "b": _floats(b)})
        elif type(module) in kinds and len(layers) == len(activations) + 1:
            activations.append(kinds[type(module)])
        elif isinstance(module, torch.nn.Identity):
            continue
        else:
            raise ActorExportError(
                f"{name}: not exportable: a {type(module).__name__} layer in the actor "
                f"(the exporters write Linear layers with {' or '.join(ACTIVATIONS)} between them)"
            )
    if not layers or len(activations) != len(layers) - 1:
        raise ActorExportError(f"{name}: not exportable: the actor does not end in a Linear mean layer")
    return layers, activations


def actor_law(policy: Any) -> dict[str, Any]:
    """The ``law`` (``type = "actor"``) of an SB3 policy with a one-dimensional ``Box`` action.

    Parameters
    ----------
    policy : cartpole_lab.agents.peers.SB3Policy
        A trained or loaded SB3 SAC, TD3 or PPO policy on a continuous task.

    Returns
    -------
    dict
        ``algo``, ``sizes`` (inputs, hidden widths, 1), ``layers`` (``W`` as ``(n_in, n_out)``,
        ``b``), ``activations`` (one per hidden layer), ``clip_mean`` (``None`` or the gSDE
        mean's bound), ``squash`` (``"tanh"``: scaled from ``[-1, 1]`` to the bounds; ``"clip"``:
        clipped to them), ``low`` / ``high`` (the action bounds, N) and ``force_mag``.

    Raises
    ------
    ActorExportError
        A discrete action space, more than one action, an observation other than
        ``[x, x_dot, theta, theta_dot]``, or a network the exporters cannot write.
    """
    import gymnasium as gym

    net = policy.net
    name = policy.source or policy.name
    space = net.action_space
    if not isinstance(space, gym.spaces.Box):
        raise ActorExportError(
            f"{name}: not exportable: {policy.name} with the discrete action space {space} (SB3 models "
            "export with a continuous action: SAC, TD3, PPO on balance-continuous or swingup-continuous)"
        )
    if space.shape != (1,):
        raise ActorExportError(
            f"{name}: not exportable: {space.shape[0]} actions; the exporters write one force"
        )
    obs_shape = tuple(net.observation_space.shape or ())
    declared = getattr(policy, "interface", None)
    observation = getattr(declared, "observation", None)
    if obs_shape != (len(STATE_OBSERVATION),) or observation not in (None, STATE_OBSERVATION):
        shown = ", ".join(observation) if observation else f"{int(np.prod(obs_shape))} entries"
        raise ActorExportError(
            f"{name}: not exportable: it observes [{shown}]; the exporters read "
            f"[{', '.join(STATE_OBSERVATION)}] (observation='angle', no history)"
        )
    modules, squash, clip_mean = _parts(net, name)
    layers, activations = _layers(modules, name)
    bad = sorted({a for a in activations if a not in ACTIVATIONS})
    if bad:
        raise ActorExportError(f"{name}: not exportable: a hidden layer without an activation ({bad[0]})")
    sizes = [len(layers[0]["W"])] + [len(layer["b"]) for layer in layers]
    if sizes[0] != len(STATE_OBSERVATION) or sizes[-1] != 1:
        raise ActorExportError(f"{name}: not exportable: the actor maps {sizes[0]} inputs to {sizes[-1]}")
    low, high = float(space.low[0]), float(space.high[0])
    if not (np.isfinite(low) and np.isfinite(high) and low < high):
        raise ActorExportError(
            f"{name}: not exportable: the action bounds [{low:g}, {high:g}] are not finite"
        )
    return {
        "type": "actor",
        "algo": policy.name.removeprefix("sb3-").upper(),
        "sizes": sizes,
        "activations": activations,
        "layers": layers,
        "clip_mean": clip_mean,
        "squash": squash,
        "low": low,
        "high": high,
        "force_mag": max(abs(low), abs(high)),
    }


def actor_forces(law: dict[str, Any], obs: np.ndarray) -> np.ndarray:
    """The forces, N, that actor ``law`` gives for observations ``(N, 4)``, in float64; ``(N,)``.

    A row with a NaN or an infinity gives 0 N (as the C and ONNX exports do).
    """
    x = np.asarray(obs, dtype=np.float64).reshape(-1, law["sizes"][0])
    finite = np.all(np.isfinite(x), axis=1)
    a = np.where(finite[:, None], x, 0.0)
    for k, layer in enumerate(law["layers"]):
        a = a @ np.asarray(layer["W"]) + np.asarray(layer["b"])
        if k < len(law["activations"]):
            a = np.maximum(a, 0.0) if law["activations"][k] == "relu" else np.tanh(a)
    mean = a[:, 0]
    low, high = law["low"], law["high"]
    if law["squash"] == "tanh":
        if law["clip_mean"] is not None:
            mean = np.clip(mean, -law["clip_mean"], law["clip_mean"])
        mean = low + 0.5 * (np.tanh(mean) + 1.0) * (high - low)
    force: np.ndarray = np.where(finite, np.clip(mean, low, high), 0.0)
    return force


def actor_summary(law: dict[str, Any]) -> list[str]:
    """Header lines naming the actor's structure and output."""
    acts = sorted(set(law["activations"])) or ["none"]
    half = 0.5 * (law["high"] - law["low"])
    head = (
        f"F = {law['low']:g} + (tanh(mean) + 1) * {half:g} N (tanh scaled to the bounds)"
        if law["squash"] == "tanh"
        else f"F = clip(mean, {law['low']:g}, {law['high']:g}) N (the Gaussian's mode)"
    )
    clip = f", mean clipped to +-{law['clip_mean']:g}" if law["clip_mean"] is not None else ""
    return [
        f"SB3 {law['algo']} deterministic actor: MLP {'-'.join(map(str, law['sizes']))} "
        f"({'/'.join(acts)} hidden){clip}",
        head + f"; force limit {law['force_mag']:g} N (the action space's bounds)",
    ]
