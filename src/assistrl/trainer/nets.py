"""Stacked-parameter networks: every member's weights in one tensor, one forward pass for all.

A population of ``P`` small MLPs is stored as tensors with a leading member dimension: layer ``l`` has
``weight`` of shape ``(P, in, out)`` and ``bias`` of shape ``(P, 1, out)``, and an input batch of shape
``(P, B, in)`` goes through ``torch.baddbmm`` (a batched matmul) layer by layer. Member ``i`` only ever
touches slice ``i`` of every tensor, so one backward pass of ``sum_i loss_i`` gives each member exactly
the gradient of its own loss; nothing is mixed across members.

``torch.func.functional_call`` with ``vmap`` over stacked module state would do the same; the
explicit ``baddbmm`` form is used because it is the fastest on CPU for these tiny layers (no vmap
dispatch overhead per call) and keeps the state a plain dict of tensors, easy to slice, copy and save.

Also here: per-member gradient-norm clipping, a stacked Adam whose learning rate can differ per member
(PBT may search it), and per-member running observation statistics.

Devices: every tensor is created on the ``device`` given (default CPU). Initial weights are drawn and
orthogonalised on CPU from CPU generators and then moved, so a member starts from the same weights on
every device. ``state_dict`` and ``member_state`` return CPU copies; the loaders copy onto the device.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch
from torch import nn

from .device import cpu_copy

__all__ = ["RunningMeanStd", "StackedAdam", "StackedMLP", "clip_grad_norm_per_member"]

class _Tanh(torch.autograd.Function):
    """``tanh(x)`` computed as ``2 * sigmoid(2x) - 1``, with the backward ``g * (1 - y^2)``.

    The same function to float rounding in absolute terms: within two machine epsilons of
    ``torch.tanh`` (float32: < 2.4e-7, float64: < 4.5e-16; ``tests/test_numerics.py``). The relative
    error is larger near 0, where ``sigmoid(2x)`` is close to 0.5: in float32 it grows as about
    ``1e-7 / |x|`` (7e-5 at ``|x| = 1e-3``) and ``y = 0`` for ``|x| < 4.5e-8``, which an activation
    followed by a linear layer does not notice. Measured here, PyTorch's CPU tanh kernel takes
    400 us on a (16, 125, 64) float32 tensor where sigmoid takes 55 us, and tanh was the largest
    single cost of a PPO update.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        y = torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (y,) = ctx.saved_tensors
        return grad * (1.0 - y * y)


def _fast_tanh(x: torch.Tensor) -> torch.Tensor:
    if not torch.is_grad_enabled():  # inference: the same arithmetic without autograd.Function's overhead
        return torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)
    return _Tanh.apply(x)


_ACTIVATIONS = {"tanh": _fast_tanh, "relu": torch.relu}


