"""PPO's minibatch update written out by hand: forward, loss, gradient, clipping and Adam in few large ops.

Why: a minibatch update of 16 members (two 64x64 MLPs, 125 samples each) is ~0.1 GFLOP, but through
autograd, per-parameter clipping and a per-parameter Adam it took ~200 small operations whose
dispatch cost, not arithmetic, set its speed (single-digit GFLOP/s on a core whose batched matmul
reaches ~45). Here:

* **one flat buffer** (:class:`FlatParams`) holds every member's parameters as a ``(P, n)`` tensor;
  each parameter (the networks' weights and biases, ``log_std``) is a view of its columns, so the
  networks, checkpoints and member states see the same tensors as before. The gradient is one
  ``(P, n)`` tensor too, so per-member clipping is one norm per row and Adam (:class:`FlatAdam`) is
  eight elementwise operations on the whole population;
* **the gradient is derived, not traced** (:func:`ppo_minibatch`): the forward pass keeps each
  layer's activations and the backward pass is the chain rule written out, with the values autograd
  gives (``torch.minimum``'s tie splits the gradient in half, ``clamp`` passes it on its closed
  interval, ``tanh``'s derivative is ``1 - y^2`` of the output).

The arithmetic is that of the autograd version to float rounding, not bit for bit: the gradient
norm is summed over one row instead of parameter by parameter, and products are grouped
differently. ``tests/test_numerics.py`` checks the losses, every gradient, the clipped norms and
the Adam step against autograd, ``torch.nn.utils.clip_grad_norm_`` and ``torch.optim.Adam``.
A member's numbers still never depend on how many members share the process: every operation works
on each member's rows (reductions over the sample or parameter axis, batched matmuls per member).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from .device import cpu_copy

__all__ = ["FlatAdam", "FlatParams", "MinibatchResult", "ppo_minibatch"]

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


class FlatParams:
    """The parameters ``params`` (each ``(P, ...)``) re-homed as column blocks of one ``(P, n)`` tensor.

    After construction every parameter's ``.data`` is a view of :attr:`flat`, holding the values it
    had; in-place writes through either side are seen by the other. :attr:`grad` is a ``(P, n)``
    buffer with the same layout, and :meth:`views` gives each parameter's block of it.
    """

    def __init__(self, params: Sequence[torch.Tensor]):
        self.params = list(params)
        P = self.params[0].shape[0]
        if any(p.shape[0] != P for p in self.params):
            raise ValueError("every parameter needs the member dimension first, of the same size")
        self.shapes = [tuple(p.shape) for p in self.params]
        sizes = [p[0].numel() for p in self.params]
        self.offsets = [0]
        for s in sizes:
            self.offsets.append(self.offsets[-1] + s)
        dev, dtype = self.params[0].device, self.params[0].dtype
        self.flat = torch.cat([p.detach().reshape(P, -1) for p in self.params], 1).to(dev, dtype)
        for k, p in enumerate(self.params):
            p.data = self._view(self.flat, k)
        self.grad = torch.zeros_like(self.flat)

    def _view(self, buf: torch.Tensor, k: int) -> torch.Tensor:
        return buf[:, self.offsets[k]:self.offsets[k + 1]].view(self.shapes[k])

    def views(self, buf: torch.Tensor) -> list[torch.Tensor]:
        """Each parameter's block of a ``(P, n)`` buffer with this layout, shaped as the parameter."""
        return [self._view(buf, k) for k in range(len(self.params))]

    def write_grad(self, grads: Sequence[torch.Tensor]) -> torch.Tensor:
        """Store one gradient per parameter (same order and shapes) in :attr:`grad`; returns it."""
        P = self.flat.shape[0]
        torch.cat([g.reshape(P, -1) for g in grads], 1, out=self.grad)
        return self.grad


