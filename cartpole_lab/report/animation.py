"""Animations of policies side by side: same initial state, same pushes, drawn by the envs' renderer.

:func:`animate_policies` runs every policy in its own ``rgb_array`` environment reset with the
same seed (so the same initial state) and the same scheduled pushes, puts the frames next to
each other with the policy's name and how it did above, and writes a GIF (imageio) and, when imageio can reach
ffmpeg (the ``imageio-ffmpeg`` package), an MP4. A policy whose episode ends keeps its last
frame. :func:`animate_study` picks one run per method of a study (its lowest complete seed) and
loads its policy: controllers by name, agents from the model the run saved.
"""

from __future__ import annotations

import importlib.util
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.envs.registration import register_envs
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.policies import load_policy
from cartpole_lab.report.loader import RunRecord, StudyRecords
from cartpole_lab.study.environment import make_controller

logger = logging.getLogger(__name__)

RENDER_ENV = "cartpole_lab/Balance-v0"
"""Environment used to render a run on CartPole-v1 (the same dynamics, with pushes and a renderer)."""

DEFAULT_PUSHES: tuple[dict[str, Any], ...] = (
    {"step": 100, "magnitude": 0.6, "target": "cart"},
    {"step": 200, "magnitude": -1.0, "target": "pole"},
    {"step": 300, "magnitude": -0.8, "target": "cart"},
)
"""The pushes every policy gets (cart impulse in N s, pole kick in rad/s), at these steps."""


LABEL_HEIGHT = 22
"""Pixels of the strip above each panel that names its policy."""


