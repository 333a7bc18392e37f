"""Each schedule's options in a spec: the :class:`ScheduleSpec` base of every options model and the
built-in ones (:data:`ScheduleOptions`: ``none``, ``constant``, ``step``, ``linear``, ``exponential``,
``pbt``, ``pbt-no-assist``, ``replay``, ``adaptive``, ``handover``). Each declares exactly the options its
schedule uses, checks them against the whole spec and builds the schedule's
:class:`~assistrl.schedules.curriculum.Curriculum`; the registry that names them is
:mod:`assistrl.spec.config`'s (:func:`~assistrl.spec.config.register_schedule`)."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, NoReturn

from pydantic import BeforeValidator, Field

from ..assist.core import max_alpha_of
from ..run.folder import CONFIG_FILE, pbt_seed
from ..run.json_files import read_run_config
from ..run.lineage import best_final_member, lineage_trace
from ..run.tables import read_results_rows
from ..schedules.adaptive import Adaptive
from ..schedules.curriculum import Curriculum, HandoverPBTCurriculum, PBTCurriculum, ScheduleCurriculum
from ..schedules.facts import BUILTIN_FACTS, ScheduleFacts, schedule_facts
from ..schedules.fixed import Constant, Exponential, Linear, NoAssist, Replay, Schedule, Step
from ..schedules.handover import Handover
from ..schedules.pbt import PBT
from ..schedules.pbt_config import PBTConfig
from ..validation import SpecModel, is_real

if TYPE_CHECKING:
    from .config import ExperimentConfig

__all__ = ["AdaptiveOptions", "Alpha", "AlphaList", "ConstantOptions", "DEFAULT_SELECTION", "EVIDENCE_EPISODES",
           "ExponentialOptions", "HandoverConfig", "HandoverOptions", "LinearOptions", "NoAssistOptions",
           "PBTNoAssistOptions", "PBTOptions", "ReplayOptions", "ScheduleOptions", "ScheduleSpec", "StepOptions",
           "recorded_pbt"]


def _as_list(value: Any) -> Any:
    """A single alpha is a list of one; a tuple or a numpy array is a list."""
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        value = value.tolist()
    if is_real(value):
        return [value]
    return list(value) if isinstance(value, tuple) else value


#: an alpha value: finite and >= 0 (the environment's ``max_alpha`` is checked by ExperimentConfig)
Alpha = Annotated[float, Field(ge=0)]


AlphaList = Annotated[list[Alpha], BeforeValidator(_as_list), Field(min_length=1)]


_ALPHA = "alpha value(s), spread over the members (member i gets alpha[i % n]); the start of a decay"


_ALPHA_END = "end value of a linear/exponential decay"


_DECAY = ("iterations over which a linear/exponential decay runs: alpha is alpha_end from iteration decay_iterations "
          "(0-based) on; a run trains iterations 0 to iterations - 1, so the default, iterations, never trains at "
          "alpha_end (its last iteration is one step above it); to train the last iteration at alpha_end, set "
          "decay_iterations = iterations - 1")


class ScheduleSpec(SpecModel):
    """A schedule and its options. Each schedule's options model checks its options against the rest of
    the spec (:meth:`check`) and builds what sets alpha in a run: a :class:`~assistrl.schedules.fixed.Schedule`
    (:meth:`build`) or, for the PBT schedules, a :class:`~assistrl.schedules.pbt.PBT` (:meth:`build_pbt`).

    A schedule of your own is a subclass with a ``schedule: Literal["name"] = "name"`` field, its options
    as further fields (each a flat key of the spec: ``--set name_option=...``, or in the spec file's top
    table), and :meth:`build_curriculum` (or :meth:`build`, a :class:`~assistrl.schedules.fixed.Schedule`),
    given to :func:`~assistrl.spec.config.register_schedule` (docs/extending.md). The built-in ones are registered the
    same way. Its :attr:`facts` (:class:`~assistrl.schedules.facts.ScheduleFacts`: whether it learns, whether
    PBT selects its members, how its alpha is plotted, whether its members are grouped by alpha) are
    what the plots, the report and the spec read of it.
    """

    #: the schedule's name (each subclass narrows it to ``Literal["<name>"]`` with that default)
    schedule: str
    #: what the plots, the report and the spec need to know of it (``assistrl.schedules.facts``); a built-in
    #: schedule's are :data:`~assistrl.schedules.facts.BUILTIN_FACTS`
    facts: ClassVar[ScheduleFacts] = ScheduleFacts()

    def check(self, cfg: ExperimentConfig) -> None:
        """Refuse options that do not fit the rest of ``cfg`` (the environment's ``max_alpha``, the
        population, the run's length), with one line naming the option."""

    def notes(self, cfg: ExperimentConfig) -> list[str]:
        """Lines ``assistrl train`` prints to stderr before a run of ``cfg``: options the spec allows whose
        effect may not be the one meant (none by default)."""
        return []

    def build(self, cfg: ExperimentConfig) -> Schedule | None:
        """The schedule of alpha of a run of ``cfg`` (None: PBT sets alpha, see :meth:`build_pbt`)."""
        raise NotImplementedError

    def build_pbt(self, cfg: ExperimentConfig, repeat: int) -> PBT | None:
        """PBT for repeat ``repeat`` of a run of ``cfg`` (None: the schedule sets alpha alone)."""
        return None

    def build_curriculum(self, cfg: ExperimentConfig, repeat: int) -> Curriculum:
        """What sets every member's alpha in repeat ``repeat`` of a run of ``cfg``
        (:class:`~assistrl.schedules.curriculum.Curriculum`): PBT for the PBT schedules, else the schedule of
        :meth:`build`, new for each repeat (an adaptive schedule starts each repeat afresh)."""
        pbt = self.build_pbt(cfg, repeat)
        if pbt is not None:
            return PBTCurriculum(pbt, cfg.iterations)
        schedule = self.build(cfg)
        assert schedule is not None  # a schedule without PBT builds its schedule
        return ScheduleCurriculum(schedule)

    def to_dict(self) -> dict[str, Any]:
        d = self.model_dump()
        if "pbt" in d:
            pbt: PBTConfig = getattr(self, "pbt")  # noqa: B009 - a field of the PBT schedules' options only
            d["pbt"] = pbt.to_dict()
        return d


class NoAssistOptions(ScheduleSpec):
    """``none``: alpha 0 throughout."""

    schedule: Literal["none"] = "none"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["none"]

    def build(self, cfg: ExperimentConfig) -> Schedule:
        return NoAssist()


def _check_alphas(cfg: ExperimentConfig, alpha: list[float]) -> None:
    """The ``alpha`` option: within the environment's ``max_alpha``, at most one value per member."""
    top = max_alpha_of(cfg.env, cfg.env_kwargs)
    if max(alpha) > top:
        _refuse("alpha", alpha, f"every value must be a finite number in [0, {top:g}] ({cfg.env}'s max_alpha)")
    if len(alpha) > cfg.population:
        _refuse("alpha", alpha, f"lists {len(alpha)} values for {cfg.population} members; the values are spread "
                                "over the members (member i gets alpha[i % n]), so at most one per member")


def _check_alpha_end(cfg: ExperimentConfig, alpha_end: float) -> None:
    top = max_alpha_of(cfg.env, cfg.env_kwargs)
    if alpha_end > top:
        _refuse("alpha_end", alpha_end, f"must be a finite number in [0, {top:g}]")


class ConstantOptions(ScheduleSpec):
    """``constant``: each member keeps its alpha."""

    schedule: Literal["constant"] = "constant"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["constant"]
    alpha: AlphaList = Field([0.0], description=_ALPHA)

    def check(self, cfg: ExperimentConfig) -> None:
        _check_alphas(cfg, self.alpha)

    def build(self, cfg: ExperimentConfig) -> Schedule:
        return Constant([float(a) for a in self.alpha])


class StepOptions(ScheduleSpec):
    """``step``: each member's alpha until ``step_until``, then 0 (the paper's naive schedule, Fig. 3)."""

    schedule: Literal["step"] = "step"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["step"]
    alpha: AlphaList = Field([0.0], description=_ALPHA)
    step_until: int | None = Field(None, ge=0, description=(
        "iteration at which a step schedule switches assist off (default: half of iterations)"))

    def check(self, cfg: ExperimentConfig) -> None:
        _check_alphas(cfg, self.alpha)
        if self.step_until is not None and self.step_until >= cfg.iterations:
            _refuse("step_until", self.step_until, f"must be below iterations ({cfg.iterations}): the assist is "
                                                   f"switched off at that iteration, and the run's last iteration "
                                                   f"is {cfg.iterations - 1}")

    def build(self, cfg: ExperimentConfig) -> Schedule:
        until = cfg.iterations // 2 if self.step_until is None else self.step_until
        return Step([float(a) for a in self.alpha], until)


def _decay_notes(cfg: ExperimentConfig, options: LinearOptions | ExponentialOptions) -> list[str]:
    """A decay that does not reach ``alpha_end`` within the run: its ramp (``decay_iterations``, default
    ``iterations``) ends at or after iteration ``iterations``, which the run never trains."""
    ramp = options.decay_iterations or cfg.iterations
    last = cfg.iterations - 1
    if ramp <= last or last < 1:
        return []
    schedule = options.build(cfg)
    trained = sorted({schedule(last, m) for m in range(min(cfg.population, len(options.alpha)))})
    if all(a == options.alpha_end for a in trained):
        return []
    at = ", ".join(f"{a:.3g}" for a in trained)
    given = "the default, iterations" if options.decay_iterations is None else "decay_iterations"
    return [f"the {options.schedule} decay reaches alpha_end = {options.alpha_end:g} at iteration {ramp} ({given}), "
            f"after the run's last iteration ({last}), which trains at alpha {at}; set decay_iterations = {last} "
            "(iterations - 1) to train the last iteration at alpha_end"]


class LinearOptions(ScheduleSpec):
    """``linear``: alpha falls linearly from ``alpha`` to ``alpha_end`` over ``decay_iterations``: iteration
    ``i`` trains at ``alpha + (alpha_end - alpha) * i / decay_iterations`` and at ``alpha_end`` from iteration
    ``decay_iterations`` on. With the default ``decay_iterations = iterations`` the run's last iteration
    (``iterations - 1``) is one step above ``alpha_end`` (6 iterations from 1 to 0: 1, 0.833, ..., 0.167);
    ``decay_iterations = iterations - 1`` trains the last iteration at ``alpha_end``."""

    schedule: Literal["linear"] = "linear"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["linear"]
    alpha: AlphaList = Field([0.0], description=_ALPHA)
    alpha_end: Alpha = Field(0.0, description=_ALPHA_END)
    decay_iterations: int | None = Field(None, ge=1, description=_DECAY)

    def check(self, cfg: ExperimentConfig) -> None:
        _check_alphas(cfg, self.alpha)
        _check_alpha_end(cfg, self.alpha_end)

    def notes(self, cfg: ExperimentConfig) -> list[str]:
        return _decay_notes(cfg, self)

    def build(self, cfg: ExperimentConfig) -> Schedule:
        return Linear([float(a) for a in self.alpha], self.alpha_end, self.decay_iterations or cfg.iterations)


class ExponentialOptions(ScheduleSpec):
    """``exponential``: alpha falls geometrically from ``alpha`` to ``alpha_end`` over ``decay_iterations``,
    and is ``alpha_end`` from iteration ``decay_iterations`` on: as for ``linear``, the default
    (``iterations``) never trains at ``alpha_end``, and ``decay_iterations = iterations - 1`` trains the
    run's last iteration at it."""

    schedule: Literal["exponential"] = "exponential"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["exponential"]
    alpha: AlphaList = Field([0.0], description=_ALPHA)
    alpha_end: Alpha = Field(0.0, description=_ALPHA_END)
    decay_iterations: int | None = Field(None, ge=1, description=_DECAY)

    def check(self, cfg: ExperimentConfig) -> None:
        _check_alphas(cfg, self.alpha)
        _check_alpha_end(cfg, self.alpha_end)
        if any(float(a) <= 0 for a in self.alpha):  # a geometric path starts above 0 (schedules.fixed.Exponential)
            _refuse("alpha", self.alpha, "every value must be > 0 for an exponential schedule, which decays "
                                         "geometrically from it (give --alpha)")

    def notes(self, cfg: ExperimentConfig) -> list[str]:
        return _decay_notes(cfg, self)

    def build(self, cfg: ExperimentConfig) -> Schedule:
        alphas = [float(a) for a in self.alpha]
        return Exponential(alphas, self.alpha_end, self.decay_iterations or cfg.iterations)


def _check_pbt(cfg: ExperimentConfig, pbt: PBTConfig) -> None:
    """The ``[pbt]`` table: its alphas within the environment's ``max_alpha``, its quantiles within the population."""
    top = max_alpha_of(cfg.env, cfg.env_kwargs)
    if pbt.high > top:
        _refuse("pbt.high", pbt.high, f"must be at most {top:g}, {cfg.env}'s max_alpha")
    try:
        pbt.validate(cfg.population)
    except ValueError as exc:
        raise ValueError(f"pbt: {exc}") from None
    if pbt.selection == "evidence" and cfg.eval_episodes < EVIDENCE_EPISODES:
        _refuse("eval_episodes", cfg.eval_episodes,
                f"must be >= {EVIDENCE_EPISODES} with pbt.selection = 'evidence' (it ranks on half of the "
                "evaluation episodes and tests on the other half, and a t-test needs 2 or more)")


class HandoverConfig(SpecModel):
    """Jump-Start RL's stage rule (:class:`assistrl.schedules.handover.Handover`): the ``[handover]`` table of a spec,
    read by ``schedule = "handover"`` and by PBT with ``pbt.explore = "handover"``."""

    _label: ClassVar[str] = "handover"

    stages: int = Field(5, ge=1, le=1000, description=(
        "n: the stages above alpha 0; stage s trains at alpha = start * s / n, so under a jump-start guide each "
        "stage down hands over guide_horizon / n steps sooner"))
    window: int = Field(3, ge=1, le=1000, description=(
        "k: the iterations at a stage whose learner's success is averaged (and the least a stage lasts)"))
    tolerance: float = Field(0.05, ge=0, lt=1, description=(
        "a member moves down a stage when its average reaches best * (1 - tolerance), best its highest average "
        "so far (JSRL's threshold)"))
    min_success: float = Field(0.0, ge=0, le=1, description="the threshold's floor: the average must reach it too")
    start: float = Field(1.0, gt=0, description=(
        "alpha at the top stage (1: a jump-start guide's whole horizon); at most the environment's max_alpha"))

    def build(self) -> Handover:
        return Handover(self.stages, self.window, self.tolerance, self.min_success, self.start)


def _check_handover(cfg: ExperimentConfig, handover: HandoverConfig) -> None:
    """The stage rule reads the learner's success: a goal environment's, at most its max_alpha."""
    from ..assist import env_facts

    top = max_alpha_of(cfg.env, cfg.env_kwargs)
    if handover.start > top:
        _refuse("handover.start", handover.start, f"must be at most {top:g}, {cfg.env}'s max_alpha")
    if not env_facts(cfg.env).goal:
        _refuse("schedule", "handover", f"needs an environment that reports success (a goal environment); {cfg.env} "
                "reports none, so the learner's success at a stage is never known")


class PBTOptions(ScheduleSpec):
    """``pbt``: alpha searched by population based training (the paper's method); with ``pbt.explore =
    "handover"`` the explore of alpha is Jump-Start RL's stage rule (the ``[handover]`` table)."""

    schedule: Literal["pbt"] = "pbt"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["pbt"]
    pbt: PBTConfig = Field(default_factory=PBTConfig, description=(
        "the [pbt] table: PBT's exploit, explore and ranges of alpha (assistrl.schedules.pbt_config.PBTConfig)"))
    handover: HandoverConfig | None = Field(None, description=(
        "pbt.explore = 'handover': the stage rule (default: its defaults); refused under pbt.explore = 'perturb'"))

    def check(self, cfg: ExperimentConfig) -> None:
        _check_pbt(cfg, self.pbt)
        if self.pbt.explore == "handover":
            _check_handover(cfg, self.handover or HandoverConfig())
        elif self.handover is not None:
            _refuse("handover", self.handover.model_dump(), "is the stage rule of pbt.explore = 'handover' (or of "
                    "schedule = 'handover'); set pbt.explore = 'handover', or leave the table out")

    def build(self, cfg: ExperimentConfig) -> None:
        return None

    def build_pbt(self, cfg: ExperimentConfig, repeat: int) -> PBT:
        if self.pbt.explore == "handover":  # nothing to search: a member's alpha is its stage
            return PBT({}, self.pbt, seed=pbt_seed(cfg.seed, repeat))
        search, init = self.pbt.alpha_spaces()
        return PBT(search, self.pbt, init_space=init, seed=pbt_seed(cfg.seed, repeat))

    def build_curriculum(self, cfg: ExperimentConfig, repeat: int) -> Curriculum:
        if self.pbt.explore == "handover":
            return HandoverPBTCurriculum(self.build_pbt(cfg, repeat), cfg.iterations,
                                         (self.handover or HandoverConfig()).build())
        return super().build_curriculum(cfg, repeat)

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        if self.pbt.explore == "handover":
            d["handover"] = (self.handover or HandoverConfig()).model_dump()  # the resolved rule
        else:
            d.pop("handover", None)  # so a table of a run made before the option existed reads the same
        return d


class HandoverOptions(ScheduleSpec):
    """``handover``: Jump-Start RL's curriculum for each member alone (:class:`assistrl.schedules.handover.Handover`):
    it starts at the top stage and moves down one when its learner's own success at its stage reaches the
    threshold (the ``[handover]`` table)."""

    schedule: Literal["handover"] = "handover"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["handover"]
    handover: HandoverConfig | None = Field(None, description="the stage rule (default: its defaults)")

    def check(self, cfg: ExperimentConfig) -> None:
        _check_handover(cfg, self.handover or HandoverConfig())

    def build(self, cfg: ExperimentConfig) -> Handover:
        return (self.handover or HandoverConfig()).build()

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "handover": (self.handover or HandoverConfig()).model_dump()}


