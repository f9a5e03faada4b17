"""Regions of attraction of balance controllers: which initial angles and rates are recovered.

Every grid point ``(theta_0, theta_dot_0)`` (cart at rest at the centre) is one episode of a
batched rollout on the model (:func:`cartpole_lab.analysis.rollout.simulate`); all of them run
side by side. An episode *succeeds* when, over the whole horizon, the cart stays on the track
(``|x| <= track_limit``) and the pole never falls past ``fall_angle``, and at the end the pole is
upright (``|theta| <= settle_angle``). With ``fall_angle`` = 12 degrees and a 2.4 m track this is
"CartPole-v1 never terminates"; with the default 90 degrees it asks only that the controller
brings the pole back without it falling over.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.analysis.rollout import simulate
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams

CARTPOLE_FALL_ANGLE = 12 * 2 * math.pi / 360
"""CartPole-v1's termination angle, rad (12 degrees)."""


@dataclass(frozen=True)
class SuccessCriteria:
    """What counts as "brought back and kept on the track" (see the module docstring)."""

    steps: int = 500
    track_limit: float = 2.4
    fall_angle: float = math.pi / 2
    settle_angle: float = 0.05

    def __post_init__(self) -> None:
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ConfigError(f"steps: expected a positive integer, got {self.steps!r}")
        for name in ("track_limit", "fall_angle", "settle_angle"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name}: expected a positive number, got {value!r}")

    def judge(self, summary: Any) -> np.ndarray:
        """Boolean success per episode of a :class:`~cartpole_lab.analysis.rollout.RolloutSummary`."""
        final = summary.final_state
        success: np.ndarray = (
            (summary.max_abs_x <= self.track_limit)
            & (summary.max_abs_theta < self.fall_angle)
            & (np.abs(final[:, 2]) <= self.settle_angle)
            & np.all(np.isfinite(final), axis=1)
        )
        return success


@dataclass
class RegionOfAttraction:
    """A region-of-attraction map.

    Attributes
    ----------
    thetas : ndarray (n_theta,)
        Initial angles of the grid, rad.
    theta_dots : ndarray (n_rate,)
        Initial angular velocities, rad/s.
    success : ndarray of bool (n_rate, n_theta)
        ``success[j, i]``: the episode from ``(thetas[i], theta_dots[j])`` succeeded.
    criteria : SuccessCriteria
        The success test.
    plant : CartPoleParams
        The simulated plant.
    label : str
        Name of the policy, for titles.
    """

    thetas: np.ndarray
    theta_dots: np.ndarray
    success: np.ndarray
    criteria: SuccessCriteria
    plant: CartPoleParams
    label: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def fraction(self) -> float:
        """Fraction of the grid that succeeded."""
        return float(self.success.mean())

    def max_angle_at_rest(self) -> float:
        """Largest ``a`` such that every grid angle in ``[-a, a]`` at ``theta_dot = 0`` succeeds.

        Uses the grid row whose rate is nearest to zero; 0 when the upright itself fails.
        """
        row = self.success[int(np.argmin(np.abs(self.theta_dots)))]
        return _contiguous_extent(self.thetas, row)

    def summary(self) -> dict[str, Any]:
        """JSON-ready description: grid, criteria, fraction and extent at rest."""
        return {
            "policy": self.label,
            "theta_range": [float(self.thetas[0]), float(self.thetas[-1]), len(self.thetas)],
            "theta_dot_range": [float(self.theta_dots[0]), float(self.theta_dots[-1]), len(self.theta_dots)],
            "criteria": self.criteria.__dict__,
            "plant": self.plant.to_dict(),
            "fraction": self.fraction,
            "max_angle_at_rest_rad": self.max_angle_at_rest(),
            "max_angle_at_rest_deg": math.degrees(self.max_angle_at_rest()),
            **self.extra,
        }

    def save(self, directory: str | Path, stem: str = "roa") -> dict[str, Path]:
        """Write ``<stem>.npz`` (grid and map), ``<stem>.json`` (summary) and ``<stem>.png``."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"npz": out / f"{stem}.npz", "json": out / f"{stem}.json", "png": out / f"{stem}.png"}
        np.savez_compressed(
            paths["npz"], thetas=self.thetas, theta_dots=self.theta_dots, success=self.success
        )
        paths["json"].write_text(json.dumps(self.summary(), indent=2) + "\n")
        self.plot(paths["png"])
        return paths

    def plot(self, path: str | Path) -> None:
        """Draw the map (success in colour) to a PNG with matplotlib's Agg backend."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6.0, 4.5), dpi=120)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        t, r = self.thetas, self.theta_dots
        dt_ = (t[1] - t[0]) / 2 if len(t) > 1 else 0.5
        dr = (r[1] - r[0]) / 2 if len(r) > 1 else 0.5
        ax.imshow(
            self.success.astype(float),
            origin="lower",
            aspect="auto",
            extent=(t[0] - dt_, t[-1] + dt_, r[0] - dr, r[-1] + dr),
            cmap="Greens",
            vmin=0.0,
            vmax=1.0,
            interpolation="nearest",
        )
        box = 0.05  # CartPole-v1's reset distribution: every component uniform in [-0.05, 0.05]
        corners = ([-box, box, box, -box, -box], [-box, -box, box, box, -box])
        ax.plot(*corners, "r-", lw=0.8, label="CartPole-v1 reset")
        ax.legend(loc="upper right", fontsize=7)
        ax.set_xlabel("initial angle theta_0 (rad)")
        ax.set_ylabel("initial angular velocity theta_dot_0 (rad/s)")
        c = self.criteria
        ax.set_title(
            f"{self.label or 'policy'}: {100 * self.fraction:.1f}% of grid recovered\n"
            f"{c.steps} steps, |x| <= {c.track_limit:g} m, |theta| < {math.degrees(c.fall_angle):.0f} deg",
            fontsize=9,
        )
        fig.tight_layout()
        fig.savefig(str(path))