class StackedMLP(nn.Module):
    """``P`` independent MLPs evaluated in one pass.

    :param population: number of members ``P``
    :param sizes: layer widths including input and output, e.g. ``(8, 64, 64, 4)``
    :param activation: ``"tanh"`` or ``"relu"`` between hidden layers
    :param out_gain: orthogonal-init gain of the last layer (hidden layers use ``sqrt(2)``)
    :param generator: CPU torch generator for the initialisation (determinism), or one per member (then
        member ``p``'s weights depend on ``generator[p]`` only, drawn layer by layer)
    :param device: where the weights live; they are drawn on CPU and moved there, so they do not depend on it
    """

    def __init__(self, population: int, sizes: Sequence[int], activation: str = "tanh", out_gain: float = 1.0,
                 generator: torch.Generator | Sequence[torch.Generator] | None = None,
                 device: str | torch.device = "cpu"):
        super().__init__()
        device = torch.device(device)
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        self.population = population
        self.sizes = tuple(int(s) for s in sizes)
        self.act = _ACTIVATIONS[activation]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        n_layers = len(self.sizes) - 1
        if isinstance(generator, Sequence):
            if len(generator) != population:
                raise ValueError(f"need one generator per member ({population}), got {len(generator)}")
            gens: list[torch.Generator | None] = list(generator)
        else:
            gens = [generator] * population
        for layer, (i, o) in enumerate(zip(self.sizes[:-1], self.sizes[1:])):
            gain = out_gain if layer == n_layers - 1 else math.sqrt(2.0)
            w = torch.empty(population, i, o, device="cpu")
            for p in range(population):
                w[p] = _orthogonal(i, o, gain, gens[p])
            self.weights.append(nn.Parameter(w if device.type == "cpu" else w.to(device)))
            self.biases.append(nn.Parameter(torch.zeros(population, 1, o, device=device)))
        # the layers as a plain tuple: iterating ParameterLists costs more than the tiny layers themselves
        # (parameters are only ever changed in place, so the tuple stays valid)
        self._layers = tuple(zip(self.weights, self.biases))

    @classmethod
    def concat(cls, nets: Sequence[StackedMLP]) -> StackedMLP:
        """One network of ``sum(P_k)`` members: the members of ``nets`` (alike in sizes and activation) one
        after another, their weights copied (not shared). Twin critics stacked this way run as one batched
        product per layer; member ``p`` of ``nets[k]`` is member ``k * P + p`` of the result."""
        first = nets[0]
        if any(n.sizes != first.sizes or n.act is not first.act for n in nets):
            raise ValueError("StackedMLP.concat needs networks of the same sizes and activation")
        out = cls.__new__(cls)
        nn.Module.__init__(out)
        out.population = sum(n.population for n in nets)
        out.sizes, out.act = first.sizes, first.act
        with torch.no_grad():
            out.weights = nn.ParameterList([nn.Parameter(torch.cat([n.weights[j] for n in nets]))
                                            for j in range(len(first.weights))])
            out.biases = nn.ParameterList([nn.Parameter(torch.cat([n.biases[j] for n in nets]))
                                           for j in range(len(first.biases))])
        out._layers = tuple(zip(out.weights, out.biases))
        return out

    def forward(self, x: torch.Tensor, rows: slice | None = None) -> torch.Tensor:
        """``x``: ``(P, B, in)`` -> ``(P, B, out)``; with ``rows``, only those members' networks (``x`` then
        has one row per member of ``rows``)."""
        last = len(self._layers) - 1
        layers = self._layers if rows is None else tuple((w[rows], b[rows]) for w, b in self._layers)
        for layer, (w, b) in enumerate(layers):
            if w.shape[-1] == 1:
                # a one-unit layer (a value head) as a product and a sum over the inputs: torch's batched
                # matmul takes another kernel for a matrix-vector product when the batch (P) is 1, which
                # rounds differently, and a member's value must not depend on how many members share
                # its process (tests/test_rng.py)
                x = (x * w.transpose(1, 2)).sum(-1, keepdim=True) + b
            else:
                x = torch.baddbmm(b, x, w)
            if layer != last:
                x = self.act(x)
        # in the weights' dtype: under autocast (a bf16 update, trainer/device.py) the products' bf16 output
        # goes on in float32, as the heads' losses and the actions' tanh need; a no-op otherwise
        return x if x.dtype == w.dtype else x.to(w.dtype)


def _orthogonal(rows: int, cols: int, gain: float, generator: torch.Generator | None) -> torch.Tensor:
    """An orthogonal ``(rows, cols)`` matrix scaled by ``gain`` (as ``nn.init.orthogonal_``, seeded).

    The QR decomposition runs on one thread: LAPACK rounds differently on two, and a member's initial
    weights must not depend on the thread count of the process it is built in (a Ray actor with one
    CPU, a local run with two). Drawn and decomposed on CPU (``generator`` is a CPU generator)."""
    flat = torch.randn(max(rows, cols), min(rows, cols), generator=generator, device="cpu")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        q, r = torch.linalg.qr(flat)
    finally:
        torch.set_num_threads(threads)
    q = q * torch.sign(torch.diagonal(r)).unsqueeze(0)
    if rows < cols:
        q = q.T
    return gain * q[:rows, :cols]


@torch.no_grad()
def clip_grad_norm_per_member(params: Iterable[torch.Tensor], max_norm: float) -> torch.Tensor:
    """Clip each member's gradient (over all ``params``) to ``max_norm``; returns the norms ``(P,)``.

    Every parameter has the member dimension first. Member ``i``'s norm is computed over slice ``i`` of
    all gradients, so one member's large gradient never shrinks another member's step: member ``i``'s
    slices are scaled as ``torch.nn.utils.clip_grad_norm_(slices, max_norm)`` would scale them.
    """
    grads = [p.grad for p in params if p.grad is not None]
    # the per-parameter sums are added one after another, not reduced as a (params, P) stack: a reduction
    # over the first dimension rounds differently for different P (the SIMD path depends on the row
    # width), and a member's numbers must not depend on how many members share its process
    sq = grads[0].pow(2).flatten(1).sum(1)
    for g in grads[1:]:
        sq = sq + g.pow(2).flatten(1).sum(1)
    norms = sq.sqrt()
    coef = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    torch._foreach_mul_(grads, [coef.view(-1, *([1] * (g.dim() - 1))) for g in grads])
    return norms


