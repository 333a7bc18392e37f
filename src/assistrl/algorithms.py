"""The learning algorithms a run can name (``algo``), each described once.

An :class:`Algorithm` says everything the rest of the package needs to know about one algorithm: its
name (``algo = "ppo"`` and the spec's ``[ppo]`` table), its options model, its population class, the
columns it adds to ``metrics.csv``, the three diagnostics its plot shows, what actions it needs, its
default ``steps_per_iteration`` and its memory estimate. The spec, the executors, the driver, the run
folder, the plots and the CLI read these fields, and none of them compares an algorithm's name with a
string. PPO, DDPG and TD3 are registered here; a new algorithm is one :func:`register_algorithm` call
(``tests/test_extending.py`` adds one from outside the package, CONTRIBUTING.md "Extending assistrl").

The built-ins name their classes by import path (``"assistrl.trainer.ppo:PPOPopulation"``), resolved on
first use, so that reading a descriptor (the analysis does, for its diagnostics) never imports torch;
a user's descriptor may give the classes themselves. For the same reason the registry sits beside
:mod:`assistrl.trainer` rather than in it: the analysis reads it and never imports the trainer
(``tests/test_imports.py``).

>>> algorithm("td3").diagnostics[0]
('critic_loss', 'critic loss')
>>> algorithm("sac")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: algo = 'sac' is not allowed: must be one of ppo, ddpg, td3 (or register one with ...)
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["DEFAULT_ALGORITHM", "Algorithm", "algorithm", "algorithm_names", "builtin_algorithms",
           "register_algorithm", "unregister_algorithm"]

#: the algorithm of a spec that names none (``algo``)
DEFAULT_ALGORITHM = "ppo"


def _resolve(target: Any) -> Any:
    """``"module:attribute"`` imported; anything else returned as it is."""
    if not isinstance(target, str):
        return target
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class Algorithm:
    """One learning algorithm, as the package sees it.

    :param name: what ``algo`` names it, and the name of its options table in a spec (``[name]``)
    :param config: its options model: a :class:`~assistrl.validation.SpecModel` subclass whose
        ``from_dict(table, label=name)`` validates the table (``steps_per_iteration`` included, which the
        spec sets at the top level), whose ``_label`` is the algorithm's name (the prefix of its fields
        in messages: ``ppo.learning_rate = -1 is not allowed``) and whose instances have ``num_envs``,
        ``hidden_sizes`` and ``to_dict()`` (:class:`~assistrl.trainer.config.AlgoConfig` gives the last);
        or its import path ``"module:Class"``
    :param population: its population class (a :class:`~assistrl.trainer.base.Population` subclass)
        built as ``population(env_id, members, config, seed=, num_workers=, members=, eval_episodes=,
        deterministic_eval=, env_kwargs=, device=)``; or its import path
    :param metrics: the diagnostics an iteration reports per member, the columns ``metrics.csv`` adds
        after the common ones (or the import path of that tuple)
    :param diagnostics: up to three ``(metric, label)`` panels of the run's diagnostics plot
    :param continuous_actions: whether it needs a ``Box`` action space (refused before a run otherwise)
    :param default_steps: ``steps_per_iteration`` when the spec gives none
    :param memory: ``memory(cfg, config, obs_dim, act_dim, goal_dim) -> {part: bytes}``: what the
        algorithm holds at its largest (``networks``, ``rollouts``, ``replay``...), by which a spec that
        cannot fit is refused; or its import path; None counts nothing
    :param memory_knobs: the options that lower its memory, named in the refusal (``ddpg.buffer_size``)
    :param check_env: ``check_env(config, env)`` raises ``ValueError`` (one line) when the algorithm with
        these options cannot train in ``env`` (an environment built from the spec); or its import path
    :param config_extra: keys added to the table before ``config.from_dict`` (DDPG and TD3 share one
        options model and tell it which they are: ``{"algo": "td3"}``)
    :param summary: one line for ``assistrl train --help`` and the docs
    """

    name: str
    config: Any
    population: Any
    metrics: Any = ()
    diagnostics: tuple[tuple[str, str], ...] = ()
    continuous_actions: bool = False
    default_steps: int = 1000
    memory: Any = None
    memory_knobs: tuple[str, ...] = ()
    check_env: Any = None
    config_extra: Mapping[str, Any] = field(default_factory=dict)
    summary: str = ""

    def config_class(self) -> Any:
        """The options model (imported on first use)."""
        return _resolve(self.config)

    def population_class(self) -> Any:
        """The population class (imported on first use)."""
        return _resolve(self.population)

    def metric_names(self) -> tuple[str, ...]:
        """The columns it adds to ``metrics.csv``."""
        return tuple(_resolve(self.metrics))

    def make_config(self, table: Mapping[str, Any], steps_per_iteration: int) -> Any:
        """Its options, validated, from a spec's table and the spec's ``steps_per_iteration``."""
        data = {**dict(table), **dict(self.config_extra), "steps_per_iteration": steps_per_iteration}
        return self.config_class().from_dict(data, label=self.name)

    def estimate_memory(self, cfg: Any, config: Any, obs_dim: int, act_dim: int, goal_dim: int) -> dict[str, float]:
        """Bytes by part (:attr:`memory`); empty when the descriptor gives no estimate."""
        fn = _resolve(self.memory)
        return {} if fn is None else dict(fn(cfg, config, obs_dim, act_dim, goal_dim))

    def check(self, config: Any, env: Any) -> None:
        """Refuse (``ValueError``, one line) an environment this algorithm cannot act in."""
        import gymnasium as gym

        if self.continuous_actions and not isinstance(env.action_space, gym.spaces.Box):
            raise ValueError(f"algo = {self.name!r} needs continuous actions; {env.spec.id if env.spec else env} has "
                             f"{env.action_space} (use an algorithm for discrete actions, such as 'ppo', or "
                             "env_kwargs = {continuous = true} for LunarLander)")
        fn = _resolve(self.check_env)
        if fn is not None:
            fn(config, env)


_REGISTRY: dict[str, Algorithm] = {}


def register_algorithm(descriptor: Algorithm, *, overwrite: bool = False) -> None:
    """Make ``descriptor`` an algorithm a spec can name (``algo = descriptor.name``, its options in
    ``[descriptor.name]``).

    :param descriptor: the :class:`Algorithm`
    :param overwrite: replace an algorithm of the same name instead of raising ``ValueError``
    """
    if not isinstance(descriptor, Algorithm):
        raise TypeError(f"register_algorithm takes an Algorithm, got {type(descriptor).__name__}")
    name = descriptor.name
    if not isinstance(name, str) or not name.isidentifier() or not name.islower():
        raise ValueError(f"algorithm name = {name!r} is not allowed: must be a lower-case identifier (it names the "
                         "spec's table of its options)")
    if name in _BUILTIN:
        raise ValueError(f"algo = {name!r} is built in and cannot be replaced; give yours a name of its own")
    if name in reserved_names():
        raise ValueError(f"algorithm name = {name!r} is not allowed: it is a field or a schedule option of the spec")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"an algorithm named {name!r} is registered already; pass overwrite=True to replace it")
    if _BUILTIN:  # a user's descriptor is checked now, not when a run first uses it (the built-ins are known good)
        _check_descriptor(descriptor)
    _REGISTRY[name] = descriptor


def _check_descriptor(d: Algorithm) -> None:
    """Refuse, in one line naming the field, a descriptor whose classes cannot be imported or are not what
    :class:`Algorithm` says they must be."""
    def resolved(what: str, target: Any) -> Any:
        try:
            return _resolve(target)
        except (ImportError, AttributeError, ValueError) as exc:
            raise ValueError(f"Algorithm {d.name!r}: {what} = {target!r} cannot be imported: {exc}") from None

    config = resolved("config", d.config)
    if not (isinstance(config, type) and callable(getattr(config, "from_dict", None))):
        raise ValueError(f"Algorithm {d.name!r}: config = {d.config!r} is not allowed: must be an options model (a "
                         "SpecModel subclass, with from_dict) or its import path 'module:Class'")
    population = resolved("population", d.population)
    if not isinstance(population, type):
        raise ValueError(f"Algorithm {d.name!r}: population = {d.population!r} is not allowed: must be a population "
                         "class (a Population subclass) or its import path 'module:Class'")
    metrics = resolved("metrics", d.metrics)
    if isinstance(metrics, str) or not all(isinstance(m, str) and m for m in metrics):
        raise ValueError(f"Algorithm {d.name!r}: metrics = {metrics!r} is not allowed: must be a tuple of column names")
    taken = [m for m in metrics if m in COMMON_METRICS or m in _KEY_COLUMNS]
    twice = sorted({m for m in metrics if list(metrics).count(m) > 1})
    if taken or twice:
        raise ValueError(f"Algorithm {d.name!r}: metrics = {tuple(metrics)!r} is not allowed: "
                         + (f"{', '.join(taken)} is a column every run writes already" if taken
                            else f"{', '.join(twice)} appears twice"))
    for what in ("memory", "check_env"):
        fn = resolved(what, getattr(d, what))
        if fn is not None and not callable(fn):
            raise ValueError(f"Algorithm {d.name!r}: {what} = {fn!r} is not allowed: must be a callable or None")


def unregister_algorithm(name: str) -> None:
    """Remove the algorithm ``name`` registered by :func:`register_algorithm` (a test's or a plugin's);
    the built-in ones stay."""
    if name in _BUILTIN:
        raise ValueError(f"algo = {name!r} is built in and cannot be unregistered")
    _REGISTRY.pop(name, None)


def builtin_algorithms() -> frozenset[str]:
    """The names of the package's own algorithms."""
    return _BUILTIN


