"""Every member's randomness is its own: one set of random streams per member, drawn in one call.

With one generator for a whole population, member ``i``'s random numbers (initial weights, sampled
actions, minibatch orders, replay indices, exploration noise) would depend on how many members come
before it in the same process. With :class:`MemberRNG` they depend only on the run seed
and the member's *id* (its index in the whole population), so a member trains the same whether it
sits in a population of 16 in one process or in a shard of 4 on another machine (the Ray executor),
and results do not depend on how members are grouped.

Each member has two streams (one of float64 uniforms, one of float32 standard normals), each a
``torch.Generator`` seeded from ``(seed, member, stream)`` with :class:`numpy.random.SeedSequence`, plus
one more for its initial weights (:meth:`MemberRNG.init_generator`). Drawing ``P`` small tensors from
``P`` generators at every environment step would cost ``P`` calls where one sufficed before, so each
stream is drawn in chunks of ``chunk`` numbers per member (one ``torch.rand``/``torch.randn`` call per
member per chunk) and handed out in slices of the stacked ``(P, chunk)`` buffer. Every member consumes
the same count at every call (the members step in lockstep), so one read position serves all. A
member's ``k``-th number is the same whatever the chunk size, as long as it is a multiple of 16 (torch
fills normals in blocks of 16, and a block cut short is drawn differently), so the chunking is
invisible in results.

From the two streams come uniforms, normals, integers below a bound (``floor(u * high)``, float64, so
exact to 2**-53 for any bound below 2**31) and permutations (the argsort of ``n`` uniforms).

Devices: the generators are ``torch.Generator`` objects on CPU, and every number is drawn on CPU
whatever device the population trains on; each chunk is then moved to that device in one copy
(``device``). A member's numbers therefore do not depend on the device (nor on a GPU's random number
generator), and on CPU nothing is moved at all.

The state (each stream's generator state at the start of its current chunk, and the read position)
is plain CPU tensors, per member along the first dimension, so a checkpoint of a sharded population is
the concatenation of its shards' states.

>>> rng = MemberRNG(seed=0, members=[0, 1, 2])
>>> rng.uniform(4).shape
torch.Size([3, 4])
>>> a = MemberRNG(seed=0, members=[0, 1, 2]).normal(5)
>>> b = MemberRNG(seed=0, members=[1]).normal(5)   # member 1 alone: the same numbers
>>> bool((a[1] == b[0]).all())
True
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np
import torch

from ..validation import is_int

__all__ = ["MemberRNG", "member_seed"]

#: stream ids mixed into each member's seed (distinct, arbitrary)
_UNIFORM, _NORMAL, _INIT = 1, 2, 3
_BELOW_ONE = float(np.nextafter(np.float32(1.0), np.float32(0.0)))


def member_seed(seed: int, member: int, stream: int) -> int:
    """A 63-bit seed for ``stream`` of member ``member`` of a run seeded ``seed``."""
    words = np.random.SeedSequence([int(seed), int(member), int(stream), 0x4D454D42]).generate_state(2, dtype=np.uint32)
    return int(words[0]) | (int(words[1] & 0x7FFFFFFF) << 32)


class _Stream:
    """One kind of number for every member, in chunks (see the module docstring)."""

    def __init__(self, seeds: Sequence[int], chunk: int, normal: bool, device: torch.device):
        self.gens = [torch.Generator(device="cpu").manual_seed(s) for s in seeds]
        self.chunk = chunk
        self.normal = normal
        self.device = device
        self.buf: torch.Tensor | None = None
        self.pos = chunk  # nothing drawn yet: the first take() draws a chunk
        self.start_states = [g.get_state() for g in self.gens]

    def _refill(self) -> None:
        self.start_states = [g.get_state() for g in self.gens]
        cpu = torch.device("cpu")
        if self.normal:
            rows = [torch.randn(self.chunk, generator=g, device=cpu) for g in self.gens]
        else:
            rows = [torch.rand(self.chunk, generator=g, dtype=torch.float64, device=cpu) for g in self.gens]
        buf = torch.stack(rows)
        self.buf = buf if self.device.type == "cpu" else buf.to(self.device)  # drawn on CPU, moved once
        self.pos = 0

    def take(self, n: int) -> torch.Tensor:
        """The next ``n`` numbers of every member, ``(P, n)`` (a view when they lie in one chunk)."""
        if self.pos + n <= self.chunk and self.buf is not None:
            out = self.buf[:, self.pos:self.pos + n]
            self.pos += n
            return out
        parts = []
        need = n
        while need:
            if self.pos == self.chunk or self.buf is None:
                self._refill()
            k = min(need, self.chunk - self.pos)
            parts.append(cast(torch.Tensor, self.buf)[:, self.pos:self.pos + k])  # _refill set it
            self.pos += k
            need -= k
        return torch.cat(parts, 1) if len(parts) > 1 else parts[0]

    def state_dict(self) -> dict:
        return {"states": torch.stack(self.start_states),
                "pos": torch.tensor([self.pos] * len(self.gens), device="cpu")}

    def load_state_dict(self, state: dict) -> None:
        states, pos = state["states"].cpu(), state["pos"].cpu()
        if states.shape[0] != len(self.gens):
            raise ValueError(f"random state holds {states.shape[0]} members, this population has {len(self.gens)}")
        if not bool((pos == pos[0]).all()):
            raise ValueError("random state: members are at different positions of their streams")
        for g, s in zip(self.gens, states):
            g.set_state(s.clone())
        self.start_states = [s.clone() for s in states]
        p = int(pos[0])
        if p < self.chunk:
            self._refill()  # from the saved start states: the same chunk as before
            self.pos = p
        else:
            self.buf, self.pos = None, self.chunk


class MemberRNG:
    """Random numbers for members ``members`` of a run seeded ``seed``, each member from its own streams.

    Every method returns a tensor whose first dimension is the member (``P = len(members)``).

    :param seed: the population's seed
    :param members: the members' ids in the whole population (``range(P)`` for an unsharded one)
    :param chunk: numbers drawn per member per generator call, a multiple of 16 (a speed knob; results do
        not depend on it)
    :param device: where the numbers are handed out; they are drawn on CPU whatever it is (the module
        docstring), so they do not depend on it
    """

    def __init__(self, seed: int, members: Sequence[int], chunk: int = 8192, device: str | torch.device = "cpu"):
        self.seed = int(seed)
        self.members = [int(m) for m in members]
        if not self.members:
            raise ValueError("MemberRNG needs at least one member")
        if not is_int(chunk) or chunk < 16 or chunk % 16:
            raise ValueError(f"chunk must be a positive multiple of 16, got {chunk!r}")
        self.P = len(self.members)
        self.device = torch.device(device)
        self._u = _Stream([member_seed(seed, m, _UNIFORM) for m in self.members], chunk, normal=False,
                          device=self.device)
        self._n = _Stream([member_seed(seed, m, _NORMAL) for m in self.members], chunk, normal=True,
                          device=self.device)

    def init_generator(self, k: int) -> torch.Generator:
        """A fresh CPU generator for the initial weights of the ``k``-th member (position ``k`` here)."""
        return torch.Generator(device="cpu").manual_seed(member_seed(self.seed, self.members[k], _INIT))

    def uniform(self, *shape: int) -> torch.Tensor:
        """float32 uniforms in [0, 1), ``(P, *shape)``."""
        u = self._u.take(_numel(shape))
        return u.float().clamp_(max=_BELOW_ONE).view(self.P, *shape)

    def uniform64(self, *shape: int) -> torch.Tensor:
        """float64 uniforms in [0, 1), ``(P, *shape)``."""
        return self._u.take(_numel(shape)).reshape(self.P, *shape)

    def normal(self, *shape: int) -> torch.Tensor:
        """float32 standard normals, ``(P, *shape)``."""
        return self._n.take(_numel(shape)).reshape(self.P, *shape)

    def integers(self, high: int | torch.Tensor, *shape: int) -> torch.Tensor:
        """int64 uniform on ``[0, high)``, ``(P, *shape)``; ``high`` an int >= 1 or a tensor of such
        bounds that broadcasts against ``(P, *shape)``."""
        u = self.uniform64(*shape)
        high_t = torch.as_tensor(high, dtype=torch.int64, device=u.device)
        return torch.minimum((u * high_t.double()).long(), high_t - 1)

    def permutation(self, n: int) -> torch.Tensor:
        """A uniformly random permutation of ``range(n)`` per member, ``(P, n)``."""
        return torch.argsort(self.uniform64(n), dim=1)

    def state_dict(self) -> dict:
        """Plain CPU tensors, member along the first dimension (shards concatenate)."""
        return {"uniform": self._u.state_dict(), "normal": self._n.state_dict(),
                "members": torch.tensor(self.members, dtype=torch.int64, device="cpu")}

    def load_state_dict(self, state: dict) -> None:
        saved = state["members"].tolist()
        if saved != self.members:
            raise ValueError(f"random state is for members {saved}, this population holds {self.members}")
        self._u.load_state_dict(state["uniform"])
        self._n.load_state_dict(state["normal"])


def _numel(shape: tuple[int, ...]) -> int:
    n = 1
    for s in shape:
        n *= int(s)
    return n
