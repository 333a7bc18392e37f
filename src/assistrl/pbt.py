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
  the scores say. ``"evidence"`` (:meth:`PBT.step` with ``evidence=``, see :class:`Evidence`) copies a
  parent only when the parent's per-episode alpha-0 evaluation is better than the member's by a
  one-sided t-test at ``level`` (``test``: paired on the shared starting states, the default, or
  Welch's; :func:`parent_is_better`). The members are ranked on the first half of the evaluation
  episodes, with ties broken at random (seeded), never by member index; each bottom-quantile member
  draws one parent from the top quantile, as under the paper rule, and tests it on the other half
  (:meth:`Evidence.halves`); a member whose parent is not better keeps its weights and explores its
  own hyperparameters (an :class:`Exploit` with ``copied=False``). Failed members are replaced under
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
bound 10 for FetchReach): :func:`paper_alpha_space` returns that pair. The ablation "PBT without
assist" is ``PBT({}, hold={"alpha": 0.0})``: exploit only, with alpha held at 0.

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
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BeforeValidator, Field, model_validator

from .validation import SpecModel, is_int, is_real

__all__ = [
    "Exploit",
    "LogUniform",
    "PBT",
    "PBTConfig",
    "Space",
    "Uniform",
    "paired_p_greater",
    "paper_alpha_space",
    "parent_is_better",
    "TESTS",
    "rank_members",
    "welch_p_greater",
    "Evidence",
    "EvidenceWindow",
    "SELECTIONS",
    "better_on",
]

#: the exploit rules of :class:`PBTConfig` ``selection`` (see the module docstring)
SELECTIONS = ("paper", "evidence")
#: the options of :class:`PBTConfig` that only the ``"evidence"`` rule reads
_EVIDENCE_OPTIONS = ("level", "test", "evidence_window")

_STATE_FORMAT = "assistrl.pbt/1"


def _check_bounds(cls_name: str, low: Any, high: Any, positive: bool) -> tuple[float, float]:
    if not (is_real(low) and is_real(high)):
        raise ValueError(f"{cls_name} bounds must be real numbers, got low={low!r}, high={high!r}")
    lo, hi = float(low), float(high)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{cls_name} bounds must be finite, got low={low!r}, high={high!r}")
    if positive and lo <= 0:
        raise ValueError(f"{cls_name} needs 0 < low < high, got low={low!r}, high={high!r} (low must be > 0)")
    if lo >= hi:
        raise ValueError(f"{cls_name} needs low < high, got low={low!r}, high={high!r}")
    return lo, hi


class _Bounded:
    low: float
    high: float

    def clip(self, x: float) -> float:
        """Return ``x`` clipped to ``[low, high]``.

        :param x: a real number (``inf`` is clipped to a bound; NaN raises ``ValueError``)
        """
        if not is_real(x) or math.isnan(float(x)):
            raise ValueError(f"cannot clip {x!r}: a real, non-NaN number is required")
        return float(min(max(float(x), self.low), self.high))


@dataclass(frozen=True)
class LogUniform(_Bounded):
    """A log-uniform distribution on ``[low, high]``, ``0 < low < high``, both finite.

    >>> space = LogUniform(1e-4, 1.0)
    >>> space.clip(5.0), space.clip(1e-6)
    (1.0, 0.0001)
    >>> x = space.sample(np.random.default_rng(0))
    >>> 1e-4 <= x <= 1.0
    True
    >>> LogUniform(0.0, 1.0)
    Traceback (most recent call last):
    ...
    ValueError: LogUniform needs 0 < low < high, got low=0.0, high=1.0 (low must be > 0)

    :param low: the lower bound, finite and ``> 0``
    :param high: the upper bound, finite and ``> low``
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        lo, hi = _check_bounds("LogUniform", self.low, self.high, positive=True)
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one value whose logarithm is uniform on ``[log(low), log(high)]``.

        :param rng: the random generator to draw from
        """
        return self.clip(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))


