"""Headless recordings of a comparison: frames, GIF / MP4 files, and matplotlib animations."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.interactive.panels import PANEL_SIZE, SCOPE_HEIGHT, PanelLayout, status_line, surface_pixels
from cartpole_lab.interactive.session import CompareSession

DEFAULT_FPS = 25
"""Frames per second of a recording (one frame every second step at 50 Hz)."""

DEFAULT_DURATION = 10.0
"""Seconds of simulation a recording covers."""

VIDEO_SUFFIXES = (".gif", ".mp4")


MAX_RECORDING_BYTES = 2 * 2**30
"""Largest recording kept in memory, bytes of raw frames."""

MAX_RECORDING_STEPS = 1_000_000
"""Longest recording, simulation steps."""


def frame_stride(rate: int, fps: float) -> int:
    """Steps between two frames for a recording at ``fps`` of an environment stepping at ``rate`` Hz."""
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (math.isfinite(fps) and fps > 0):
        raise ConfigError(f"fps: expected a positive number, got {fps!r}")
    return max(1, round(rate / fps))


def record(
    session: CompareSession,
    duration: float = DEFAULT_DURATION,
    fps: float = DEFAULT_FPS,
    panel_size: tuple[int, int] = PANEL_SIZE,
) -> list[np.ndarray]:
    """Run ``session`` for ``duration`` seconds and return its frames.

    Frame ``k`` shows the panels after ``k * stride`` steps (frame 0 is the initial state), with
    ``stride = round(rate / fps)``: ``duration * rate / stride`` frames (rounded down) of shape
    ``(rows * height + BAR_HEIGHT, columns * width, 3)``, uint8; a session with a ``scope``
    draws each panel's traces under it (:data:`~cartpole_lab.interactive.panels.SCOPE_HEIGHT`
    pixels more per row).
    """
    import pygame

    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration):
        raise ConfigError(f"duration: expected a positive number of seconds, got {duration!r}")
    if duration <= 0:
        raise ConfigError(f"duration: expected a positive number of seconds, got {duration!r}")
    stride = frame_stride(session.rate, fps)
    if duration * session.rate > MAX_RECORDING_STEPS:
        raise ConfigError(
            f"duration: at most {MAX_RECORDING_STEPS / session.rate:g} s of recording, got {duration!r}"
        )
    count = max(1, round(duration * session.rate) // stride)
    layout = PanelLayout(len(session.panels), panel_size, SCOPE_HEIGHT if session.traces() is not None else 0)
    width, height = layout.new_surface().get_size()
    size = count * width * height * 3
    if size > MAX_RECORDING_BYTES:
        raise ConfigError(
            f"recording: {count} frames of {width}x{height} would take {size / 2**30:.1f} GiB (at most "
            f"{MAX_RECORDING_BYTES / 2**30:g}); ask for a shorter --duration, lower --fps or smaller panels"
        )
    if not pygame.font.get_init():
        pygame.font.init()
    surface = layout.new_surface()
    frames = []
    for k in range(count):
        if k:
            session.run(stride)
        layout.draw(
            surface,
            session.scenes(),
            [p.push_age for p in session.panels],
            status_line(session),
            traces=session.traces(),
        )
        frames.append(surface_pixels(surface))
    return frames


def save_frames(path: str | Path, frames: Sequence[np.ndarray], fps: float) -> Path:
    """Write ``frames`` to a ``.gif`` (Pillow) or ``.mp4`` (imageio, needs ``imageio-ffmpeg``).

    Consecutive identical frames of a GIF are merged by Pillow (their durations add up); the
    status bar's clock makes every recorded frame differ.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ConfigError(f"--save {str(path)!r}: expected a .gif or .mp4 file name")
    if not frames:
        raise ConfigError("frames: nothing to save")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ModuleNotFoundError:
            raise ConfigError(
                f"--save {str(path)!r}: MP4 needs the imageio-ffmpeg package "
                "(pip install imageio-ffmpeg), or save a .gif"
            ) from None
        import imageio.v3 as iio

        iio.imwrite(path, np.stack(frames), plugin="FFMPEG", fps=fps, codec="libx264", quality=7)
    else:
        write_gif(path, frames, fps)
    return path


