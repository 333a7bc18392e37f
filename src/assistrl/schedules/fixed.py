"""The schedule protocol and the fixed schedules: alpha as a function of the training iteration (and of
the member).

A :class:`Schedule` is called as ``schedule(iteration, member)`` with a 0-based iteration and returns
the alpha that ``member`` trains with during that iteration. The hand-made schedules here are the
paper's baselines and ablations:

* :class:`NoAssist`: plain training, alpha = 0;
* :class:`Constant`: alpha held constant, one value for everyone or several spread over the members
  (Figure 4 holds 0, 1e-4, 1e-3, 1e-2, 0.1 and 1 across 16 members);
* :class:`Step`: constant, then switched off (Figure 3 switches assist off at iteration 30 of 60);
* :class:`Linear` and :class:`Exponential`: annealing from a start to an end value;
* :class:`Replay`: replay a recorded trace, e.g. the schedule PBT found (:func:`assistrl.run.lineage.lineage_trace`).

Two learn from each member's own results (:attr:`Schedule.learns`): :class:`~assistrl.schedules.adaptive.Adaptive`
(from its alpha-0 evaluation) and :class:`~assistrl.schedules.handover.Handover` (Jump-Start RL's curriculum:
from the learner's own success at its stage).

Everywhere a value may be a sequence, member ``i`` gets ``values[i % len(values)]``.

A spec names a schedule by its options model in :mod:`assistrl.spec.config` (the one registry of schedules,
:func:`assistrl.spec.config.register_schedule`); ``pbt`` and ``pbt-no-assist`` are learned by population based
training (:mod:`assistrl.schedules.pbt`) rather than set in advance. :mod:`assistrl.schedules.curriculum` drives a
:class:`Schedule` in a run.

:func:`assistrl.run.lineage.lineage_trace` recovers, from a PBT results table, the alpha schedule that a
final member's weights actually experienced, which :class:`Replay` replays.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

from ..validation import check_alpha, check_int, check_real, is_real

__all__ = ["Constant", "Exponential", "Linear", "NoAssist", "Replay", "Schedule", "Step"]


def _alphas(value: Any, name: str) -> tuple[float, ...]:
    """A scalar or a non-empty sequence of alphas as a tuple."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} = {value!r} is not allowed: must be a finite number >= 0 or a non-empty "
                         "sequence of them")
    if isinstance(value, Sequence) or (hasattr(value, "__len__") and hasattr(value, "__getitem__")):
        values = list(value)
        if not values:
            raise ValueError(f"{name} = {value!r} is not allowed: must be a finite number >= 0 or a non-empty "
                             "sequence of them")
        return tuple(check_alpha(v, f"{name}[{i}]") for i, v in enumerate(values))
    return (check_alpha(value, name),)


def _count(value: Any, name: str, minimum: int) -> int:
    return check_int(name, value, minimum=minimum)


def _spread(values: tuple[float, ...], member: int) -> float:
    return values[member % len(values)]


def _show(values: tuple[float, ...]) -> str:
    return repr(values[0]) if len(values) == 1 else repr(list(values))