def algorithm_names() -> tuple[str, ...]:
    """The names of the registered algorithms, the built-ins first."""
    return tuple(_REGISTRY)


def algorithm(name: str) -> Algorithm:
    """The registered algorithm ``name``; a one-line ``ValueError`` naming the allowed ones otherwise."""
    if isinstance(name, str) and name in _REGISTRY:
        return _REGISTRY[name]
    raise ValueError(f"algo = {name!r} is not allowed: must be one of {', '.join(_REGISTRY)} (or register one with "
                     "assistrl.register_algorithm)")


#: diagnostics every algorithm reports: training episodes finished, their mean length, and the
#: population's training steps per second of the iteration (``metrics.csv``, run/folder.py)
COMMON_METRICS = ("episodes", "episode_length", "steps_per_s")
#: the columns ``metrics.csv`` keys its rows by (run.folder.KEY_COLUMNS): no algorithm's metric may take them
_KEY_COLUMNS = ("repeat", "iteration", "member")

#: what gives the names an algorithm cannot take: the spec's fields and every registered schedule's options
#: (``assistrl.spec.config`` sets it when it is imported, :func:`reserve_names_from`, so the list is the spec's own)
_RESERVED_SOURCE: Any = None


def reserve_names_from(source: Any) -> None:
    """Let ``source()`` (the set of the spec's field names and schedule options) name what an algorithm
    cannot be called; ``assistrl.spec.config`` calls it once."""
    global _RESERVED_SOURCE
    _RESERVED_SOURCE = source


