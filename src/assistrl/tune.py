"""Ray Tune integration: one assistrl member as a Tune function trainable, for your own ``tune.Tuner``.

This module is for Ray Tune users who want Tune's schedulers (``PopulationBasedTraining``, ``PB2``,
ASHA, ...) and search algorithms over the assist level ``alpha``. :func:`make_trainable` turns an
:class:`~assistrl.spec.config.ExperimentConfig` (the *base spec*: environment, algorithm and its
options, budgets, seed) into a function trainable that trains **one member**: every Tune trial is a
population of one, its ``alpha`` taken from the trial's config. You write the ``Tuner``: the number
of trials (``num_samples``), the scheduler, the search space, the resources and the storage are
Tune's, and so are the semantics. Only Tune's public API is used (``tune.report``,
``tune.get_checkpoint``, ``tune.Checkpoint.from_directory``, ``tune.get_context``).

**How it differs from** ``assistrl train --backend ray``. That command runs an assistrl experiment:
the project's own PBT over the whole population, the same results as a local run, and the run
folder that ``assistrl plot``, ``report``, ``render`` and ``train --resume`` read. This module runs
whatever *Tune* decides, with Tune's semantics, and writes only Tune's results and checkpoints:

* a PBT exploit restores the parent's checkpoint **whole**: weights, optimiser state, observation
  statistics, the running training environments and the parent's random streams (in assistrl's PBT a
  clone keeps its own streams); the clone then trains with its explored ``config["alpha"]``, so a
  clone whose new alpha is the parent's (PB2 can propose that) repeats the parent's iterations exactly;
* Tune's PBT perturbs a continuous value (``* 0.8``, ``* 1.2``) without clipping it to the range it
  resamples from; pass ``custom_explore_fn=clip_alpha(low, high)`` to clip as assistrl's PBT does;
* Tune decides when to exploit, which trials pause and restart, and whether a trial is stopped early
  (ASHA). Every pause is a restart of the trial from its checkpoint; ``TuneConfig(reuse_actors=True)``
  keeps the worker process (measured here, synchronous PBT with 4 tiny trials on 2 CPUs: 58 s
  without, 20-34 s with). Asynchronous PBT and PB2 can exploit a trial after its last report: the
  trial is restored from its parent's checkpoint, which holds all ``iterations`` already, and ends
  without another report, so its ``Result`` (metrics, config, checkpoint) is then its parent's, ``member``
  included;
* there is no ``results.csv``: read Tune's ``ResultGrid`` (or a ``tune.Callback``, which sees every
  report), and :func:`load_population` turns a trial's checkpoint back into a population, to evaluate
  or render it.

**The trial.** ``config["alpha"]`` (a float; ``config["log10_alpha"]`` instead gives it as a power of
ten, for PB2, whose model works on the linear scale of its bounds) is the member's alpha for every
iteration; PBT's explore changes it between iterations. ``config["member"]`` (optional, an int) is the
member id that keys the member's random streams (initial weights, actions, environments; see
``trainer/rng.py``), by default the index of the Tune trial (``..._00003`` is member 3), so trials
differ and a rerun repeats them. It matters only for a trial that starts fresh: a restored trial
continues the random streams in its checkpoint (its own or, after an exploit, its parent's). Under
PBT or PB2 leave it out: an exploit copies the parent's whole config, ``member`` included. Any
other config key is refused (put fixed options in the base spec). Each iteration trains
``steps_per_iteration`` steps with ``alpha``, evaluates the member without assist over
``eval_episodes`` episodes (every trial on the same starting states at the same iteration, as in an
assistrl population), and reports with a checkpoint:

``eval_return``, ``eval_success``
    the evaluation without assist (the metric to schedule on, ``mode="max"``)
``train_return``, ``train_success``, ``episodes``
    the training episodes that finished in the iteration (NaN if none did)
``alpha``, ``iteration``, ``env_steps``, ``member``
    the alpha it trained with, the 0-based index of the iteration (``results.csv``'s convention; Tune's
    own counter is ``training_iteration``), training steps so far, the trial's member id
``restored_from``
    on the first report after the trial started from a checkpoint, the member id of the trial that wrote
    it (another trial's after a PBT exploit); else -1

The checkpoint is a directory holding :data:`STATE_FILE`, a ``torch.save`` of plain tensors and
containers (the population's ``state_dict``, the id of the member that wrote it and the id its
random streams are keyed by, the base spec), loaded with
``torch.load(..., weights_only=True)``. A trial stops after the base spec's ``iterations`` (ASHA's
``max_t`` is then ``iterations``). Torch runs single-threaded in a trial and the environments step
in the trial's process (``num_workers = 0`` unless the base spec sets it), so one trial needs one CPU
or less (``tune.with_resources(trainable, {"cpu": 0.5})``).

The base spec describes one member: its ``population`` must be 1, ``schedule`` ``"none"`` and
``repeats`` 1 (Tune's ``num_samples``, scheduler and search space take their place; a dict base spec
gets these by default). ``examples/tune_pb2.py`` runs PB2 on LunarLander.

>>> from ray import tune                                                      # doctest: +SKIP
>>> from ray.tune.schedulers import PopulationBasedTraining                   # doctest: +SKIP
>>> import assistrl.tune as at
>>> trainable = at.make_trainable({"env": "LunarLander-v3", "iterations": 60, "steps_per_iteration": 4000})
>>> pbt = PopulationBasedTraining(time_attr="training_iteration", perturbation_interval=1,
...                               hyperparam_mutations=at.tune_search_space(1e-4, 1.0),
...                               custom_explore_fn=at.clip_alpha(1e-4, 1.0))  # doctest: +SKIP
>>> tuner = tune.Tuner(trainable, param_space=at.tune_search_space(1e-5, 1.0),
...                    tune_config=tune.TuneConfig(metric="eval_return", mode="max", scheduler=pbt,
...                                                num_samples=16))           # doctest: +SKIP
>>> best = tuner.fit().get_best_result()                                      # doctest: +SKIP
>>> pop = at.load_population(best.checkpoint)                                 # doctest: +SKIP
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .driver.experiment import check_env
from .executors import load_executor_state
from .executors.local import make_population
from .run.folder import population_seed
from .run.log import member_numbers
from .spec.config import ExperimentConfig
from .validation import check_alpha, check_int, check_real, is_real

__all__ = ["METRICS", "STATE_FILE", "base_spec", "clip_alpha", "load_population", "make_trainable", "member_of_trial",
           "train_member", "trial_alpha", "tune_search_space"]

#: the file inside a trial's checkpoint directory (``torch.save`` of plain tensors and containers)
STATE_FILE = "population.pt"
#: the metrics every report holds (Tune adds its own, ``training_iteration`` among them)
METRICS = ("eval_return", "eval_success", "train_return", "train_success", "episodes", "alpha", "iteration",
           "env_steps", "member", "restored_from")
#: the keys of a trial's config the trainable reads
CONFIG_KEYS = ("alpha", "log10_alpha", "member")
#: what the base spec must hold: one member, alpha from the trial's config, one repeat
_ONE_MEMBER = {"population": 1, "schedule": "none", "repeats": 1}
_INSTEAD = {"population": "each Tune trial is one member: set the number of trials with TuneConfig(num_samples=...)",
            "schedule": "alpha comes from the trial's config['alpha'], which Tune's scheduler and search space set",
            "repeats": "run the Tuner once per seed"}


def base_spec(base: ExperimentConfig | Mapping) -> ExperimentConfig:
    """``base`` as a validated one-member :class:`ExperimentConfig` (see the module docstring).

    A mapping gets ``population = 1`` and ``schedule = "none"`` unless it says otherwise; a spec that
    says otherwise is refused, naming the field and what takes its place.

    >>> base_spec({"iterations": 3}).population
    1
    >>> base_spec({"population": 16})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ValueError: population = 16 is not allowed in a base spec of assistrl.tune: must be 1 (each Tune trial ...)
    """
    if isinstance(base, Mapping):
        d = {"population": 1, "schedule": "none", **base}
        _check_one_member(d.get)  # before from_dict, whose PBT check would name another cause
        cfg = ExperimentConfig.from_dict(d, source="base spec")
    elif isinstance(base, ExperimentConfig):
        cfg = base
    else:
        raise TypeError(f"the base spec must be an ExperimentConfig or a dict, got {type(base).__name__}")
    _check_one_member(lambda key, default=None: getattr(cfg, key))
    cfg.validate()
    return cfg


def _check_one_member(get: Callable) -> None:
    for key, want in _ONE_MEMBER.items():
        value = get(key, want)
        if value != want:
            raise ValueError(f"{key} = {value!r} is not allowed in a base spec of assistrl.tune: must be {want!r} "
                             f"({_INSTEAD[key]})")


def make_trainable(base: ExperimentConfig | Mapping) -> Callable[[dict], None]:
    """A Tune function trainable that trains one member of ``base`` per trial (:func:`train_member`).

    The base spec is validated, and one of its environments built, here, so a bad spec is refused
    before Tune starts. The trainable is a plain function of the trial's config (picklable; it holds
    the spec as a dict), so wrap it as Tune allows (``tune.with_resources``).
    """
    cfg = base_spec(base)
    check_env(cfg)
    spec = cfg.to_dict()

    def assistrl_member(config: dict) -> None:
        train_member(config, spec)

    assistrl_member.__doc__ = f"One assistrl member ({cfg.algo} on {cfg.env}, {cfg.iterations} iterations) per trial."
    return assistrl_member


def train_member(config: Mapping, base: ExperimentConfig | Mapping) -> None:
    """The body of the trainable: one member of ``base``, trained with ``config``'s alpha, one
    ``tune.report`` with a checkpoint per iteration until the base spec's ``iterations``.

    Call it inside a Tune trial (it reports to Tune); :func:`make_trainable` binds ``base``.
    """
    import torch
    from ray import tune

    cfg = base if isinstance(base, ExperimentConfig) else base_spec(base)
    alpha = trial_alpha(config, cfg)
    torch.set_num_threads(1)  # a trial is one core's worth, or less
    checkpoint = tune.get_checkpoint()
    saved = None
    if checkpoint is not None:
        with checkpoint.as_directory() as folder:
            saved = _read_state(Path(folder) / STATE_FILE)
    member = _trial_member(config)
    # the member id the random streams are keyed by: this trial's, or those of the checkpoint it continues
    streams = member if saved is None else int(saved["streams"])
    pop = make_population(cfg, population_seed(cfg.seed, 0), members=[streams],
                          num_workers=0 if cfg.num_workers is None else cfg.num_workers)
    try:
        restored_from = -1
        if saved is not None:
            _load_into(pop, saved, cfg, where="the trial's checkpoint")
            restored_from = int(saved["member"])
        while pop.iteration < cfg.iterations:
            i = pop.iteration
            pop.set_alphas([alpha])  # after a restore too: the trial's (explored) alpha, not the saved one
            stats = pop.train_iteration()
            ev = pop.evaluate(seed_key=i)
            values = {**member_numbers(stats, ev, 0), "episodes": int(stats.episodes[0]), "alpha": alpha,
                      "iteration": i, "member": member, "restored_from": restored_from}
            metrics = {k: values[k] for k in METRICS}
            with tempfile.TemporaryDirectory(prefix="assistrl-tune-") as folder:
                state = {"population": pop.state_dict(), "member": member, "streams": streams, "spec": cfg.to_dict()}
                torch.save(state, os.path.join(folder, STATE_FILE))
                tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(folder))
            restored_from = -1
    finally:
        pop.close()


def trial_alpha(config: Mapping, cfg: ExperimentConfig) -> float:
    """The alpha a trial's ``config`` asks for (``alpha``, or ``10 ** log10_alpha``), validated
    against the environment's largest alpha; unknown keys are refused.

    >>> from assistrl.spec.config import ExperimentConfig
    >>> cfg = ExperimentConfig(population=1, schedule="none")
    >>> trial_alpha({"alpha": 0.01, "member": 3}, cfg), trial_alpha({"log10_alpha": -2}, cfg)
    (0.01, 0.01)
    >>> trial_alpha({"alpha": 0.1, "lr": 3e-4}, cfg)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ValueError: config key(s) ['lr'] are not read by assistrl.tune (it reads alpha or log10_alpha, and member); ...
    """
    from .assist.core import max_alpha_of

    unknown = sorted(set(config) - set(CONFIG_KEYS))
    if unknown:
        raise ValueError(f"config key(s) {unknown} are not read by assistrl.tune (it reads alpha or log10_alpha, "
                         "and member); put fixed options in the base spec")
    given = [k for k in ("alpha", "log10_alpha") if k in config]
    if len(given) != 1:
        raise ValueError(f"the trial's config must hold exactly one of 'alpha' and 'log10_alpha', got {dict(config)!r} "
                         "(put e.g. tune_search_space(low, high) in param_space)")
    top = max_alpha_of(cfg.env, cfg.env_kwargs)
    if given[0] == "alpha":
        return check_alpha(config["alpha"], name="config['alpha']", maximum=top)
    # 10 ** log10_alpha must be an alpha (and a float: 10.0 ** 400 overflows)
    exponent = check_real("config['log10_alpha']", config["log10_alpha"], maximum=math.log10(top),
                          why=f" (alpha = 10 ** log10_alpha is at most {top:g}, {cfg.env}'s max_alpha)")
    return check_alpha(10.0 ** exponent, name="10 ** config['log10_alpha']", maximum=top)


def tune_search_space(low: float = 1e-4, high: float = 1.0) -> dict:
    """``{"alpha": tune.loguniform(low, high)}``: alpha log-uniform on ``[low, high]``, for a Tuner's
    ``param_space`` and PBT's ``hyperparam_mutations`` (assistrl's PBT draws initial alphas from
    ``[1e-5, 1]`` and resamples from ``[1e-4, 1]``, the paper's ranges for LunarLander)."""
    from ray import tune

    if not (is_real(low) and is_real(high) and 0 < low < high
            and math.isfinite(high)):
        raise ValueError(f"need 0 < low < high (finite), got low = {low!r}, high = {high!r}")
    return {"alpha": tune.loguniform(float(low), float(high))}


