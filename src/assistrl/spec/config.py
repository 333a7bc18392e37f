"""The experiment spec: one typed model, validated in one place, before any file is written.

:class:`ExperimentConfig` is the whole spec of an experiment. A TOML file, ``assistrl train``'s flags,
``--set KEY=VALUE``, a preset, a Python call and a run's ``config.json`` all become one through
:meth:`ExperimentConfig.from_dict`, and the flags and their help are generated from the same fields
(:func:`~assistrl.spec.flags.spec_flags`), so a field is declared once.

**Shape.** On disk and on the command line the spec is flat (``schedule = "step"``, ``alpha = [...]``,
``step_until = 30``, ``[pbt]``, ``[ppo]``). Inside, the schedule and its options are one
:class:`~assistrl.spec.schedule.ScheduleSpec`, the options model registered for ``schedule`` (:func:`register_schedule`;
the built-in ones are :data:`~assistrl.spec.schedule.ScheduleOptions`): each schedule declares exactly the options it
uses (:class:`~assistrl.spec.schedule.StepOptions` has ``alpha`` and ``step_until``,
:class:`~assistrl.spec.schedule.PBTOptions` has ``pbt``, ...), so an option the chosen schedule would ignore is refused,
naming the schedules that use it. Each builds the
:class:`~assistrl.schedules.curriculum.Curriculum` that sets alpha in a run (``build_curriculum``).
The algorithm is chosen by ``algo``; its table (``[ppo]``, ``[ddpg]`` or ``[td3]``) is validated by
that algorithm's config (:class:`~assistrl.trainer.ppo.PPOConfig`,
:class:`~assistrl.trainer.offpolicy.OffPolicyConfig`) and a table of another algorithm is refused.

**config.json** (:meth:`ExperimentConfig.to_dict`) holds the resolved spec: every top-level field, the
options of the run's schedule, and the run's algorithm table with every hyperparameter (defaults
included, as SB3 and CleanRL log them; a default that depends on the environment, as DDPG's and TD3's
``replay_action``, as the value the run used). A recorded ``config.json`` may also hold options its schedule
does not use, each with its default (Figure 5's no-assist arm records PBT's bounds, which no-assist
never reads); reading it with ``from_dict(..., recorded=True)`` drops them. A field a recorded
``config.json`` does not hold takes its default (one without ``device`` is a CPU run).

**Errors** are one line (:func:`assistrl.validation.explain`): the field as the spec names it, the
value, and what is allowed.

Why pydantic: ``extra="forbid"``, strict types, field bounds and tagged unions are declarations in one
place rather than hand-written checks in every module that reads a spec; the JSON schema and the CLI
help come from the same declarations.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from contextvars import ContextVar
from typing import Any, Literal, cast

from pydantic import Field, PrivateAttr, field_validator, model_validator

from ..algorithms import (
    DEFAULT_ALGORITHM,
    Algorithm,
    algorithm,
    algorithm_names,
    builtin_algorithms,
    reserve_names_from,
)
from ..assist import assisted_env_ids
from ..assist.core import is_builtin_env
from ..schedules.curriculum import Curriculum
from ..schedules.facts import register_facts
from ..schedules.fixed import Schedule
from ..schedules.pbt import PBT
from ..schedules.pbt_config import PBTConfig
from ..validation import SpecError, SpecModel, is_real
from .schedule import (
    _ALPHA,
    _ALPHA_END,
    _DECAY,
    PBTOptions,
    ScheduleOptions,
    ScheduleSpec,
    _as_list,
    _refuse,
    _with_selection,
)

__all__ = ["OPTION_KEYS", "SCHEDULES", "register_schedule", "unregister_schedule", "ExperimentConfig",
           "schedules_using", "resolve_recorded"]

#: set while a run's config.json is read (:meth:`ExperimentConfig.from_dict` with ``recorded=True``);
#: a context variable because pydantic passes no validation context through a model's ``__init__``
_RECORDED: ContextVar[bool] = ContextVar("assistrl_spec_recorded", default=False)


# ------------------------------------------------------------------------------------------------
# the schedule registry


#: the registry: ``schedule`` name -> its options model (:func:`register_schedule`)
_OPTION_CLASSES: dict[str, type[ScheduleSpec]] = {}
#: the registered schedule names, in order
SCHEDULES: tuple[str, ...] = ()
#: every schedule option (the flat keys of the spec that belong to the schedule)
OPTION_KEYS: tuple[str, ...] = ()


def _schedule_name(cls: type[ScheduleSpec]) -> str:
    field = cls.model_fields.get("schedule")
    args = typing.get_args(field.annotation) if field is not None else ()
    if field is None or typing.get_origin(field.annotation) is not Literal or len(args) != 1 \
            or not isinstance(args[0], str):
        raise ValueError(f"{cls.__name__} must have a field schedule: Literal['<name>'] = '<name>'")
    return args[0]


#: the package's own schedules (filled once they are registered, below)
_BUILTIN_SCHEDULES: frozenset[str] = frozenset()


def register_schedule(options: type[ScheduleSpec], *, overwrite: bool = False) -> None:
    """Make the schedule whose options model is ``options`` one a spec can name (``schedule = "<name>"``,
    its options flat keys of the spec).

    :param options: a :class:`~assistrl.spec.schedule.ScheduleSpec` subclass with
        ``schedule: Literal["<name>"] = "<name>"``
    :param overwrite: replace a schedule of the same name instead of raising ``ValueError``
    """
    if not (isinstance(options, type) and issubclass(options, ScheduleSpec)):
        raise TypeError(f"register_schedule takes a ScheduleSpec subclass, got {options!r}")
    name = _schedule_name(options)
    if name in _BUILTIN_SCHEDULES:
        raise ValueError(f"schedule = {name!r} is built in and cannot be replaced; give yours a name of its own")
    if name in _OPTION_CLASSES and not overwrite:
        raise ValueError(f"a schedule named {name!r} is registered already; pass overwrite=True to replace it")
    clash = sorted(k for k in options.model_fields if k != "schedule" and k in ExperimentConfig.model_fields)
    if clash:
        raise ValueError(f"{options.__name__}: option(s) {clash} are fields of the spec; name them otherwise")
    _OPTION_CLASSES[name] = options
    register_facts(name, options.facts)
    _refresh_schedules()


def unregister_schedule(name: str) -> None:
    """Remove the schedule ``name`` registered by :func:`register_schedule` (a test's or a plugin's); the
    built-in ones stay."""
    if name in _BUILTIN_SCHEDULES:
        raise ValueError(f"schedule = {name!r} is built in and cannot be unregistered")
    if _OPTION_CLASSES.pop(name, None) is not None:
        _refresh_schedules()


def _refresh_schedules() -> None:
    """The names derived from the registry: :data:`SCHEDULES`, :data:`OPTION_KEYS` and the options' defaults."""
    global SCHEDULES, OPTION_KEYS, _OPTION_DEFAULTS
    SCHEDULES = tuple(_OPTION_CLASSES)
    OPTION_KEYS = tuple(dict.fromkeys(k for c in _OPTION_CLASSES.values() for k in c.model_fields if k != "schedule"))
    _OPTION_DEFAULTS = _option_defaults()


