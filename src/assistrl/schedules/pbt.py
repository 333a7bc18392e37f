"""Population based training's exploit and explore, as pure seeded logic.

This module decides *who is replaced by whom, and with which hyperparameters*; it never touches a
network, an environment or a process. The trainer runs every member of the population for one
iteration, evaluates it (without assist), and hands the scores and the current hyperparameters to
:meth:`PBT.step`, which returns one :class:`Exploit` per member to replace. The trainer then copies
the parent's weights into the member and sets the member's new hyperparameters. This is the search
of §3.3 of the paper:

* **Ready**: :meth:`PBT.ready` is true every ``perturbation_interval`` iterations (default every
  iteration, as in the paper: "1 PPO iteration has elapsed").
* **Exploit** (truncation selection): members are ranked by score, higher is better. Each member in
  the bottom quantile (``quantile_fraction``, default 25%) clones a parent drawn uniformly at random
  from the top quantile. The number of members in each quantile is
  ``ceil(population * quantile_fraction)``, capped at ``floor(population / 2)`` so the two quantiles
  never overlap (16 members: 4 replaced, 4 possible parents). A score that is NaN, ``None`` or
  ``-inf`` ranks below every real score, so a diverged member is replaced instead of crashing the
  run. Ties are broken by member index: among equal scores the *lower* index ranks *higher*.
* **Selection rule** (``selection``): ``"paper"`` is the truncation selection above, Ray Tune's and
  the paper's, where ties go to the lower member index and the bottom quantile copies the top whatever
  the scores say. ``"evidence"`` (:meth:`PBT.step` with ``evidence=``, see
  :class:`~assistrl.schedules.evidence.Evidence`) copies a parent only when the parent's per-episode alpha-0 evaluation
  is better than the member's by a one-sided t-test at ``level`` (``test``: paired on the shared starting states, the
  default, or Welch's; :func:`~assistrl.schedules.evidence.parent_is_better`). The members are ranked on the first half
  of the evaluation episodes, with ties broken at random (seeded), never by member index; each bottom-quantile member
  draws one parent from the top quantile, as under the paper rule, and tests it on the other half
  (:meth:`~assistrl.schedules.evidence.Evidence.halves`); a member whose parent is not better keeps its weights and
  explores its own hyperparameters (an :class:`Exploit` with ``copied=False``). Failed members are replaced under
  both rules.
* **Failed members** (``failed``, a mask given to :meth:`PBT.step`: members whose loss, weights or
  returns became non-finite) are never parents, and every one of them is replaced, as the bottom
  quantile is: the parents are the ``q`` best of the healthy members (all of them if fewer), and the
  replaced members are the bottom quantile and the failed ones. Without a failed member the decisions
  are exactly those made without the mask.
* **Explore**: the member's new hyperparameters are the parent's, then per searched key: with
  probability ``resample_probability`` (default 0.25) resample from the search space, otherwise
  multiply by a factor drawn uniformly from ``perturbation_factors`` (default ``(1.2, 0.8)``); the
  result is clipped to the search bounds. Keys in ``hold`` are set to their held value and never
  explored; any other keys are copied from the parent unchanged.

The paper initialises ``alpha`` log-uniformly on ``[1e-5, 1]`` and resamples on ``[1e-4, 1]`` (upper
bound 10 for FetchReach): :func:`~assistrl.schedules.pbt_config.paper_alpha_space` returns that pair. The ablation "PBT
without assist" is ``PBT({}, hold={"alpha": 0.0})``: exploit only, with alpha held at 0.

The knob names mirror Ray Tune's ``PopulationBasedTraining`` (``quantile_fraction``,
``resample_probability``, ``perturbation_factors``, ``perturbation_interval``) with the same
defaults, except that ``perturbation_interval`` counts training iterations here (Ray's default
counts seconds of ``time_total_s``). One deliberate difference: the quantile size is computed after
rounding ``population * quantile_fraction`` to 9 decimals, so that e.g. ``10 * 0.3`` gives 3 members
rather than the 4 that naive float arithmetic (``ceil(3.0000000000000004)``) would give.

All randomness comes from one :class:`numpy.random.Generator` seeded by ``seed``; the same seed and
the same inputs give the same decisions, and :meth:`PBT.state_dict` / :meth:`PBT.load_state_dict`
let a resumed run continue the same random stream.

>>> pbt = PBT({"alpha": LogUniform(1e-4, 1.0)}, seed=0)
>>> hparams = pbt.initial(4)
>>> exploits = pbt.step([1.0, 4.0, float("nan"), 3.0], hparams)
>>> [(e.member, e.parent) for e in exploits]
[(2, 1)]
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..validation import is_int, is_real
from .evidence import Evidence, EvidenceWindow, _score_key, better_on, parent_is_better, rank_members
from .pbt_config import LogUniform, PBTConfig, Space, Uniform

__all__ = ["PBT", "Exploit"]


_STATE_FORMAT = "assistrl.pbt/1"


@dataclass(frozen=True)
class Exploit:
    """One replacement decided by :meth:`PBT.step`.

    :param member: the member that is replaced: it takes ``parent``'s weights and ``new``
    :param parent: the member whose weights (and hyperparameters, before explore) are cloned
    :param old: ``member``'s hyperparameters before the exploit
    :param new: ``member``'s hyperparameters after explore
    :param copied: whether ``member`` takes ``parent``'s weights; False (``selection = "evidence"``, no parent
        better on evidence): ``parent == member``, the member keeps its weights and explores its own
        hyperparameters
    :param decided: what decided it: ``"rank"`` (the paper rule), ``"evidence"`` (a parent better by the
        test), ``"failed"`` (a failed member, always replaced) or ``"explore"`` (no parent better)
    :param p_value: ``"evidence"`` and ``"explore"``: the one-sided p-value of the test that decided, on
        ``on`` (None for the other decisions)
    :param on: ``"evidence"`` and ``"explore"``: what that p-value was computed on, ``"return"``,
        ``"success"`` or ``"distance"``
    :param tested: ``"evidence"`` and ``"explore"``: the top-quantile member drawn and tested (``parent``
        when copied)
    :param episodes: ``"evidence"`` and ``"explore"``: how many episodes the test compared, ``(tested
        member's, member's)``: each one's test half of this iteration and, with ``evidence_window`` above
        1, its pooled earlier evaluations (:class:`~assistrl.schedules.evidence.EvidenceWindow`)
    """

    member: int
    parent: int
    old: dict[str, float]
    new: dict[str, float]
    copied: bool = True
    decided: str = "rank"
    p_value: float | None = None
    on: str | None = None
    tested: int | None = None
    episodes: tuple[int, int] | None = None


class PBT:
    """Exploit/explore for a population, seeded and checkpointable.

    :param search_space: the hyperparameters explore may change, each with its range (a
        :class:`~assistrl.schedules.pbt_config.LogUniform` or :class:`~assistrl.schedules.pbt_config.Uniform`); may be
        empty (exploit only)
    :param config: the exploit/explore knobs (:class:`~assistrl.schedules.pbt_config.PBTConfig`; default: Ray Tune's
        defaults)
    :param init_space: the ranges :meth:`initial` samples from; defaults to ``search_space`` and must
        have the same keys
    :param seed: seed of the random stream behind every decision
    :param hold: hyperparameters held at a fixed value and never explored (``{"alpha": 0.0}`` for
        "PBT without assist"); must not overlap ``search_space``
    """

    def __init__(
        self,
        search_space: Mapping[str, Space],
        config: PBTConfig | None = None,
        init_space: Mapping[str, Space] | None = None,
        seed: int = 0,
        hold: Mapping[str, float] | None = None,
    ) -> None:
        if config is None:
            config = PBTConfig()
        if not isinstance(config, PBTConfig):
            raise TypeError(f"config must be a PBTConfig, got {type(config).__name__}")
        config.validate()
        self.search_space: dict[str, Space] = self._check_space("search_space", search_space)
        self.init_space: dict[str, Space] = (
            dict(self.search_space) if init_space is None else self._check_space("init_space", init_space)
        )
        if set(self.init_space) != set(self.search_space):
            raise ValueError(
                f"init_space must have the same keys as search_space, got {sorted(self.init_space)} "
                f"and {sorted(self.search_space)}"
            )
        held: dict[str, float] = {}
        for key, value in (hold or {}).items():
            if not is_real(value) or not math.isfinite(float(value)):
                raise ValueError(f"hold[{key!r}] must be a finite number, got {value!r}")
            if key in self.search_space:
                raise ValueError(f"hold[{key!r}]: a hyperparameter cannot be both held and in search_space")
            held[str(key)] = float(value)
        self.hold: dict[str, float] = held
        if not is_int(seed) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.config: PBTConfig = config
        self.seed: int = int(seed)
        self.steps: int = 0
        self._rng: np.random.Generator = np.random.default_rng(self.seed)
        #: the evidence rule's window (``evidence_window`` above 1), else None: the current test half alone
        self.window: EvidenceWindow | None = (EvidenceWindow(config.evidence_window)
                                              if config.selection == "evidence" and config.evidence_window > 1
                                              else None)

    @staticmethod
    def _check_space(name: str, space: Mapping[str, Space]) -> dict[str, Space]:
        if not isinstance(space, Mapping):
            raise TypeError(f"{name} must be a mapping of name -> LogUniform/Uniform, got {type(space).__name__}")
        for key, dist in space.items():
            if not isinstance(key, str):
                raise ValueError(f"{name} keys must be strings, got {key!r}")
            if not isinstance(dist, (LogUniform, Uniform)):
                raise ValueError(f"{name}[{key!r}] must be a LogUniform or Uniform, got {dist!r}")
        return dict(space)

    def initial(self, population: int) -> list[dict[str, float]]:
        """Sample the starting hyperparameters of each member from ``init_space`` (plus held values).

        :param population: the number of members (validated with
            :meth:`~assistrl.schedules.pbt_config.PBTConfig.validate`)
        :return: one dict per member
        """
        self.config.validate(population)
        out = []
        for _ in range(int(population)):
            hp = {key: dist.sample(self._rng) for key, dist in self.init_space.items()}
            hp.update(self.hold)
            out.append(hp)
        return out

    def ready(self, iteration: int) -> bool:
        """Whether exploit/explore happens after (0-based) ``iteration``.

        True when ``(iteration + 1) % perturbation_interval == 0``.

        :param iteration: the iteration just finished, an integer ``>= 0``
        """
        if not is_int(iteration) or iteration < 0:
            raise ValueError(f"iteration must be an integer >= 0, got {iteration!r}")
        return (int(iteration) + 1) % int(self.config.perturbation_interval) == 0

    def explore(self, hparams: Mapping[str, Any]) -> dict[str, Any]:
        """Return an explored copy of ``hparams`` (a parent's): resample or perturb each searched key.

        Searched keys are handled in ``search_space`` order; held keys take their held value; other
        keys are copied unchanged. Does not mutate ``hparams``.

        :param hparams: the parent's hyperparameters; must hold every key of ``search_space``
        """
        new = copy.deepcopy(dict(hparams))
        cfg = self.config
        factors = cfg.perturbation_factors
        for key, dist in self.search_space.items():
            if self._rng.random() < cfg.resample_probability:
                new[key] = dist.sample(self._rng)
            else:
                factor = float(factors[int(self._rng.integers(len(factors)))])
                new[key] = dist.clip(float(new[key]) * factor)
        new.update(self.hold)
        return new

    def record(self, iteration: int, evidence: Evidence) -> None:
        """Keep the evaluation of ``iteration``, one at which PBT is not ready, for the evidence window
        (nothing to keep without one)."""
        if self.window is not None:
            self.window.add(iteration, evidence)

    def step(self, scores: Sequence[Any], hparams: Sequence[Mapping[str, Any]],
             failed: Sequence[bool] | None = None, evidence: Evidence | None = None,
             iteration: int | None = None) -> list[Exploit]:
        """Truncation selection and explore for one ready point, under the config's ``selection`` rule.

        :param scores: one score per member, higher is better; NaN, ``None`` and ``-inf`` rank lowest
            (the ``"paper"`` rule ranks by them; ``"evidence"`` only reads which are not finite)
        :param hparams: one dict of hyperparameters per member (not mutated)
        :param failed: one flag per member, true for a failed member (never a parent, always replaced;
            see the module docstring); None or no true flag: the decisions without failed members
        :param evidence: every member's per-episode evaluation (required by ``selection = "evidence"``,
            ignored by ``"paper"``)
        :param iteration: the iteration ``evidence`` measured, for the evidence window (default: the one
            after the last the window holds; 0 for the first)
        :return: one :class:`Exploit` per replaced member, sorted by member (none when every member
            failed); under ``"evidence"`` also one with ``copied=False`` per bottom-quantile member that
            no parent beats on evidence
        """
        n = len(scores)
        if len(hparams) != n:
            raise ValueError(f"scores and hparams must have one entry per member, got {n} scores and "
                             f"{len(hparams)} hparams")
        self.config.validate(n)
        for i, hp in enumerate(hparams):
            if not isinstance(hp, Mapping):
                raise ValueError(f"hparams[{i}] must be a mapping, got {type(hp).__name__}")
            for key in self.search_space:
                if key not in hp:
                    raise ValueError(f"hparams[{i}] has no {key!r}, a key of search_space")
                value = hp[key]
                if not is_real(value) or not math.isfinite(float(value)):
                    raise ValueError(f"hparams[{i}][{key!r}] must be a finite number, got {value!r}")
        if self.config.selection == "evidence":
            return self._step_on_evidence(scores, hparams, failed, evidence, iteration)
        order = rank_members(scores)
        q = self.config.quantile_size(n)
        top, bottom = order[:q], sorted(order[-q:])
        dead = self._failed_members(failed, n)
        if dead:
            top = [m for m in order if m not in dead][:q]
            bottom = sorted((set(order[-q:]) - set(top)) | dead)
        exploits = []
        for member in bottom if top else []:
            parent = top[int(self._rng.integers(len(top)))]
            new = self.explore(hparams[parent])
            exploits.append(Exploit(member=member, parent=parent, old=copy.deepcopy(dict(hparams[member])), new=new))
        self.steps += 1
        return exploits

    def _step_on_evidence(self, scores: Sequence[Any], hparams: Sequence[Mapping[str, Any]],
                          failed: Sequence[bool] | None, evidence: Evidence | None,
                          iteration: int | None) -> list[Exploit]:
        """:meth:`step` under ``selection = "evidence"`` (the module docstring states the rule)."""
        n = len(scores)
        if not isinstance(evidence, Evidence):
            raise ValueError("selection = 'evidence' needs each member's per-episode evaluation (evidence=Evidence)")
        if np.asarray(evidence.returns).shape[0] != n:
            raise ValueError(f"evidence holds {np.asarray(evidence.returns).shape[0]} members, scores {n}")
        if evidence.episodes < 4:
            raise ValueError(f"selection = 'evidence' needs at least 4 evaluation episodes per member (2 to rank by, "
                             f"2 to test on), got {evidence.episodes}")
        ranking, tested = evidence.halves()
        keys, whole = ranking.keys(), evidence.keys()
        window = self.window
        if window is not None:
            if iteration is None:
                iteration = max(window.rows) + 1 if window.rows else 0
            window.add(iteration, evidence)
        dead = self._failed_members(failed, n) | {
            i for i, s in enumerate(scores) if _score_key(s, i) == -math.inf or whole[i][0] == -math.inf}
        # best first; equal keys in an order drawn at random, so no member index ever decides
        tiebreak = self._rng.permutation(n)
        order = sorted(range(n), key=lambda i: (i in dead, tuple(-k for k in keys[i]), int(tiebreak[i])))
        q = self.config.quantile_size(n)
        top = [m for m in order if m not in dead][:q]
        bottom = sorted((set(order[-q:]) - set(top)) | dead)
        level, test = float(self.config.level), self.config.test
        exploits = []
        for member in bottom:
            old = copy.deepcopy(dict(hparams[member]))
            if member in dead:
                if not top:
                    continue
                parent = top[int(self._rng.integers(len(top)))]
                exploits.append(Exploit(member, parent, old, self.explore(hparams[parent]), decided="failed"))
                continue
            # one parent drawn from the top quantile, as under the paper rule, and one test of it: testing every
            # top member and taking any that passes would copy on noise q times as often
            parent = top[int(self._rng.integers(len(top)))]
            if window is not None:
                assert iteration is not None
                a, b = window.pooled(parent, member, iteration, test)
                ok, p, on = better_on(a, b, level, test)
                counts = (a.episodes, b.episodes)
            else:
                ok, p, on = parent_is_better(tested, parent, member, level, test)
                counts = (tested.episodes, tested.episodes)
            if ok:
                exploits.append(Exploit(member, parent, old, self.explore(hparams[parent]), decided="evidence",
                                        p_value=p, on=on, tested=parent, episodes=counts))
            else:
                exploits.append(Exploit(member, member, old, self.explore(hparams[member]), copied=False,
                                        decided="explore", p_value=p, on=on, tested=parent, episodes=counts))
        if window is not None:
            assert iteration is not None
            for e in exploits:
                if e.copied:
                    window.copied(e.member, iteration)
        self.steps += 1
        return exploits

    @staticmethod
    def _failed_members(failed: Sequence[bool] | None, n: int) -> set[int]:
        if failed is None:
            return set()
        flags = list(failed)
        if len(flags) != n:
            raise ValueError(f"failed must have one flag per member, got {len(flags)} for {n} members")
        for i, f in enumerate(flags):
            if not isinstance(f, (bool, np.bool_)):
                raise ValueError(f"failed[{i}] must be true or false, got {f!r}")
        return {i for i, f in enumerate(flags) if f}

    def state_dict(self) -> dict[str, Any]:
        """A JSON-serialisable snapshot of the random stream (and step count) to resume from."""
        out = {
            "format": _STATE_FORMAT,
            "seed": self.seed,
            "steps": self.steps,
            "bit_generator": copy.deepcopy(self._rng.bit_generator.state),
        }
        if self.window is not None:  # only then: a run without a window keeps the state it always had
            out["window"] = self.window.state_dict()
        return out

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict` so that the next decisions continue the saved stream.

        :param state: a dict returned by :meth:`state_dict` (possibly after a JSON round trip)
        """
        if not isinstance(state, Mapping) or state.get("format") != _STATE_FORMAT:
            raise ValueError(f"not a PBT state dict (expected format {_STATE_FORMAT!r})")
        bg = state.get("bit_generator")
        expected = type(self._rng.bit_generator).__name__
        if not isinstance(bg, Mapping) or bg.get("bit_generator") != expected:
            raise ValueError(f"PBT state dict must hold a {expected} bit generator state")
        self._rng.bit_generator.state = copy.deepcopy(dict(bg))
        self.seed = int(state.get("seed", self.seed))
        self.steps = int(state.get("steps", 0))
        if self.window is not None:
            if not isinstance(state.get("window"), Mapping):
                raise ValueError("PBT state dict holds no evidence window, but pbt.evidence_window = "
                                 f"{self.window.size}: it was saved by a run without one")
            self.window.load_state_dict(state["window"])
