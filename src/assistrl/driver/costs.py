"""What a run will cost on this machine, from a short measured run of its own spec, before it starts.

:func:`estimate` builds the spec's population on the executor the run will use (the same members,
environments, assist, algorithm options and precision), sets the alphas its schedule starts from, and
times one training iteration cut to a fraction of ``steps_per_iteration`` and one evaluation of one
episode per member, after an untimed iteration of the same cut that starts the workers and warms the
caches up. The run's estimate is then

    iterations x repeats x (train time x steps_per_iteration / cut steps + evaluation time x eval_episodes)

in wall seconds. What the measured iteration counts:

* every environment step, the hidden ones too: a jump-start guide's steps under PPO run inside the
  environments' resets (up to ``guide_horizon`` per learner step), and they are timed as they run;
* the update at its full cost per step: an off-policy cut learns from its first step
  (``learning_starts`` 0), where the run's first ``learning_starts`` steps per member do not, so the
  estimate is high by at most ``learning_starts / (iterations x steps_per_iteration)`` of the training;
* the alphas of the schedule's first iteration: a jump-start share that falls over the run costs less
  later, so a guide run's estimate is an upper bound.

A cut changes no file: nothing is written but the executor's temporary state. The estimate of a
machine under load is the time under that load.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..executors import ExecutorSpec
    from ..spec.config import ExperimentConfig

__all__ = ["CostEstimate", "cut_spec", "estimate"]

#: the fraction of an iteration's steps the measured cut trains (at least one vector step per member)
CUT = 0.05


@dataclass(frozen=True)
class CostEstimate:
    """A run's estimated wall time and the measurements it was made from (seconds)."""

    #: the whole run: every iteration of every repeat
    seconds: float
    #: training, per iteration of ``steps_per_iteration`` steps per member
    train_per_iteration: float
    #: evaluation, per iteration of ``eval_episodes`` episodes per member
    eval_per_iteration: float
    #: iterations x repeats the estimate counts
    iterations: int
    #: the steps per member of the measured cut
    cut_steps: int

    @property
    def hours(self) -> float:
        return self.seconds / 3600.0

    def line(self) -> str:
        """One line for a person: the estimate and what it is made of."""
        per = self.train_per_iteration + self.eval_per_iteration
        return (f"about {self.hours:.2f} h on this machine ({self.iterations} iterations x {per:.1f} s: training "
                f"{self.train_per_iteration:.1f} s, evaluation {self.eval_per_iteration:.1f} s; timed on a cut of "
                f"{self.cut_steps} steps per member)")


def cut_spec(cfg: ExperimentConfig, fraction: float = CUT) -> ExperimentConfig:
    """``cfg`` with iterations of about ``fraction`` of its steps, the fewest evaluation episodes it
    accepts (one; four under PBT's evidence rule), one repeat, and (off-policy) learning from the first
    step. Its ``iterations`` stay the run's: a schedule's options
    name iterations of the run (a step's ``step_until``, a decay's ``decay_iterations``), and
    :func:`estimate` trains two of them whatever the field says. The steps are the largest multiple of the algorithm's
    ``num_envs`` at or under ``fraction x steps_per_iteration`` that its options accept (at least
    ``num_envs``): PPO's minibatches must fit too, with two samples each at least."""
    from ..spec.config import ExperimentConfig
    from ..spec.schedule import EVIDENCE_EPISODES

    d = cfg.to_dict()
    table = dict(d.get(cfg.algo) or {})
    n = int(getattr(cfg.algo_config(), "num_envs", 1))
    S = cfg.steps_per_iteration
    assert S is not None  # set by the spec's validation
    want = max(n, int(S * fraction) // n * n)
    if "learning_starts" in table:
        table["learning_starts"] = 0
    d.update(repeats=1, name=cfg.name or "cut")
    d[cfg.algo] = table
    # PPO's minibatches: two samples each at least, so that an advantage's normalisation has a spread
    floor = 2 * int(getattr(cfg.algo_config(), "num_minibatches", 0))
    # the fewest evaluation episodes the spec accepts (PBT's evidence rule tests halves of 2 or more)
    for episodes in sorted({1, EVIDENCE_EPISODES, cfg.eval_episodes}):
        if episodes > cfg.eval_episodes:
            continue
        for steps in range(want, S + 1, n):
            if steps < floor:
                continue
            d.update(steps_per_iteration=steps, eval_episodes=episodes)
            try:
                return ExperimentConfig.from_dict(dict(d))
            except ValueError:
                continue
    d.update(steps_per_iteration=S, eval_episodes=cfg.eval_episodes)
    return ExperimentConfig.from_dict(dict(d))


def estimate(cfg: ExperimentConfig, executor: ExecutorSpec | None = None, iterations_left: int | None = None,
             fraction: float = CUT) -> CostEstimate:
    """The estimated wall time of ``cfg`` on ``executor`` (of its ``iterations_left`` iterations, over every
    repeat, for a run that is partly done; default all of them), from a timed cut of its own spec (the
    module's docstring)."""
    from ..executors import make_executor

    cut = cut_spec(cfg, fraction)
    plan = cut.make_curriculum(0)
    plan.start(cut.population)
    pop: Any = make_executor(cut, 0, executor)
    try:
        alphas = plan.alphas(0)
        pop.set_alphas(alphas)
        pop.train_iteration()  # workers start, first allocations, caches: not timed
        pop.evaluate(seed_key=0)
        pop.set_alphas(alphas)
        t = time.perf_counter()
        pop.train_iteration()
        train = time.perf_counter() - t
        t = time.perf_counter()
        pop.evaluate(seed_key=1)
        ev = time.perf_counter() - t
    finally:
        pop.close()
    S, cut_steps = cfg.steps_per_iteration, cut.steps_per_iteration
    assert S is not None and cut_steps is not None  # set by the spec's validation
    per_train = train * S / cut_steps
    per_eval = ev * cfg.eval_episodes / cut.eval_episodes
    n = cfg.iterations * cfg.repeats if iterations_left is None else int(iterations_left)
    return CostEstimate(seconds=n * (per_train + per_eval), train_per_iteration=per_train,
                        eval_per_iteration=per_eval, iterations=n, cut_steps=cut_steps)
