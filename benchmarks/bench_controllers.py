"""Controllers: time per control step beside the 20 ms budget at 50 Hz, and batched throughput.

MPC solves a nonlinear program at every step, so its time is measured call by call over closed-loop
episodes on the model (median, 95th percentile, max, deadline misses at 50 Hz), IPOPT and the
real-time iteration (``solver="sqp-rti"``) side by side: their episodes alternate from the same
starts, so both see the same load of the shared machine. The explicit laws are timed per call.

Run: ``python benchmarks/bench_controllers.py [--quick]`` (prints a Markdown section for RESULTS.md).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import casadi
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, machine

from cartpole_lab.controllers import (
    CascadedPIDController,
    EnergySwingUpController,
    LQRController,
    MPCController,
)
from cartpole_lab.controllers.mpc import MPC_SWINGUP_OPTIONS
from cartpole_lab.model import CartPoleParams, step

BUDGET = 0.020  # s: one step at 50 Hz


def mpc_step_times(
    controller: MPCController, starts: np.ndarray, steps: int, params: CartPoleParams
) -> np.ndarray:
    """Seconds of each ``controller.force`` call along closed-loop episodes on the model."""
    times = []
    for s0 in starts:
        controller.reset(1)
        s = s0.copy()
        for _ in range(steps):
            t0 = time.perf_counter()
            u = controller.force(s)
            times.append(time.perf_counter() - t0)
            s = step(s, u, params)
    return np.asarray(times)


def side_by_side(
    options: dict, starts: np.ndarray, steps: int, params: CartPoleParams
) -> dict[str, np.ndarray]:
    """Step times of IPOPT and of the real-time iteration, their episodes alternating."""
    ctrls = {s: MPCController(params, solver=s, **options) for s in ("ipopt", "sqp-rti")}
    times: dict[str, list[np.ndarray]] = {s: [] for s in ctrls}
    for s0 in starts:
        for solver, ctrl in ctrls.items():
            times[solver].append(mpc_step_times(ctrl, s0[None, :], steps, params))
    return {s: np.concatenate(t) for s, t in times.items()}


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    params = CartPoleParams()
    rng = np.random.default_rng(0)
    balance = rng.uniform(-0.05, 0.05, size=(2 if quick else 5, 4))
    hanging = rng.uniform(-0.05, 0.05, size=(1 if quick else 2, 4))
    hanging[:, 2] += np.pi
    obs1 = np.array([0.01, -0.02, 0.03, 0.01])
    big = rng.uniform(-0.05, 0.05, size=(10_000, 4))

    rows = []
    mpc_rows = []
    ratios = []
    for label, options, starts, steps in (
        ("`mpc` (balance, horizon 30)", {}, balance, 250),
        ("`mpc-swingup` (horizon 60)", MPC_SWINGUP_OPTIONS, hanging, 250),
    ):
        by_solver = side_by_side(options, starts, steps, params)
        for solver, t in by_solver.items():
            name = (
                label
                if solver == "ipopt"
                else label.replace("` (", "-rti` (").replace("`mpc-swingup`", "`mpc-swingup-rti`")
            )
            mpc_rows.append(
                (
                    f"{name}, {solver}",
                    len(t),
                    np.median(t),
                    np.percentile(t, 95),
                    t.max(),
                    int(np.sum(t > BUDGET)),
                )
            )
        ipopt, rti = by_solver["ipopt"], by_solver["sqp-rti"]
        ratios.append(
            (label, np.median(ipopt) / np.median(rti), np.percentile(ipopt, 95) / np.percentile(rti, 95))
        )

    for label, ctrl in (
        ("`lqr`", LQRController(params)),
        ("`pid`", CascadedPIDController(params)),
        ("`energy-lqr`", EnergySwingUpController(params)),
    ):
        ctrl.reset(1)
        t1 = best_time(lambda c=ctrl: c.force(obs1), 5_000)
        ctrl.reset(len(big))
        tn = best_time(lambda c=ctrl: c.force_batch(big), 50)
        rows.append((label, t1, len(big) / tn))

    print("## Controllers\n")
    print(f"Command: `python benchmarks/bench_controllers.py{' --quick' if quick else ''}`  ")
    print(f"Machine: {machine()}, casadi {casadi.__version__}\n")
    print(
        "MPC time per control step (`controller.force`, warm-started, closed loop on the model), "
        "IPOPT and the SQP real-time iteration side by side in one run (alternating episodes); "
        "budget 20 ms at 50 Hz:\n"
    )
    print("| controller, solver | steps timed | median | p95 | max | misses at 50 Hz (> 20 ms) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for label, n, med, p95, mx, misses in mpc_rows:
        print(
            f"| {label} | {n} | {1e3 * med:.3f} ms | {1e3 * p95:.3f} ms | {1e3 * mx:.2f} ms | "
            f"{misses} ({100 * misses / n:.1f}%) |"
        )
    print()
    for label, r_med, r_p95 in ratios:
        print(
            f"- {label}: the real-time iteration is {r_med:.1f}x faster than IPOPT at the median, "
            f"{r_p95:.1f}x at p95."
        )
    print("\nExplicit control laws (best of 5):\n")
    print("| controller | one observation | ratio to the 20 ms budget | batched N = 10,000, observations/s |")
    print("| --- | ---: | ---: | ---: |")
    for label, t1, rate in rows:
        print(f"| {label} | {1e6 * t1:.1f} us | {t1 / BUDGET:.5f} | {rate:,.0f} |")
    med_mpc = mpc_rows[0][2]
    lqr_t1 = rows[0][1]
    print(f"\nMPC (balance) median step / LQR step: {med_mpc / lqr_t1:,.0f}x.")


if __name__ == "__main__":
    main()