class StackedAdam:
    """Adam on stacked parameters, with a learning rate per member (a ``(P,)`` tensor).

    Adam is elementwise, so members are independent; the only shared quantity is the step count,
    which is the same for all members since they update together (a cloned member inherits its
    parent's moments, whose step count is the same). Member ``i``'s slices follow the updates of
    ``torch.optim.Adam(slices, lr=lr[i], betas=betas, eps=eps)`` (no weight decay, no amsgrad, not
    maximising) to float rounding (``tests/test_numerics.py``). Gradient clipping is not part of the
    optimiser: call :func:`clip_grad_norm_per_member` before :meth:`step`.

    The default ``eps = 1e-5`` is SB3's and CleanRL's for PPO (``torch.optim.Adam``'s is ``1e-8``).
    A parameter whose ``.grad`` is ``None`` is skipped in that step (value and moments unchanged), but
    the shared step count still advances, whereas ``torch.optim.Adam`` counts steps per parameter; the
    trainers give every parameter of an optimiser a gradient at every step, where the two agree.

    >>> import torch
    >>> w = torch.zeros(2, 3, requires_grad=True)            # 2 members, 3 weights each
    >>> opt = StackedAdam([w], lr=torch.tensor([0.1, 0.01]))
    >>> w.grad = torch.ones(2, 3)
    >>> opt.step()                            # Adam's first step is about lr * sign(grad)
    >>> [round(x, 6) for x in w[:, 0].tolist()]
    [-0.099999, -0.01]
    """

    def __init__(self, params: Sequence[torch.Tensor], lr: torch.Tensor, betas=(0.9, 0.999), eps: float = 1e-5,
                 groups: int = 1):
        self.params = list(params)
        self.lr = lr.clone().double()
        #: parameters hold ``groups`` stacks of the ``P`` members one after another (``StackedMLP.concat``):
        #: row ``k * P + i`` belongs to member ``i`` and steps with its learning rate
        self.groups = int(groups)
        self.b1, self.b2 = betas
        self.eps = eps
        self.t = 0
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        self.t += 1
        c1 = 1 - self.b1 ** self.t
        c2 = 1 - self.b2 ** self.t
        live = [(p, m, v) for p, m, v in zip(self.params, self.m, self.v) if p.grad is not None]
        if not live:
            return
        ps, ms, vs = (list(x) for x in zip(*live))
        gs = [p.grad for p in ps]
        # the same arithmetic as one loop over parameters, in a few multi-tensor kernels
        torch._foreach_mul_(ms, self.b1)
        torch._foreach_add_(ms, gs, alpha=1 - self.b1)
        torch._foreach_mul_(vs, self.b2)
        torch._foreach_addcmul_(vs, gs, gs, value=1 - self.b2)
        denom = torch._foreach_div(vs, c2)
        torch._foreach_sqrt_(denom)
        torch._foreach_add_(denom, self.eps)
        lr = self.lr.to(ps[0].dtype) / c1
        if self.groups > 1:
            lr = lr.repeat(self.groups)
        steps = torch._foreach_mul(ms, [lr.view(-1, *([1] * (p.dim() - 1))) for p in ps])
        torch._foreach_div_(steps, denom)
        torch._foreach_sub_(ps, steps)

    def _rows(self, t: torch.Tensor, i: int) -> torch.Tensor:
        """Member ``i``'s rows of a moment (one per group)."""
        return t[i] if self.groups == 1 else t.view(self.groups, -1, *t.shape[1:])[:, i]

    def member_state(self, i: int) -> dict[str, torch.Tensor]:
        """A CPU copy of member ``i``'s moments and learning rate."""
        out = {f"m{j}": cpu_copy(self._rows(m, i)) for j, m in enumerate(self.m)}
        out.update({f"v{j}": cpu_copy(self._rows(v, i)) for j, v in enumerate(self.v)})
        out["lr"] = cpu_copy(self.lr[i])
        return out

    def load_member_state(self, i: int, state: dict[str, torch.Tensor]) -> None:
        for j, m in enumerate(self.m):
            self._rows(m, i).copy_(state[f"m{j}"])
        for j, v in enumerate(self.v):
            self._rows(v, i).copy_(state[f"v{j}"])
        self.lr[i] = state["lr"]

    def state_dict(self) -> dict:
        """CPU copies of the learning rates and moments, and the step count."""
        return {"t": self.t, "lr": cpu_copy(self.lr), "m": [cpu_copy(m) for m in self.m],
                "v": [cpu_copy(v) for v in self.v]}

    def load_state_dict(self, state: dict) -> None:
        self.t = int(state["t"])
        self.lr.copy_(state["lr"])
        for dst, src in zip(self.m, state["m"]):
            dst.copy_(src)
        for dst, src in zip(self.v, state["v"]):
            dst.copy_(src)