def _option_defaults() -> dict[str, Any]:
    """Each option's default in the first schedule that takes it (None for a required one), as a spec
    file writes it: the value of an option that a schedule does not take."""
    out: dict[str, Any] = {}
    for c in _OPTION_CLASSES.values():
        for key, f in c.model_fields.items():
            if key == "schedule" or key in out:
                continue
            default = None if f.is_required() else f.get_default(call_default_factory=True)
            out[key] = default.to_dict() if isinstance(default, PBTConfig) else default
    return out


#: the value an option has when it is not given
_OPTION_DEFAULTS: dict[str, Any] = {}


def _build_options(cls: type[ScheduleSpec], opts: dict[str, Any]) -> ScheduleSpec:
    """The options model ``cls`` of the spec's schedule, from its flat options (one-line errors)."""
    return cls.from_dict(opts)


def schedules_using(option: str) -> tuple[str, ...]:
    """The schedules that take ``option``.

    >>> schedules_using("step_until")
    ('step',)
    """
    return tuple(s for s, c in _OPTION_CLASSES.items() if option in c.model_fields)


def _is_default(key: str, value: Any) -> bool:
    default = _OPTION_DEFAULTS[key]
    if key == "pbt":
        if isinstance(value, PBTConfig):
            return value == PBTConfig()
        try:
            return bool(PBTConfig.from_dict(value) == PBTConfig())
        except ValueError:
            return False
    value = _as_list(value) if key == "alpha" else value
    if key == "alpha":
        return isinstance(value, list) and value == [0]
    return (type(value) is type(default) or is_real(value)) and value == default