class Schedule:
    """Base class: ``schedule(iteration, member=0) -> alpha``.

    Subclasses implement :meth:`value`; :meth:`__call__` validates the arguments first. A subclass
    sets :attr:`name`; a spec's ``schedule = "<name>"`` is an options model in :mod:`assistrl.spec.config` that
    builds it.
    """

    #: the schedule's name in a spec (set by each named schedule)
    name: ClassVar[str]
    #: whether it learns from each member's results (:meth:`observe`; :class:`~assistrl.schedules.adaptive.Adaptive`
    #: does)
    learns: ClassVar[bool] = False

    def observe(self, iteration: int, member: int, alpha: float, eval_return: float, train_return: float | None = None,
                eval_success: float | None = None, learner_success: float | None = None) -> None:
        """Tell a schedule that :attr:`learns` how ``member``'s iteration went: its alpha, its evaluation at
        alpha 0, its training return and the learner's own success in training (``learner_success``: under a
        jump-start guide, over the episodes not already solved at the hand-over; else the training
        success); a fixed schedule has nothing to learn and ignores it."""

    def state_dict(self) -> dict:
        """What a schedule that learns must continue from (empty for a fixed one)."""
        return {}

    def load_state_dict(self, state: Mapping) -> None:
        """Continue from :meth:`state_dict` (nothing for a fixed schedule)."""

    def __call__(self, iteration: int, member: int = 0) -> float:
        """The alpha ``member`` trains with during (0-based) ``iteration``.

        :param iteration: the training iteration, an integer ``>= 0``
        :param member: the population member, an integer ``>= 0``
        """
        return self.value(_count(iteration, "iteration", 0), _count(member, "member", 0))

    def value(self, iteration: int, member: int) -> float:
        """The alpha for validated arguments; implemented by subclasses."""
        raise NotImplementedError

    def trace(self, iterations: int, member: int = 0) -> list[float]:
        """The alphas of iterations ``0 .. iterations - 1`` for ``member``.

        >>> Step(0.1, until=2).trace(4)
        [0.1, 0.1, 0.0, 0.0]

        :param iterations: how many iterations, an integer ``>= 0``
        :param member: the population member
        """
        return [self(i, member) for i in range(_count(iterations, "iterations", 0))]


class NoAssist(Schedule):
    """No assist: alpha = 0 at every iteration.

    >>> NoAssist()(10, member=3)
    0.0
    """

    name = "none"

    def __init__(self) -> None:
        pass

    def value(self, iteration: int, member: int) -> float:
        return 0.0

    def __repr__(self) -> str:
        return "NoAssist()"


class Constant(Schedule):
    """A constant alpha, the same for everyone or spread over the members.

    >>> Constant(0.01)(59)
    0.01
    >>> figure4 = Constant([0, 1e-4, 1e-3, 1e-2, 0.1, 1])
    >>> [figure4(0, member=m) for m in (0, 1, 5, 6, 7)]
    [0.0, 0.0001, 1.0, 0.0, 0.0001]

    :param alphas: a finite alpha ``>= 0``, or a non-empty sequence of them (member ``i`` gets
        ``alphas[i % len(alphas)]``)
    """

    name = "constant"

    def __init__(self, alphas: float | Sequence[float]) -> None:
        self.alphas = _alphas(alphas, "alphas")

    def value(self, iteration: int, member: int) -> float:
        return _spread(self.alphas, member)

    def __repr__(self) -> str:
        return f"Constant({_show(self.alphas)})"


class Step(Schedule):
    """Like :class:`Constant` before iteration ``until`` (exclusive), then 0.

    >>> figure3 = Step(0.1, until=30)
    >>> figure3(29), figure3(30)
    (0.1, 0.0)

    :param alphas: a finite alpha ``>= 0`` or a non-empty sequence of them, spread over members
    :param until: the first iteration without assist, an integer ``>= 0``
    """

    name = "step"

    def __init__(self, alphas: float | Sequence[float], until: int) -> None:
        self.alphas = _alphas(alphas, "alphas")
        self.until = _count(until, "until", 0)

    def value(self, iteration: int, member: int) -> float:
        return _spread(self.alphas, member) if iteration < self.until else 0.0

    def __repr__(self) -> str:
        return f"Step({_show(self.alphas)}, until={self.until})"


class Linear(Schedule):
    """Linear interpolation from ``start`` (iteration 0) to ``end`` (iteration ``iterations``), then ``end``.

    ``alpha(i) = start + (end - start) * min(i, iterations) / iterations``.

    >>> s = Linear(0.1, 0.0, iterations=10)
    >>> s(0), s(5), s(10), s(50)
    (0.1, 0.05, 0.0, 0.0)

    :param start: alpha at iteration 0: a finite number ``>= 0`` or a non-empty sequence spread over
        members
    :param end: alpha from iteration ``iterations`` on: same form as ``start``
    :param iterations: length of the ramp, an integer ``>= 1``
    """

    name = "linear"

    def __init__(self, start: float | Sequence[float], end: float | Sequence[float], iterations: int) -> None:
        self.start = _alphas(start, "start")
        self.end = _alphas(end, "end")
        self.iterations = _count(iterations, "iterations", 1)

    def value(self, iteration: int, member: int) -> float:
        a, b = _spread(self.start, member), _spread(self.end, member)
        t = min(iteration, self.iterations)
        if t == self.iterations:
            return b
        return max(0.0, a + (b - a) * t / self.iterations)

    def __repr__(self) -> str:
        return f"Linear({_show(self.start)}, {_show(self.end)}, iterations={self.iterations})"


