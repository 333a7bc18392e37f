"""What population based training searches and how: the search spaces of a hyperparameter
(:class:`LogUniform`, :class:`Uniform`, the paper's :func:`paper_alpha_space`) and the ``[pbt]`` table of
a spec (:class:`PBTConfig`: the quantile, the explore, the selection rule and its test). :mod:`.pbt`
reads them; they know no population and draw nothing but what they are handed a generator for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BeforeValidator, Field, model_validator

from ..validation import SpecModel, is_int, is_real

__all__ = ["SELECTIONS", "LogUniform", "PBTConfig", "Space", "Uniform", "paper_alpha_space"]


#: the exploit rules of :class:`PBTConfig` ``selection`` (see the module docstring)
SELECTIONS = ("paper", "evidence")


#: the options of :class:`PBTConfig` that only the ``"evidence"`` rule reads
_EVIDENCE_OPTIONS = ("level", "test", "evidence_window")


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

    :class:`~assistrl.schedules.pbt.PBT` uses the four knobs; ``init_low``, ``low`` and ``high`` are the ranges the
    experiment gives alpha (:meth:`alpha_spaces`).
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
