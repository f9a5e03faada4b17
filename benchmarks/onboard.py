"""Policies on board: every exported policy on a simulated Arduino Uno (ATmega328P, 16 MHz, simavr).

For each policy and weight format (float; int8 and q15 for the networks) the script builds the
on-board firmware (``firmware/onboard``: the policy and the float cart-pole model on the chip,
``avr-gcc -Os``), runs it cycle-accurately in simavr from ``--episodes`` CartPole-v1 start states,
decodes the state stream, and reports:

- flash and static RAM of the whole firmware and the policy's own flash (``avr-size``), and
  whether the policy fits the Uno beside the rig firmware (``cartpole_lab.export.check_fits``:
  19,968 B of flash, 1,280 B of RAM);
- cycles per policy call, median and worst over every call of the run, and the worst in ms at 16 MHz
  against the 20 ms period of 50 Hz;
- the return (steps balanced of 500) on board, the same policy on the Python model from the same
  start states, and on 100 more start states in Python (the integer laws in their numpy reference).

Run: ``PYTHONPATH=. python benchmarks/onboard.py [--episodes 5] [--json out.json]`` (prints a
Markdown section for RESULTS.md). Needs avr-gcc, avr-libc, simavr and libsimavr-dev. The small
networks are in ``benchmarks/onboard_models`` (``cartpole-lab train ddqn --seed 0 --env CartPole-v1
--hidden N,N``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import machine

from cartpole_lab.export import check_fits, export_sources
from cartpole_lab.export.quantize import quantize_mlp
from cartpole_lab.onboard import (
    PERIOD_S,
    build_harness,
    calibration_inputs,
    evaluate_onboard,
    initial_states,
    load_for_board,
    python_policy,
    rollout,
)

HERE = Path(__file__).parent
SMALL = HERE / "onboard_models"
# (label, policy, load_policy keywords, weight formats, episodes on board: None = --episodes)
CASES: tuple[tuple[str, str, dict, tuple[str, ...], int | None], ...] = (
    ("`lqr`", "lqr", {}, ("float",), None),
    ("`pid`", "pid", {}, ("float",), None),
    ("`models/ddqn-seed0` (last)", "models/ddqn-seed0", {}, ("float", "int8", "q15"), 3),
    ("`models/ddqn-seed0` (best)", "models/ddqn-seed0", {"checkpoint": "best"}, ("float", "int8", "q15"), 3),
    ("`models/ddqn-hc-seed0`", "models/ddqn-hc-seed0", {}, ("float", "int8", "q15"), 3),
    (
        "`models/beat-the-teacher-latency4`",
        "models/beat-the-teacher-latency4",
        {},
        ("float", "int8", "q15"),
        3,
    ),
    ("DDQN 4-32-32-2 (seed 0)", str(SMALL / "ddqn-h32-seed0"), {}, ("float", "int8", "q15"), None),
    (
        "DDQN 4-16-16-2 (seed 0)",
        str(SMALL / "ddqn-h16-seed0"),
        {"checkpoint": "best"},
        ("float", "int8", "q15"),
        None,
    ),
)
PYTHON_EPISODES = 100


def python_return(policy: str, load_kwargs: dict, variant: str, episodes: int, seed: int) -> float:
    """Mean return in Python from ``episodes`` other start states (the integer law's numpy reference)."""
    loaded, desc, plant = load_for_board(policy, **load_kwargs)
    qlaw = None
    if variant != "float":
        qlaw = quantize_mlp(desc["law"], variant, calibration_inputs(python_policy(loaded, desc), plant))
    actor = python_policy(loaded, desc, qlaw)
    if hasattr(actor, "reset"):
        actor.reset(episodes)
    return rollout(actor.act_batch, initial_states(episodes, seed), plant).mean_return


def fits_uno(policy: str, load_kwargs: dict, variant: str) -> str:
    """``yes`` / ``no (...)`` from the export's budget check."""
    loaded, desc, plant = load_for_board(policy, **load_kwargs)
    qlaw = None
    if variant != "float":
        _, qlaw = export_sources(
            desc, quantize=variant, calibration=calibration_inputs(python_policy(loaded, desc), plant)
        )
    try:
        check_fits(desc, "uno", qlaw)
    except ValueError as err:
        return "no: " + str(err).split(": ", 1)[1].split(" (")[0]
    return "yes"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=5, help="episodes on board per policy (default 5)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the start states (default 0)")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    ap.add_argument("--only", help="run the cases whose label contains this text")
    args = ap.parse_args()
    harness = build_harness()
    rows = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for label, policy, kwargs, variants, episodes in CASES:
            if args.only and args.only not in label:
                continue
            for variant in variants:
                n = episodes or args.episodes
                t0 = time.perf_counter()
                r = evaluate_onboard(
                    policy,
                    work_dir=Path(tmp) / f"{len(rows)}",
                    quantize=None if variant == "float" else variant,
                    episodes=n,
                    seed=args.seed,
                    harness=harness,
                    **kwargs,
                )
                row = {
                    "policy": label,
                    "variant": variant,
                    "sizes": list(r.sizes) if r.sizes else None,
                    "flash": r.flash,
                    "policy_flash": r.policy_flash,
                    "ram": r.ram,
                    "stack": r.stack,
                    "median_cycles": r.median_cycles,
                    "max_cycles": r.max_cycles,
                    "max_ms": r.max_ms,
                    "meets_period": r.meets_period,
                    "fits_uno": fits_uno(policy, kwargs, variant),
                    "episodes": n,
                    "board_lengths": r.board_lengths.tolist(),
                    "python_lengths": r.python_lengths.tolist(),
                    "python_100": python_return(policy, kwargs, variant, PYTHON_EPISODES, args.seed + 1),
                    "wall_s": time.perf_counter() - t0,
                }
                rows.append(row)
                print(f"{label} {variant}: {row}", file=sys.stderr, flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    print(table(rows, args, time.perf_counter() - started))
    return 0


def table(rows: list[dict], args: argparse.Namespace, wall: float) -> str:
    """The Markdown section."""
    period_ms = PERIOD_S * 1e3
    out = [
        "## Policies on board: a simulated Arduino Uno (ATmega328P, 16 MHz)",
        "",
        f"`PYTHONPATH=. python benchmarks/onboard.py --episodes {args.episodes} --seed {args.seed}` "
        f"({wall:.0f} s; {machine()}). The policy and the float cart-pole model both run on the chip "
        "in simavr (`firmware/onboard`); the host only reads the state stream. Cycles per policy call "
        f"over every call of the run, against the {period_ms:g} ms period of 50 Hz (320,000 cycles). "
        "Flash: the whole on-board firmware (`avr-size`: text + data) and the policy's own object; "
        "RAM: static (data + bss) + the stack's high-water mark (painted RAM, measured on board). "
        "*Fits the Uno*: the policy within the 19,968 B of flash and 1,280 B of RAM left beside the "
        "rig firmware (`cartpole-lab export --target avr`). Returns: "
        "steps balanced of 500, on board and in Python from the same start states, and in Python on "
        "100 others.",
        "",
        "| policy | weights | firmware flash | policy flash | RAM | cycles/call median | worst | worst ms "
        "| in 20 ms | fits the Uno | return on board | Python, same starts | Python, 100 starts |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- | --- | --- | ---: |",
    ]
    for r in rows:
        board = np.asarray(r["board_lengths"])
        py = np.asarray(r["python_lengths"])
        out.append(
            f"| {r['policy']} | {r['variant']} | {r['flash']:,} | {r['policy_flash']:,} | "
            f"{r['ram']:,} + {r['stack']:,} | "
            f"{r['median_cycles']:,.0f} | {r['max_cycles']:,} | {r['max_ms']:.2f} | "
            f"{'yes' if r['meets_period'] else 'no'} | {r['fits_uno']} | "
            f"{board.mean():.1f} ({r['episodes']} ep.) | {py.mean():.1f} | {r['python_100']:.1f} |"
        )
    return "\n".join(out)


if __name__ == "__main__":
    raise SystemExit(main())
