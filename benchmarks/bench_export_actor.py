"""How far the exported C and ONNX actors are from SB3's deterministic action: max |force gap|, N.

SAC, TD3 and PPO trained 300 steps on balance-continuous (``tests/actor_models.py``), as trained
and with the mean layer spread over the bounds (``spread`` of ``tests/test_export_actor.py``), on
10,000 random states. Needs the ``peers`` and ``export`` extras and a C compiler::

    python benchmarks/bench_export_actor.py     # from the repository root
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cartpole_lab import load_policy
from cartpole_lab.export import OnnxPolicy, export_policy, load_compiled
from tests.actor_models import save_model, sb3_model
from tests.test_export_actor import random_states, sb3_forces, spread


def main() -> None:
    """Print one line per actor and form."""
    root = Path(tempfile.mkdtemp())
    states = random_states(1)
    for algo in ("SAC", "TD3", "PPO"):
        path = save_model(sb3_model(algo), algo, root / algo)
        for label, policy in (("trained", load_policy(path)), ("spread", spread(load_policy(path), states))):
            out = root / f"{algo}-{label}"
            export_policy(policy, "c", out / "c")
            (onnx,) = export_policy(policy, "onnx", out / "onnx")
            expected = sb3_forces(policy, states)
            c_gap = np.max(np.abs(load_compiled(out / "c").act_sequence(states) - expected))
            onnx_gap = np.max(np.abs(OnnxPolicy(onnx).act_batch(states) - expected))
            print(
                f"{algo} {label}: force std {np.std(expected):.3f} N, max |C - SB3| {c_gap:.2e} N, "
                f"max |ONNX - SB3| {onnx_gap:.2e} N"
            )


if __name__ == "__main__":
    main()
