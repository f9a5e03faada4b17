"""DDQN training throughput beside Stable-Baselines3's DQN configured the same, in one run.

Environment steps per second with one gradient step of batch 64 per environment step on the
4-64-64-2 network, single thread (``torch.set_num_threads(1)``), replay memory 10,000, learning
from 64 transitions on:

- SB3 ``DQN("MlpPolicy", net_arch=[64, 64], batch_size=64, train_freq=1, gradient_steps=1,
  learning_starts=64)`` (needs ``pip install -e .[bench]``);
- cartpole-lab ``train_ddqn`` on the same Gymnasium ``CartPole-v1`` (one seed) and
  ``train_ddqn_ensemble`` with K = 10 seeds (total seed-steps per second);
- for the update alone, a tight eager PyTorch update (``nn.Sequential`` + autograd +
  ``torch.optim.Adam``) beside cartpole-lab's stacked update at K = 1 and K = 10;
- and the stacked update with its hand-written backward pass beside the same update with the
  backward done by ``torch.func`` (``stack_module_state`` + ``vmap`` + ``grad``), K = 1 and K = 10.

Run: ``python benchmarks/bench_agents.py [--steps N]`` (prints a Markdown section for RESULTS.md).
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from _timing import machine

from cartpole_lab.agents import DDQNConfig, train_ddqn, train_ddqn_ensemble


def sb3_rate(steps: int) -> float:
    """SB3 DQN environment steps per second."""
    from stable_baselines3 import DQN

    env = gym.make("CartPole-v1")
    model = DQN(
        "MlpPolicy",
        env,
        policy_kwargs={"net_arch": [64, 64]},
        learning_rate=1e-3,
        buffer_size=10_000,
        learning_starts=64,
        batch_size=64,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        device="cpu",
        seed=0,
        verbose=0,
    )
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - start)


def ours_config(steps: int) -> DDQNConfig:
    """Budget in environment steps, no evaluations: only training is timed."""
    return DDQNConfig(
        episodes=10**9, max_env_steps=steps, stop_on_solved=False, evaluation={"every": 0, "final": False}
    )


def ours_rate(steps: int) -> float:
    start = time.perf_counter()
    result = train_ddqn(ours_config(steps), seed=0, env_id="CartPole-v1")
    return result.env_steps / (time.perf_counter() - start)


def ensemble_rate(steps: int, k: int) -> float:
    start = time.perf_counter()
    results = train_ddqn_ensemble(ours_config(steps), seeds=list(range(k)), env_id="CartPole-v1")
    return sum(r.env_steps for r in results) / (time.perf_counter() - start)


def eager_update_rate(calls: int) -> float:
    """Updates per second of a tight eager PyTorch DDQN update on one 4-64-64-2 network."""
    net = torch.nn.Sequential(
        torch.nn.Linear(4, 64),
        torch.nn.ReLU(),
        torch.nn.Linear(64, 64),
        torch.nn.ReLU(),
        torch.nn.Linear(64, 2),
    )
    target = copy.deepcopy(net)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(0)
    s, s2 = torch.randn(64, 4, generator=g), torch.randn(64, 4, generator=g)
    a = torch.randint(0, 2, (64, 1), generator=g)
    r, nd = torch.ones(64), torch.ones(64)

    def update() -> None:
        with torch.no_grad():
            na = net(s2).argmax(1, keepdim=True)
            y = r + 0.99 * nd * target(s2).gather(1, na).squeeze(1)
        loss = torch.nn.functional.mse_loss(net(s).gather(1, a).squeeze(1), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return _calls_per_second(update, calls)


def _calls_per_second(fn, calls: int, warmup: int = 50) -> float:
    for _ in range(warmup):
        fn()
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return calls / (time.perf_counter() - start)


def stacked_update_rate(calls: int, k: int) -> float:
    """Updates per second (of all K networks together) of cartpole-lab's stacked update."""
    trainer, rows = _filled_trainer(k), list(range(k))
    return _calls_per_second(lambda: trainer.update(rows), calls)