@dataclass(frozen=True)
class Uniform(_Bounded):
    """A uniform distribution on ``[low, high]``, ``low < high``, both finite.

    >>> Uniform(0.0, 0.5).clip(0.7)
    0.5

    :param low: the lower bound, finite
    :param high: the upper bound, finite and ``> low``
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        lo, hi = _check_bounds("Uniform", self.low, self.high, positive=False)
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one value uniformly from ``[low, high]``.

        :param rng: the random generator to draw from
        """
        return self.clip(rng.uniform(self.low, self.high))


#: a searchable range for one hyperparameter
Space = LogUniform | Uniform


def paper_alpha_space(upper: float = 1.0) -> tuple[dict[str, LogUniform], dict[str, LogUniform]]:
    """The paper's alpha ranges: ``(search_space, init_space)``.

    Explore resamples alpha log-uniformly on ``[1e-4, upper]``; the population is initialised
    log-uniformly on ``[1e-5, upper]``. ``upper`` is 1 for LunarLander and 10 for FetchReach (§4.2).

    >>> search, init = paper_alpha_space(10.0)
    >>> search["alpha"], init["alpha"]
    (LogUniform(low=0.0001, high=10.0), LogUniform(low=1e-05, high=10.0))

    :param upper: the largest alpha, finite and ``> 1e-4``
    """
    if not is_real(upper) or not math.isfinite(float(upper)) or float(upper) <= 1e-4:
        raise ValueError(f"upper must be a finite number > 1e-4 (the smallest resampled alpha), got {upper!r}")
    return {"alpha": LogUniform(1e-4, float(upper))}, {"alpha": LogUniform(1e-5, float(upper))}


