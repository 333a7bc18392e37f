"""Who sets every member's alpha in one repeat of a run: the one protocol the driver calls.

A :class:`Curriculum` is asked, each iteration, for every member's alpha (:meth:`~Curriculum.alphas`);
after training and the alpha-0 evaluation it decides which members take another member's weights
(:meth:`~Curriculum.decide`, PBT's exploits) and learns from the results
(:meth:`~Curriculum.observe`). A fixed schedule (``constant``, ``step``, ...), a schedule that learns
from each member's own history (``adaptive``) and PBT are three kinds of the same thing, so the driver
(:mod:`assistrl.driver.experiment`) has one path for all of them: a schedule's options model builds its
curriculum (``build_curriculum`` in :mod:`assistrl.spec.config`), and a schedule a user registers brings its
own (CONTRIBUTING.md, "Extending assistrl").

:class:`ScheduleCurriculum` drives a :class:`~assistrl.schedules.fixed.Schedule` (and feeds one that learns,
:attr:`~assistrl.schedules.fixed.Schedule.learns`); :class:`PBTCurriculum` drives :class:`~assistrl.schedules.pbt.PBT`.
Both checkpoint as ``{"hparams": ..., "pbt": ..., "schedule": ...}``. Like :mod:`assistrl.schedules.pbt` and
:mod:`assistrl.schedules`, this module knows no torch and no files.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .fixed import Schedule
from .handover import Handover
from .pbt import PBT, Evidence, Exploit

__all__ = ["Curriculum", "HandoverPBTCurriculum", "PBTCurriculum", "ScheduleCurriculum", "learner_success"]


class Curriculum:
    """The protocol: every member's alpha for one repeat, and what happens after each evaluation.

    Subclass it for a schedule of your own: :meth:`alphas` is the one method to write; override
    :meth:`observe` to learn from results, :meth:`decide` to copy members (PBT), and
    :meth:`state_dict` / :meth:`load_state_dict` for whatever a resumed run must continue from.
    """

    #: each member's hyperparameters in force (``{"alpha": ...}`` at least), one dict per member
    hparams: list[dict[str, Any]]

    def __init__(self) -> None:
        self.hparams = []

    def start(self, population: int) -> None:
        """A new repeat of ``population`` members begins (no checkpoint to continue from)."""
        self.hparams = [{} for _ in range(population)]

    def alphas(self, iteration: int) -> list[float]:
        """Each member's alpha for (0-based) ``iteration``."""
        raise NotImplementedError

    def decide(self, iteration: int, ev: Any, failed: np.ndarray) -> list[Exploit]:
        """The members that take another member's weights after ``iteration``, given its evaluation ``ev``
        (``EvalResult``: per-member means and per-episode arrays) and the ``failed`` flags; none here."""
        return []

    def adopt(self, exploit: Exploit) -> None:
        """A decision of :meth:`decide` is carried out: the member takes its new hyperparameters."""
        self.hparams[exploit.member] = dict(exploit.new)

    def observe(self, iteration: int, alphas: Sequence[float], stats: Any, ev: Any) -> None:
        """The members' results of ``iteration`` (``IterationStats`` of training, ``EvalResult`` at alpha
        0), to learn from; nothing here."""

    def state_dict(self) -> dict[str, Any]:
        """What a resumed run continues from (plain containers)."""
        return {"hparams": self.hparams, "pbt": None, "schedule": None}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`."""
        self.hparams = [dict(h) for h in state["hparams"]]


def learner_success(stats: Any) -> np.ndarray:
    """Each member's learner's own success of an iteration (``IterationStats``): ``learner_success`` where the
    trainer reports it (under a jump-start guide, the episodes not already solved at the hand-over), else
    ``train_success``."""
    learner = getattr(stats, "learner_success", None)
    return np.asarray(stats.train_success if learner is None else learner, dtype=float)


class ScheduleCurriculum(Curriculum):
    """A :class:`~assistrl.schedules.fixed.Schedule` of alpha, told each member's results when it learns.

    >>> from assistrl.schedules.fixed import Step
    >>> c = ScheduleCurriculum(Step(0.1, until=1))
    >>> c.start(2)
    >>> c.alphas(0), c.alphas(1)
    ([0.1, 0.1], [0.0, 0.0])

    :param schedule: the schedule
    """

    def __init__(self, schedule: Schedule) -> None:
        super().__init__()
        self.schedule = schedule
        self.population = 0

    def start(self, population: int) -> None:
        super().start(population)
        self.population = int(population)

    def alphas(self, iteration: int) -> list[float]:
        alphas = [self.schedule(iteration, m) for m in range(self.population)]
        self.hparams = [{"alpha": a} for a in alphas]
        return alphas

    def observe(self, iteration: int, alphas: Sequence[float], stats: Any, ev: Any) -> None:
        """Tell a learning schedule each member's results. A member without a finite evaluation return (a
        failed member: its weights are not finite, and nothing overwrites them under a schedule) has
        nothing to teach; its iteration is left out."""
        if not getattr(self.schedule, "learns", False):
            return
        learner = learner_success(stats)
        for m in range(self.population):
            if not np.isfinite(ev.mean_return[m]):
                continue
            self.schedule.observe(iteration, m, alpha=float(alphas[m]), eval_return=float(ev.mean_return[m]),
                                  train_return=float(stats.train_return[m]), eval_success=float(ev.success[m]),
                                  learner_success=float(learner[m]))

    def state_dict(self) -> dict[str, Any]:
        learns = getattr(self.schedule, "learns", False)
        return {**super().state_dict(), "schedule": self.schedule.state_dict() if learns else None}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.population = len(self.hparams)
        if getattr(self.schedule, "learns", False) and state.get("schedule") is not None:
            self.schedule.load_state_dict(state["schedule"])


class PBTCurriculum(Curriculum):
    """Population based training of alpha: :class:`~assistrl.schedules.pbt.PBT`'s exploits after each ready
    iteration but the last (so that the final checkpoint holds, for every member, the weights whose
    evaluation the last row records).

    :param pbt: the PBT of this repeat (seeded)
    :param iterations: the repeat's iterations
    """

    def __init__(self, pbt: PBT, iterations: int) -> None:
        super().__init__()
        self.pbt = pbt
        self.last = int(iterations) - 1

    def start(self, population: int) -> None:
        self.hparams = self.pbt.initial(population)

    def alphas(self, iteration: int) -> list[float]:
        return [h["alpha"] for h in self.hparams]

    def decide(self, iteration: int, ev: Any, failed: np.ndarray) -> list[Exploit]:
        """PBT's exploits after ``iteration`` (``[]`` between its perturbation intervals and after the
        last): the failed members are never parents and are all replaced (``PBT.step``); under the
        evidence rule a decision may also be an explore without a copy (``copied`` false)."""
        evidence = Evidence.of(ev.returns, ev.episode_success, ev.distance) \
            if self.pbt.config.selection == "evidence" else None
        if not (self.pbt.ready(iteration) and iteration < self.last):
            if evidence is not None:
                self.pbt.record(iteration, evidence)  # the evidence window keeps every iteration's episodes
            return []
        return self.pbt.step(list(ev.mean_return), self.hparams, failed=[bool(f) for f in failed], evidence=evidence,
                             iteration=iteration)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "pbt": self.pbt.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.pbt.load_state_dict(state["pbt"])


class HandoverPBTCurriculum(PBTCurriculum):
    """PBT whose explore of alpha is Jump-Start RL's rule (``pbt.explore = "handover"``): exploit is PBT's,
    unchanged (who copies whom, on the evaluation at alpha 0, under the spec's selection rule), and each
    member's alpha is its :class:`~assistrl.schedules.handover.Handover` stage, lowered on its learner's own success;
    a member that copies a parent takes the parent's stage, its successes at that stage and its best.

    :param pbt: the PBT of this repeat, with nothing to search (its explore copies the parent's alpha)
    :param iterations: the repeat's iterations
    :param handover: the stage rule, new for the repeat
    """

    def __init__(self, pbt: PBT, iterations: int, handover: Handover) -> None:
        super().__init__(pbt, iterations)
        self.handover = handover

    def start(self, population: int) -> None:
        self.hparams = [{"alpha": self.handover(0, m)} for m in range(population)]

    def alphas(self, iteration: int) -> list[float]:
        alphas = [self.handover(iteration, m) for m in range(len(self.hparams))]
        for h, a in zip(self.hparams, alphas):
            h["alpha"] = a
        return alphas

    def observe(self, iteration: int, alphas: Sequence[float], stats: Any, ev: Any) -> None:
        """Each member's learner's success at its stage; a member without a finite evaluation (failed: PBT
        replaces it) is left out."""
        learner = learner_success(stats)
        for m in range(len(self.hparams)):
            if np.isfinite(ev.mean_return[m]):
                self.handover.observe(iteration, m, alpha=float(alphas[m]), eval_return=float(ev.mean_return[m]),
                                      learner_success=float(learner[m]))

    def adopt(self, exploit: Exploit) -> None:
        if exploit.copied:
            self.handover.copy_member(exploit.parent, exploit.member)
        self.hparams[exploit.member] = {**exploit.new, "alpha": self.handover.value(0, exploit.member)}

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "schedule": self.handover.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.handover.load_state_dict(state["schedule"])