class FuncUpdate:
    """The stacked update of ``trainer`` with the backward pass done by ``torch.func`` instead of by
    hand: ``stack_module_state`` of K ``nn.Sequential`` copies of the stack's rows, ``vmap`` of
    ``grad_and_value`` of the autograd loss over the K networks, then the same fused Adam kernel."""

    def __init__(self, trainer) -> None:
        from torch.func import functional_call, grad_and_value, stack_module_state, vmap

        from cartpole_lab.agents.networks import ddqn_targets
        from cartpole_lab.agents.reference import mlp_from_row

        self.trainer, cfg = trainer, trainer.cfg
        stack = trainer.stack
        nets = [mlp_from_row(trainer.sizes, row) for row in stack.net.flat]
        targets = [mlp_from_row(trainer.sizes, row) for row in stack.target.flat]
        self.params = {k: v.detach() for k, v in stack_module_state(nets)[0].items()}
        self.target = {k: v.detach() for k, v in stack_module_state(targets)[0].items()}
        self.m = [torch.zeros_like(p) for p in self.params.values()]
        self.v = [torch.zeros_like(p) for p in self.params.values()]
        self.step_count = torch.zeros(())
        base = copy.deepcopy(nets[0]).to("meta")
        b, gamma = cfg.batch_size, cfg.gamma

        def loss(params, target, s, a, r, s2, term):
            q = functional_call(base, params, (torch.cat([s, s2]),))
            q_next_target = functional_call(base, target, (s2,))
            y = ddqn_targets(q[b:].detach(), q_next_target, r, term, gamma).detach()
            return torch.nn.functional.mse_loss(q[:b].gather(1, a).squeeze(1), y)

        self.grad = vmap(grad_and_value(loss))

    def update(self, rows: list[int]) -> np.ndarray:
        batch = self.trainer.sample(rows)
        s, s2 = torch.from_numpy(batch.obs), torch.from_numpy(batch.next_obs)
        a = torch.from_numpy(batch.actions)[..., None]
        r, term = torch.from_numpy(batch.rewards), torch.from_numpy(batch.terminal)
        grads, losses = self.grad(self.params, self.target, s, a, r, s2, term)
        self.step_count.add_(1.0)
        params = list(self.params.values())
        torch._fused_adam_(
            params,
            [grads[k] for k in self.params],
            self.m,
            self.v,
            [],
            [self.step_count] * len(params),
            lr=self.trainer.cfg.lr,
            beta1=0.9,
            beta2=0.999,
            weight_decay=0.0,
            eps=1e-8,
            amsgrad=False,
            maximize=False,
        )
        return losses.detach().cpu().numpy()

    def row(self, k: int) -> torch.Tensor:
        """Network ``k``'s parameters in the stack's layout (to compare with the hand-written path)."""
        parts = [p[k].T.flatten() if p.ndim == 3 else p[k] for p in self.params.values()]
        flat = torch.cat(parts)
        return torch.nn.functional.pad(flat, (0, self.trainer.stack.net.width - flat.numel()))


def _filled_trainer(k: int, seed: int = 0):
    """A trainer of K seeds whose replay memories hold 1,000 random transitions each."""
    from cartpole_lab.agents.ddqn import DDQNTrainer

    trainer = DDQNTrainer(
        DDQNConfig(evaluation={"every": 0}), list(range(k)), "CartPole-v1", {}, None, None, None
    )
    rng = np.random.default_rng(seed)
    for s in trainer.seeds:
        n = 1000
        obs = rng.normal(size=(n, 4)).astype(np.float32)
        trainer.buffers.extend(
            s.index,
            obs,
            rng.integers(0, 2, n),
            np.ones(n, np.float32),
            obs,
            np.zeros(n, np.float32),
            demo=False,
        )
    return trainer


def func_update_rate(calls: int, k: int) -> float:
    """Updates per second (of all K networks together) with the ``torch.func`` backward."""
    func, rows = FuncUpdate(_filled_trainer(k)), list(range(k))
    return _calls_per_second(lambda: func.update(rows), calls)


