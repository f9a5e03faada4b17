"""Sample efficiency: environment steps until the greedy policy first averages >= 475 over 100 episodes.

Methods, each over the same seeds (teacher steps included in the count):

- ``ddqn``: Double DQN with the report's hyper-parameters (defects fixed);
- ``ddqn-hc``: the same after prefilling 50 episodes of a hill-climbing teacher trained first with
  the same seed (its training steps are charged too);
- ``ddqn-lqr``: the same after prefilling 50 LQR episodes;
- ``sb3-zoo``: Stable-Baselines3 DQN with rl-baselines3-zoo's CartPole-v1 hyper-parameters.

Protocol (reduced to fit a shared 2-core machine; say so when quoting it): greedy evaluation over
100 episodes (seeds 1,000,000 + i, the same for every run) every ``--eval-every`` training episodes
for cartpole-lab's agents and every ``--sb3-eval-steps`` environment steps for SB3; each seed stops
at the first evaluation reaching 475 or at ``--budget`` environment steps. A seed that never
reaches 475 counts as "not reached" (its steps are not averaged in).

Run: ``python benchmarks/sample_efficiency.py [--seeds 10] [--budget 100000] [--methods ...]``
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from _timing import machine

from cartpole_lab import evaluate, load_policy
from cartpole_lab.agents import DDQNConfig, HillClimbingConfig, train_ddqn_ensemble, train_hill_climbing
from cartpole_lab.agents.peers import ZOO_HYPERPARAMS

THRESHOLD = 475.0
EVAL_EPISODES = 100
EVAL_SEED = 1_000_000

# rl-baselines3-zoo hyperparams/dqn.yml, CartPole-v1 (one env)
ZOO = {k: copy.deepcopy(v) for k, v in ZOO_HYPERPARAMS["DQN"].items() if k != "n_envs"}
ZOO_TIMESTEPS = 50_000


def ddqn_runs(
    method: str, seeds: list[int], budget: int, eval_every: int
) -> tuple[list[int | None], list[int]]:
    """Steps to the threshold per seed, and the teacher's steps per seed (included in them)."""
    cfg = DDQNConfig(
        episodes=10**9,
        max_env_steps=budget,
        stop_on_solved=False,
        evaluation={
            "every": eval_every,
            "episodes": EVAL_EPISODES,
            "seed": EVAL_SEED,
            "stop_threshold": THRESHOLD,
        },
    )
    teacher, charge = None, 0
    if method == "ddqn-lqr":
        cfg = cfg.replace(prefill_episodes=50)
        teacher = load_policy("lqr")
    elif method == "ddqn-hc":
        cfg = cfg.replace(prefill_episodes=50)
        hcs = [
            train_hill_climbing(HillClimbingConfig(final_eval=False), seed=s, env_id="CartPole-v1")
            for s in seeds
        ]
        teacher, charge = [h.policy for h in hcs], [h.env_steps for h in hcs]
    results = train_ddqn_ensemble(
        cfg, seeds=seeds, env_id="CartPole-v1", teacher=teacher, teacher_name=method, charge_steps=charge
    )
    teacher_steps = [r.episodes[0].teacher_steps if r.episodes else 0 for r in results]
    return [r.steps_to_threshold(THRESHOLD) for r in results], teacher_steps


class _SB3Greedy:
    def __init__(self, model) -> None:
        self.model = model

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return self.model.predict(obs, deterministic=True)[0]

    def act(self, obs: np.ndarray) -> int:
        return int(self.act_batch(np.asarray(obs)[None])[0])


def sb3_run(seed: int, budget: int, eval_steps: int) -> int | None:
    import gymnasium as gym
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    found: list[int] = []

    class EvalCallback(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_steps:
                return True
            res = evaluate(_SB3Greedy(self.model), "CartPole-v1", EVAL_EPISODES, EVAL_SEED)
            if res.returns.mean() >= THRESHOLD:
                found.append(self.num_timesteps)
                return False
            return True

    model = DQN("MlpPolicy", gym.make("CartPole-v1"), seed=seed, device="cpu", verbose=0, **ZOO)
    model.learn(total_timesteps=budget, callback=EvalCallback())
    return found[0] if found else None


def summarize(steps: list[int | None]) -> tuple[str, str, str]:
    got = sorted(s for s in steps if s is not None)
    reached = f"{len(got)}/{len(steps)}"
    if not got:
        return reached, "-", "-"
    # Lower median over all seeds, counting "not reached" as worse than any budget.
    ordered = got + [None] * (len(steps) - len(got))
    mid = ordered[(len(ordered) - 1) // 2]
    median = "> budget" if mid is None else f"{mid:,}"
    return reached, median, f"{int(np.mean(got)):,}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--budget", type=int, default=100_000, help="env steps per seed (cartpole-lab)")
    parser.add_argument("--sb3-budget", type=int, default=ZOO_TIMESTEPS, help="env steps per seed (SB3)")
    parser.add_argument("--eval-every", type=int, default=5, help="training episodes between evaluations")
    parser.add_argument("--sb3-eval-steps", type=int, default=1000, help="SB3 env steps between evaluations")
    parser.add_argument("--methods", nargs="+", default=["ddqn", "ddqn-hc", "ddqn-lqr", "sb3-zoo"])
    parser.add_argument("--json", type=Path, help="also write per-seed results here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(args.seeds))
    per_method: dict[str, list[int | None]] = {}
    teacher: dict[str, list[int]] = {}
    wall: dict[str, float] = {}
    for method in args.methods:
        start = time.perf_counter()
        if method == "sb3-zoo":
            per_method[method] = [sb3_run(s, args.sb3_budget, args.sb3_eval_steps) for s in seeds]
            teacher[method] = [0] * len(seeds)
        else:
            per_method[method], teacher[method] = ddqn_runs(method, seeds, args.budget, args.eval_every)
        wall[method] = time.perf_counter() - start
        print(f"# {method}: {per_method[method]} ({wall[method]:.0f} s)", file=sys.stderr, flush=True)
    if args.json:
        args.json.write_text(
            json.dumps(
                {"seeds": seeds, "steps_to_475": per_method, "teacher_steps": teacher, "wall_s": wall},
                indent=2,
            )
        )
    print("### Sample efficiency\n")
    cmd = "python benchmarks/sample_efficiency.py " + " ".join(sys.argv[1:])
    print(f"Command: `{cmd.strip()}`  ")
    print(
        f"Machine: {machine()}. Steps (teacher steps included) until a greedy evaluation over "
        f"{EVAL_EPISODES} episodes first averages >= {THRESHOLD:g}; evaluation every {args.eval_every} "
        f"training episodes (cartpole-lab) or {args.sb3_eval_steps:,} steps (SB3); budget "
        f"{args.budget:,} steps (cartpole-lab) and {args.sb3_budget:,} (SB3, the zoo's budget); "
        f"seeds {seeds[0]}-{seeds[-1]}.\n"
    )
    print(
        "| method | seeds reaching 475 | median steps | mean steps of those reaching | per seed "
        "| median own steps (teacher's excluded) |"
    )
    print("| --- | ---: | ---: | ---: | --- | ---: |")
    for method, steps in per_method.items():
        reached, median, mean = summarize(steps)
        cells = ", ".join("-" if s is None else f"{s:,}" for s in steps)
        own = [None if s is None else s - t for s, t in zip(steps, teacher[method], strict=True)]
        print(f"| {method} | {reached} | {median} | {mean} | {cells} | {summarize(own)[1]} |")


if __name__ == "__main__":
    main()