def clip_alpha(low: float, high: float) -> Callable[[dict], dict]:
    """A ``custom_explore_fn`` for Tune's ``PopulationBasedTraining`` that clips an explored
    ``alpha`` to ``[low, high]`` (Tune multiplies by a perturbation factor without clipping).

    >>> clip_alpha(1e-4, 1.0)({"alpha": 1.2}), clip_alpha(1e-4, 1.0)({"alpha": 0.5})
    ({'alpha': 1.0}, {'alpha': 0.5})
    """
    return _ClipAlpha(check_real("low", low), check_real("high", high))


class _ClipAlpha:
    """:func:`clip_alpha`'s function, as a class so that it pickles."""

    def __init__(self, low: float, high: float) -> None:
        if not 0 <= low < high:
            raise ValueError(f"need 0 <= low < high, got low = {low!r}, high = {high!r}")
        self.low, self.high = low, high

    def __call__(self, config: dict) -> dict:
        if "alpha" in config:
            config["alpha"] = float(min(max(float(config["alpha"]), self.low), self.high))
        return config


def load_population(checkpoint: Any, num_workers: int = 0):
    """The one-member population saved in a trial's checkpoint (a ``tune.Checkpoint``, its directory,
    or the :data:`STATE_FILE` in it), built from the base spec stored with it: ``evaluate()`` it,
    train it on, or render it. Its ``iteration`` is the number of iterations trained.
    """
    if hasattr(checkpoint, "as_directory"):
        with checkpoint.as_directory() as folder:
            saved = _read_state(Path(folder) / STATE_FILE)
    else:
        path = Path(checkpoint)
        saved = _read_state(path / STATE_FILE if path.is_dir() else path)
    cfg = ExperimentConfig.from_dict(saved["spec"], source="the checkpoint's spec", recorded=True)
    pop = make_population(cfg, population_seed(cfg.seed, 0), members=[int(saved["streams"])],
                          num_workers=num_workers)
    try:
        _load_into(pop, saved, cfg, where="the checkpoint")
    except BaseException:
        pop.close()
        raise
    return pop


def _read_state(path: Path) -> dict:
    import torch

    if not path.is_file():
        raise FileNotFoundError(f"{str(path)!r} does not exist: not a checkpoint of assistrl.tune")
    return torch.load(path, weights_only=True, map_location="cpu")


def _load_into(pop, saved: dict, cfg: ExperimentConfig, where: str) -> None:
    load_executor_state(pop, saved["population"], f"{where} does not fit the base spec ({cfg.algo} on {cfg.env})")


def member_of_trial(trial_id: str) -> int:
    """The member id of a Tune trial: the index its id ends with (``"a1b2c_00003"`` is 3), else a
    stable hash of the id.

    >>> member_of_trial("a1b2c_00003"), member_of_trial("custom") == member_of_trial("custom")
    (3, True)
    """
    m = re.search(r"_(\d+)$", trial_id)
    return int(m.group(1)) if m else zlib.crc32(trial_id.encode()) % 2**31


def _trial_member(config: Mapping) -> int:
    if "member" in config:
        return check_int("config['member']", config["member"], minimum=0)
    from ray import tune

    try:
        trial_id = tune.get_context().get_trial_id()
    except Exception:  # outside a Tune trial there is no id
        trial_id = None
    return member_of_trial(trial_id) if trial_id else 0
