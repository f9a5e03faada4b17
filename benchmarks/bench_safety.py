"""Cost of a safety filter per control step, against the 20 ms period of the 50 Hz loop.

One loop (N = 1, the rig's case) on the balance task's short track (|x| <= 1 m): a policy that
proposes a uniformly random force (continuous) or action (discrete), pushing at the track's end
half of the time, so that the filter intervenes often (the costly path); the true nonlinear model
is stepped with the filtered force. For each filter: the time per step, wall clock
(``perf_counter``) and the thread's CPU time (``thread_time``: what the filter itself costs when
other processes share the cores), median and p95 over the steps, the intervention rate and the
violations (which must be 0).

Run: ``python benchmarks/bench_safety.py [STEPS]`` (prints a Markdown section).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from _timing import machine

from cartpole_lab.model import CartPoleParams, step
from cartpole_lab.safety import BarrierSafetyFilter, PredictiveSafetyFilter, SafetyLimits


def measure(kind: type, forces: tuple[float, ...] | None, steps: int, seed: int = 0) -> dict[str, float]:
    """Timings (ms) and counts of ``steps`` filtered steps of one loop."""
    params, limits = CartPoleParams(), SafetyLimits(x_max=1.0)
    flt = kind(params, limits, forces=forces)
    rng = np.random.default_rng(seed)
    state = rng.uniform(-0.05, 0.05, 4)
    flt.reset(1)
    wall, cpu = [], []
    interventions = violations = 0
    for _ in range(steps):
        if forces is None:
            proposal = rng.uniform(-10.0, 10.0)
        else:
            proposal = float(rng.choice(forces))
        if rng.random() < 0.5:
            proposal = 10.0
        w0, c0 = time.perf_counter(), time.thread_time()
        out = flt.filter_batch(state[None], np.array([proposal]))
        cpu.append((time.thread_time() - c0) * 1e3)
        wall.append((time.perf_counter() - w0) * 1e3)
        interventions += int(out.intervened[0])
        state = step(state, out.forces[0], params)
        if abs(state[0]) > limits.x_max or abs(state[2]) > (limits.theta_max or np.inf):
            violations += 1
            state = rng.uniform(-0.05, 0.05, 4)
            flt.reset(1)
    return {
        "wall_median": float(np.median(wall)),
        "wall_p95": float(np.percentile(wall, 95)),
        "cpu_median": float(np.median(cpu)),
        "cpu_p95": float(np.percentile(cpu, 95)),
        "interventions": interventions / steps,
        "violations": violations,
    }


def main() -> None:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 3000
    print(f"## Safety filter time per step ({steps} steps, one loop; {machine()})\n")
    columns = ("wall median ms", "wall p95 ms", "CPU median ms", "CPU p95 ms", "interventions", "violations")
    print("| filter | actions | " + " | ".join(columns) + " |")
    print("|---|---|---|---|---|---|---|---|")
    for kind in (PredictiveSafetyFilter, BarrierSafetyFilter):
        for forces in (None, (-10.0, 10.0)):
            r = measure(kind, forces, steps)
            actions = "continuous" if forces is None else "discrete"
            print(
                f"| {kind.name} | {actions} | {r['wall_median']:.3f} | "
                f"{r['wall_p95']:.3f} | {r['cpu_median']:.3f} | {r['cpu_p95']:.3f} | "
                f"{r['interventions']:.2f} | {r['violations']} |"
            )
    print("\nThe 50 Hz loop's period is 20 ms; the target is p95 <= 2 ms.")


if __name__ == "__main__":
    main()
