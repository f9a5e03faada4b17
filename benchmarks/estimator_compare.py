"""Which velocity estimator balances better from 1 mm / 0.1 degree encoders (issue 25, deliverable 5).

The LQR designed on CartPole-v1's constants balances the simulated plant for 30 s at 50 Hz in the
loop (``run_loop``, simulated clock), the plant's positions reported in whole counts
(``EncoderPlant``, 1000 counts/m and 1800/pi counts/rad) and no velocities; a random force
disturbance (``force_noise``) keeps the pole moving. Per estimator and seed: the RMS of the *true*
pole angle, cart position and command over the run, and the steps balanced.

    python benchmarks/estimator_compare.py --seeds 0 1 2 3 4
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cartpole_lab import load_policy
from cartpole_lab.model import CartPoleParams
from cartpole_lab.rig import SimulatedPlant, run_loop
from cartpole_lab.rig.estimation import EncoderPlant, FilteredDifference, KalmanEstimator

COUNTS = (1000.0, 1800.0 / math.pi)


def run(kind: str, seed: int, seconds: float, force_noise: float, rate: float) -> dict[str, float]:
    nominal = CartPoleParams(dt=1.0 / rate)
    sim = SimulatedPlant(nominal, {"force_noise": force_noise}, seed=seed)
    plant = EncoderPlant(sim, *COUNTS) if kind != "exact" else sim
    estimator = None
    if kind == "kalman":
        estimator = KalmanEstimator(nominal, 1 / COUNTS[0], 1 / COUNTS[1], force_std=max(force_noise, 0.1))
    elif kind.startswith("diff"):
        cutoff = float(kind.split("@")[1]) if "@" in kind else math.inf
        estimator = FilteredDifference(nominal.dt, cutoff)
    true: list[np.ndarray] = []
    forces: list[float] = []

    def record(k: int, obs: np.ndarray, force: float) -> None:
        true.append(sim.state)
        forces.append(force)

    policy = load_policy("lqr", params=nominal, action="continuous")
    result = run_loop(
        policy, plant, rate, seconds, realtime=False, estimator=estimator, on_step=record, max_overruns=10**9
    )
    states = np.asarray(true)
    return {
        "theta_rms_mrad": 1e3 * float(np.sqrt(np.mean(states[:, 2] ** 2))),
        "x_rms_mm": 1e3 * float(np.sqrt(np.mean(states[:, 0] ** 2))),
        "force_rms": float(np.sqrt(np.mean(np.square(forces)))),
        "force_step_rms": float(np.sqrt(np.mean(np.diff(forces) ** 2))),
        "steps": result.steps,
        "fault": result.fault is not None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--force-noise", type=float, default=2.0)
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument(
        "--kinds", nargs="+", default=["exact", "kalman", "diff@5", "diff@10", "diff@20", "diff"]
    )
    args = parser.parse_args()
    print(
        f"rate {args.rate:g} Hz, {args.seconds:g} s, force_noise {args.force_noise:g} N, seeds {args.seeds}"
    )
    print("| estimator | theta RMS, mrad | x RMS, mm | F RMS, N | F step-to-step RMS, N | steps | faults |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for kind in args.kinds:
        rows = [run(kind, s, args.seconds, args.force_noise, args.rate) for s in args.seeds]
        mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
        print(
            f"| {kind} | {mean['theta_rms_mrad']:.2f} | {mean['x_rms_mm']:.1f} | {mean['force_rms']:.2f} | "
            f"{mean['force_step_rms']:.2f} | {mean['steps']:.0f} | {sum(r['fault'] for r in rows)} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
