"""The greedy evaluations of a DDQN run: one ``evaluate`` per policy beside one ``evaluate_policies``.

A run of ``seed_report`` evaluates its greedy policy 31 times on the same 10 selection episodes
(every 10 of 300 episodes, and once before the first own step). This measures those evaluations
one by one and all together in one vector env, on Gymnasium's ``CartPole-v1``, with Q-networks
that balance for a while (4-64-64-2: one ``train_ddqn`` network, perturbed), and checks that both
give the same numbers, bit for bit.

Run: ``python benchmarks/bench_evaluation.py [--policies 31] [--episodes 10]`` (a Markdown section).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import machine

from cartpole_lab.agents import DDQNConfig, QNetworkPolicy, train_ddqn
from cartpole_lab.evaluation import evaluate, evaluate_policies

FIELDS = ("returns", "lengths", "control_effort", "max_abs_x", "max_abs_theta", "time_to_upright")


def policies(count: int) -> list[QNetworkPolicy]:
    """``count`` Q-networks that balance for a while: one trained briefly, then perturbed."""
    cfg = DDQNConfig(episodes=60, evaluation={"every": 0, "final": False}, stop_on_solved=False)
    trained = train_ddqn(cfg, seed=0, env_id="CartPole-v1").policy
    rng = np.random.default_rng(0)
    return [
        QNetworkPolicy([w + rng.normal(0.0, 0.01 * i, w.shape).astype(np.float32) for w in trained.weights])
        for i in range(count)
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=31)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    group = policies(args.policies)
    alone = together = float("inf")
    for _ in range(args.repeats):
        start = time.process_time()
        one_by_one = [evaluate(p, "CartPole-v1", args.episodes, 2_000_000) for p in group]
        alone = min(alone, time.process_time() - start)
        start = time.process_time()
        batched = evaluate_policies(group, "CartPole-v1", args.episodes, 2_000_000)
        together = min(together, time.process_time() - start)
    same = all(
        getattr(a, name).tobytes() == getattr(b, name).tobytes()
        for a, b in zip(one_by_one, batched, strict=True)
        for name in FIELDS
    )
    steps = sum(r.steps for r in batched)
    print(f"Machine: {machine()}; CPU time, best of {args.repeats}\n")
    head = f"{args.policies} policies x {args.episodes} episodes ({steps:,} episode steps)"
    print(f"| {head} | CPU s | ratio |")
    print("| --- | ---: | ---: |")
    print(f"| `evaluate`, one policy after the other | {alone:.3f} | 1.00x |")
    print(f"| `evaluate_policies`, all together | {together:.3f} | {alone / together:.2f}x |")
    print(f"\nSame numbers bit for bit: {'yes' if same else 'NO'}")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
