"""The fixed-rate loop's deadline misses at 200 / 500 / 1000 Hz: Python policy vs exported C (issue 25).

Each run: ``cartpole-lab loop lqr --plant sim --rate R --seconds S --json --max-overruns 1000000``
in real time (sleeping to the schedule, busy-waiting the last ``--spin`` ms), with the policy in
Python or, with ``--native``, as the exported C compiled at run time and called through ctypes.
Also the per-step work with no sleeping (``--no-realtime``): the loop's compute ceiling.

    python benchmarks/loop_rates.py --seconds 10

Run it on an idle machine for the rig's numbers; on a loaded one the misses measure the
scheduler (a process runnable beside many others waits for a CPU for milliseconds).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys


def loop(rate: float, seconds: float, native: bool, spin_ms: float, realtime: bool = True) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "cartpole_lab.cli",
        "loop",
        "lqr",
        "--rate",
        str(rate),
        "--seconds",
        str(seconds),
    ]
    cmd += ["--json", "--max-overruns", "1000000", "--spin", str(spin_ms)]
    cmd += ["--native"] if native else []
    cmd += [] if realtime else ["--no-realtime"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if not proc.stdout.strip():
        raise SystemExit(f"{' '.join(cmd)} printed nothing: {proc.stderr.strip()}")
    return json.loads(proc.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[200.0, 500.0, 1000.0])
    parser.add_argument("--spins", type=float, nargs="+", default=[0.0, 0.5])
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print("| rate, Hz | policy | spin, ms | steps | misses | miss % | jitter p50 / p99, ms | step max, ms |")
    print("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for rate in args.rates:
        for native in (False, True):
            for spin in args.spins:
                if spin > 1e3 / rate:
                    continue
                d = loop(rate, args.seconds, native, spin)
                print(
                    f"| {rate:g} | {'C (ctypes)' if native else 'Python'} | {spin:g} | {d['steps']} | "
                    f"{d['deadline_misses']} | {100 * d['deadline_misses'] / max(d['steps'], 1):.2f} | "
                    f"{d['jitter_p50_ms']:.3f} / {d['jitter_p99_ms']:.3f} | {d['step_max_ms']:.3f} |",
                    flush=True,
                )
    for native in (False, True):
        d = loop(1000.0, args.seconds, native, 0.0, realtime=False)
        per_step = d["compute_p50_ms"]
        print(
            f"no-realtime, {'C' if native else 'Python'} policy: compute p50 {per_step:.4f} ms, "
            f"p99 {d['compute_p99_ms']:.4f} ms; step max {d['step_max_ms']:.3f} ms"
        )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
