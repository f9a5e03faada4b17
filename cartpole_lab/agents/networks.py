"""Stacks of K independent ReLU MLPs trained without autograd: batched matrix products + fused Adam.

The Q-networks of DDQN are tiny (4-64-64-2), so one gradient step is dominated by per-operation
overhead, not arithmetic. :class:`StackedMLP` therefore keeps the parameters of ``K`` independent
networks in one flat ``(K, P)`` tensor (weights and biases are views into it), computes forward and
backward passes by hand with ``torch.baddbmm`` / ``torch.bmm`` over the stack, and updates all of
them with one fused Adam step over the flat tensor (:class:`StackedAdam`). K = 1 is a single
network; K = 10 trains ten seeds for little more than the cost of one. (``torch.func``'s
``vmap(grad(...))`` over a module stack computes the same gradients with autograd, but
``benchmarks/bench_agents.py`` measures it several times slower here, at K = 1 and at K = 10;
:mod:`cartpole_lab.agents.reference` is the autograd form the tests compare this one with.)

Each network's numbers depend only on its own row: every operation is either a per-matrix product
of the stack or elementwise, and the flat width ``P`` is padded to a multiple of 64 so vectorised
loops never straddle two networks differently for different K. (A test checks that a seed trained
alone and inside a stack gives bit-identical results.)

:class:`QNetworkStack` puts them together for DDQN: the online networks, target networks and Adam
states of the seeds of an ensemble, with the Double-DQN (or DQN) update of every row at once
(:func:`ddqn_targets`, :func:`dqn_targets`, :func:`loss_and_output_gradient`), optional dueling
heads (:func:`dueling_q` and its backward :func:`dueling_backward`), n-step bootstrap discounts,
and optional acting weights (the target network or a moving average of the online weights).
"""

from __future__ import annotations

import contextlib
import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.greedy import QNetworkPolicy
from cartpole_lab.agents.replay import Batch
from cartpole_lab.errors import ConfigError

_PAD = 64


def _layout(sizes: Sequence[int]) -> tuple[list[tuple[int, tuple[int, ...]]], int]:
    """Offsets and shapes of ``W0, b0, W1, b1, ...`` in the flat row, and the padded row width."""
    entries: list[tuple[int, tuple[int, ...]]] = []
    offset = 0
    for fan_in, fan_out in itertools.pairwise(sizes):
        entries.append((offset, (fan_in, fan_out)))
        offset += fan_in * fan_out
        entries.append((offset, (fan_out,)))
        offset += fan_out
    return entries, _PAD * math.ceil(offset / _PAD)