@torch.no_grad()
def clip_rows_(grad: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Scale each row of ``grad`` ``(P, n)`` to an L2 norm of at most ``max_norm`` (as
    ``torch.nn.utils.clip_grad_norm_`` scales one member's gradients); returns the norms before, ``(P,)``."""
    norms = grad.pow(2).sum(1).sqrt()
    coef = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    grad.mul_(coef.unsqueeze(1))
    return norms


class FlatAdam:
    """Adam on a :class:`FlatParams` buffer, with a learning rate per member (a ``(P,)`` float64 tensor).

    The same update as :class:`~assistrl.trainer.nets.StackedAdam` (and so as ``torch.optim.Adam`` on
    each member's slices, no weight decay, one step count shared by the members), elementwise on the
    whole ``(P, n)`` buffer at once. :attr:`m` and :attr:`v` are per-parameter views of the moments,
    in the parameters' order, so member states and checkpoints name them as before.
    """

    def __init__(self, flat: FlatParams, lr: torch.Tensor, betas=(0.9, 0.999), eps: float = 1e-5):
        self.flat = flat
        self.lr = lr.clone().double()
        self.b1, self.b2 = betas
        self.eps = eps
        self.t = 0
        self.m_flat = torch.zeros_like(flat.flat)
        self.v_flat = torch.zeros_like(flat.flat)
        self.m = flat.views(self.m_flat)
        self.v = flat.views(self.v_flat)

    @torch.no_grad()
    def step(self, grad: torch.Tensor, active: torch.Tensor | None = None) -> None:
        """One Adam step with ``grad`` ``(P, n)``; members where ``active`` is False keep their weights and
        moments exactly (the shared step count still advances, as in ``StackedAdam``)."""
        self.t += 1
        c1 = 1 - self.b1 ** self.t
        c2 = 1 - self.b2 ** self.t
        m, v, w = self.m_flat, self.v_flat, self.flat.flat
        if active is not None:
            frozen = torch.nonzero(~active).flatten()
            saved = [(t, t[frozen].clone()) for t in (m, v, w)]
        m.mul_(self.b1).add_(grad, alpha=1 - self.b1)
        v.mul_(self.b2).addcmul_(grad, grad, value=1 - self.b2)
        denom = (v / c2).sqrt_().add_(self.eps)
        lr = (self.lr.to(w.dtype) / c1).unsqueeze(1)
        w.sub_((m * lr).div_(denom))
        if active is not None:
            for t, old in saved:
                t[frozen] = old

    def member_state(self, i: int) -> dict[str, torch.Tensor]:
        """A CPU copy of member ``i``'s moments and learning rate (as ``StackedAdam.member_state``)."""
        out = {f"m{j}": cpu_copy(m[i]) for j, m in enumerate(self.m)}
        out.update({f"v{j}": cpu_copy(v[i]) for j, v in enumerate(self.v)})
        out["lr"] = cpu_copy(self.lr[i])
        return out


# -- the stacked MLP, forward with its activations kept, and backward -------------------------------
Layers = Sequence[tuple[torch.Tensor, torch.Tensor]]


def _act(x: torch.Tensor, activation: str) -> torch.Tensor:
    if activation == "tanh":  # 2 sigmoid(2x) - 1, as nets._fast_tanh computes it
        return torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)
    return torch.relu(x)


def mlp_forward(layers: Layers, x: torch.Tensor, activation: str) -> list[torch.Tensor]:
    """``[x, h_1, ..., out]``: the input and every layer's output (after the activation, but the last),
    computed as :class:`~assistrl.trainer.nets.StackedMLP` computes them."""
    outs = [x]
    last = len(layers) - 1
    for k, (w, b) in enumerate(layers):
        if w.shape[-1] == 1:  # a one-unit head as a product and a sum (see StackedMLP.forward)
            x = (x * w.transpose(1, 2)).sum(-1, keepdim=True) + b
        else:
            x = torch.baddbmm(b, x, w)
        if k != last:
            x = _act(x, activation)
        outs.append(x)
    return outs


def mlp_backward(layers: Layers, outs: list[torch.Tensor], grad_out: torch.Tensor,
                 activation: str) -> list[torch.Tensor]:
    """The gradients ``[dW_1, ..., dW_L, db_1, ..., db_L]`` (the order of ``StackedMLP.parameters()``)
    of a loss whose gradient with respect to the network's output is ``grad_out`` (``outs`` from
    :func:`mlp_forward`). The input gets none."""
    dws: list[torch.Tensor] = []
    dbs: list[torch.Tensor] = []
    g = grad_out
    last = len(layers) - 1
    for k in range(last, -1, -1):
        w, _ = layers[k]
        if k != last:  # through the activation, from its output
            y = outs[k + 1]
            g = g * (1.0 - y * y) if activation == "tanh" else g * (y > 0)
        x = outs[k]
        if w.shape[-1] == 1:
            dw = (x * g).sum(1, keepdim=True).transpose(1, 2)
        else:
            dw = torch.bmm(x.transpose(1, 2), g)
        dbs.append(g.sum(1, keepdim=True))
        dws.append(dw)
        if k:
            g = g * w.transpose(1, 2) if w.shape[-1] == 1 else torch.bmm(g, w.transpose(1, 2))
    return dws[::-1] + dbs[::-1]


@dataclass
class MinibatchResult:
    """One minibatch's per-member losses ``(P,)`` (as optimised) and diagnostics, and the gradient of
    ``policy_loss + vf_coef * value_loss - ent_coef * entropy`` with respect to every parameter."""

    policy_loss: torch.Tensor
    value_loss: torch.Tensor
    entropy: torch.Tensor
    approx_kl: torch.Tensor
    clip_fraction: torch.Tensor
    grads: list[torch.Tensor]  # the actor's weights then biases, the critic's, then log_std's (continuous)


@torch.no_grad()
def ppo_minibatch(actor: Layers, critic: Layers, log_std: torch.Tensor | None, activation: str,
                  x: torch.Tensor, actions: torch.Tensor, logp_old: torch.Tensor, adv: torch.Tensor,
                  ret: torch.Tensor, clip_coef: float, vf_coef: float, ent_coef: float,
                  norm_adv: bool) -> MinibatchResult:
    """PPO's loss on one minibatch of every member, and its gradient, without autograd.

    ``x`` ``(P, B, obs)``; ``actions`` ``(P, B)`` (discrete, ``log_std`` None) or ``(P, B, d)``;
    ``logp_old``, ``adv``, ``ret`` ``(P, B)``. Member ``i``'s loss is the mean over its ``B`` samples of
    ``-min(r A, clip(r, 1 - eps, 1 + eps) A) + vf_coef 0.5 (V - R)^2 - ent_coef H`` with
    ``r = exp(logp - logp_old)`` and ``A`` the advantages, normalised per member when ``norm_adv``.
    """
    B = x.shape[1]
    a_outs = mlp_forward(actor, x, activation)
    c_outs = mlp_forward(critic, x, activation)
    head, value = a_outs[-1], c_outs[-1].squeeze(-1)
    discrete = log_std is None
    if discrete:
        lsm = head.log_softmax(-1)
        probs = lsm.exp()
        logp = lsm.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        entropy = -(probs * lsm).sum(-1)
    else:
        assert log_std is not None
        inv_std = torch.exp(-log_std).unsqueeze(1)
        z = (actions - head) * inv_std
        logp = (-0.5 * z.pow(2) - log_std.unsqueeze(1) - _HALF_LOG_2PI).sum(-1)
        entropy = (0.5 + _HALF_LOG_2PI + log_std).sum(-1).unsqueeze(1).expand(logp.shape)
    a = adv
    if norm_adv:
        a = (a - a.mean(1, keepdim=True)) / (a.std(1, keepdim=True) + 1e-8)
    log_ratio = logp - logp_old
    ratio = log_ratio.exp()
    clipped = ratio.clamp(1 - clip_coef, 1 + clip_coef)
    unc, clp = ratio * a, clipped * a
    pg = -torch.minimum(unc, clp).mean(1)
    err = value - ret
    v_loss = 0.5 * err.pow(2).mean(1)
    ent = entropy.mean(1)
    approx_kl = ((ratio - 1) - log_ratio).mean(1)
    clip_frac = ((ratio - 1).abs() > clip_coef).float().mean(1)

    # d(loss)/d(logp) = -A r / B where the unclipped side is the minimum, else 0. This is autograd's
    # rule for min (a tie gives each side half) and clamp (passes the gradient on [lo, hi]) with the
    # cases folded: a tie happens either inside [lo, hi], where both halves pass, or where A = 0, where
    # there is no gradient; outside [lo, hi] with the clipped side smaller, neither side passes.
    g_logp = (unc <= clp) * a * ratio * (-1.0 / B)
    if discrete:
        # d(loss)/d(log_softmax): the chosen action's log-probability, and -ent_coef * H / B with
        # dH/dl_k = -p_k (l_k + 1); then log_softmax's backward g - softmax * sum(g)
        g_lsm = probs * (lsm + 1.0) * (ent_coef / B)
        g_lsm.scatter_add_(-1, actions.unsqueeze(-1), g_logp.unsqueeze(-1))
        g_head = g_lsm - probs * g_lsm.sum(-1, keepdim=True)
        g_log_std = None
    else:
        # logp = sum_d -z^2/2 - log_std_d - c, z = (action - mean) / std: dlogp/dmean = z / std,
        # dlogp/dlog_std = z^2 - 1; the entropy's mean gives d/dlog_std = 1
        gl = g_logp.unsqueeze(-1)
        g_head = gl * z * inv_std
        g_log_std = (gl * (z * z - 1.0)).sum(1) - ent_coef
    g_value = (err * (vf_coef / B)).unsqueeze(-1)
    grads = mlp_backward(actor, a_outs, g_head, activation) + mlp_backward(critic, c_outs, g_value, activation)
    if g_log_std is not None:
        grads.append(g_log_std)
    return MinibatchResult(pg, v_loss, ent, approx_kl, clip_frac, grads)