class PBTNoAssistOptions(ScheduleSpec):
    """``pbt-no-assist``: PBT's exploit with alpha held at 0 (the paper's ablation, Fig. 2)."""

    schedule: Literal["pbt-no-assist"] = "pbt-no-assist"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["pbt-no-assist"]
    pbt: PBTConfig = Field(default_factory=PBTConfig, description=(
        "the [pbt] table: PBT's exploit (assistrl.schedules.pbt_config.PBTConfig), with alpha held at 0"))

    def check(self, cfg: ExperimentConfig) -> None:
        _check_pbt(cfg, self.pbt)

    def build(self, cfg: ExperimentConfig) -> None:
        return None

    def build_pbt(self, cfg: ExperimentConfig, repeat: int) -> PBT:
        return PBT({}, self.pbt, seed=pbt_seed(cfg.seed, repeat), hold={"alpha": 0.0})


class ReplayOptions(ScheduleSpec):
    """``replay``: every member follows the alpha trace of a finished PBT run's best final member."""

    schedule: Literal["replay"] = "replay"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["replay"]
    replay_from: str = Field(description="a finished PBT run folder whose best final member's alpha trace to replay")

    def check(self, cfg: ExperimentConfig) -> None:
        """The source must be a PBT run whose repeat 0 covers the run's iterations."""
        src = Path(self.replay_from)
        try:
            rows = [r for r in read_results_rows(src) if int(r["repeat"]) == 0]
        except FileNotFoundError:
            _refuse("replay_from", self.replay_from, "must be a run folder holding results.csv (a finished PBT run)")
        except ValueError as exc:  # the reader's one line: the file, the line and what is wrong
            _refuse("replay_from", self.replay_from, f"its results.csv cannot be read: {exc}")
        cfg_path = src / CONFIG_FILE
        if cfg_path.is_file():
            schedule = read_run_config(cfg_path).get("schedule")
            if not schedule_facts(schedule).pbt:
                _refuse("replay_from", self.replay_from, f"must be a PBT run; that folder's schedule is {schedule!r}")
        done = len({int(r["iteration"]) for r in rows})
        if done < cfg.iterations:
            _refuse("replay_from", self.replay_from, f"its repeat 0 has {done} iteration(s) of alpha schedule; "
                    f"this run needs {cfg.iterations} (lower iterations or finish the source run)")

    def build(self, cfg: ExperimentConfig) -> Schedule:
        rows = read_results_rows(Path(self.replay_from))
        best = best_final_member(rows, repeat=0)
        return Replay(lineage_trace(rows, best, repeat=0))


