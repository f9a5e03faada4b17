"""Issue 25's sysid targets: logs made as tests/sysid_fixture.py makes them, fitted by the CLI.

Plants the docs do not use: cart 0.9 kg, pole 0.13 kg, half-length 0.42 m, Coulomb cart friction
0.3; case ``A`` with the fixture's sensor noise and encoders and the applied force logged, case
``B`` with sensor noise 0.01 on every channel, a 40 ms actuator delay (2 steps at 50 Hz) and only
the command logged, as a serial rig writes it. Each fit starts from CartPole-v1's constants.

    python benchmarks/sysid_targets.py --seeds 0 1 2 --out /tmp/sysid-targets

prints one Markdown row per case and seed: the largest error of any parameter, the delay found,
whether ``sysid --strict`` passed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cartpole_lab.model import CartPoleParams
from tests.sysid_fixture import write_fixture

TRUE = CartPoleParams(cart_mass=0.9, pole_mass=0.13, pole_half_length=0.42, cart_friction=0.3)
CASES = {
    "A": ({"seconds": 20.0, "amplitude": 4.0}, "cart_mass,pole_mass,pole_half_length,cart_friction"),
    "B": (
        {"seconds": 20.0, "amplitude": 4.0, "delay": 2, "noise": 0.01, "log_applied": False},
        "cart_mass,pole_mass,pole_half_length,cart_friction,actuator_delay",
    ),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES))
    parser.add_argument("--out", type=Path, default=Path("/tmp/sysid-targets"))
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each log, s (20)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    print(
        "| case | seed | cart | pole | half-length | friction | delay | worst | trimmed chi² | strict | s |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for case in args.cases:
        kwargs, fit = CASES[case]
        kwargs = {**kwargs, "seconds": args.seconds}
        for seed in args.seeds:
            name = f"{case}-seed{seed}" + ("" if args.seconds == 20.0 else f"-{args.seconds:g}s")
            log = write_fixture(args.out / f"{name}.csv", TRUE, seed=seed, **kwargs)
            cmd = [
                sys.executable,
                "-m",
                "cartpole_lab.cli",
                "sysid",
                str(log),
                "--fit",
                fit,
                "--json",
                "--strict",
            ]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            took = time.perf_counter() - t0
            out = json.loads(proc.stdout)
            errors = {
                name: 100 * (e["value"] - getattr(TRUE, name)) / getattr(TRUE, name)
                for name, e in out["estimates"].items()
                if name != "actuator_delay"
            }
            delay = out["estimates"].get("actuator_delay", {}).get("value")
            cells = [
                f"{errors[n]:+.2f} %" for n in ("cart_mass", "pole_mass", "pole_half_length", "cart_friction")
            ]
            delay_text = "-" if delay is None else f"{1e3 * delay:.0f} ms"
            worst = max(abs(v) for v in errors.values())
            chi2 = f"{out['residuals']['chi2_trimmed']:.2f}"
            row = [
                case,
                str(seed),
                *cells,
                delay_text,
                f"{worst:.2f} %",
                chi2,
                str(proc.returncode),
                f"{took:.0f}",
            ]
            print("| " + " | ".join(row) + " |", flush=True)
            for problem in out["problems"]:
                print(f"|  |  | {problem} |", flush=True)


if __name__ == "__main__":
    main()
