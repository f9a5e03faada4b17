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
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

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
        ones = torch.ones(grad_out.shape[0], 1, r, dtype=grad_out.dtype, device=grad_out.device)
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
        kwargs = {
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
                [self._p[r]], [grads[r]], [self._m[r]], [self._v[r]], [], [self.steps[r]],
                lr=float(lrs[r]), beta1=self.beta1, beta2=self.beta2, weight_decay=0.0,
                eps=self.eps, amsgrad=False, maximize=False,
            )  # fmt: skip


def clip_rows_(grad: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Scale each row of ``grad`` (``(K, P)``) in place to L2 norm at most ``max_norm``.

    The coefficient is ``torch.nn.utils.clip_grad_norm_``'s, ``min(1, max_norm / (norm + 1e-6))``,
    with each row's norm over all of that network's parameters (the zero padding adds nothing).
    """
    norms = torch.linalg.vector_norm(grad, dim=1, keepdim=True)
    grad.mul_(torch.clamp(max_norm / (norms + 1e-6), max=1.0))
    return grad