def _flat_option(key: str, doc: str) -> property:
    """A schedule option read and set as a flat attribute of the spec (``cfg.alpha``)."""
    return property(lambda self: self._option(key), lambda self, v: self._set_option(key, v), doc=doc)


# ------------------------------------------------------------------------------------------------
# the spec


class ExperimentConfig(SpecModel):
    """The whole spec of an experiment. Every field has a default; see ``assistrl train --help``.

    Built flat, as a spec file writes it:

    >>> cfg = ExperimentConfig(schedule="step", alpha=[0.0, 0.1], step_until=30, population=4)
    >>> cfg.schedule, cfg.alpha, cfg.step_until, type(cfg.options).__name__
    ('step', [0.0, 0.1], 30, 'StepOptions')
    >>> ExperimentConfig(schedule="constant", step_until=30)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    assistrl.validation.SpecError: step_until = 30 is not allowed: is not used by schedule 'constant'; only step ...
    """

    name: str | None = Field(None,
                             description="label of this variant in plots and reports (default: the schedule's name)")
    figure: str | None = Field(None, description="the paper figure this run belongs to, if any (fig1 ... fig6)",
                               json_schema_extra={"flag": None})
    env: str = Field("LunarLander-v3", description="environment id with an assist (see `assistrl envs`)")
    env_kwargs: dict[str, Any] = Field({}, description="keyword arguments of the environment, e.g. {continuous = true}",
                                       json_schema_extra={"flag": None})
    algo: str = Field(DEFAULT_ALGORITHM, description="the learning algorithm: ppo, ddpg, td3, or one registered with "
                      "assistrl.register_algorithm")
    options: ScheduleSpec = Field(default_factory=PBTOptions, description="the schedule of alpha and its options")
    population: int = Field(16, ge=1, description="members trained side by side")
    iterations: int = Field(60, ge=1, description="iterations per repeat")
    steps_per_iteration: int | None = Field(None, ge=1, description=(
        "environment steps per member per iteration (default: 4000 for ppo, 1000 for ddpg/td3)"))
    eval_episodes: int = Field(10, ge=1, description="evaluation episodes per member per iteration, without assist")
    eval_deterministic: bool = Field(True, description="evaluate with the policy's most likely action (false: sample)",
                                     json_schema_extra={"flag": None})
    seed: int = Field(0, ge=0, lt=2**32, description="seed of the run (each member's streams derive from it)")
    repeats: int = Field(1, ge=1, description="independent repeats of the whole run (seeds derived from seed)")
    num_workers: int | None = Field(None, ge=0, description=(
        "environment worker processes (default: one per core when the population has enough environments)"))
    device: str = Field("cpu", description=(
        "where the members' tensors live: cpu, cuda, cuda:N or auto (cuda when torch.cuda.is_available(), "
        "else cpu); config.json keeps what is asked, backend.json the device each part ran on"))
    ppo: dict[str, Any] = Field({}, description="PPO hyperparameters (fields of PPOConfig)",
                                json_schema_extra={"flag": None})
    ddpg: dict[str, Any] = Field({}, description="DDPG hyperparameters (fields of OffPolicyConfig)",
                                 json_schema_extra={"flag": None})
    td3: dict[str, Any] = Field({}, description="TD3 hyperparameters (fields of OffPolicyConfig)",
                                json_schema_extra={"flag": None})
    #: the resolved table :meth:`from_dict` validated (``validate`` checks again only a spec changed since)
    _validated_table: dict[str, Any] | None = PrivateAttr(default=None)
    plugins: list[str] = Field([], description=(
        "modules imported before the spec is read, which register algorithms, schedules or assists (assistrl "
        "train --import MODULE); config.json also lists the modules that define the run's own extensions, so "
        "that every process of the run imports them (assistrl.plugins)"), json_schema_extra={"flag": None})
    algo_tables: dict[str, dict[str, Any]] = Field({}, description=(
        "the options tables of registered algorithms beyond the built-in three, by name (a spec writes each as "
        "its own table, [name])"), json_schema_extra={"flag": None})

    @classmethod
    def spec_keys(cls) -> list[str]:
        """The keys a flat spec may have: the fields, ``schedule``, every schedule option and the table of
        every registered algorithm."""
        extra = [a for a in algorithm_names() if a not in cls.model_fields]
        return [k for k in cls.model_fields if k not in ("options", "algo_tables")] + ["schedule", *OPTION_KEYS,
                                                                                      *extra]

    @field_validator("algo")
    @classmethod
    def _registered(cls, value: str) -> str:
        algorithm(value)  # one line naming the registered algorithms
        return value

    def algo_table(self, name: str | None = None) -> dict[str, Any]:
        """The spec's options table of algorithm ``name`` (default: the run's), as written (``{}`` when none)."""
        name = self.algo if name is None else name
        value = getattr(self, name) if name in type(self).model_fields else self.algo_tables.get(name, {})
        return dict(value)

    @property
    def algorithm(self) -> Algorithm:
        """The run's algorithm (:class:`~assistrl.algorithms.Algorithm`)."""
        return algorithm(self.algo)

    # -- the flat spec <-> the model ---------------------------------------------------------------
    @model_validator(mode="before")
    @classmethod
    def _nest(cls, data: Any) -> Any:
        """Gather the flat schedule keys into ``options``; refuse the ones the schedule does not use
        (or, for a recorded config.json, drop them: they were never used)."""
        if isinstance(data, ExperimentConfig):
            return data
        if isinstance(data, dict) and data.get("plugins"):
            # before anything else: the plugins register the names the rest of the spec uses
            from ..plugins import import_plugins

            plugins = data["plugins"]
            if not isinstance(plugins, (list, tuple)):
                raise ValueError(f"plugins = {plugins!r} is not allowed: must be a list of module names")
            import_plugins(plugins, "the spec's plugins")
        if not isinstance(data, dict):
            raise ValueError(f"the spec must be a table of fields, got {type(data).__name__} {data!r}")
        if "options" in data:  # the model's own field, not a key of the flat spec
            raise ValueError(f"unknown key(s): ['options']; allowed: {', '.join(sorted(cls.spec_keys()))}")
        d = dict(data)
        if "algo_tables" in d:  # the model's own field, not a key of the flat spec
            raise ValueError(f"unknown key(s): ['algo_tables']; allowed: {', '.join(sorted(cls.spec_keys()))}")
        tables = {name: d.pop(name) for name in algorithm_names() if name not in cls.model_fields and name in d}
        if tables:
            d["algo_tables"] = tables
        schedule = d.pop("schedule", "pbt")
        opts: dict[str, Any] = {"schedule": schedule}
        recorded = _RECORDED.get()
        cls_opts = _OPTION_CLASSES.get(schedule) if isinstance(schedule, str) else None
        for key in OPTION_KEYS:
            if key not in d:
                continue
            value = d.pop(key)
            if cls_opts is None or key in cls_opts.model_fields:
                opts[key] = value
            elif not (recorded or _is_default(key, value)):
                users = schedules_using(key)
                raise ValueError(f"{key} = {value!r} is not allowed: is not used by schedule {schedule!r}; only "
                                 f"{', '.join(users)} use{'s' if len(users) == 1 else ''} it (leave it out)")
        if cls_opts is None:
            allowed = ", ".join(repr(n) for n in SCHEDULES)
            raise ValueError(f"schedule = {schedule!r} is not allowed: must be one of {allowed}")
        if "pbt" in cls_opts.model_fields:
            episodes = d.get("eval_episodes", cls.model_fields["eval_episodes"].default)
            opts["pbt"] = _with_selection(opts.get("pbt"), recorded, episodes)
        d["options"] = _build_options(cls_opts, opts)
        return d

    def to_dict(self) -> dict[str, Any]:
        """The flat spec, resolved (what config.json holds): every top-level field, the schedule's own
        options, and the run's algorithm table with all its hyperparameters."""
        out: dict[str, Any] = {"name": self.name, "figure": self.figure, "env": self.env,
                               "env_kwargs": dict(self.env_kwargs), "algo": self.algo}
        out.update(self.options.to_dict())
        for key in ("population", "iterations", "steps_per_iteration", "eval_episodes", "eval_deterministic",
                    "seed", "repeats", "num_workers", "device"):
            out[key] = getattr(self, key)
        table = self.algo_config().to_dict()
        table.pop("steps_per_iteration", None)
        table.pop("algo", None)
        out[self.algo] = table
        plugins = self.run_plugins()
        if plugins:  # only then: a run without extensions keeps the config.json it always had
            out["plugins"] = plugins
        return out

    def run_plugins(self) -> list[str]:
        """The modules another process of this run must import (:mod:`assistrl.plugins`): those the spec
        names, then those that define its algorithm, schedule and assist when they are not built in."""
        from ..assist import env_facts
        from ..plugins import extension_modules

        descriptor = self.algorithm
        options = type(self.options)
        facts = env_facts(self.env)
        found = extension_modules(descriptor if descriptor.name not in builtin_algorithms() else None,
                                  options if self.schedule not in _BUILTIN_SCHEDULES else None,
                                  facts.assist if not is_builtin_env(self.env) else None)
        return list(dict.fromkeys([*self.plugins, *found]))

    @classmethod
    def from_dict(cls, d: Any, source: str | None = None, recorded: bool = False) -> ExperimentConfig:
        """Build and validate a spec from its flat table.

        :param source: what the table came from (a file, a preset), named at the start of an error
        :param recorded: the table is a run's config.json: options its schedule did not use are
            dropped instead of refused (a config.json may hold every option of every schedule)
        """
        token = _RECORDED.set(recorded)
        try:
            cfg = super().from_dict(d, label="")
            cfg._validated_table = cfg.to_dict()  # what validate() then knows to be checked
            return cfg
        except SpecError as exc:
            if source and source != "command line":
                raise SpecError(f"{source}: {exc}") from None
            raise
        finally:
            _RECORDED.reset(token)

    def validate(self) -> None:  # type: ignore[override]  # see SpecModel.validate
        """Check again a spec changed after construction (attributes are not validated on assignment): a
        spec whose resolved table is still the one :meth:`from_dict` validated is not checked twice."""
        table = self.to_dict()
        if table == self._validated_table:
            return
        type(self).from_dict(table)
        self._validated_table = table

    # -- the schedule's options, read flat -----------------------------------------------------------
    @property
    def schedule(self) -> str:
        """none | constant | step | linear | exponential | pbt | pbt-no-assist | replay | adaptive, or a
        schedule registered with :func:`register_schedule`"""
        return self.options.schedule

    def _option(self, key: str) -> Any:
        value = getattr(self.options, key, None)
        if value is None and key not in type(self.options).model_fields:
            default = _OPTION_DEFAULTS[key]
            return PBTConfig() if key == "pbt" else (list(default) if isinstance(default, list) else
                                                     (dict(default) if isinstance(default, dict) else default))
        return value

    def _set_option(self, key: str, value: Any) -> None:
        if key not in type(self.options).model_fields:
            users = ", ".join(schedules_using(key))
            raise AttributeError(f"schedule {self.schedule!r} has no option {key!r} (used by {users})")
        setattr(self.options, key, value)

    def __getattr__(self, key: str) -> Any:
        """A registered schedule's option read flat, as the built-in ones are (``cfg.halving_start``), and a
        registered algorithm's table by its name, as ``cfg.ppo`` is (``cfg.hillclimb``: the table as
        written, ``{}`` when none; :meth:`algo_table`)."""
        try:
            return super().__getattr__(key)  # type: ignore[misc]
        except AttributeError:
            if not key.startswith("_") and key in OPTION_KEYS:
                return self._option(key)
            if not key.startswith("_") and key in algorithm_names():
                return self.algo_table(key)
            raise

    # the schedule's options as flat attributes: properties, not fields of the model (hence the ignores:
    # pydantic's mypy plugin takes every unannotated class attribute for a field)
    alpha = _flat_option("alpha", _ALPHA)  # type: ignore[pydantic-field]
    alpha_end = _flat_option("alpha_end", _ALPHA_END)  # type: ignore[pydantic-field]
    step_until = _flat_option("step_until", "iteration at which a step schedule switches assist off")  # type: ignore[pydantic-field]
    decay_iterations = _flat_option("decay_iterations", _DECAY)  # type: ignore[pydantic-field]
    replay_from = _flat_option("replay_from", "the replay schedule's source run folder")  # type: ignore[pydantic-field]
    pbt = _flat_option("pbt", "PBT's settings (defaults for a schedule without PBT)")  # type: ignore[pydantic-field]
    adaptive = _flat_option("adaptive", "the adaptive schedule's options")  # type: ignore[pydantic-field]

    # -- rules between fields ------------------------------------------------------------------------
    @model_validator(mode="after")
    def _rules(self) -> ExperimentConfig:
        if self.name is None:
            self.name = self.schedule
        if self.steps_per_iteration is None:
            self.steps_per_iteration = self.algorithm.default_steps
        self._check_env_and_name()
        from ..trainer.device import check_device_name

        check_device_name(self.device)  # the name only: whether this machine has that GPU is asked when a run starts
        self._check_schedule_options()
        self._build_algo_config()  # refuses a bad table now; algo_config() builds it again from the fields
        for algo in algorithm_names():
            section = self.algo_table(algo)
            if algo != self.algo and section:
                keys = ", ".join(f"{algo}.{k}" for k in sorted(section))
                _refuse(algo, section, f"this run's algo is {self.algo!r}, so {keys} would be ignored "
                                       f"(set algo = {algo!r}, or move the options to [{self.algo}])")
        return self

    def _check_env_and_name(self) -> None:
        """The environment has an assist, the name is a plain folder name, ``env_kwargs`` are plain values."""
        if self.env not in assisted_env_ids():
            _refuse("env", self.env, f"must be one of {', '.join(assisted_env_ids())} (or register an assist)")
        if not self.name or "/" in self.name or "\\" in self.name or self.name.startswith(".") \
                or not self.name.isprintable():
            _refuse("name", self.name, "must be a plain name: no path separators or control characters, not "
                                       "starting with '.'")
        _check_env_kwargs(self.env_kwargs)

    def _check_schedule_options(self) -> None:
        """The schedule's options fit the environment's ``max_alpha``, the population and the run's length."""
        self.options.check(self)

    def _build_algo_config(self) -> Any:
        table = self.algo_table()
        for key in ("steps_per_iteration", "algo"):
            if key in table:
                if key == "algo" and table[key] == self.algo:
                    table.pop(key)
                    continue
                raise ValueError(f"{self.algo}.{key}: set {key} at the top level instead")
        try:
            config = self.algorithm.make_config(table, cast(int, self.steps_per_iteration))
        except SpecError as exc:  # steps_per_iteration is set at the top level: name it so
            text = str(exc)
            if text.startswith(f"{self.algo}.steps_per_iteration = "):
                raise SpecError(text.removeprefix(f"{self.algo}.")) from None
            raise
        return _resolved(config, self.env, self.env_kwargs)

    # -- derived objects ---------------------------------------------------------------------------
    def pbt_config(self) -> PBTConfig:
        """PBT's settings (the ``[pbt]`` table)."""
        return cast(PBTConfig, self.pbt)

    def algo_config(self) -> Any:
        """The algorithm's options (its descriptor's options model: PPOConfig, OffPolicyConfig, ...),
        validated, built from the current fields (so a field changed after construction is used, or
        refused, here), with the options whose default depends on the environment resolved
        (``AlgoConfig.resolved``: DDPG's and TD3's ``replay_action``), as config.json records them."""
        return self._build_algo_config()

    def make_pbt(self, repeat: int) -> PBT | None:
        """PBT for repeat ``repeat`` (its seed derived from the run's), or None for a schedule without PBT."""
        return self.options.build_pbt(self, repeat)

    def make_schedule(self) -> Schedule | None:
        """A new schedule of alpha for one repeat, or None for the schedules PBT drives."""
        return self.options.build(self)

    def make_curriculum(self, repeat: int) -> Curriculum:
        """What sets every member's alpha in repeat ``repeat`` (:class:`~assistrl.schedules.curriculum.Curriculum`):
        the one object the driver asks, whatever the schedule."""
        return self.options.build_curriculum(self, repeat)

    @property
    def selection_rule(self) -> str | None:
        """PBT's exploit rule in this run (``pbt.selection``: ``"paper"`` or ``"evidence"``), or None for a
        schedule without PBT."""
        pbt: PBTConfig | None = getattr(self.options, "pbt", None)
        return None if pbt is None else pbt.selection

    @property
    def selects_on_evidence(self) -> bool:
        """Whether PBT drives this run under the ``"evidence"`` rule (``pbt.selection``): its run folder
        then has ``selection.csv``."""
        return self.selection_rule == "evidence"

    @property
    def evidence_window(self) -> int:
        """``pbt.evidence_window`` of an evidence-rule run (its ``selection.csv`` then counts the pooled
        episodes when above 1), else 1."""
        pbt: PBTConfig | None = getattr(self.options, "pbt", None)
        return int(pbt.evidence_window) if pbt is not None and pbt.selection == "evidence" else 1


