"""The random draws of the environments, in one fixed layout shared by the single and the vector env.

Each (sub-)environment owns two generators:

- its Gymnasium generator ``np_random`` (seeded by ``reset(seed=...)``), from which every reset
  draws, in this order, the 4 components of the start state (uniform in ``[low, high]``, exactly
  as Gymnasium's CartPole does), then one uniform value per randomized parameter (in sorted
  name order) and, with ``randomize_latency``, one for the latency: ``4 + len(randomize)
  (+ 1)`` doubles, each one 64-bit output of the bit generator;
- a *noise key* (64 bits, from ``SeedSequence([seed, NOISE_STREAM])`` at a seeded reset, kept
  across episodes otherwise) and a counter of the noise rows used so far. Row ``k`` of the noise
  stream is a pure function of ``(key, k)``, :func:`noise_rows`: two 64-bit words from the
  SplitMix64 mixer (counter-based, so N sub-envs compute their rows in one vectorized call and a
  single env computes the very same numbers). A row holds standard normal variates for the
  sensor noise of ``x, x_dot, theta, theta_dot`` and for the force noise, a uniform in ``[0, 1)``
  (a random push happens when it is below the step's push probability) and the push's sign
  (+1 or -1), see :class:`NoiseRows`. Normal variates are drawn by inverse
  transform from 16 random bits through a table of the ``2**16`` Gaussian quantiles at
  ``(i + 1/2) / 2**16`` (so the tails are cut at about 4.3 standard deviations). Each step uses one
  row, and each reset one (for the sensor noise of the first observation).

Because a double is drawn as ``(raw >> 11) * 2**-53`` from one raw 64-bit output, the vector env
can fetch raw outputs in blocks (:func:`unit_doubles`) and still reproduce a single env's resets bit
for bit.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from scipy.special import ndtri

from cartpole_lab.envs.options import Effects

RESET_LOW, RESET_HIGH = -0.05, 0.05
"""Default bounds of the start state's uniform perturbation (Gymnasium's)."""

NOISE_STREAM = 0x6E6F697365
"""Second word of the noise generator's seed, so that it never equals ``np_random``'s stream."""

_TWO_POW_MINUS_53 = 1.0 / 9007199254740992.0


def unit_doubles(raw: np.ndarray) -> np.ndarray:
    """Doubles in ``[0, 1)`` from raw 64-bit outputs, as ``Generator.random`` makes them."""
    doubles: np.ndarray = (raw >> np.uint64(11)) * _TWO_POW_MINUS_53
    return doubles


def reset_draws(
    rng: np.random.Generator, effects: Effects, low: float, high: float
) -> tuple[np.ndarray, dict[str, float], int | None]:
    """Start-state perturbation ``(4,)``, randomized parameters and latency of one reset (single env).

    The latency is ``None`` unless ``effects.randomize_latency`` is set.
    """
    state = rng.uniform(low=low, high=high, size=(4,))
    drawn: dict[str, float] = {}
    if effects.randomize:
        bounds = np.array(list(effects.randomize.values()))
        values = rng.uniform(bounds[:, 0], bounds[:, 1])  # one draw per parameter, in order
        drawn = dict(zip(effects.randomize, values.tolist(), strict=True))
    latency = None
    if effects.randomize_latency is not None:
        latency = int(latency_from_unit(np.array([rng.random()]), effects.randomize_latency)[0])
    return state, drawn, latency


def latency_from_unit(u: np.ndarray, bounds: tuple[int, int]) -> np.ndarray:
    """Latencies uniform on the integers ``low..high`` from doubles ``u`` in ``[0, 1)``."""
    low, high = bounds
    latencies: np.ndarray = np.minimum(low + np.floor(u * (high - low + 1)).astype(np.int64), high)
    return latencies


NOISE_BLOCK = 64
"""Noise rows the vector env computes at once for all its sub-envs (every sub-env uses one row per
step, so their row counters are always equal)."""

SINGLE_NOISE_BLOCK = 1024
"""Noise rows a single env computes at once. Rows are a function of ``(key, row)`` only, so the
block sizes are free choices that change no number."""

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_NORMAL_TABLE = ndtri((np.arange(65536) + 0.5) / 65536.0)


def noise_key(seed: int | None) -> np.uint64:
    """The noise key of a (sub-)environment reset with ``seed`` (fresh entropy for ``None``)."""
    seq = np.random.SeedSequence(None if seed is None else [int(seed), NOISE_STREAM])
    key: np.uint64 = seq.generate_state(1, dtype=np.uint64)[0]
    return key


def _splitmix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    mixed: np.ndarray = z ^ (z >> np.uint64(31))
    return mixed


class NoiseRows(NamedTuple):
    """Noise rows of B row indices of M streams.

    ``sensor (B, M, 4)``, ``force (B, M)``, ``push_u (B, M)``, ``push_sign (B, M)``; the parts that
    the effects do not use are ``None``.
    """

    sensor: np.ndarray | None
    force: np.ndarray | None
    push_u: np.ndarray | None
    push_sign: np.ndarray | None


def noise_rows(keys: np.ndarray, counters: np.ndarray, effects: Effects) -> NoiseRows:
    """Noise rows ``counters`` (uint64 ``(B,)``) of the streams ``keys`` (uint64 ``(M,)``).

    Word 0 of a row gives the sensor noise (its four 16-bit chunks, low first); word 1 the force
    noise (bits 0-15), the push's sign (bit 16: negative when set) and the push uniform (bits
    32-63). Only the words that ``effects`` use are computed.
    """
    base = keys[None, :] + (counters[:, None] * np.uint64(2) + np.uint64(1)) * _GOLDEN
    b, m = base.shape
    sensor = force = push_u = push_sign = None
    if any(effects.sensor_noise):
        chunks = np.asarray(_splitmix(base), dtype="<u8").view("<u2").reshape(b, m, 4)
        sensor = np.take(_NORMAL_TABLE, chunks)
    random_pushes = effects.random_pushes is not None and effects.random_pushes.rate > 0
    if effects.force_noise > 0 or random_pushes:
        w1 = np.asarray(_splitmix(base + _GOLDEN), dtype="<u8")
        chunks = w1.view("<u2").reshape(b, m, 4)
        if effects.force_noise > 0:
            force = np.take(_NORMAL_TABLE, chunks[..., 0])
        if random_pushes:
            push_u = w1.view("<u4").reshape(b, m, 2)[..., 1] * (1.0 / 4294967296.0)
            push_sign = 1.0 - 2.0 * (chunks[..., 1] & np.uint16(1))
    return NoiseRows(sensor, force, push_u, push_sign)


def push_probability(effects: Effects, dt: Any) -> Any:
    """Probability that a step of length ``dt`` carries a random push (0 without random pushes)."""
    rp = effects.random_pushes
    if rp is None or rp.rate <= 0 or rp.magnitude <= 0:
        return np.zeros(np.shape(dt)) if np.ndim(dt) else 0.0
    return -np.expm1(-rp.rate * np.asarray(dt, dtype=np.float64))