def _factors(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


class PBTConfig(SpecModel):
    """PBT's settings: the knobs of exploit/explore, named and defaulted as in Ray Tune's
    ``PopulationBasedTraining``, and the ranges of alpha (paper §4.1). The ``[pbt]`` table of a spec.

    >>> PBTConfig().quantile_size(16)
    4
    >>> PBTConfig(quantile_fraction=0.6)
    Traceback (most recent call last):
    ...
    assistrl.validation.SpecError: pbt.quantile_fraction = 0.6 is not allowed: must be <= 0.5

    :class:`PBT` uses the four knobs; ``init_low``, ``low`` and ``high`` are the ranges the experiment
    gives alpha (:meth:`alpha_spaces`).
    """

    _label: ClassVar[str] = "pbt"

    quantile_fraction: float = Field(0.25, gt=0, le=0.5, description=(
        "fraction of the population in the bottom (replaced) and in the top (parent) quantile"))
    resample_probability: float = Field(0.25, ge=0, le=1, description=(
        "probability that explore resamples alpha from its range instead of perturbing it"))
    perturbation_factors: Annotated[tuple[Annotated[float, Field(gt=0)], ...], BeforeValidator(_factors)] = Field(
        (1.2, 0.8), min_length=1, description="factors a perturbed alpha is multiplied by, one drawn uniformly")
    perturbation_interval: int = Field(1, ge=1, description="exploit/explore every this many iterations")
    init_low: float = Field(1e-5, ge=0, description="initial alphas are drawn on [init_low, high] (log-uniform, "
                            "or uniform with alpha_scale = 'uniform')",
                            json_schema_extra={"flag": "--alpha-init-low"})
    low: float = Field(1e-4, ge=0, description="explore resamples on [low, high] (log-uniform, or uniform with "
                       "alpha_scale = 'uniform') and clips perturbations to it",
                       json_schema_extra={"flag": "--alpha-low"})
    high: float = Field(1.0, gt=0, description="upper bound of alpha (the paper: 1; 10 for FetchReach)",
                        json_schema_extra={"flag": "--alpha-high"})
    alpha_scale: Literal["log", "uniform"] = Field("log", description=(
        "how alpha is drawn on its ranges: 'log', log-uniform (the paper's: alpha a gain spanning decades), or "
        "'uniform' (alpha a share in [0, 1], as under a guide mode; low and init_low may then be 0)"))
    selection: Literal["paper", "evidence"] = Field("paper", description=(
        "exploit rule: 'paper' copies the top quantile into the bottom one whatever the scores (ties by member "
        "index); 'evidence' copies only a parent better by a one-sided t-test on the per-episode evaluation at "
        "alpha 0, else the member keeps its weights and explores its own alpha (a spec that names none takes "
        "'evidence' with 4 or more evaluation episodes)"))
    level: float = Field(0.05, gt=0, lt=1, description=(
        "selection = 'evidence': a parent is better when the one-sided p-value is below this level"))
    test: Literal["paired", "welch"] = Field("paired", description=(
        "selection = 'evidence': the one-sided t-test, 'paired' on the per-episode differences (every member is "
        "evaluated from the same starting states) or Welch's unpaired test"))
    explore: Literal["perturb", "handover"] = Field("perturb", description=(
        "how a member's alpha moves: 'perturb', Ray Tune's explore (resample or multiply by a factor after each "
        "exploit); 'handover', Jump-Start RL's rule on the member's learner's own success at its stage (the "
        "[handover] table; a copied member takes its parent's stage), exploit unchanged"))
    evidence_window: int = Field(3, ge=1, le=1000, description=(
        "selection = 'evidence': a member's evidence is its held-out evaluation episodes of up to this many "
        "iterations since its weights last changed by a copy (1: the current iteration's test half alone; see "
        "EvidenceWindow). 3, the default since claims E5 and E6 held; a recorded config.json that names no "
        "window was made with 1"))

    @model_validator(mode="after")
    def _evidence_options(self) -> PBTConfig:
        if self.selection == "paper":
            for name in _EVIDENCE_OPTIONS:
                value, default = getattr(self, name), type(self).model_fields[name].default
                if value != default:
                    raise ValueError(f"pbt.{name} = {value!r} is not allowed with pbt.selection = 'paper': it is an "
                                     f"option of the evidence rule (set pbt.selection = 'evidence', or leave "
                                     f"pbt.{name} at {default!r})")
        return self

    @model_validator(mode="after")
    def _ranges(self) -> PBTConfig:
        if self.alpha_scale == "log":
            for name in ("low", "init_low"):
                if not getattr(self, name) > 0:
                    raise ValueError(f"pbt.{name} = {getattr(self, name)!r} is not allowed: must be > 0 with "
                                     "pbt.alpha_scale = 'log' (a log-uniform range starts above 0)")
        if not self.low < self.high:
            raise ValueError(f"pbt.low = {self.low!r} is not allowed: must be below pbt.high ({self.high})")
        if not self.init_low < self.high:
            raise ValueError(f"pbt.init_low = {self.init_low!r} is not allowed: must be below pbt.high ({self.high})")
        return self

    def to_dict(self) -> dict[str, Any]:
        """The ``[pbt]`` table (``perturbation_factors`` as a list; ``explore`` only when it is not Ray Tune's
        ``"perturb"``, so a table of a run made before the option existed reads the same)."""
        d = self.model_dump()
        d["perturbation_factors"] = list(self.perturbation_factors)
        if d["explore"] == "perturb":
            del d["explore"]
        return d

    def alpha_spaces(self) -> tuple[dict[str, Space], dict[str, Space]]:
        """``(search_space, init_space)`` of alpha: on ``[low, high]`` and ``[init_low, high]``, log-uniform
        or uniform (:attr:`alpha_scale`)."""
        dist: type[LogUniform] | type[Uniform] = LogUniform if self.alpha_scale == "log" else Uniform
        return {"alpha": dist(self.low, self.high)}, {"alpha": dist(self.init_low, self.high)}

    def quantile_size(self, population: int) -> int:
        """How many members are in the bottom (and in the top) quantile of ``population``.

        ``ceil(population * quantile_fraction)`` capped at ``floor(population / 2)``, as in Ray Tune
        (the product is rounded to 9 decimals first, see the module docstring).

        :param population: the number of members
        """
        n = math.ceil(round(population * float(self.quantile_fraction), 9))
        return int(min(n, population // 2))

    def validate(self, population: int | None = None) -> None:  # type: ignore[override]
        """Raise ``ValueError`` if a field (changed after construction), or ``population`` with these
        fields, is not allowed.

        :param population: the number of members, an integer ``>= 2`` such that each quantile holds
            at least one member
        """
        super().validate()
        if population is None:
            return
        if not is_int(population) or population < 2:
            raise ValueError("population must be an integer >= 2 (PBT needs a member to replace and one to clone), "
                             f"got {population!r}")
        if self.quantile_size(int(population)) < 1:
            raise ValueError(
                f"population={population} with quantile_fraction={self.quantile_fraction} gives an empty quantile; "
                "ceil(population * quantile_fraction), capped at floor(population / 2), must be >= 1"
            )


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
        1, its pooled earlier evaluations (:class:`EvidenceWindow`)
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


def _score_key(score: Any, index: int) -> float:
    """A score as a float where NaN, ``None`` and ``-inf`` become ``-inf``."""
    if score is None:
        return -math.inf
    if not is_real(score):
        raise ValueError(f"score of member {index} must be a number or None, got {score!r}")
    f = float(score)
    return -math.inf if math.isnan(f) else f


def rank_members(scores: Sequence[Any]) -> list[int]:
    """Member indices ordered best first (higher score is better).

    NaN, ``None`` and ``-inf`` rank below every real score; equal scores are ordered by member index,
    lower index first.

    >>> rank_members([1.0, float("nan"), 3.0, 1.0, None])
    [2, 0, 3, 1, 4]

    :param scores: one score per member
    """
    keys = [_score_key(s, i) for i, s in enumerate(scores)]
    return sorted(range(len(keys)), key=lambda i: (-keys[i], i))


def welch_p_greater(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """The one-sided p-value of Welch's t-test that the mean of ``a`` is greater than the mean of ``b``.

    Equal means are never evidence (p = 1, also when both samples are constant); a greater mean with no
    spread in either sample is certain (p = 0). Otherwise ``t = (mean(a) - mean(b)) / sqrt(var(a)/n_a +
    var(b)/n_b)`` (sample variances) with the Welch-Satterthwaite degrees of freedom, and
    ``p = P(T_df > t)``: the number :func:`scipy.stats.ttest_ind` gives with ``equal_var=False,
    alternative="greater"`` wherever that is defined (``tests/test_selection.py``).

    >>> welch_p_greater([1.0, 1.0], [1.0, 1.0]), welch_p_greater([2.0, 2.0], [1.0, 1.0])
    (1.0, 0.0)
    >>> round(welch_p_greater([3.0, 4.0, 5.0], [1.0, 2.0, 3.0]), 4)
    0.0352

    :param a: at least 2 finite values
    :param b: at least 2 finite values
    """
    from scipy.special import stdtr

    x, y = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    if x.size < 2 or y.size < 2:
        raise ValueError(f"Welch's test needs at least 2 values per sample, got {x.size} and {y.size}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("Welch's test needs finite values")
    diff = float(x.mean() - y.mean())
    if not diff > 0:
        return 1.0
    vx, vy = float(x.var(ddof=1)) / x.size, float(y.var(ddof=1)) / y.size
    se2 = vx + vy
    if se2 <= 0.0:
        return 0.0
    df = se2 * se2 / (vx * vx / (x.size - 1) + vy * vy / (y.size - 1))
    return float(stdtr(df, -diff / math.sqrt(se2)))


def paired_p_greater(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """The one-sided p-value of the paired t-test that ``a`` is greater than ``b``, episode by episode.

    On the differences ``d = a - b``: equal means are never evidence (p = 1, also when every difference is
    0); a greater mean with no spread of the differences is certain (p = 0). Otherwise ``t = mean(d) /
    (std(d) / sqrt(n))`` with ``n - 1`` degrees of freedom and ``p = P(T > t)``: the number
    :func:`scipy.stats.ttest_rel` gives with ``alternative="greater"`` wherever that is defined
    (``tests/test_selection.py``).

    >>> paired_p_greater([1.0, 2.0], [1.0, 2.0]), paired_p_greater([1.5, 2.5], [1.0, 2.0])
    (1.0, 0.0)
    >>> round(paired_p_greater([3.0, 4.0, 6.0], [1.0, 2.0, 3.0]), 4)
    0.0099

    :param a: at least 2 finite values
    :param b: as many finite values as ``a``, ``b[e]`` paired with ``a[e]``
    """
    from scipy.special import stdtr

    x, y = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    if x.size != y.size or x.size < 2:
        raise ValueError(f"the paired test needs two samples of one length >= 2, got {x.size} and {y.size}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("the paired test needs finite values")
    d = x - y
    mean = float(d.mean())
    if not mean > 0:
        return 1.0
    sd = float(d.std(ddof=1))
    if sd <= 0.0:
        return 0.0
    return float(stdtr(d.size - 1, -mean / (sd / math.sqrt(d.size))))


#: the one-sided tests of :class:`PBTConfig` ``test``
TESTS = {"paired": paired_p_greater, "welch": welch_p_greater}


@dataclass(frozen=True)
class Evidence:
    """Every member's per-episode evaluation at alpha 0: what ``selection = "evidence"`` tests.

    :param returns: ``(P, E)`` episode returns
    :param success: ``(P, E)`` episode successes (1 or 0), or None where the environment reports none
    :param distance: ``(P, E)`` the distance between achieved and desired goal at each episode's end
        (goal environments: Fetch), or None. On a goal environment the score is success first, then this
        distance (lower is better): the assist never acts at alpha 0, and a member that moves the block
        closer to the goal is told apart from one that does not touch it.
    """

    returns: np.ndarray
    success: np.ndarray | None = None
    distance: np.ndarray | None = None

    @classmethod
    def of(cls, returns: np.ndarray, success: np.ndarray | None = None,
           distance: np.ndarray | None = None) -> Evidence:
        """The evidence of an evaluation: a goal environment's (success and distance) when some member has a
        finite final distance, else the returns alone (another environment reports no distance)."""
        goal = distance is not None and bool(np.isfinite(distance).any())
        return cls(returns, success if goal else None, distance if goal else None)

    @property
    def goal_based(self) -> bool:
        """Whether the score is success, then final distance (a goal environment), rather than the return."""
        return self.distance is not None and self.success is not None

    @property
    def episodes(self) -> int:
        """Episodes per member."""
        return int(np.asarray(self.returns).shape[1])

    def halves(self) -> tuple[Evidence, Evidence]:
        """``(ranking, test)``: the first ``E // 2`` episodes, by which the evidence rule ranks the members,
        and the other ``E - E // 2``, on which it tests a drawn parent. Disjoint, so that picking the
        extremes of the population does not bias the test: tested on the episodes it was ranked by, the
        best of 16 equal members beats the worst far more often than the test's level."""
        h = self.episodes // 2

        def cut(a: np.ndarray | None, sl: slice) -> np.ndarray | None:
            return None if a is None else np.asarray(a)[:, sl]

        first, second = slice(0, h), slice(h, None)
        return (Evidence(np.asarray(self.returns)[:, first], cut(self.success, first), cut(self.distance, first)),
                Evidence(np.asarray(self.returns)[:, second], cut(self.success, second), cut(self.distance, second)))

    def row(self, member: int) -> Evidence:
        """Member ``member``'s episodes alone (one row)."""
        def one(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.asarray(a)[member:member + 1]

        return Evidence(np.asarray(self.returns)[member:member + 1], one(self.success), one(self.distance))

    def keys(self) -> list[tuple[float, float]]:
        """Each member's ranking key, higher is better: ``(success rate, -mean final distance)`` on a goal
        environment, ``(mean return, 0)`` elsewhere; ``(-inf, -inf)`` where a value is not finite."""
        out = []
        for m in range(np.asarray(self.returns).shape[0]):
            if self.goal_based:
                assert self.success is not None and self.distance is not None
                k = (float(np.mean(self.success[m])), -float(np.mean(self.distance[m])))
            else:
                k = (float(np.mean(self.returns[m])), 0.0)
            out.append(k if all(math.isfinite(v) for v in k) else (-math.inf, -math.inf))
        return out


def parent_is_better(ev: Evidence, parent: int, member: int, level: float,
                     test: str = "paired") -> tuple[bool, float, str]:
    """Whether member ``parent``'s evaluation is better than member ``member``'s on evidence at ``level``:
    ``(better, p, on)``, where ``p`` is the p-value that decided and ``on`` what it was computed on.

    Elsewhere than on a goal environment: the one-sided ``test`` (:data:`TESTS`: ``"paired"``,
    :func:`paired_p_greater`, or ``"welch"``, :func:`welch_p_greater`) of the episode returns, ``p <
    level``. On a goal environment (:attr:`Evidence.goal_based`) the parent is better when its success
    is greater by the test at ``level / 2``, or, with a success rate at least the member's, its final
    distance is lower by the test at ``level / 2`` (two tests, so each at half the level: the chance
    that equal members pass either stays below ``level``).

    >>> ev = Evidence(np.array([[10.0, 12.0, 11.0], [1.0, 2.0, 0.0]]))
    >>> better, p, on = parent_is_better(ev, 0, 1, 0.05)
    >>> better, on, p < 0.01
    (True, 'return', True)
    >>> parent_is_better(ev, 1, 0, 0.05)[0]
    False
    """
    return better_on(ev.row(parent), ev.row(member), level, test)


def better_on(a: Evidence, b: Evidence, level: float, test: str = "paired") -> tuple[bool, float, str]:
    """:func:`parent_is_better` on two one-member samples: whether ``a`` (the parent's episodes, one row)
    is better than ``b`` (the member's); ``(better, p, on)``. The paired test needs the two rows to pair
    episode by episode; Welch's takes rows of any lengths."""
    if test not in TESTS:
        raise ValueError(f"test = {test!r} is not allowed: must be one of {', '.join(TESTS)}")
    greater = TESTS[test]
    if not (a.goal_based and b.goal_based):
        p = greater(a.returns[0], b.returns[0])
        return p < level, p, "return"
    assert a.success is not None and a.distance is not None and b.success is not None and b.distance is not None
    half = level / 2.0
    p_s = greater(a.success[0], b.success[0])
    if p_s < half:
        return True, p_s, "success"
    if float(np.mean(a.success[0])) < float(np.mean(b.success[0])):
        return False, p_s, "success"
    p_d = greater(-np.asarray(a.distance[0]), -np.asarray(b.distance[0]))
    return p_d < half, p_d, "distance"


class EvidenceWindow:
    """What each member's evidence is under ``pbt.evidence_window = size``: its held-out evaluation
    episodes of the last ``size`` iterations since its weights last changed by a copy.

    The evaluations of every iteration are added (:meth:`add`), whether or not PBT is ready after it; a
    copy into a member (:meth:`copied`) starts that member's window afresh at the next iteration, since
    the weights the earlier episodes measured are gone. A member that was not copied trained on since
    its earlier evaluations: those measured the same lineage a few updates earlier, which is the bet the
    pooling makes (docs/training.md, "Evidence that accumulates").

    The test of a drawn parent against a member (:meth:`pooled`) compares, for each iteration of the
    window, that iteration's episodes: at the current iteration the test half only (the ranking half
    chose the member and the parent, :meth:`Evidence.halves`), at earlier ones every episode (they took
    no part in this ranking). Under the paired test the episodes pair by iteration and episode (every
    member of an iteration is evaluated from the same starting states), so it compares the iterations
    that both members' windows hold; Welch's test takes each member's own window. With ``size = 1``
    the test is the current iteration's test half alone, the rule without a window.
    """

    def __init__(self, size: int) -> None:
        if not is_int(size) or size < 1:
            raise ValueError(f"evidence_window = {size!r} is not allowed: must be an integer >= 1")
        self.size = int(size)
        self.rows: dict[int, Evidence] = {}  # iteration -> every member's evaluation of it
        self.since: dict[int, int] = {}  # member -> the first iteration of its window (after its last copy)

    def add(self, iteration: int, ev: Evidence) -> None:
        """The evaluation of ``iteration`` (every member's episodes); iterations that can no longer be in a
        window are dropped."""
        self.rows[int(iteration)] = ev
        for it in [k for k in self.rows if k <= int(iteration) - self.size]:
            del self.rows[it]

    def copied(self, member: int, iteration: int) -> None:
        """``member`` took another's weights after ``iteration``: its window restarts at ``iteration + 1``."""
        self.since[int(member)] = int(iteration) + 1

    def iterations(self, member: int, iteration: int) -> list[int]:
        """The iterations of ``member``'s window at ``iteration``, oldest first."""
        first = max(int(iteration) - self.size + 1, self.since.get(int(member), 0))
        return [it for it in sorted(self.rows) if first <= it <= int(iteration)]

    def pooled(self, parent: int, member: int, iteration: int, test: str) -> tuple[Evidence, Evidence]:
        """``(parent's, member's)`` pooled episodes for the test at ``iteration`` (see the class docstring)."""
        own_p, own_m = self.iterations(parent, iteration), self.iterations(member, iteration)
        if test == "paired":
            theirs = set(own_m)
            own_p = own_m = [it for it in own_p if it in theirs]
        return self._gather(parent, own_p, iteration), self._gather(member, own_m, iteration)

    def _gather(self, member: int, its: list[int], iteration: int) -> Evidence:
        parts = [self.rows[it].halves()[1] if it == int(iteration) else self.rows[it] for it in its]
        rows = [p.row(member) for p in parts]

        def cat(name: str) -> np.ndarray | None:
            got = [getattr(r, name) for r in rows]
            return None if any(g is None for g in got) else np.concatenate(got, axis=1)

        returns = cat("returns")
        assert returns is not None
        return Evidence(returns, cat("success"), cat("distance"))

    def state_dict(self) -> dict[str, Any]:
        """A JSON-serialisable snapshot (lists of floats, NaN as ``None``)."""
        def lists(a: np.ndarray | None) -> list | None:
            return None if a is None else [[None if not math.isfinite(x) else float(x) for x in r] for r in
                                            np.asarray(a, dtype=np.float64)]

        return {"size": self.size, "since": {str(k): v for k, v in self.since.items()},
                "rows": {str(it): {"returns": lists(e.returns), "success": lists(e.success),
                                   "distance": lists(e.distance)} for it, e in self.rows.items()}}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`."""
        def arr(v: Any) -> np.ndarray | None:
            return None if v is None else np.array([[np.nan if x is None else x for x in r] for r in v], dtype=float)

        self.since = {int(k): int(v) for k, v in dict(state.get("since", {})).items()}
        self.rows = {}
        for it, e in dict(state.get("rows", {})).items():
            returns = arr(e["returns"])
            assert returns is not None
            self.rows[int(it)] = Evidence(returns, arr(e.get("success")), arr(e.get("distance")))


class PBT:
    """Exploit/explore for a population, seeded and checkpointable.

    :param search_space: the hyperparameters explore may change, each with its range (a
        :class:`LogUniform` or :class:`Uniform`); may be empty (exploit only)
    :param config: the exploit/explore knobs (:class:`PBTConfig`; default: Ray Tune's defaults)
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

        :param population: the number of members (validated with :meth:`PBTConfig.validate`)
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
