"""Exported policies: latency per action of the Python policy, numpy, onnxruntime and compiled C.

For each exportable policy, one observation at a time (what a control loop does):

- Python: the library's policy object (``load_policy(...).act(obs)``);
- numpy: the bare law from the exported JSON description (``-K s``, a matrix chain), one state;
- onnxruntime: the exported ONNX graph (networks only; one intra-op thread);
- C: the exported C99 compiled with ``cc -O2`` and called through ``ctypes`` (the ctypes call and
  the conversion of the observation dominate; the law itself is far cheaper).

Run: ``PYTHONPATH=. python benchmarks/bench_export.py`` (prints a Markdown section for RESULTS.md).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, machine

from cartpole_lab import load_policy
from cartpole_lab.export import describe_policy, export_policy, find_compiler, load_compiled

CASES = (
    ("`lqr` (continuous)", "lqr", {"action": "continuous"}),
    ("`pid` (continuous)", "pid", {"action": "continuous"}),
    ("`energy-lqr` (continuous)", "energy-lqr", {"action": "continuous"}),
    ("`models/hc-seed0` (linear)", "models/hc-seed0", {}),
    ("`models/ddqn-seed0` (MLP 4-64-64-2)", "models/ddqn-seed0", {}),
)
CALLS = 2000


def numpy_law(desc: dict):
    """The description's law as a few numpy operations on one state, or ``None`` (stateful laws)."""
    law = desc["law"]
    if law["type"] == "lqr":
        k = np.asarray(law["K"])
        f = law["force_mag"]
        return lambda s: float(np.clip(-(k @ s), -f, f))
    if law["type"] == "linear":
        w = np.asarray(law["W"])
        return lambda s: int(np.argmax(s @ w))
    if law["type"] == "mlp":
        layers = [(np.asarray(x["W"], np.float32), np.asarray(x["b"], np.float32)) for x in law["layers"]]

        def forward(s):
            h = s.astype(np.float32)
            for i, (w, b) in enumerate(layers):
                h = h @ w + b
                if i < len(layers) - 1:
                    h = np.maximum(h, 0.0)
            return int(np.argmax(h))

        return forward
    return None


def main() -> None:
    obs = np.array([0.01, -0.02, 0.03, 0.01])
    have_cc = find_compiler() is not None
    try:
        import onnxruntime  # noqa: F401

        from cartpole_lab.export import OnnxPolicy

        have_ort = True
    except ModuleNotFoundError:
        have_ort = False
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, name, kwargs in CASES:
            policy = load_policy(name, **kwargs)
            desc = describe_policy(policy)
            times = {"Python": best_time(lambda p=policy: p.act(obs), CALLS)}
            law = numpy_law(desc)
            if law is not None:
                times["numpy"] = best_time(lambda f=law: f(obs), CALLS)
            out = Path(tmp) / name.replace("/", "_")
            if have_ort and desc["law"]["type"] in ("linear", "mlp"):
                (path,) = export_policy(name, "onnx", out / "onnx", **kwargs)
                ort = OnnxPolicy(path)
                o32 = obs.astype(np.float32)[None, :]
                times["onnxruntime"] = best_time(lambda r=ort, o=o32: r.act(o), CALLS)
            if have_cc:
                export_policy(name, "c", out / "c", **kwargs)
                compiled = load_compiled(out / "c")
                times["C (ctypes)"] = best_time(lambda c=compiled: c.act(obs), CALLS)
            rows.append((label, times))
    cols = ("Python", "numpy", "onnxruntime", "C (ctypes)")
    print("## Exported policies: latency per action\n")
    print("Command: `PYTHONPATH=. python benchmarks/bench_export.py`  ")
    print(
        f"Machine: {machine()}. One observation per call, best of 5 repeats of {CALLS} calls; "
        "ratio = Python / C.\n"
    )
    print("| policy | " + " | ".join(f"{c} (us)" for c in cols) + " | Python / C |")
    print("| --- | " + " | ".join("---:" for _ in cols) + " | ---: |")
    for label, times in rows:
        cells = [f"{times[c] * 1e6:.2f}" if c in times else "–" for c in cols]
        ratio = f"{times['Python'] / times['C (ctypes)']:.1f}x" if "C (ctypes)" in times else "–"
        print(f"| {label} | " + " | ".join(cells) + f" | {ratio} |")


if __name__ == "__main__":
    main()