class RunningMeanStd:
    """Per-member running mean and variance of observations (parallel-update formula), ``(P, dim)``.

    After updates with batches ``x_1, ..., x_k`` of member ``i``'s observations, ``mean[i]`` and
    ``var[i]`` are the mean and the (population, ``ddof=0``) variance of all of them together, whatever
    the batch sizes: the batches' moments are merged exactly (Chan et al.'s pairwise formula, in float64).
    ``tests/test_numerics.py`` checks this against numpy over arbitrary chunkings of one stream.

    Before the first update ``mean`` is 0 and ``var`` 1 (:meth:`normalize` leaves ``x`` as it is, but
    clipped). Unlike SB3's
    ``RunningMeanStd`` there is no pseudo-count (SB3 starts at ``count = 1e-4`` with that mean and
    variance, which biases its statistics by about ``1e-4 / n``); ``count`` starts at 0 and the first
    update replaces the initial values.

    >>> import torch
    >>> rms = RunningMeanStd(population=1, dim=1)
    >>> rms.update(torch.tensor([[[1.0], [2.0]]]))
    >>> rms.update(torch.tensor([[[3.0], [4.0], [5.0]]]))
    >>> rms.mean.tolist(), rms.var.tolist(), rms.count.tolist()
    ([[3.0]], [[2.0]], [5.0])
    """

    def __init__(self, population: int, dim: int, clip: float = 10.0, eps: float = 1e-8,
                 device: str | torch.device = "cpu"):
        self.device = torch.device(device)
        self.mean = torch.zeros(population, dim, dtype=torch.float64, device=self.device)
        self.var = torch.ones(population, dim, dtype=torch.float64, device=self.device)
        self.count = torch.zeros(population, dtype=torch.float64, device=self.device)
        self.clip = clip
        self.eps = eps

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """``x``: ``(P, B, dim)``, a batch of each member's observations (an empty batch changes nothing)."""
        b_count = x.shape[1]
        if b_count == 0:
            return
        x = x.double()
        b_mean = x.mean(1)
        b_var = x.var(1, unbiased=False)
        delta = b_mean - self.mean
        tot = self.count + b_count
        self.mean = self.mean + delta * (b_count / tot).unsqueeze(1)
        m2 = (self.var * self.count.unsqueeze(1) + b_var * b_count
              + delta.pow(2) * (self.count * b_count / tot).unsqueeze(1))
        self.var = m2 / tot.unsqueeze(1)
        self.count = tot

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: ``(P, B, dim)`` float32 -> normalised and clipped."""
        mean = self.mean.to(x.dtype).unsqueeze(1)
        std = (self.var + self.eps).sqrt().to(x.dtype).unsqueeze(1)
        return ((x - mean) / std).clamp(-self.clip, self.clip)

    def member_state(self, i: int) -> dict[str, torch.Tensor]:
        """A CPU copy of member ``i``'s statistics."""
        return {"mean": cpu_copy(self.mean[i]), "var": cpu_copy(self.var[i]), "count": cpu_copy(self.count[i])}

    def load_member_state(self, i: int, state: dict[str, torch.Tensor]) -> None:
        self.mean[i] = state["mean"]
        self.var[i] = state["var"]
        self.count[i] = state["count"]

    def state_dict(self) -> dict:
        """CPU copies of the statistics."""
        return {"mean": cpu_copy(self.mean), "var": cpu_copy(self.var), "count": cpu_copy(self.count)}

    def load_state_dict(self, state: dict) -> None:
        """The statistics of ``state``, copied onto this object's device."""
        self.mean = state["mean"].to(self.device, copy=True)
        self.var = state["var"].to(self.device, copy=True)
        self.count = state["count"].to(self.device, copy=True)