def reserved_names() -> frozenset[str]:
    """The names an algorithm cannot take (its table's name would collide with a key of the spec)."""
    return frozenset(_RESERVED_SOURCE()) if _RESERVED_SOURCE is not None else frozenset()

_OFFPOLICY_DIAGNOSTICS = (("critic_loss", "critic loss"), ("q_mean", "mean Q(s, a)"), ("actor_loss", "actor loss"))


def _builtins() -> list[Algorithm]:
    ppo = Algorithm(
        name=DEFAULT_ALGORITHM, config="assistrl.trainer.ppo:PPOConfig",
        population="assistrl.trainer.ppo:PPOPopulation",
        metrics="assistrl.trainer.ppo:PPO_METRICS",
        diagnostics=(("approx_kl", "approx KL"), ("entropy", "policy entropy"),
                     ("explained_variance", "explained variance")),
        default_steps=4000, memory="assistrl.trainer.ppo:estimate_memory",
        summary="proximal policy optimisation, discrete or continuous actions (the paper's)")
    off: dict[str, Any] = dict(
        config="assistrl.trainer.offpolicy:OffPolicyConfig",
        population="assistrl.trainer.offpolicy:OffPolicyPopulation",
        metrics="assistrl.trainer.offpolicy:OFFPOLICY_METRICS", diagnostics=_OFFPOLICY_DIAGNOSTICS,
        continuous_actions=True, default_steps=1000, memory="assistrl.trainer.offpolicy:estimate_memory",
        check_env="assistrl.trainer.offpolicy:check_env")
    return [ppo,
            Algorithm(name="ddpg", memory_knobs=("ddpg.buffer_size",), config_extra={"algo": "ddpg"},
                      summary="deep deterministic policy gradient, continuous actions, optional HER (Figure 6)", **off),
            Algorithm(name="td3", memory_knobs=("td3.buffer_size",), config_extra={"algo": "td3"},
                      summary="twin delayed DDPG, continuous actions, optional HER", **off)]


#: the algorithms of the package itself (filled once they are registered, below)
_BUILTIN: frozenset[str] = frozenset()
for _descriptor in _builtins():
    register_algorithm(_descriptor)
_BUILTIN = frozenset(_REGISTRY)