def func_matches_hand_written(k: int, updates: int = 50) -> float:
    """Largest parameter difference between the two backward passes after ``updates`` updates from
    the same weights on the same minibatches (two trainers with identically seeded generators)."""
    hand, other = _filled_trainer(k), _filled_trainer(k)
    func = FuncUpdate(other)
    rows = list(range(k))
    for _ in range(updates):
        hand.update(rows)
        func.update(rows)
    return max((func.row(i) - hand.stack.net.flat[i]).abs().max().item() for i in rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="environment steps per seed (5000)")
    parser.add_argument("--k", type=int, default=10, help="ensemble size (10)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats, best of each (3)")
    args = parser.parse_args()
    torch.set_num_threads(1)

    # Interleaved repeats, best of each: the machine is shared, so a slow moment hurts one
    # measurement of a repeat rather than one method.
    rates: dict[str, float] = {}
    for _ in range(args.repeats):
        for name, fn in (
            ("sb3", lambda: sb3_rate(args.steps)),
            ("single", lambda: ours_rate(args.steps)),
            ("ens", lambda: ensemble_rate(args.steps, args.k)),
            ("eager", lambda: eager_update_rate(2000)),
            ("up1", lambda: stacked_update_rate(2000, 1)),
            ("upk", lambda: stacked_update_rate(500, args.k)),
            ("func1", lambda: func_update_rate(2000, 1)),
            ("funck", lambda: func_update_rate(500, args.k)),
        ):
            rates[name] = max(rates.get(name, 0.0), fn())
    sb3, single, ens = rates["sb3"], rates["single"], rates["ens"]
    eager, up1, upk = rates["eager"], rates["up1"], rates["upk"]
    func1, funck = rates["func1"], rates["funck"]
    gap = max(func_matches_hand_written(1), func_matches_hand_written(args.k))

    import stable_baselines3

    cmd = "python benchmarks/bench_agents.py" + (f" --steps {args.steps}" if args.steps != 5000 else "")
    cmd += f" --k {args.k}" if args.k != 10 else ""
    cmd += f" --repeats {args.repeats}" if args.repeats != 3 else ""
    print("## Agents\n")
    print(f"Command: `{cmd}`  ")
    print(
        f"Machine: {machine()}, torch {torch.__version__}, "
        f"stable-baselines3 {stable_baselines3.__version__}; single thread; best of {args.repeats} "
        f"interleaved repeats; {args.steps:,} environment steps per seed, one gradient step of "
        "batch 64 per environment step on 4-64-64-2 from 64 transitions on.\n"
    )
    print("| training | environment steps per second | ratio to SB3 DQN |")
    print("| --- | ---: | ---: |")
    print(f"| SB3 DQN (MlpPolicy [64, 64], batch 64, train_freq 1, gradient_steps 1) | {sb3:,.0f} | 1.00x |")
    print(f"| cartpole-lab `train_ddqn`, 1 seed | {single:,.0f} | {single / sb3:.2f}x |")
    print(
        f"| cartpole-lab `train_ddqn_ensemble`, K = {args.k} seeds (total seed-steps) | {ens:,.0f} | "
        f"{ens / sb3:.2f}x |"
    )
    print()
    print("| gradient step alone (batch 64, Double-DQN target) | updates per second | ratio to eager |")
    print("| --- | ---: | ---: |")
    print(f"| eager PyTorch: `nn.Sequential`, autograd, `torch.optim.Adam` | {eager:,.0f} | 1.00x |")
    print(f"| cartpole-lab stacked update, K = 1 | {up1:,.0f} | {up1 / eager:.2f}x |")
    print(
        f"| cartpole-lab stacked update, K = {args.k} (network-updates/s: {upk * args.k:,.0f}) | "
        f"{upk:,.0f} | {upk / eager:.2f}x |"
    )
    print()
    print(f"| backward pass of the stacked update | K = 1 updates/s | K = {args.k} updates/s |")
    print("| --- | ---: | ---: |")
    print(f"| hand-written (`StackedMLP.backward`) | {up1:,.0f} | {upk:,.0f} |")
    print(
        "| `torch.func`: `stack_module_state` + `vmap(grad_and_value(loss))`, same fused Adam | "
        f"{func1:,.0f} | {funck:,.0f} |"
    )
    print(f"| ratio torch.func / hand-written | {func1 / up1:.2f}x | {funck / upk:.2f}x |")
    print(
        f"\nBoth backward passes from the same weights on the same minibatches: largest parameter "
        f"difference after 50 updates {gap:.1e} (K = 1 and K = {args.k})."
    )


if __name__ == "__main__":
    main()
