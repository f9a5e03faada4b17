"""The fixed-rate control loop: read, act, command, on a schedule, with timing and a CSV log.

Step ``k`` is scheduled at ``k / rate_hz`` seconds from the loop's start. It reads the plant's
observation, asks the policy, adds the excitation, sends the command, and logs one row. With
``realtime=True`` the loop sleeps until each step's scheduled time on the wall clock
(``time.perf_counter``); with ``realtime=False`` the schedule runs on a simulated clock: a step
starts at its scheduled time or when the previous one ended, whichever is later, and takes as
long as the loop's *own computation* really took (below), so deadline misses and jitter are
measured without sleeping.

A step *misses its deadline* when its work ends after the next step's scheduled start; its
*jitter* is how late its command went out (after the read and the policy). In real time the
work is everything the step does on the wall clock (the read, the estimator, the policy, the
guard, the command). In simulated time it is the loop's own computation only: the CPU time
of the loop's thread (``compute_clock``, :func:`time.thread_time`) from the end of the read to
the command going out (the estimator, the policy, the excitation and the guard, e.g. a safety
filter). The plant's read and command are not counted there: a simulated plant's physics and a
lock-step rig's link take no simulated time (the rig waits for the command); and CPU time does
not count the time other processes of a loaded machine take. So a loaded machine or a slow link
cannot make a simulated loop miss a deadline, and a policy whose computation is longer than the
period does (``docs/loop.md``). The loop fails
safe on a fault (the plant stops answering, the policy overruns ``max_overruns`` steps in a
row, the cart beyond ``track_limit``): it calls the plant's
:meth:`~cartpole_lab.rig.plant.Plant.stop` (zero force), keeps the log, and returns a
result whose ``fault`` says what happened. A simulated plant must step exactly one period:
its ``dt`` must equal ``1 / rate_hz`` (else ``ValueError``).
"""

from __future__ import annotations

import csv
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.controllers.base import wrap_angle
from cartpole_lab.errors import ConfigError
from cartpole_lab.rig.estimation import StateEstimator
from cartpole_lab.rig.excitation import Excitation
from cartpole_lab.rig.plant import Plant, PlantError

logger = logging.getLogger(__name__)

LOG_COLUMNS: tuple[str, ...] = (
    "step",
    "t_s",
    "x_m",
    "x_dot_m_s",
    "theta_rad",
    "theta_dot_rad_s",
    "force_cmd_N",
    "force_applied_N",
    "excitation_N",
    "compute_ms",
    "deadline_miss",
    "t_sched_s",
    "lateness_ms",
    "step_ms",
)
"""Columns of the loop's CSV log (the first eleven are fixed; see ``docs/hardware.md``)."""

BALANCE_THETA = 12 * 2 * math.pi / 360
"""Angle bound of the balance task's reward (CartPole-v1's 12 degrees), rad."""

SPIN_S = 0.0005
"""The last stretch before a step's scheduled time that the real-time loop busy-waits, s.

``time.sleep`` wakes up late by the scheduler's granularity (tens of microseconds idle, a
millisecond or more on a loaded machine); sleeping to ``SPIN_S`` before the deadline and spinning
the rest starts steps on time at 500 Hz and more, at the cost of that much CPU per step."""

RATE_CHECK_STEPS = 25
"""Steps over which the plant's timestamps are compared with the loop's period."""


@dataclass
class LoopResult:
    """Statistics of one run of :func:`run_loop` (times in ms)."""

    steps: int
    rate_hz: float
    realtime: bool
    deadline_misses: int
    jitter_p50_ms: float
    jitter_p99_ms: float
    compute_p50_ms: float
    compute_p99_ms: float
    step_max_ms: float
    episode_return: float
    fault: str | None = None
    log: str | None = None
    final_obs: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """JSON-friendly ``dict`` (``return``: the steps inside CartPole-v1's bounds, angle wrapped)."""
        return {
            "steps": self.steps,
            "rate_hz": self.rate_hz,
            "realtime": self.realtime,
            "deadline_misses": self.deadline_misses,
            "jitter_p50_ms": self.jitter_p50_ms,
            "jitter_p99_ms": self.jitter_p99_ms,
            "compute_p50_ms": self.compute_p50_ms,
            "compute_p99_ms": self.compute_p99_ms,
            "step_max_ms": self.step_max_ms,
            "return": self.episode_return,
            "fault": self.fault,
            "log": self.log,
            "final_obs": self.final_obs,
        }


def action_to_force(action: Any, forces: tuple[float, ...]) -> float:
    """The force, N, of a policy's output: a discrete index into ``forces`` or a force itself."""
    if isinstance(action, (int, np.integer)):
        return float(forces[int(action)])
    return float(np.asarray(action, dtype=np.float64).reshape(-1)[0])


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else 0.0