def init_row(sizes: Sequence[int], generator: torch.Generator) -> torch.Tensor:
    """One network's flat parameter row, initialised like ``torch.nn.Linear`` (U(±1/sqrt(fan_in))).

    Parameters
    ----------
    sizes : sequence of int
        Layer widths, input first (e.g. ``(4, 64, 64, 2)``).
    generator : torch.Generator
        The run's torch generator (CPU); the only source of randomness.
    """
    entries, width = _layout(sizes)
    row = torch.zeros(width, dtype=torch.float32)
    for layer in range(len(entries) // 2):
        bound = 1.0 / math.sqrt(sizes[layer])  # weight and bias of a layer: U(±1/sqrt(fan_in))
        for offset, shape in entries[2 * layer : 2 * layer + 2]:
            n = math.prod(shape)
            row[offset : offset + n] = (torch.rand(n, generator=generator) * 2.0 - 1.0) * bound
    return row


@dataclass
class ForwardCache:
    """Inputs and pre-activations of each layer, kept for the backward pass."""

    inputs: list[torch.Tensor]
    preacts: list[torch.Tensor]


class StackedMLP:
    """``K`` independent ReLU MLPs whose parameters are the rows of one ``(K, P)`` tensor.

    Parameters
    ----------
    sizes : sequence of int
        Layer widths, input first.
    flat : torch.Tensor
        Parameters, shape ``(K, P)`` float32 (see :func:`init_row`); used in place.
    """

    def __init__(self, sizes: Sequence[int], flat: torch.Tensor) -> None:
        self.sizes = tuple(int(s) for s in sizes)
        self.entries, self.width = _layout(self.sizes)
        if flat.ndim != 2 or flat.shape[1] != self.width:
            raise ValueError(f"flat: expected shape (K, {self.width}), got {tuple(flat.shape)}")
        self.flat = flat
        self._ones_cache: torch.Tensor | None = None
        self._views()

    def _views(self) -> None:
        k = self.flat.shape[0]
        self.weights: list[torch.Tensor] = []
        self.biases: list[torch.Tensor] = []
        for i, (offset, shape) in enumerate(self.entries):
            n = math.prod(shape)
            view = self.flat[:, offset : offset + n]
            if i % 2 == 0:
                self.weights.append(view.view(k, *shape))
            else:
                self.biases.append(view.view(k, 1, shape[0]))

    @property
    def n_networks(self) -> int:
        """Number of networks in the stack."""
        return self.flat.shape[0]

    def forward(self, x: torch.Tensor, cache: bool = False) -> tuple[torch.Tensor, ForwardCache | None]:
        """Outputs ``(K, B, out)`` for inputs ``(K, B, in)``; with ``cache`` also what backward needs."""
        inputs: list[torch.Tensor] = []
        preacts: list[torch.Tensor] = []
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if cache:
                inputs.append(h)
            z = torch.baddbmm(b, h, w)
            if i == last:
                return z, (ForwardCache(inputs, preacts) if cache else None)
            if cache:
                preacts.append(z)
            h = torch.relu(z)
        raise AssertionError("unreachable")  # pragma: no cover

    def backward(self, fc: ForwardCache, grad_out: torch.Tensor, rows: int | None = None) -> torch.Tensor:
        """Gradient of the loss w.r.t. the flat parameters, shape ``(K, P)``.

        Parameters
        ----------
        fc : ForwardCache
            From :meth:`forward` with ``cache=True``.
        grad_out : torch.Tensor
            dLoss/dOutput, shape ``(K, R, out)``: the first ``R`` rows of the cached batch.
        rows : int, optional
            ``R`` when only the first rows of the cached forward pass carry a loss.
        """
        # Layer i computes z_i = h_i W_i + b_i (h_i: (R, in), one row per sample) and, below the
        # last layer, h_{i+1} = relu(z_i). With g = dL/dz_i (R, out), the chain rule gives
        #   dL/dW_i = sum_n h_i[n]^T g[n] = h_i^T g,   dL/db_i = sum_n g[n] = 1^T g,
        #   dL/dh_i = g W_i^T,   and through the ReLU   dL/dz_{i-1} = dL/dh_i * [z_{i-1} > 0]
        # (threshold_backward; its subgradient at z = 0 is 0, as autograd's). Each bmm does this
        # for all K networks of the stack at once.
        r = grad_out.shape[1] if rows is None else rows
        ones = self._ones(grad_out.shape[0], r, grad_out)
        parts: list[torch.Tensor] = [torch.empty(0)] * (2 * len(self.weights))
        g = grad_out  # dL/dz of the last layer: the loss's gradient w.r.t. the outputs
        for i in range(len(self.weights) - 1, -1, -1):
            h = fc.inputs[i][:, :r]
            if g.shape[2] < 8:  # narrow output: (g^T h)^T is several times faster than h^T g
                parts[2 * i] = torch.bmm(g.transpose(1, 2), h).transpose(1, 2).flatten(1)
            else:
                parts[2 * i] = torch.bmm(h.transpose(1, 2), g).flatten(1)  # dL/dW_i = h_i^T g
            parts[2 * i + 1] = torch.bmm(ones, g).flatten(1)  # dL/db_i = 1^T g
            if i > 0:
                g = torch.bmm(g, self.weights[i].transpose(1, 2))  # dL/dh_i = g W_i^T
                g = torch.ops.aten.threshold_backward(g, fc.preacts[i - 1][:, :r], 0.0)  # * [z > 0]
        used = sum(p.shape[1] for p in parts)
        if used < self.width:
            parts.append(torch.zeros(g.shape[0], self.width - used, dtype=g.dtype, device=g.device))
        return torch.cat(parts, dim=1)

    def _ones(self, k: int, r: int, like: torch.Tensor) -> torch.Tensor:
        """A ``(k, 1, r)`` tensor of ones like ``like`` (kept: the same shape every update)."""
        ones = self._ones_cache
        if ones is None or ones.shape != (k, 1, r) or ones.dtype != like.dtype or ones.device != like.device:
            ones = self._ones_cache = torch.ones(k, 1, r, dtype=like.dtype, device=like.device)
        return ones

    def numpy_weights(self, row: int) -> list[np.ndarray]:
        """Weights and biases of network ``row`` as float32 numpy copies (``W0, b0, W1, b1, ...``)."""
        flat = self.flat[row].detach().cpu().numpy()
        return [flat[o : o + math.prod(s)].reshape(s).copy() for o, s in self.entries]


class StackedAdam:
    """Adam (Kingma & Ba 2015, exactly PyTorch's) over the rows of a ``(K, P)`` parameter tensor.

    Per element, with gradient ``g`` at step ``t``: ``m <- b1 m + (1 - b1) g``,
    ``v <- b2 v + (1 - b2) g^2``, ``p <- p - lr (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)``.

    One call of PyTorch's fused Adam kernel (``torch._fused_adam_``) updates all rows; each row is
    its own parameter tensor with its own step count, so a row can sit out an update (``mask``)
    without its moments or bias correction moving.
    """

    def __init__(
        self, flat: torch.Tensor, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8
    ):
        self.flat = flat
        self.lr = float(lr)
        self.beta1, self.beta2 = (float(b) for b in betas)
        self.eps = float(eps)
        self.m = torch.zeros_like(flat)
        self.v = torch.zeros_like(flat)
        self._shared_step = torch.zeros((), dtype=torch.float32, device=flat.device)
        self._same_steps = True
        self.steps: list[torch.Tensor] = []
        self._rows()

    def _rows(self) -> None:
        self._p = list(self.flat.unbind(0))
        self._m = list(self.m.unbind(0))
        self._v = list(self.v.unbind(0))

    def select(self, rows: Sequence[int], flat: torch.Tensor) -> StackedAdam:
        """This optimizer's state for ``rows`` only, attached to ``flat`` (already selected)."""
        idx = torch.as_tensor(list(rows), dtype=torch.long, device=self.m.device)
        new = StackedAdam(flat, self.lr, (self.beta1, self.beta2), self.eps)
        new.m = self.m.index_select(0, idx)
        new.v = self.v.index_select(0, idx)
        if self._same_steps:
            new._shared_step = self._shared_step.clone()
        else:
            new._same_steps = False
            new.steps = [self.steps[r].clone() for r in rows]
        new._rows()
        return new

    def step(
        self, grad: torch.Tensor, mask: np.ndarray | None = None, lrs: Sequence[float] | None = None
    ) -> None:
        """Apply one Adam step with gradient ``grad`` (shape ``(K, P)``) to the rows where ``mask``.

        ``lrs``: one learning rate per row (a schedule), instead of ``self.lr`` for all.
        """
        if lrs is not None:
            self._step_rows(grad, mask, lrs)
            return
        kwargs: dict[str, Any] = {
            "lr": self.lr,
            "beta1": self.beta1,
            "beta2": self.beta2,
            "weight_decay": 0.0,
            "eps": self.eps,
            "amsgrad": False,
            "maximize": False,
        }
        if mask is None and self._same_steps:
            # Every row at the same step: one call over the whole stack (elementwise, so each row
            # gets exactly the numbers it would get alone).
            self._shared_step.add_(1.0)
            torch._fused_adam_([self.flat], [grad], [self.m], [self.v], [], [self._shared_step], **kwargs)
            return
        if self._same_steps:  # rows are about to diverge in step count: give each its own
            self.steps = [self._shared_step.clone() for _ in range(self.flat.shape[0])]
            self._same_steps = False
        rows = range(self.flat.shape[0]) if mask is None else np.flatnonzero(mask).tolist()
        if not rows:
            return
        grads = grad.unbind(0)
        steps = [self.steps[r] for r in rows]
        torch._foreach_add_(steps, 1.0)
        torch._fused_adam_(
            [self._p[r] for r in rows],
            [grads[r] for r in rows],
            [self._m[r] for r in rows],
            [self._v[r] for r in rows],
            [],
            steps,
            **kwargs,
        )

    def _step_rows(self, grad: torch.Tensor, mask: np.ndarray | None, lrs: Sequence[float]) -> None:
        """One fused call per row, each with its own learning rate."""
        if self._same_steps:
            self.steps = [self._shared_step.clone() for _ in range(self.flat.shape[0])]
            self._same_steps = False
        rows = range(self.flat.shape[0]) if mask is None else np.flatnonzero(mask).tolist()
        grads = grad.unbind(0)
        for r in rows:
            self.steps[r].add_(1.0)
            torch._fused_adam_(
                [self._p[r]],
                [grads[r]],
                [self._m[r]],
                [self._v[r]],
                [],
                [self.steps[r]],
                lr=float(lrs[r]),
                beta1=self.beta1,
                beta2=self.beta2,
                weight_decay=0.0,
                eps=self.eps,
                amsgrad=False,
                maximize=False,
            )


def network_sizes(sizes: Sequence[int], dueling: bool) -> tuple[int, ...]:
    """The stacked MLP's layer widths for Q-values of ``sizes`` (input first, actions last): with
    dueling heads the last layer has one more output, the value ``V(s)`` after the advantages."""
    widths = tuple(int(s) for s in sizes)
    return (*widths[:-1], widths[-1] + 1) if dueling else widths


def dueling_q(raw: torch.Tensor) -> torch.Tensor:
    """Q-values of dueling heads: ``raw[..., :n]`` the advantages ``A``, ``raw[..., n]`` the value
    ``V``; ``Q(s, a) = V(s) + A(s, a) - mean_b A(s, b)`` (Wang et al. 2016), shape ``(..., n)``."""
    advantages = raw[..., :-1]
    return raw[..., -1:] + advantages - advantages.mean(dim=-1, keepdim=True)


def dueling_backward(dq: torch.Tensor) -> torch.Tensor:
    """``dL/draw`` from ``dL/dQ`` (``(..., n)`` to ``(..., n + 1)``) through :func:`dueling_q`.

    With ``Q_a = V + A_a - (1/n) sum_b A_b``: ``dL/dA_b = sum_a g_a (delta_ab - 1/n) = g_b - mean(g)``
    and ``dL/dV = sum_a g_a``.
    """
    return torch.cat([dq - dq.mean(dim=-1, keepdim=True), dq.sum(dim=-1, keepdim=True)], dim=-1)


def fold_dueling(weights: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Plain MLP weights with the same Q-values as dueling ones: the heads are linear in the last
    hidden layer, so ``W_q = W_A - mean_cols(W_A) + W_V`` and ``b_q = b_A - mean(b_A) + b_V``."""
    *body, w, b = (np.asarray(x, dtype=np.float32) for x in weights)
    w_a, w_v, b_a, b_v = w[:, :-1], w[:, -1:], b[:-1], b[-1]
    folded_w = w_v + w_a - w_a.mean(axis=1, keepdims=True)
    folded_b = b_v + b_a - b_a.mean()
    return [*body, folded_w.astype(np.float32), folded_b.astype(np.float32)]


def clip_rows_(grad: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Scale each row of ``grad`` (``(K, P)``) in place to L2 norm at most ``max_norm``.

    The coefficient is ``torch.nn.utils.clip_grad_norm_``'s, ``min(1, max_norm / (norm + 1e-6))``,
    with each row's norm over all of that network's parameters (the zero padding adds nothing).
    """
    norms = torch.linalg.vector_norm(grad, dim=1, keepdim=True)
    grad.mul_(torch.clamp(max_norm / (norms + 1e-6), max=1.0))
    return grad


def ddqn_targets(
    q_next_online: torch.Tensor,
    q_next_target: torch.Tensor,
    rewards: torch.Tensor,
    terminal: torch.Tensor,
    gamma: float | torch.Tensor,
) -> torch.Tensor:
    """Double-DQN targets ``r + gamma * (1 - terminal) * Q_target(s', argmax_a Q_online(s', a))``.

    Parameters
    ----------
    q_next_online, q_next_target : torch.Tensor
        Q-values of the next states, ``(..., n_actions)``, from the online and target networks.
    rewards, terminal : torch.Tensor
        ``(...)``; ``terminal`` is 1 only where the episode truly terminated (a time-limit
        truncation is 0 and bootstraps).
    gamma : float or torch.Tensor
        Discount; for n-step transitions ``gamma**k`` of each (``(...)``).
    """
    next_action = q_next_online.argmax(dim=-1, keepdim=True)
    next_value = q_next_target.gather(-1, next_action).squeeze(-1)
    return rewards + gamma * (1.0 - terminal) * next_value


def dqn_targets(
    q_next_target: torch.Tensor, rewards: torch.Tensor, terminal: torch.Tensor, gamma: float | torch.Tensor
) -> torch.Tensor:
    """DQN targets ``r + gamma * (1 - terminal) * max_a Q_target(s', a)`` (``double=False``).

    Arguments as :func:`ddqn_targets`; the target network both selects and evaluates.
    """
    return rewards + gamma * (1.0 - terminal) * q_next_target.amax(dim=-1)


def loss_and_output_gradient(
    q_s: torch.Tensor,
    actions: torch.Tensor,
    targets: torch.Tensor,
    demo: torch.Tensor | None,
    cfg: DDQNConfig,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The loss of each network and its gradient with respect to the network's outputs.

    Parameters
    ----------
    q_s : torch.Tensor
        ``Q(s_i, .)``, shape ``(K, B, n_actions)``.
    actions : torch.Tensor
        ``a_i``, shape ``(K, B, 1)`` int64.
    targets : torch.Tensor
        The TD targets ``y_i``, ``(K, B)``: constants (no gradient flows through them).
    demo : torch.Tensor or None
        ``(K, B)``, 1 where the teacher acted (needed when ``margin_loss_weight > 0``).
    cfg : DDQNConfig
        ``loss`` (``"mse"`` or ``"huber"``), ``margin_loss_weight``, ``margin``.

    Returns
    -------
    loss : torch.Tensor
        ``(K,)``, the mean over the batch.
    dq : torch.Tensor
        ``dLoss/dQ(s_i, a)``, ``(K, B, n_actions)``, what :meth:`StackedMLP.backward` takes.
    """
    batch_size = q_s.shape[1]
    q_sa = q_s.gather(2, actions).squeeze(2)
    diff = q_sa - targets  # d_i = Q(s_i, a_i) - y_i
    if cfg.loss == "mse":
        # L = (1/B) sum_i d_i^2  =>  dL/dQ(s_i, a_i) = 2 d_i / B.
        loss = (diff * diff).mean(dim=1)
        grad = diff * (2.0 / batch_size)
    else:
        # Huber (delta 1): l(d) = d^2/2 for |d| < 1, |d| - 1/2 beyond, so l'(d) = d inside and
        # sign(d) outside, i.e. clamp(d, -1, 1); L = (1/B) sum_i l(d_i).
        size = diff.abs()
        loss = torch.where(size < 1.0, 0.5 * diff * diff, size - 0.5).mean(dim=1)
        grad = diff.clamp(-1.0, 1.0) * (1.0 / batch_size)
    # Only the taken action's output enters the TD loss: dL/dQ(s_i, a) = 0 for a != a_i.
    dq = torch.zeros_like(q_s).scatter_(2, actions, grad[..., None])
    if cfg.margin_loss_weight > 0:
        # DQfD margin on demo transitions: M_i = max_a [Q(s_i, a) + m (a != a_i)] - Q(s_i, a_i),
        # added as (lambda/B) sum_i demo_i M_i. Its (sub)gradient is +lambda demo_i / B at the
        # maximising action a*_i and -lambda demo_i / B at a_i (they cancel when a*_i = a_i).
        if demo is None:
            raise ValueError("demo: the margin loss needs the demo flags of the batch")
        margins = torch.full_like(q_s, cfg.margin).scatter_(2, actions, 0.0)
        augmented = q_s + margins
        best_action = augmented.argmax(dim=2, keepdim=True)
        margin_loss = (augmented.gather(2, best_action).squeeze(2) - q_sa) * demo
        loss = loss + cfg.margin_loss_weight * margin_loss.mean(dim=1)
        weight = (cfg.margin_loss_weight / batch_size) * demo[..., None]
        dq.scatter_add_(2, best_action, weight)
        dq.scatter_add_(2, actions, -weight)
    return loss, dq


@contextlib.contextmanager
def small_network_settings(num_threads: int | None) -> Iterator[None]:
    """PyTorch's settings for these tiny networks while training; restored afterwards.

    ``num_threads`` threads (``None``: unchanged) and subnormals flushed to zero: Adam moments of
    parameters with zero gradient (dead ReLUs) decay through the subnormal range, where CPU
    arithmetic is very slow; flushing them made training ~20% faster (measured) and is
    deterministic. PyTorch's default (off) is restored.
    """
    previous = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(num_threads)
    flushed = torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_num_threads(previous)
        if flushed:
            torch.set_flush_denormal(False)


def resolve_device(name: str) -> torch.device:
    """``"auto"`` → CUDA when available, else CPU; ``"cuda"`` without CUDA raises ``ValueError``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device: 'cuda' requested but CUDA is not available")
    return torch.device(name)


class QNetworkStack:
    """The online networks, target networks and Adam states of an ensemble's seeds, one row each.

    Row ``r`` is one seed's Q-network: :meth:`learn` takes one gradient step of every row on its
    own minibatch, :meth:`greedy` gives every row's greedy action, :meth:`keep` drops the rows of
    seeds that finished. With ``cfg.dueling`` the networks end in dueling heads; with
    ``cfg.acting_weights`` ``"target"`` or ``"ema"`` the greedy policies (:meth:`policy`) and,
    with ``cfg.acting_behaviour``, :meth:`greedy` use the target network or ``average``, the
    moving average of the online weights updated after every gradient step.

    Parameters
    ----------
    sizes : tuple of int
        Layer widths, input first, the number of actions last.
    rows : list of torch.Tensor
        Each seed's initial parameters (:func:`init_row` of :func:`network_sizes`); the target
        networks (and the averages) start equal.
    cfg : DDQNConfig
        ``lr`` (Adam), and what :meth:`learn` uses.
    device : torch.device
        Where the parameters live.
    """

    def __init__(
        self, sizes: tuple[int, ...], rows: list[torch.Tensor], cfg: DDQNConfig, device: torch.device
    ) -> None:
        flat = torch.stack(rows).to(device)
        self.n_actions = int(sizes[-1])
        self.dueling = cfg.dueling
        self.sizes = network_sizes(sizes, cfg.dueling)
        self.cfg = cfg
        self.net = StackedMLP(self.sizes, flat)
        self.target = StackedMLP(self.sizes, flat.clone())
        self.average = StackedMLP(self.sizes, flat.clone()) if cfg.acting_weights == "ema" else None
        self.opt = StackedAdam(flat, cfg.lr)
        self.device = device
        self._numpy_views()

    @property
    def acting(self) -> StackedMLP:
        """The networks that act greedily (``cfg.acting_weights``): online, target or the average."""
        if self.average is not None:
            return self.average
        return self.target if self.cfg.acting_weights == "target" else self.net

    def _numpy_views(self) -> None:
        """Numpy views of the behaviour weights (CPU only: acting then needs no copy per step)."""
        flat = (self.acting if self.cfg.acting_behaviour else self.net).flat
        self.np_weights = self._views(flat.detach().numpy()) if flat.device.type == "cpu" else None

    def _views(self, arr: np.ndarray) -> list[np.ndarray]:
        count = arr.shape[0]
        out = []
        for offset, shape in self.net.entries:
            view = arr[:, offset : offset + math.prod(shape)]
            out.append(view.reshape(count, *shape) if len(shape) == 2 else view.reshape(count, 1, shape[0]))
        return out

    @property
    def n_rows(self) -> int:
        """Number of networks (seeds) in the stack."""
        return self.net.n_networks

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions of every row for one observation each, ``obs`` of shape ``(K, obs_dim)``,
        by the behaviour weights (the online ones, or the acting ones with ``acting_behaviour``;
        with dueling heads the advantages decide: ``V`` and ``mean A`` are the same for every action)."""
        if self.np_weights is not None:
            weights = self.np_weights
        else:
            behaviour = self.acting if self.cfg.acting_behaviour else self.net
            weights = self._views(behaviour.flat.cpu().numpy())
        hidden = obs[:, None, :]
        last = len(weights) // 2 - 1
        with np.errstate(all="ignore"):  # a diverged network is reported by its loss, not here
            for i in range(last + 1):
                hidden = np.matmul(hidden, weights[2 * i]) + weights[2 * i + 1]
                if i < last:
                    np.maximum(hidden, 0.0, out=hidden)
        return np.asarray(np.argmax(hidden[:, 0, : self.n_actions], axis=1))

    def learn(
        self, batch: Batch, mask: np.ndarray | None = None, lrs: list[float] | None = None
    ) -> torch.Tensor:
        """One gradient step of every row on its minibatch; returns each row's loss, ``(K,)``.

        Rows where ``mask`` is False keep their weights and Adam state; ``lrs``: each row's
        learning rate (a schedule), else the config's ``lr``.
        """
        cfg, device = self.cfg, self.device
        obs = torch.from_numpy(batch.obs).to(device)
        next_obs = torch.from_numpy(batch.next_obs).to(device)
        actions = torch.from_numpy(batch.actions).to(device)[..., None]
        rewards = torch.from_numpy(batch.rewards).to(device)
        terminal = torch.from_numpy(batch.terminal).to(device)
        size = cfg.batch_size
        # n-step transitions bootstrap with gamma**k, k the rewards each sums
        gamma = (
            cfg.gamma if cfg.n_step == 1 else torch.pow(cfg.gamma, torch.from_numpy(batch.steps).to(device))
        )
        q_next_target, _ = self.target.forward(next_obs)
        if self.dueling:
            q_next_target = dueling_q(q_next_target)
        if cfg.double:  # one forward pass of the online net over s and s' together
            q, cache = self.net.forward(torch.cat([obs, next_obs], dim=1), cache=True)
            if self.dueling:
                q = dueling_q(q)
            q_s = q[:, :size]
            targets = ddqn_targets(q[:, size:], q_next_target, rewards, terminal, gamma)
        else:  # the online net's values of s' are not needed
            q_s, cache = self.net.forward(obs, cache=True)
            if self.dueling:
                q_s = dueling_q(q_s)
            targets = dqn_targets(q_next_target, rewards, terminal, gamma)
        demo = torch.from_numpy(batch.demo).to(device).to(q_s.dtype) if cfg.margin_loss_weight > 0 else None
        loss, dq = loss_and_output_gradient(q_s, actions, targets, demo, cfg)
        assert cache is not None
        if self.dueling:
            dq = dueling_backward(dq)
        grad = self.net.backward(cache, dq, rows=size)  # rows=size: s' carries no loss
        if cfg.grad_clip_norm is not None:
            clip_rows_(grad, cfg.grad_clip_norm)
        if lrs is None:
            self.opt.step(grad, mask)
        else:
            self.opt.step(grad, mask, lrs)
        if self.average is not None:
            self.update_average(mask)
        return loss

    def update_average(self, mask: np.ndarray | None = None) -> None:
        """``average <- d average + (1 - d) online`` (``d = acting_ema_decay``) of the rows where ``mask``."""
        assert self.average is not None
        decay = self.cfg.acting_ema_decay
        mixed = self.average.flat * decay + self.net.flat * (1.0 - decay)
        if mask is None:
            self.average.flat.copy_(mixed)
        else:
            keep = torch.as_tensor(mask, device=self.device)[:, None]
            self.average.flat.copy_(torch.where(keep, mixed, self.average.flat))

    def keep(self, rows: list[int]) -> None:
        """Drop every row not in ``rows`` (seeds that finished)."""
        index = torch.as_tensor(rows, dtype=torch.long, device=self.device)
        flat = self.net.flat.index_select(0, index)
        self.opt = self.opt.select(rows, flat)
        self.net = StackedMLP(self.sizes, flat)
        self.target = StackedMLP(self.sizes, self.target.flat.index_select(0, index))
        if self.average is not None:
            self.average = StackedMLP(self.sizes, self.average.flat.index_select(0, index))
        self._numpy_views()

    def copy_target(self, row: int | None = None) -> None:
        """Target network <- online network, of ``row`` (``None``: every row)."""
        if row is None:
            self.target.flat.copy_(self.net.flat)
        else:
            self.target.flat[row].copy_(self.net.flat[row])

    def soft_target(self, tau: float, mask: np.ndarray | None) -> None:
        """Polyak averaging ``target <- (1 - tau) target + tau online`` of the rows where ``mask``."""
        mixed = self.target.flat * (1.0 - tau) + self.net.flat * tau
        if mask is None:
            self.target.flat.copy_(mixed)
        else:
            keep = torch.as_tensor(mask, device=self.device)[:, None]
            self.target.flat.copy_(torch.where(keep, mixed, self.target.flat))

    def policy(self, row: int) -> QNetworkPolicy:
        """A greedy policy holding a copy of row ``row``'s acting weights (the online ones by
        default; dueling heads folded into a plain last layer, :func:`fold_dueling`)."""
        weights = self.acting.numpy_weights(row)
        return QNetworkPolicy(fold_dueling(weights) if self.dueling else weights)