def _label(width: int, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    strip = Image.new("RGB", (width, LABEL_HEIGHT), (255, 255, 255))
    ImageDraw.Draw(strip).text((6, 5), text, fill=(0, 0, 0))
    return np.asarray(strip)


def _act(policy: Any, obs: np.ndarray) -> Any:
    if hasattr(policy, "act"):
        return policy.act(obs)
    return policy.act_batch(np.asarray(obs)[None])[0]


def rollout_frames(
    policy: Any,
    env_id: str,
    seed: int,
    steps: int,
    pushes: Sequence[Mapping[str, Any]] = DEFAULT_PUSHES,
    frame_every: int = 2,
    scale: int = 1,
    **env_options: Any,
) -> tuple[list[np.ndarray], str]:
    """Frames of one seeded episode of ``policy`` (every ``frame_every``-th step, every ``scale``-th
    pixel) and how it ended (``"failed at step 45"``, ``"balanced 400 steps"``)."""
    import gymnasium as gym

    register_envs()
    env = gym.make(env_id, render_mode="rgb_array", pushes=[dict(p) for p in pushes], **env_options)
    try:
        if hasattr(policy, "reset"):
            policy.reset(1)
        obs, _ = env.reset(seed=seed)
        frames = [np.asarray(env.render())[::scale, ::scale].copy()]
        outcome = f"balanced {steps} steps"
        for t in range(steps):
            obs, _, terminated, truncated, _ = env.step(_act(policy, obs))
            if (t + 1) % frame_every == 0 or terminated or truncated:
                frames.append(np.asarray(env.render())[::scale, ::scale].copy())
            if terminated or truncated:
                outcome = f"failed at step {t + 1}" if terminated else f"balanced {t + 1} steps"
                break
    finally:
        env.close()
    return frames, outcome


def animate_policies(
    policies: Mapping[str, Any],
    out_path: str | Path,
    env_id: str = RENDER_ENV,
    seed: int = 0,
    steps: int = 400,
    pushes: Sequence[Mapping[str, Any]] = DEFAULT_PUSHES,
    frame_every: int = 2,
    scale: int = 2,
    mp4: bool = True,
    **env_options: Any,
) -> list[Path]:
    """Write the side-by-side animation of ``policies`` (name -> policy); returns the files written.

    Parameters
    ----------
    out_path : str or Path
        The GIF's path (an MP4 goes next to it when ffmpeg is available and ``mp4``).
    seed : int
        Reset seed of every environment: all policies start from the same state.
    pushes : sequence of mapping
        Scheduled pushes (the environments' ``pushes`` option), the same for every policy.
    frame_every, scale : int
        Keep every ``frame_every``-th step and every ``scale``-th pixel (smaller files).
    """
    import imageio.v3 as iio

    if not policies:
        raise ValueError("policies: expected at least one policy to animate")
    panels = []
    for name, policy in policies.items():
        frames, total = rollout_frames(policy, env_id, seed, steps, pushes, frame_every, scale, **env_options)
        panels.append((name, frames, total))
    length = max(len(f) for _, f, _ in panels)
    h, w = panels[0][1][0].shape[:2]
    top = LABEL_HEIGHT
    video = np.empty((length, h + top, w * len(panels), 3), dtype=np.uint8)
    for k, (name, frames, total) in enumerate(panels):
        video[:, :top, k * w : (k + 1) * w] = _label(w, f"{name}: {total}")
        for i in range(length):
            video[i, top:, k * w : (k + 1) * w] = frames[min(i, len(frames) - 1)]
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fps = 50.0 / frame_every
    iio.imwrite(out, video, extension=".gif", duration=1000.0 / fps, loop=0)
    written = [out]
    if mp4 and importlib.util.find_spec("imageio_ffmpeg") is not None:
        mp4_path = out.with_suffix(".mp4")
        try:
            # Pad to multiples of 16 pixels (the codec's macro blocks) with white.
            pad = ((0, 0), (0, -video.shape[1] % 16), (0, -video.shape[2] % 16), (0, 0))
            padded = np.pad(video, pad, constant_values=255)
            iio.imwrite(mp4_path, padded, extension=".mp4", fps=fps)
            written.append(mp4_path)
        except Exception as exc:  # ffmpeg problems must not cost the GIF
            logger.warning("MP4 not written: %s", exc)
    return written


def policy_of_run(run: RunRecord) -> Any:
    """The policy of a complete run: a controller from its config, an agent from its saved model."""

    config = run.config
    env = config.get("env") or {}
    design = CartPoleParams.from_dict(env.get("design_params") or env.get("params") or {})
    if run.kind == "controller":
        if "env" in config:  # the runner's own construction (resolves action="auto" from the env)
            return make_controller(config)
        forces = tuple(config["forces"]) if config.get("forces") else None
        action = config.get("action", "auto")
        action = "discrete" if action == "auto" else action
        return load_policy(config["policy"], params=design, action=action, forces=forces, **run.options)
    return load_policy(str(run.path / "model"))


def animate_study(
    records: StudyRecords, directory: str | Path, steps: int = 400, seed: int = 0, mp4: bool = True
) -> tuple[list[Path], str]:
    """Animate one run per method of the study's first variant; returns (files, note on what was left out).

    ``mp4``: also write the MP4 twin (when ffmpeg is available), as :func:`animate_policies`.
    """
    variant = records.variants[0] if records.variants else None
    policies: dict[str, Any] = {}
    left_out: list[str] = []
    env: Mapping[str, Any] = {}
    for method in records.methods:
        runs = records.select(method, variant)
        if not runs:
            continue
        try:
            policies[method] = policy_of_run(runs[0])
            env = env or runs[0].config.get("env") or {}
        except Exception as exc:  # a policy that cannot be loaded is named, not fatal
            text = " ".join(str(exc).split())
            text = text if len(text) <= 80 else text[:77] + "..."
            left_out.append(f"{method} ({type(exc).__name__}: {text})")
    if not policies:
        return [], "no policy could be loaded" + (f": {'; '.join(left_out)}" if left_out else "")
    env_id = str(env.get("id") or RENDER_ENV)
    options = dict(env.get("options") or {})
    options.pop("pushes", None)
    if env_id == "CartPole-v1":
        env_id = RENDER_ENV
    elif env.get("params"):
        options.setdefault("params", env["params"])
    files = animate_policies(
        policies,
        Path(directory) / "animation" / "policies.gif",
        env_id=env_id,
        seed=seed,
        steps=steps,
        mp4=mp4,
        **options,
    )
    note = f"left out: {'; '.join(left_out)}" if left_out else ""
    return files, note