class AdaptiveOptions(ScheduleSpec):
    """``adaptive``: each member learns its own alpha from its own results
    (:class:`assistrl.schedules.adaptive.Adaptive`)."""

    schedule: Literal["adaptive"] = "adaptive"
    facts: ClassVar[ScheduleFacts] = BUILTIN_FACTS["adaptive"]
    adaptive: dict[str, Any] = Field(
        {}, description="options of assistrl.schedules.adaptive.Adaptive, e.g. {rule = \"progress\"}")

    def check(self, cfg: ExperimentConfig) -> None:
        self.build(cfg)

    def build(self, cfg: ExperimentConfig) -> Adaptive:
        opts = dict(self.adaptive)
        known = [p for p in inspect.signature(Adaptive.__init__).parameters if p != "self"]
        unknown = sorted(set(opts) - set(known))
        if unknown:
            raise ValueError(f"unknown key(s) in [adaptive]: {unknown}; allowed: {', '.join(known)}")
        if "grid" in opts and isinstance(opts["grid"], list):
            top = max_alpha_of(cfg.env, cfg.env_kwargs)
            if any(is_real(a) and a > top for a in opts["grid"]):
                raise ValueError(f"adaptive.grid = {opts['grid']!r} is not allowed: values must be at most {top:g} "
                                 f"({cfg.env}'s max_alpha)")
        return Adaptive(**opts)