for _options in typing.get_args(ScheduleOptions):
    register_schedule(_options)
_BUILTIN_SCHEDULES = frozenset(_OPTION_CLASSES)
# an algorithm's table shares the spec's top level: it cannot be named as a field or a schedule option is
reserve_names_from(lambda: {*ExperimentConfig.model_fields, "schedule", *OPTION_KEYS} - {"algo_tables"})


def _resolved(config: Any, env: str, env_kwargs: Mapping[str, Any]) -> Any:
    """An algorithm's options with the values that depend on the environment resolved for ``env`` with
    ``env_kwargs`` (:meth:`~assistrl.trainer.config.AlgoConfig.resolved`; an options model without that
    method is as it is)."""
    resolve = getattr(config, "resolved", None)
    return resolve(env, dict(env_kwargs)) if callable(resolve) else config


def resolve_recorded(config: dict[str, Any]) -> dict[str, Any]:
    """A recorded flat spec (the ``config`` a checkpoint holds) with the options of its algorithm's table that
    it holds as None, left to the environment (DDPG's and TD3's ``replay_action``), as
    :meth:`ExperimentConfig.to_dict` records them: the values the run trained with. ``config`` itself when
    it holds none, or its table cannot be read.

    >>> old = {"algo": "td3", "env": "FetchPush-v4", "env_kwargs": {"mode": "jumpstart"}, "steps_per_iteration": 1000,
    ...        "td3": {"replay_action": None}}
    >>> resolve_recorded(old)["td3"]
    {'replay_action': 'executed'}
    """
    algo, env = config.get("algo"), config.get("env")
    if not isinstance(algo, str) or not isinstance(env, str):
        return config
    table = config.get(algo)
    if not isinstance(table, dict) or not any(v is None for v in table.values()):
        return config
    try:
        descriptor = algorithm(algo)
        steps = config.get("steps_per_iteration") or descriptor.default_steps
        full = _resolved(descriptor.make_config(table, steps), env, config.get("env_kwargs") or {}).to_dict()
    except (ValueError, TypeError):
        return config
    return {**config, algo: {k: full.get(k, v) if v is None else v for k, v in table.items()}}


def _check_env_kwargs(kwargs: dict[str, Any], where: str = "env_kwargs") -> None:
    """Values a spec file can hold (so config.json can record them), and no boolean written as a string."""
    for key, value in kwargs.items():
        name = f"{where}.{key}"
        if isinstance(value, dict):
            _check_env_kwargs(value, name)
        elif isinstance(value, str) and value in ("True", "False", "TRUE", "FALSE", "true", "false"):
            raise ValueError(f"{name} = {value!r} is not allowed: a string, not a boolean; write {value.lower()} "
                             "without quotes")
        elif not (value is None or type(value) in (bool, int, float, str)
                  or (type(value) is list and all(type(v) in (bool, int, float, str) for v in value))):
            raise ValueError(f"{name} = {value!r} is not allowed: must be a number, a boolean, a string or a list of "
                             f"them (got {type(value).__name__})")