def _contiguous_extent(values: np.ndarray, ok: np.ndarray) -> float:
    zero = int(np.argmin(np.abs(values)))
    if not ok[zero]:
        return 0.0
    extents = []
    for direction in (1, -1):
        i = zero
        while 0 <= i + direction < len(values) and ok[i + direction]:
            i += direction
        extents.append(abs(float(values[i])))
    return min(extents)


def region_of_attraction(
    policy: Any,
    *,
    plant: CartPoleParams | None = None,
    thetas: np.ndarray | None = None,
    theta_dots: np.ndarray | None = None,
    criteria: SuccessCriteria | None = None,
    action: str | None = None,
    forces: Any = None,
    label: str = "",
) -> RegionOfAttraction:
    """Map where ``policy`` balances: one batched rollout per grid point, all at once.

    Parameters
    ----------
    policy : ForceController, adapter or Policy
        The controller (see :func:`cartpole_lab.analysis.rollout.policy_forces`).
    plant : CartPoleParams, optional
        The simulated plant (CartPole-v1's by default).
    thetas, theta_dots : ndarray, optional
        Grid axes; default 81 angles in ``[-1, 1]`` rad and 61 rates in ``[-3, 3]`` rad/s.
    criteria : SuccessCriteria, optional
        The success test (500 steps, 2.4 m track, no fall past 90 degrees, upright within
        0.05 rad at the end by default).
    action, forces
        How to decode a generic policy's actions.
    label : str
        Name for titles and the summary.
    """
    th = np.linspace(-1.0, 1.0, 81) if thetas is None else np.asarray(thetas, dtype=np.float64)
    rd = np.linspace(-3.0, 3.0, 61) if theta_dots is None else np.asarray(theta_dots, dtype=np.float64)
    if th.ndim != 1 or len(th) < 1 or rd.ndim != 1 or len(rd) < 1:
        raise ConfigError("thetas, theta_dots: expected non-empty 1-D arrays")
    crit = criteria or SuccessCriteria()
    p = plant or CartPoleParams()
    grid_rate, grid_theta = np.meshgrid(rd, th, indexing="ij")
    start = np.zeros((grid_theta.size, 4))
    start[:, 2] = grid_theta.ravel()
    start[:, 3] = grid_rate.ravel()
    summary = simulate(policy, start, crit.steps, plant=p, action=action, forces=forces)
    ok = crit.judge(summary).reshape(grid_theta.shape)
    return RegionOfAttraction(th, rd, ok, crit, p, label)


def max_recoverable_angle(
    policy: Any,
    *,
    plant: CartPoleParams | None = None,
    criteria: SuccessCriteria | None = None,
    resolution: float = 0.001,
    limit: float = math.pi / 2,
    action: str | None = None,
    forces: Any = None,
) -> float:
    """Largest initial angle ``a`` (rad, at rest, cart centred) such that all of ``[-a, a]`` is recovered.

    Scans a grid of step ``resolution`` over ``[-limit, limit]`` in one batched rollout.
    """
    n = round(limit / resolution)
    thetas = np.linspace(-n * resolution, n * resolution, 2 * n + 1)
    roa = region_of_attraction(
        policy,
        plant=plant,
        thetas=thetas,
        theta_dots=np.zeros(1),
        criteria=criteria,
        action=action,
        forces=forces,
    )
    return roa.max_angle_at_rest()