def run_loop(
    policy: Any,
    plant: Plant,
    rate_hz: float,
    seconds: float,
    *,
    log: str | Path | None = None,
    realtime: bool = True,
    excitation: Excitation | None = None,
    forces: tuple[float, ...] = (-10.0, 10.0),
    initial_state: np.ndarray | None = None,
    track_limit: float = 2.4,
    max_overruns: int = 5,
    guard: Callable[[np.ndarray, float], tuple[float, str | None]] | None = None,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
    estimator: StateEstimator | None = None,
    spin: float = SPIN_S,
    on_step: Callable[[int, np.ndarray, float], None] | None = None,
    compute_clock: Callable[[], float] = time.thread_time,
) -> LoopResult:
    """Run ``policy`` on ``plant`` at ``rate_hz`` for ``seconds``.

    Parameters
    ----------
    policy : Policy
        ``act(obs)`` returns a force (continuous policies) or an index into ``forces``; it is
        ``reset(1)`` first when it has a ``reset``.
    plant : Plant
        A :class:`~cartpole_lab.rig.plant.SimulatedPlant` (its ``dt`` must be ``1 / rate_hz``),
        a :class:`~cartpole_lab.rig.serial_plant.SerialPlant`, or any :class:`Plant`.
    rate_hz, seconds : float
        The loop's rate and duration (``round(seconds * rate_hz)`` steps).
    log : str or Path, optional
        CSV log (:data:`LOG_COLUMNS`); rows are written as the loop runs and kept on a fault.
    realtime : bool
        Sleep to the wall-clock schedule (``True``), or run the schedule on a simulated clock.
    excitation : callable, optional
        ``excitation(step, t) -> N`` added to the policy's force (``force_cmd_N`` is the sum).
    forces : tuple of float
        The forces of a discrete policy's actions.
    initial_state : array, optional
        Passed to ``plant.reset``.
    track_limit : float
        A reported ``|x|`` beyond this (m) is a fault.
    max_overruns : int
        This many deadline misses in a row is a fault.
    guard : callable, optional
        ``guard(obs, force) -> (force, fault)``: the command after a safety envelope
        (:meth:`cartpole_lab.safety.envelope.Envelope.guard`); a fault stops the loop.
    estimator : StateEstimator, optional
        Run on the measured ``x`` and ``theta`` (and the force applied over the last period)
        at every step; the policy acts on its estimate (:mod:`cartpole_lab.rig.estimation`).
        Required where the plant does not measure velocities
        (:class:`~cartpole_lab.rig.estimation.EncoderPlant`). The log then holds the measured
        positions and the estimated velocities.
    spin : float
        Real time: busy-wait the last ``spin`` seconds before each step (:data:`SPIN_S`; only
        on the real clock: with a ``clock`` or ``sleep`` of the caller's the loop only sleeps).
    on_step : callable, optional
        ``on_step(k, obs, force)`` after each step (a live view); not timed as the step's work.
    compute_clock : callable
        Simulated time: the clock of the loop's own computation (the thread's CPU time).

    A plant whose timestamps advance by a different period than the loop's (a rig running at
    another rate) is a fault after :data:`RATE_CHECK_STEPS` steps (in real time, and on the
    simulated clock for plants without a ``dt``: rigs).
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"rate_hz: expected a positive rate, got {rate_hz!r}")
    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"seconds: expected a positive duration, got {seconds!r}")
    if not (math.isfinite(spin) and spin >= 0):
        raise ConfigError(f"spin: expected a non-negative number of seconds, got {spin!r}")
    if clock is not time.perf_counter or sleep is not time.sleep:
        spin = 0.0  # a caller's clock may advance only when slept on: spinning on it never ends
    period = 1.0 / rate_hz
    dt = getattr(plant, "dt", None)
    if dt is not None and abs(dt - period) > 1e-9 * period:
        raise ConfigError(
            f"the simulated plant steps dt = {dt:g} s but the loop's period is {period:g} s "
            f"(rate {rate_hz:g} Hz): make params.dt = 1 / rate"
        )
    if getattr(plant, "realtime", False) and not realtime:
        raise ConfigError("the plant runs on the wall clock (realtime=True): run the loop in real time too")
    n_steps = max(1, round(seconds * rate_hz))
    # a simulated plant on the simulated clock keeps no time of its own to compare
    check_rate = realtime or dt is None
    handle = open(log, "w", newline="") if log is not None else None
    writer = csv.writer(handle) if handle is not None else None
    if writer is not None:
        writer.writerow(LOG_COLUMNS)
    lateness: list[float] = []
    compute: list[float] = []
    step_ms: list[float] = []
    misses = consecutive = 0
    episode_return = 0.0
    fault: str | None = None
    obs = np.full(4, np.nan)
    seen = obs
    steps_done = 0
    try:
        if hasattr(policy, "reset"):
            policy.reset(1)
        try:
            reading = plant.reset(initial_state)
        except PlantError as exc:
            fault = f"plant failed at reset: {exc}"
            reading = None
        t_first = reading.timestamp if reading is not None else 0.0
        stamps: list[float] = []
        last_applied = 0.0
        start_wall = clock()
        sim_end = 0.0
        for k in range(n_steps if reading is not None else 0):
            scheduled = k * period
            if realtime:
                target = start_wall + scheduled
                wait = target - clock() - spin
                if wait > 0:
                    sleep(wait)
                while spin and clock() < target:
                    pass
                began = clock()
                start = began - start_wall
            else:
                began = clock()
                start = max(scheduled, sim_end)
            try:
                if k > 0:
                    reading = plant.read()
                assert reading is not None  # the loop runs only after a successful reset
                own_start = compute_clock()  # simulated time: the loop's own computation starts here
                obs = np.asarray(reading.obs, dtype=np.float64)
                if estimator is not None:
                    if not (math.isfinite(obs[0]) and math.isfinite(obs[2])):
                        fault = f"step {k}: the plant reported a non-finite position {obs.tolist()}"
                        break
                    if k == 0:
                        est = estimator.reset(float(obs[0]), float(obs[2]))
                    else:
                        est = estimator.update(float(obs[0]), float(obs[2]), last_applied)
                    seen = np.asarray(est, dtype=np.float64)
                    obs = np.array([obs[0], seen[1], obs[2], seen[3]])  # logged: measured and estimated
                else:
                    seen = obs
                if not np.all(np.isfinite(obs)):
                    hint = "" if estimator is not None else " (no velocities measured? use an estimator)"
                    fault = f"step {k}: the plant reported a non-finite state {obs.tolist()}{hint}"
                    break
                stamps.append(reading.timestamp)
                if len(stamps) == RATE_CHECK_STEPS and check_rate:
                    advance = float(np.median(np.diff(stamps)))
                    if advance > 0 and not (0.5 * period <= advance <= 2.0 * period):
                        fault = (
                            f"step {k}: the plant's readings advance {advance:g} s per step but the loop's "
                            f"period is {period:g} s ({rate_hz:g} Hz): a rig running at another rate?"
                        )
                        break
                if abs(obs[0]) > track_limit:
                    fault = (
                        f"step {k}: cart at x = {obs[0]:.3f} m, beyond the track (|x| <= {track_limit:g} m)"
                    )
                    break
                c0 = clock()
                force = action_to_force(policy.act(seen), forces)
                c1 = clock()
                exc_force = float(excitation(k, scheduled)) if excitation is not None else 0.0
                command = force + exc_force
                if guard is not None:
                    command, stop = guard(obs, command)
                    if stop is not None:
                        fault = f"step {k}: {stop}"
                        break
                sent = clock()  # jitter: when the command goes out, not when the step began
                own = compute_clock() - own_start  # read done to command out: estimator, policy, guard
                applied = plant.apply(command)
                last_applied = float(applied)
            except PlantError as exc:
                fault = f"step {k}: plant failed: {exc}"
                break
            done = clock()
            work = done - began
            end = (done - start_wall) if realtime else start + own
            sim_end = end
            miss = end > scheduled + period
            misses += miss
            consecutive = consecutive + 1 if miss else 0
            lateness.append(((sent - start_wall if realtime else start + own) - scheduled) * 1e3)
            compute.append((c1 - c0) * 1e3)
            step_ms.append(work * 1e3)
            if abs(obs[0]) <= 2.4 and abs(wrap_angle(obs[2])) <= BALANCE_THETA:
                episode_return += 1.0
            steps_done = k + 1
            if writer is not None:
                writer.writerow(
                    (
                        k,
                        f"{reading.timestamp - t_first:.6f}",
                        *(repr(float(v)) for v in obs),
                        repr(command),
                        repr(float(applied)),
                        repr(exc_force),
                        f"{compute[-1]:.4f}",
                        int(miss),
                        f"{scheduled:.6f}",
                        f"{lateness[-1]:.4f}",
                        f"{step_ms[-1]:.4f}",
                    )
                )
                if k % 50 == 49 and handle is not None:
                    handle.flush()  # a crash keeps all but the last rows
            if on_step is not None:
                on_step(k, obs, command)
            if consecutive >= max_overruns:
                fault = f"step {k}: {consecutive} deadline misses in a row (period {period * 1e3:g} ms)"
                break
    finally:
        try:
            plant.stop()
        except PlantError as exc:  # the link may be what failed
            logger.warning("could not send the zero force: %s", exc)
        if handle is not None:
            handle.close()
    if fault is not None:
        logger.info("loop stopped, zero force sent: %s", fault)
    return LoopResult(
        steps=steps_done,
        rate_hz=float(rate_hz),
        realtime=realtime,
        deadline_misses=misses,
        jitter_p50_ms=_percentile(lateness, 50),
        jitter_p99_ms=_percentile(lateness, 99),
        compute_p50_ms=_percentile(compute, 50),
        compute_p99_ms=_percentile(compute, 99),
        step_max_ms=max(step_ms, default=0.0),
        episode_return=episode_return,
        fault=fault,
        log=None if log is None else str(log),
        final_obs=[float(v) for v in obs],
    )