#: the built-in schedules' options models, one per ``schedule`` name
ScheduleOptions = (NoAssistOptions | ConstantOptions | StepOptions | LinearOptions | ExponentialOptions | PBTOptions
                   | PBTNoAssistOptions | ReplayOptions | AdaptiveOptions | HandoverOptions)


#: the exploit rule of a PBT run whose ``[pbt]`` table names none: ``"evidence"`` (claim E1 held,
#: docs/results/README.md, "Selection on evidence"), with at least :data:`EVIDENCE_EPISODES` evaluation
#: episodes per member, else ``"paper"``; a recorded config.json that names none is ``"paper"``: the trainer that
#: wrote such a file had no other rule. A config.json this trainer writes always names the rule. The rule's
#: window (``pbt.evidence_window``) defaults to 3 (claims E5 and E6 held); a recorded config.json of the
#: evidence rule that names no window was made with 1.
DEFAULT_SELECTION = "evidence"


#: the fewest evaluation episodes the evidence rule works with (2 to rank by, 2 to test on)
EVIDENCE_EPISODES = 4


def _with_selection(table: Any, recorded: bool, eval_episodes: Any) -> Any:
    """The ``[pbt]`` table with its ``selection`` filled in when it names none (:data:`DEFAULT_SELECTION`)."""
    if isinstance(table, PBTConfig) or (table is not None and not isinstance(table, dict)):
        return table  # a PBTConfig names its rule; anything else is refused by the model
    table = dict(table or {})
    if "selection" not in table:
        enough = is_real(eval_episodes) and eval_episodes >= EVIDENCE_EPISODES
        # an option of the evidence rule names the rule (then too few episodes are refused, not ignored)
        named = not recorded and any(k in table for k in ("level", "test", "evidence_window"))
        table["selection"] = "evidence" if named else "paper" if recorded or not enough else DEFAULT_SELECTION
    if recorded and table["selection"] == "evidence" and "evidence_window" not in table:
        table["evidence_window"] = 1  # a config.json written before the window existed: the trainer had none
    return table


def recorded_pbt(config: dict[str, Any]) -> PBTConfig:
    """The :class:`~assistrl.schedules.pbt_config.PBTConfig` a recorded ``config.json`` (as a dict) trained under, read
    by the rule :meth:`~assistrl.spec.config.ExperimentConfig.from_dict` applies to a recorded file: a table that names
    no rule is the paper's, and an evidence-rule table that names no window was made with a window of 1. What replays a
    run's exploit from its tables (the report) reads the options through this, never through today's
    defaults."""
    return PBTConfig(**_with_selection(config.get("pbt"), True, config.get("eval_episodes")))


def _refuse(fieldname: str, value: Any, allowed: str) -> NoReturn:
    """Refuse a spec: ``fieldname = value is not allowed: allowed`` (pydantic wraps it in one error line)."""
    raise ValueError(f"{fieldname} = {value!r} is not allowed: {allowed}")