class Exponential(Schedule):
    """Geometric interpolation from ``start`` (iteration 0) to ``end`` (iteration ``iterations``), then ``end``.

    With ``end > 0``: ``alpha(i) = start * (end / start) ** (min(i, iterations) / iterations)``, so
    alpha changes by the same factor every iteration (``start`` and ``end`` must be ``> 0``; growth is
    allowed too).

    A geometric path never reaches 0, so ``end == 0`` means: decay geometrically from ``start`` to
    ``start * zero_ratio`` (default ``1e-3``, three decades) over ``iterations``, and be exactly 0
    from iteration ``iterations`` on.

    >>> s = Exponential(1.0, 0.01, iterations=2)
    >>> s(0), round(s(1), 12), s(2), s(9)
    (1.0, 0.1, 0.01, 0.01)
    >>> z = Exponential(1.0, 0.0, iterations=3)
    >>> [round(z(i), 12) for i in range(5)]
    [1.0, 0.1, 0.01, 0.0, 0.0]

    :param start: alpha at iteration 0: a finite number ``> 0`` or a non-empty sequence of them,
        spread over members
    :param end: alpha from iteration ``iterations`` on: a finite number ``> 0``, or ``0``; or a
        sequence of them
    :param iterations: length of the decay, an integer ``>= 1``
    :param zero_ratio: when ``end == 0``, the ratio reached just before switching to 0, in ``(0, 1)``
    """

    name = "exponential"

    def __init__(
        self,
        start: float | Sequence[float],
        end: float | Sequence[float],
        iterations: int,
        *,
        zero_ratio: float = 1e-3,
    ) -> None:
        self.start = _alphas(start, "start")
        for i, a in enumerate(self.start):
            if a <= 0:
                name = "start" if len(self.start) == 1 else f"start[{i}]"
                raise ValueError(f"{name} = {a!r} is not allowed: must be a finite number > 0 for an exponential "
                                 "schedule")
        self.end = _alphas(end, "end")
        self.iterations = _count(iterations, "iterations", 1)
        self.zero_ratio: float = check_real("zero_ratio", zero_ratio, 0, 1, low_open=True, high_open=True)

    def value(self, iteration: int, member: int) -> float:
        a, b = _spread(self.start, member), _spread(self.end, member)
        t = min(iteration, self.iterations)
        if t == self.iterations:
            return b
        ratio = self.zero_ratio if b == 0.0 else b / a
        return a * ratio ** (t / self.iterations)

    def __repr__(self) -> str:
        extra = "" if self.zero_ratio == 1e-3 else f", zero_ratio={self.zero_ratio!r}"
        return f"Exponential({_show(self.start)}, {_show(self.end)}, iterations={self.iterations}{extra})"


class Replay(Schedule):
    """Replay a recorded trace: alpha at iteration ``i`` is ``trace[i]`` (the last value after the end).

    The same for every member.

    >>> r = Replay([0.0, 0.5, 0.25])
    >>> r(1), r(2), r(100)
    (0.5, 0.25, 0.25)

    :param trace: a non-empty sequence of finite alphas ``>= 0``
    """

    name = "replay"

    def __init__(self, trace: Sequence[float]) -> None:
        if is_real(trace):
            raise ValueError(f"trace = {trace!r} is not allowed: must be a non-empty sequence of finite numbers >= 0")
        self.trace_values = _alphas(trace, "trace")

    def value(self, iteration: int, member: int) -> float:
        return self.trace_values[min(iteration, len(self.trace_values) - 1)]

    def __repr__(self) -> str:
        return f"Replay({list(self.trace_values)!r})"