def write_gif(path: Path, frames: Sequence[np.ndarray], fps: float) -> None:
    """A looping GIF with one palette for all frames (Pillow's fast octree, from a sample of frames).

    One shared palette is several times faster to apply than a palette per frame (imageio's
    default), and the panels have few colours.
    """
    from PIL import Image

    sample = np.concatenate(list(frames[:: max(1, len(frames) // 8)]), axis=0)
    palette = Image.fromarray(sample).quantize(
        colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
    )
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=1000.0 / fps, loop=0)


def animation(frames: Sequence[np.ndarray], fps: float) -> Any:
    """A ``matplotlib.animation.FuncAnimation`` of ``frames`` (its figure is closed, so a notebook
    shows it once: display ``anim.to_jshtml()`` or save it with ``anim.save``)."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation

    height, width = frames[0].shape[:2]
    dpi = 100
    fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_axis_off()
    image = ax.imshow(frames[0])

    def update(k: int) -> tuple[Any, ...]:
        image.set_data(frames[k])
        return (image,)

    anim = FuncAnimation(fig, update, frames=len(frames), interval=1000.0 / fps, blit=True)
    plt.close(fig)
    return anim


def compare(
    policies: Sequence[Any],
    env: str = "balance",
    *,
    seed: int = 0,
    pushes: str | Sequence[Any] | None = None,
    duration: float = DEFAULT_DURATION,
    noise: float | Sequence[float] | None = None,
    fps: float = DEFAULT_FPS,
    panel_size: tuple[int, int] = PANEL_SIZE,
    as_animation: bool = False,
    names: Sequence[str] | None = None,
    scope: float | None = None,
    **env_options: Any,
) -> list[np.ndarray] | Any:
    """Run policies side by side, headless, and return the frames (or an animation).

    Parameters
    ----------
    policies : sequence of str, Path or Policy
        Policy names (``"lqr"``, ``"energy-lqr"``, …), saved-model paths or ready policies.
    env : str
        ``"balance"``, ``"swingup"``, their ``-continuous`` variants or a ``cartpole_lab/...`` id.
    seed : int
        Seed of the shared initial state (and of the noise).
    pushes : str or sequence, optional
        Push schedule: ``"2.0:+20,4.0:-20"`` or ``[(2.0, 20.0), (4.0, -20.0)]`` (seconds, newtons;
        each push acts during one step on every cart).
    duration : float
        Seconds of simulation.
    noise : float or 4 floats, optional
        Sensor noise std (``None``: no noise).
    fps : float
        Frames per second (a frame every ``round(50 / fps)`` steps at 50 Hz).
    panel_size : (int, int)
        Size of one panel, pixels.
    as_animation : bool
        Return a ``matplotlib.animation.FuncAnimation`` instead of the list of frames.
    names : sequence of str, optional
        Panel titles.
    scope : float, optional
        Draw under each panel a scope of the last ``scope`` seconds of x, theta and F.
    **env_options
        Environment options (``params=``, physical parameters, effects).

    Returns
    -------
    list of numpy.ndarray or matplotlib.animation.FuncAnimation
        Frames of shape ``(height, width, 3)`` uint8, one panel per policy side by side.

    Examples
    --------
    >>> frames = cartpole_lab.compare(["lqr", "pid"], pushes="1.0:+30", duration=3.0)
    """
    session = CompareSession(
        policies, env, seed=seed, noise=noise, pushes=pushes, names=names, scope=scope, **env_options
    )
    try:
        frames = record(session, duration=duration, fps=fps, panel_size=panel_size)
        actual_fps = session.rate / frame_stride(session.rate, fps)
    finally:
        session.close()
    return animation(frames, actual_fps) if as_animation else frames
