"""A live scope: scrolling traces of x, theta and the force (and the safety filter's interventions).

:class:`ScopeTraces` keeps the last ``window_s`` seconds of samples (ring buffers; no pygame, so
it is tested headless); :func:`draw_scope` draws them into a rectangle of a pygame surface, one
strip per trace with its range and latest value; :class:`LiveScope` is a window of its own that
the fixed-rate loop feeds (``cartpole-lab loop --live``: ``run_loop(..., on_step=scope.on_step)``).

Interventions: a safety filter that changes the policy's force reports it with
:meth:`ScopeTraces.add` (``intervention=`` the force it removed, N) or
:meth:`LiveScope.on_intervention`; the scope then shows a fourth strip. Until something reports
one, the strip is not drawn.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np

TRACES: tuple[tuple[str, str, float], ...] = (
    ("x", "m", 1.0),
    ("theta", "deg", 180.0 / math.pi),
    ("force", "N", 1.0),
    ("intervention", "N", 1.0),
)
"""The strips: name, unit shown, factor from SI to the unit shown."""

COLOURS = {
    "x": (90, 170, 255),
    "theta": (255, 170, 60),
    "force": (120, 220, 120),
    "intervention": (240, 80, 80),
}


class ScopeTraces:
    """The last ``window_s`` seconds of x, theta, force and interventions at ``rate_hz``."""

    def __init__(self, rate_hz: float, window_s: float = 10.0) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: expected a positive rate, got {rate_hz!r}")
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"window_s: expected a positive duration, got {window_s!r}")
        self.rate_hz = float(rate_hz)
        self.window_s = float(window_s)
        size = max(2, round(rate_hz * window_s))
        self.t: deque[float] = deque(maxlen=size)
        self.values: dict[str, deque[float]] = {name: deque(maxlen=size) for name, _, _ in TRACES}
        self.interventions_seen = False

    def add(self, step: int, obs: Any, force: float, intervention: float | None = None) -> None:
        """Append step ``step``'s sample (``obs`` = ``[x, x_dot, theta, theta_dot]``)."""
        self.t.append(step / self.rate_hz)
        self.values["x"].append(float(obs[0]))
        self.values["theta"].append(float(obs[2]))
        self.values["force"].append(float(force))
        if intervention is not None:
            self.interventions_seen = True
        self.values["intervention"].append(0.0 if intervention is None else float(intervention))

    def mark_intervention(self, delta: float) -> None:
        """Set the latest sample's intervention (the force the filter removed), N."""
        self.interventions_seen = True
        if self.values["intervention"]:
            self.values["intervention"][-1] = float(delta)

    def __len__(self) -> int:
        return len(self.t)

    def shown(self) -> list[str]:
        """Names of the strips to draw (the intervention strip once one was reported)."""
        return [n for n, _, _ in TRACES if n != "intervention" or self.interventions_seen]

    def series(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t, values)`` of one trace, in the unit shown."""
        factor = dict((n, f) for n, _, f in TRACES)[name]
        return np.asarray(self.t), np.asarray(self.values[name]) * factor


def draw_scope(surface: Any, rect: tuple[int, int, int, int], traces: ScopeTraces, font: Any = None) -> None:
    """Draw ``traces`` into ``rect`` (x, y, w, h) of a pygame ``surface``: one strip per trace."""
    import pygame

    x0, y0, w, h = rect
    pygame.draw.rect(surface, (18, 18, 24), rect)
    names = traces.shown()
    strip_h = h // max(len(names), 1)
    units = {n: u for n, u, _ in TRACES}
    for i, name in enumerate(names):
        top = y0 + i * strip_h
        pygame.draw.rect(surface, (50, 50, 60), (x0, top, w, strip_h), 1)
        t, v = traces.series(name)
        if len(t) >= 2:
            span = max(float(np.max(np.abs(v))), 1e-6)
            mid = top + strip_h / 2
            pygame.draw.line(surface, (60, 60, 70), (x0, mid), (x0 + w, mid))
            t_end = float(t[-1])
            xs = x0 + w * (1.0 - (t_end - t) / traces.window_s)
            ys = mid - (v / span) * (strip_h / 2 - 4)
            points = list(zip(xs.tolist(), ys.tolist(), strict=True))
            pygame.draw.lines(surface, COLOURS[name], False, points, 2)
            label = f"{name} {v[-1]:+.3g} {units[name]}  (±{span:.3g})"
        else:
            label = name
        if font is not None:
            surface.blit(font.render(label, True, (220, 220, 220)), (x0 + 6, top + 4))


class LiveScope:
    """A pygame window of :class:`ScopeTraces`, fed once per loop step, redrawn at ``fps``.

    Drawing costs milliseconds: at a high loop rate ``fps`` bounds how often a step is delayed
    by it. Closing the window stops the drawing (the loop goes on).
    """

    def __init__(
        self,
        rate_hz: float,
        window_s: float = 10.0,
        size: tuple[int, int] = (720, 420),
        fps: float = 20.0,
        title: str = "cartpole-lab scope",
    ) -> None:
        import pygame

        self.traces = ScopeTraces(rate_hz, window_s)
        self.fps = float(fps)
        pygame.display.init()
        pygame.font.init()
        self.screen = pygame.display.set_mode(size)
        pygame.display.set_caption(title)
        self.font = pygame.font.Font(None, 20)
        self._last_draw = -math.inf
        self.open = True
        self.frames = 0

    def on_step(self, step: int, obs: Any, force: float) -> None:
        """The loop's ``on_step``: record, and redraw when a frame is due."""
        self.traces.add(step, obs, force)
        now = time.perf_counter()
        if self.open and now - self._last_draw >= 1.0 / self.fps:
            self._last_draw = now
            self.draw()

    def on_intervention(self, delta: float) -> None:
        """A safety filter removed ``delta`` N from this step's force."""
        self.traces.mark_intervention(delta)

    def draw(self) -> None:
        """Pump events and draw one frame."""
        import pygame

        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                self.open = False
                return
        w, h = self.screen.get_size()
        draw_scope(self.screen, (0, 0, w, h), self.traces, self.font)
        pygame.display.flip()
        self.frames += 1

    def close(self) -> None:
        """Close the window."""
        import pygame

        pygame.display.quit()
        self.open = False
