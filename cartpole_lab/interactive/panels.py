"""Laying out the panels of a comparison on one pygame surface, each drawn by ``draw_scene``.

The panels sit side by side (up to :data:`MAX_COLUMNS` per row, then further rows), with a
status bar below them: the shared clock, the speed, whether noise is on, and a hint line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cartpole_lab.envs.rendering import BACKGROUND, TEXT, SceneState, draw_scene
from cartpole_lab.errors import ConfigError
from cartpole_lab.interactive.scope import ScopeTraces, draw_scope

PANEL_SIZE = (480, 320)
"""Default width and height of one panel, pixels (multiples of 16, as video encoders like)."""

SCOPE_HEIGHT = 180
"""Default height of the scope under a panel, pixels (three or four strips)."""

BAR_HEIGHT = 32
"""Height of the status bar under the panels, pixels."""

MAX_COLUMNS = 3
"""Panels per row."""

SEPARATOR = (200, 200, 200)
BAR = (235, 235, 235)


MAX_PANEL_SIDE = 4096
"""Largest panel width or height, pixels."""


def check_panel_size(size: Any) -> tuple[int, int]:
    """``(width, height)`` of a panel, validated (``ValueError`` naming ``panel_size``)."""
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ConfigError(f"panel_size: expected (width, height) in pixels, got {size!r}") from None
    if width < 160 or height < 120:
        raise ConfigError(f"panel_size: expected at least 160 x 120 pixels, got {size!r}")
    if width > MAX_PANEL_SIDE or height > MAX_PANEL_SIDE:
        raise ConfigError(f"panel_size: expected at most {MAX_PANEL_SIDE} pixels a side, got {size!r}")
    return width, height


class PanelLayout:
    """Where each of ``count`` panels goes, and the size of the whole picture.

    Parameters
    ----------
    count : int
        Number of panels.
    panel_size : (int, int)
        Width and height of one panel, pixels.
    scope_height : int
        Height of the scope under each panel (its traces of x, theta, F: :func:`draw_scope`),
        pixels; 0: no scope.
    """

    def __init__(self, count: int, panel_size: tuple[int, int] = PANEL_SIZE, scope_height: int = 0) -> None:
        if (
            isinstance(scope_height, bool)
            or not isinstance(scope_height, int)
            or not 0 <= scope_height <= 4096
        ):
            raise ConfigError(f"scope_height: expected 0 to 4096 pixels, got {scope_height!r}")
        self.count = count
        self.panel_size = check_panel_size(panel_size)
        self.columns = min(count, MAX_COLUMNS)
        self.rows = math.ceil(count / self.columns)
        width, height = self.panel_size
        cell = height + scope_height
        self.size = (self.columns * width, self.rows * cell + BAR_HEIGHT)
        self.rects = [
            (width * (i % self.columns), cell * (i // self.columns), width, height) for i in range(count)
        ]
        self.scope_rects = (
            [(left, top + height, width, scope_height) for left, top, _, _ in self.rects]
            if scope_height
            else []
        )
        self.bar = (0, self.rows * cell, self.size[0], BAR_HEIGHT)

    def panel_at(self, position: tuple[int, int]) -> int | None:
        """Index of the panel under a pixel position, or ``None``."""
        px, py = position
        for i, (left, top, width, height) in enumerate(self.rects):
            if left <= px < left + width and top <= py < top + height:
                return i
        return None

    def draw(
        self,
        surface: Any,
        scenes: Sequence[SceneState],
        push_ages: Sequence[int],
        status: str,
        hint: str = "",
        traces: Sequence[ScopeTraces] | None = None,
    ) -> None:
        """Draw every panel and the status bar onto ``surface`` (a ``pygame.Surface`` of :attr:`size`).

        ``status`` is written on the left of the bar, ``hint`` on its right when both fit; with a
        scope (``scope_height``), each panel's ``traces`` under it.
        """
        import pygame

        for rect, scene, age in zip(self.rects, scenes, push_ages, strict=True):
            draw_scene(surface, pygame.Rect(rect), scene, age)
        if self.scope_rects and traces is not None:
            if not pygame.font.get_init():
                pygame.font.init()
            small = pygame.font.Font(None, 16)
            for rect, trace in zip(self.scope_rects, traces, strict=True):
                draw_scope(surface, rect, trace, small)
        for left, top, width, height in self.rects:
            height += self.scope_rects[0][3] if self.scope_rects else 0
            if left:
                pygame.draw.line(surface, SEPARATOR, (left, top), (left, top + height - 1), 1)
            if top:
                pygame.draw.line(surface, SEPARATOR, (left, top), (left + width - 1, top), 1)
        bar = pygame.Rect(self.bar)
        surface.fill(BAR, bar)
        if not pygame.font.get_init():
            pygame.font.init()
        font = pygame.font.Font(None, 20)
        text = font.render(status, True, TEXT)
        surface.blit(text, (bar.left + 8, bar.centery - text.get_height() // 2))
        if hint:
            right = font.render(hint, True, TEXT)
            if text.get_width() + right.get_width() + 32 <= bar.width:  # else too narrow: no hint
                surface.blit(
                    right, (bar.right - right.get_width() - 8, bar.centery - right.get_height() // 2)
                )

    def new_surface(self) -> Any:
        """An off-screen ``pygame.Surface`` of :attr:`size`."""
        import pygame

        surface = pygame.Surface(self.size)
        surface.fill(BACKGROUND)
        return surface


def surface_pixels(surface: Any) -> np.ndarray:
    """The pixels of a ``pygame.Surface`` as an ``(height, width, 3)`` uint8 array (a copy)."""
    import pygame

    width, height = surface.get_size()
    return np.frombuffer(pygame.image.tobytes(surface, "RGB"), dtype=np.uint8).reshape(height, width, 3)


def status_line(session: Any, speed: float | None = None, paused: bool = False) -> str:
    """The status bar's text: clock, episode and seed, noise, speed and pause."""
    parts = [f"t {session.time:6.2f} s", f"episode {session.episode} (seed {session.seed + session.episode})"]
    parts.append("noise on" if session.noise_on else "noise off")
    if speed is not None:
        parts.append(f"speed x{speed:g}")
    if paused:
        parts.append("PAUSED")
    return "   ".join(parts)
