"""The live comparison window: a :class:`CompareSession` driven by pygame's event loop.

Keys: left / right push every cart, space pauses, ``r`` resets all panels to a new shared
initial state, ``1``-``9`` (or a click on a panel) reset that panel alone, ``n`` toggles sensor
noise, ``+`` / ``-`` change the simulation speed, ``q`` (or Escape, or closing the window) quits.
The window draws one frame per step of the environment's rate (50 Hz); at speed ``s`` each frame
advances ``s`` steps on average, so speed 1 is real time.
"""

from __future__ import annotations

import math
from typing import Any

from cartpole_lab.errors import ConfigError
from cartpole_lab.interactive.panels import PANEL_SIZE, SCOPE_HEIGHT, PanelLayout, status_line
from cartpole_lab.interactive.session import DEFAULT_PUSH_FORCE, CompareSession

SPEEDS: tuple[float, ...] = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
"""Simulation speeds that ``+`` / ``-`` step through (1 = real time)."""

HINT = "<- -> push   space pause   r reset   1-9 reset panel   n noise   +/- speed   q quit"


class CompareWindow:
    """A pygame window showing a session's panels side by side, with keyboard control.

    Parameters
    ----------
    session : CompareSession
        What to show (the window steps it).
    push_force : float
        Force of an arrow-key push, N, during one step (the impulse ``push_force * dt``).
    speed : float
        Initial simulation speed, one of :data:`SPEEDS`.
    panel_size : (int, int)
        Size of one panel, pixels.
    realtime : bool
        Wait for the clock between frames (``False`` runs as fast as possible, e.g. in tests).

    A session made with ``scope`` shows each panel's scrolling traces under it.
    """

    def __init__(
        self,
        session: CompareSession,
        *,
        push_force: float = DEFAULT_PUSH_FORCE,
        speed: float = 1.0,
        panel_size: tuple[int, int] = PANEL_SIZE,
        realtime: bool = True,
    ) -> None:
        import pygame

        if speed not in SPEEDS:
            raise ConfigError(f"speed: expected one of {', '.join(f'{s:g}' for s in SPEEDS)}, got {speed!r}")
        if not (math.isfinite(push_force) and push_force > 0):
            raise ConfigError(f"push_force: expected a positive number of newtons, got {push_force!r}")
        self.session = session
        self.push_force = float(push_force)
        self.speed = float(speed)
        self.realtime = realtime
        self.layout = PanelLayout(
            len(session.panels), panel_size, SCOPE_HEIGHT if session.traces() is not None else 0
        )
        self.paused = False
        self.open = True
        self.frames = 0
        self.steps = 0
        self._carry = 0.0
        pygame.display.init()
        self.surface = pygame.display.set_mode(self.layout.size)
        pygame.display.set_caption("cartpole-lab compare: " + " | ".join(p.name for p in session.panels))
        self.clock = pygame.time.Clock()

    # --- input ----------------------------------------------------------------------------
    def handle(self, event: Any) -> None:
        """React to one pygame event."""
        import pygame

        if event.type == pygame.QUIT:
            self.open = False
        elif event.type == pygame.MOUSEBUTTONDOWN and event.button == 1:
            index = self.layout.panel_at(event.pos)
            if index is not None:
                self.session.reset_panel(index)
        elif event.type == pygame.KEYDOWN:
            key = event.key
            if key in (pygame.K_q, pygame.K_ESCAPE):
                self.open = False
            elif key == pygame.K_LEFT:
                self.session.push(-self.push_force)
            elif key == pygame.K_RIGHT:
                self.session.push(self.push_force)
            elif key == pygame.K_SPACE:
                self.paused = not self.paused
            elif key == pygame.K_r:
                self.session.reset()
                self._carry = 0.0
            elif key == pygame.K_n:
                self.session.toggle_noise()
            elif key in (pygame.K_PLUS, pygame.K_EQUALS, pygame.K_KP_PLUS):
                self.speed = SPEEDS[min(SPEEDS.index(self.speed) + 1, len(SPEEDS) - 1)]
            elif key in (pygame.K_MINUS, pygame.K_KP_MINUS):
                self.speed = SPEEDS[max(SPEEDS.index(self.speed) - 1, 0)]
            elif pygame.K_1 <= key <= pygame.K_9 and key - pygame.K_1 < len(self.session.panels):
                self.session.reset_panel(key - pygame.K_1)

    # --- one frame ------------------------------------------------------------------------
    def advance(self) -> int:
        """Step the session by this frame's share of the speed; returns the steps taken."""
        if self.paused:
            return 0
        self._carry += self.speed
        steps = int(self._carry)
        self._carry -= steps
        self.session.run(steps)
        self.steps += steps
        return steps

    def draw(self) -> None:
        """Draw the panels and the status bar, and show them."""
        import pygame

        session = self.session
        self.layout.draw(
            self.surface,
            session.scenes(),
            [p.push_age for p in session.panels],
            status_line(session, self.speed, self.paused),
            HINT,
            traces=session.traces(),
        )
        pygame.display.flip()

    def tick(self) -> bool:
        """One frame: events, simulation, drawing, and (real time) the wait; False once closed."""
        import pygame

        for event in pygame.event.get():
            self.handle(event)
        if not self.open:
            return False
        self.advance()
        self.draw()
        self.frames += 1
        if self.realtime:
            self.clock.tick(self.session.rate)
        return True

    def run(self, max_frames: int | None = None, max_steps: int | None = None) -> int:
        """Run until quit, ``max_frames`` frames or ``max_steps`` simulated steps; returns the frames."""
        while self.tick():
            if max_frames is not None and self.frames >= max_frames:
                break
            if max_steps is not None and self.steps >= max_steps:
                break
        return self.frames

    def close(self) -> None:
        """Close the window."""
        import pygame

        pygame.display.quit()
