"""Velocities from encoder counts: a quantised-position plant and state estimators for the loop.

A rig measures the cart's position and the pole's angle with encoders (counts per metre, counts
per radian) and no velocity at all; the exported laws need all four states.
:class:`EncoderPlant` wraps any plant and reports what such a rig reports: ``x`` and ``theta``
rounded to whole counts, the velocities ``NaN`` (not measured). An estimator, run by the loop at
every step before the policy, turns the counts (and the force applied over the last period) into
a full state:

- :class:`FilteredDifference`: the finite difference of successive counts through a first-order
  low-pass (``cutoff_hz``); the positions passed through.
- :class:`KalmanEstimator`: the steady-state Kalman filter of the model linearised about upright
  (:func:`cartpole_lab.model.linearize_discrete`), the measurement noise that of the encoders'
  quantisation (``q^2 / 12``), the process noise a force disturbance of ``force_std`` newtons.

Both are written to C (:func:`estimator_c_sources`: ``cartpole_estimator.h`` / ``.c``, state in a
caller-owned struct, constants ``const``), to run beside the exported policy on the rig.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.linearize import linearize_discrete
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.rig.plant import Plant, Reading

ESTIMATORS: tuple[str, ...] = ("kalman", "diff")
"""Names :func:`make_estimator` knows."""

ESTIMATOR_HEADER = "cartpole_estimator.h"
ESTIMATOR_SOURCE = "cartpole_estimator.c"


class StateEstimator(Protocol):
    """What the loop runs at every step: measured positions and the last force in, a state out."""

    def reset(self, x: float, theta: float) -> np.ndarray:
        """Start from positions at rest; returns the first state estimate."""
        ...

    def update(self, x: float, theta: float, force: float) -> np.ndarray:
        """The state estimate ``[x, x_dot, theta, theta_dot]`` after ``force`` acted for one period."""
        ...


def _check_resolution(x_resolution: float, theta_resolution: float) -> None:
    for name, value in (("x_resolution", x_resolution), ("theta_resolution", theta_resolution)):
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{name}: expected a non-negative number, got {value!r}")


class FilteredDifference:
    """Finite difference of successive positions, low-passed at ``cutoff_hz`` (first order).

    ``v_k = v_{k-1} + a ((p_k - p_{k-1}) / dt - v_{k-1})`` with ``a = 1 - exp(-2 pi f_c dt)``;
    ``cutoff_hz = inf`` is the raw difference.
    """

    kind = "diff"

    def __init__(self, dt: float, cutoff_hz: float = 10.0) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt: expected a positive number of seconds, got {dt!r}")
        if not (cutoff_hz > 0):
            raise ConfigError(f"cutoff_hz: expected a positive frequency, got {cutoff_hz!r}")
        self.dt = float(dt)
        self.cutoff_hz = float(cutoff_hz)
        self.alpha = 1.0 if math.isinf(cutoff_hz) else -math.expm1(-2.0 * math.pi * cutoff_hz * dt)
        self._state = np.zeros(4)

    def reset(self, x: float, theta: float) -> np.ndarray:
        """At rest at ``(x, theta)``."""
        self._state = np.array([x, 0.0, theta, 0.0])
        return self._state.copy()

    def update(self, x: float, theta: float, force: float) -> np.ndarray:
        """Difference, filter; ``force`` is not used."""
        s = self._state
        a, dt = self.alpha, self.dt
        s[1] += a * ((x - s[0]) / dt - s[1])
        s[3] += a * ((theta - s[2]) / dt - s[3])
        s[0], s[2] = x, theta
        return s.copy()


class KalmanEstimator:
    """Steady-state Kalman filter of the linearised model, measuring ``x`` and ``theta``.

    Predict ``s- = A s + B u`` with the force of the last period, correct
    ``s = s- + K (z - H s-)``. ``K`` solves the discrete Riccati equation for the measurement
    noise ``R = diag(q_x^2 / 12 + noise^2, q_theta^2 / 12 + noise^2)`` and the process noise
    ``Q = B B' force_std^2 + 1e-10 I``.

    Parameters
    ----------
    params : CartPoleParams
        The model (the policy's nominal one); ``params.dt`` is the loop's period.
    x_resolution, theta_resolution : float
        Encoder steps, m and rad (0: exact, then ``sensor_noise`` must be positive).
    force_std : float
        Standard deviation of the force the model does not know (friction, pushes, excitation
        the filter is not told about), N.
    sensor_noise : float
        Extra Gaussian noise on both measurements.
    """

    kind = "kalman"

    def __init__(
        self,
        params: CartPoleParams,
        x_resolution: float,
        theta_resolution: float,
        force_std: float = 1.0,
        sensor_noise: float = 0.0,
    ) -> None:
        from scipy.linalg import solve_discrete_are

        _check_resolution(x_resolution, theta_resolution)
        if not (math.isfinite(force_std) and force_std > 0):
            raise ConfigError(f"force_std: expected a positive number of newtons, got {force_std!r}")
        r_x = x_resolution**2 / 12.0 + sensor_noise**2
        r_t = theta_resolution**2 / 12.0 + sensor_noise**2
        if r_x <= 0 or r_t <= 0:
            raise ConfigError("the Kalman filter needs an encoder resolution or a sensor noise > 0")
        sys = linearize_discrete(params)
        self.A = np.asarray(sys.A, dtype=np.float64)
        self.B = np.asarray(sys.B, dtype=np.float64).reshape(4)
        self.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
        q = np.outer(self.B, self.B) * force_std**2 + 1e-10 * np.eye(4)
        r = np.diag([r_x, r_t])
        p = solve_discrete_are(self.A.T, self.H.T, q, r)  # the predicted covariance
        self.K = p @ self.H.T @ np.linalg.inv(self.H @ p @ self.H.T + r)
        self.dt = params.dt
        self._state = np.zeros(4)

    def reset(self, x: float, theta: float) -> np.ndarray:
        """At rest at the measured ``(x, theta)``."""
        self._state = np.array([x, 0.0, theta, 0.0])
        return self._state.copy()

    def update(self, x: float, theta: float, force: float) -> np.ndarray:
        """Predict with ``force``, correct with the measured positions."""
        pred = self.A @ self._state + self.B * force
        innovation = np.array([x - pred[0], theta - pred[2]])
        self._state = pred + self.K @ innovation
        return self._state.copy()


def make_estimator(
    kind: str,
    params: CartPoleParams,
    x_resolution: float,
    theta_resolution: float,
    *,
    cutoff_hz: float = 10.0,
    force_std: float = 1.0,
    sensor_noise: float = 0.0,
) -> FilteredDifference | KalmanEstimator:
    """The estimator ``kind`` (of :data:`ESTIMATORS`) for a loop at ``params.dt``."""
    if kind == "diff":
        return FilteredDifference(params.dt, cutoff_hz)
    if kind == "kalman":
        return KalmanEstimator(params, x_resolution, theta_resolution, force_std, sensor_noise)
    raise ConfigError(f"estimator: expected one of {', '.join(ESTIMATORS)}, got {kind!r}")


class EncoderPlant:
    """A plant as a rig with encoders sees it: whole counts of ``x`` and ``theta``, no velocities.

    Parameters
    ----------
    plant : Plant
        The plant whose readings are quantised (its own quantisation, if any, applies first).
    counts_per_m, counts_per_rad : float
        Encoder resolutions: the reported ``x`` is ``round(x * counts_per_m) / counts_per_m``,
        likewise ``theta``. 1 mm and 0.1 degree are ``1000`` and ``1800 / pi``.
    """

    def __init__(self, plant: Plant, counts_per_m: float, counts_per_rad: float) -> None:
        for name, value in (("counts_per_m", counts_per_m), ("counts_per_rad", counts_per_rad)):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name}: expected a positive number of counts, got {value!r}")
        self.plant = plant
        self.counts_per_m = float(counts_per_m)
        self.counts_per_rad = float(counts_per_rad)
        self.dt = getattr(plant, "dt", None)

    @property
    def x_resolution(self) -> float:
        """Metres per count."""
        return 1.0 / self.counts_per_m

    @property
    def theta_resolution(self) -> float:
        """Radians per count."""
        return 1.0 / self.counts_per_rad

    def _counts(self, reading: Reading) -> Reading:
        obs = np.asarray(reading.obs, dtype=np.float64)
        x = round(float(obs[0]) * self.counts_per_m) / self.counts_per_m
        theta = round(float(obs[2]) * self.counts_per_rad) / self.counts_per_rad
        return Reading(reading.timestamp, np.array([x, np.nan, theta, np.nan]))

    def reset(self, state: np.ndarray | None = None) -> Reading:
        """Reset the plant; its first reading in counts."""
        return self._counts(self.plant.reset(state))

    def read(self) -> Reading:
        """The plant's reading in counts."""
        return self._counts(self.plant.read())

    def apply(self, force: float) -> float:
        """Passed to the plant."""
        return self.plant.apply(force)

    def stop(self) -> None:
        """Passed to the plant."""
        self.plant.stop()

    def close(self) -> None:
        """Passed to the plant."""
        self.plant.close()

    def __getattr__(self, name: str) -> Any:
        # the wrapped plant's extras (stats(), state) stay reachable
        if name == "plant":
            raise AttributeError(name)
        return getattr(self.plant, name)


def _c_array(name: str, values: np.ndarray) -> str:
    flat = ", ".join(f"{float(v):.9e}f" for v in np.asarray(values, dtype=np.float64).ravel())
    return f"static const float {name}[{np.asarray(values).size}] = {{{flat}}};"


def estimator_c_sources(estimator: FilteredDifference | KalmanEstimator) -> dict[str, str]:
    """C99 of ``estimator``: ``{cartpole_estimator.h: ..., cartpole_estimator.c: ...}``.

    The API (the state in a caller-owned struct; no statics, reentrant)::

        cartpole_estimator_state est;
        cartpole_estimator_reset(&est, x, theta);
        cartpole_estimator_update(&est, x, theta, last_force, state_out);  // state_out[4]

    A non-finite measurement keeps the prediction (Kalman) or the last estimate (difference)
    and returns 1; 0 otherwise.
    """
    guard = "CARTPOLE_ESTIMATOR_H"
    header = f"""/* Velocity estimator generated by cartpole-lab ({estimator.kind}). */
#ifndef {guard}
#define {guard}

#define CARTPOLE_ESTIMATOR_DT {estimator.dt!r}

typedef struct {{
    float s[4]; /* x, x_dot, theta, theta_dot */
}} cartpole_estimator_state;

void cartpole_estimator_reset(cartpole_estimator_state *est, float x, float theta);
int cartpole_estimator_update(cartpole_estimator_state *est, float x, float theta, float force,
                              float out[4]);

#endif /* {guard} */
"""
    if isinstance(estimator, KalmanEstimator):
        consts = "\n".join(
            [
                _c_array("EST_A", estimator.A),
                _c_array("EST_B", estimator.B),
                _c_array("EST_K", estimator.K),
            ]
        )
        body = """    float pred[4];
    int i, j;
    for (i = 0; i < 4; ++i) {
        float acc = EST_B[i] * force;
        for (j = 0; j < 4; ++j) {
            acc += EST_A[4 * i + j] * est->s[j];
        }
        pred[i] = acc;
    }
    if (!isfinite(x) || !isfinite(theta) || !isfinite(force)) {
        for (i = 0; i < 4; ++i) {
            est->s[i] = isfinite(pred[i]) ? pred[i] : 0.0f;
            out[i] = est->s[i];
        }
        return 1;
    }
    {
        const float ex = x - pred[0];
        const float et = theta - pred[2];
        for (i = 0; i < 4; ++i) {
            est->s[i] = pred[i] + EST_K[2 * i] * ex + EST_K[2 * i + 1] * et;
            out[i] = est->s[i];
        }
    }
    return 0;"""
    else:
        consts = (
            f"static const float EST_ALPHA = {estimator.alpha:.9e}f;\n"
            f"static const float EST_DT = {estimator.dt:.9e}f;"
        )
        body = """    int i;
    if (!isfinite(x) || !isfinite(theta)) {
        for (i = 0; i < 4; ++i) {
            out[i] = est->s[i];
        }
        return 1;
    }
    (void)force;
    est->s[1] += EST_ALPHA * ((x - est->s[0]) / EST_DT - est->s[1]);
    est->s[3] += EST_ALPHA * ((theta - est->s[2]) / EST_DT - est->s[3]);
    est->s[0] = x;
    est->s[2] = theta;
    for (i = 0; i < 4; ++i) {
        out[i] = est->s[i];
    }
    return 0;"""
    source = f"""/* Velocity estimator generated by cartpole-lab ({estimator.kind}). */
#include <math.h>
#include "{ESTIMATOR_HEADER}"

{consts}

void cartpole_estimator_reset(cartpole_estimator_state *est, float x, float theta)
{{
    est->s[0] = x;
    est->s[1] = 0.0f;
    est->s[2] = theta;
    est->s[3] = 0.0f;
}}

int cartpole_estimator_update(cartpole_estimator_state *est, float x, float theta, float force,
                              float out[4])
{{
{body}
}}
"""
    return {ESTIMATOR_HEADER: header, ESTIMATOR_SOURCE: source}


def write_estimator_c(directory: str | Path, estimator: FilteredDifference | KalmanEstimator) -> list[Path]:
    """Write :func:`estimator_c_sources` into ``directory`` (beside an exported policy); the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in estimator_c_sources(estimator).items():
        (directory / name).write_text(text)
        written.append(directory / name)
    return written
