"""The ``assistrl`` command line: train, reproduce, plot, report, render, envs."""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

from .algorithms import algorithm

__all__ = ["main"]


#: the commands (:func:`build_parser`)
COMMANDS = ("train", "reproduce", "render", "envs", "plot", "report")
#: options of the run's algorithm that have a flag of their own (the rest go through --set)
ALGO_SHORTCUTS = ("learning_rate", "num_envs", "gamma", "ent_coef")
_SPEC_FLAGS: list = []


def _dest(flag) -> str:
    return "spec__" + "__".join(flag.path)


def _parse_value(text: str):
    """A ``--set`` value: TOML syntax (numbers, true/false, [lists], "strings"), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _train_overrides(args: argparse.Namespace, file_algo: str | None = None) -> dict:
    """The spec fields given on the command line, as a dict to merge over the ``--config`` file's.

    ``--learning-rate``, ``--num-envs``, ``--gamma`` and ``--ent-coef`` go to the section of the
    algorithm the run will use: ``--algo`` if given, else the config file's ``algo`` (``file_algo``),
    else PPO.
    """
    over: dict = {}
    if getattr(args, "plugins", None):
        over["plugins"] = list(args.plugins)
    for flag in _SPEC_FLAGS:
        value = getattr(args, _dest(flag))
        if value is None:
            continue
        target = over
        for part in flag.path[:-1]:
            target = target.setdefault(part, {})
        target[flag.path[-1]] = value
    algo = {name: getattr(args, name) for name in ALGO_SHORTCUTS if getattr(args, name) is not None}
    for item in args.set or []:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. --set ppo.learning_rate=1e-3")
        key, value = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise ValueError(f"--set {item!r}: empty key part; expected KEY=VALUE, e.g. --set ppo.learning_rate=1e-3")
        target = over
        for i, p in enumerate(parts[:-1]):
            target = target.setdefault(p, {})
            if not isinstance(target, dict):
                raise ValueError(f"--set {item!r}: {'.'.join(parts[:i + 1])} is a value, not a table")
        target[parts[-1]] = _parse_value(value.strip())
    if algo:
        section = over.get("algo", file_algo or _default_algo())
        fields = algorithm(section).config_class().model_fields
        for k in algo:
            if k not in fields:
                raise ValueError(f"--{k.replace('_', '-')} is not an option of {section}; "
                                 f"for {section} use --set {section}.KEY=VALUE")
        over.setdefault(section, {}).update(algo)
    return over


def _default_algo() -> str:
    """The algorithm a spec that names none trains with (the default of its ``algo`` field)."""
    from .spec.config import ExperimentConfig

    return str(ExperimentConfig.model_fields["algo"].default)


def train_config(args: argparse.Namespace):
    """The validated spec of ``assistrl train``: the ``--config`` file (if any) with the flags on top."""
    from .spec.config import ExperimentConfig
    from .spec.files import load_config, merge_overrides, read_config_file

    if args.config:
        file_algo = read_config_file(args.config).get("algo")
        return load_config(args.config, _train_overrides(args, file_algo if isinstance(file_algo, str) else None))
    return ExperimentConfig.from_dict(merge_overrides({}, _train_overrides(args)), source="command line")


def _executor(args: argparse.Namespace):
    """The executor the flags name; its options are validated against the population by ``run``."""
    from .executors import ExecutorSpec

    return ExecutorSpec(backend=args.backend or "local", shards=args.shards, actors=args.actors,
                        cpus_per_actor=args.cpus_per_actor,
                        address=args.address)


def _cmd_train(args: argparse.Namespace) -> int:
    from .run.folder import check_run_path

    for flag, value in (("--out", args.out), ("--resume", args.resume)):
        if value is not None and not value.strip():
            raise ValueError(f"{flag} {value!r} is not allowed: must be the path of a run folder (leave --out out for "
                             "the default runs/NAME-ENV-TIME)")
        if value is not None:
            check_run_path(value, flag)
    if args.restart and not args.resume:
        raise ValueError("--restart only applies to --resume RUN_DIR (a run whose checkpoint.pt is gone)")
    executor = _executor(args)  # validated by run(), against the run's population (the one gate)
    if executor.backend == "ray":
        from .executors.ray import require_ray

        require_ray()  # before anything else: a missing Ray is the first thing to hear about
    if args.resume:
        over = _train_overrides(args)
        device = over.pop("device", None)  # where to continue: a placement, like the backend, not the spec
        given = sorted(over) + (["config"] if args.config else []) + (["out"] if args.out else [])
        if given:
            raise ValueError(f"--resume continues the run exactly as its config.json specifies; it cannot be "
                             f"combined with spec options other than --device (given: {', '.join(given)}). Start a "
                             "new run to change them.")
        _RESUME_HINT.append(f"assistrl train --resume {args.resume}")
        _RUN_DIR.append(Path(args.resume))
        from .api import resume

        out = resume(args.resume, progress=not args.quiet, tensorboard=not args.no_tensorboard,
                     restart=args.restart, executor=executor, device=device).path
        print(f"run folder: {out}")
        return 0
    from .api import default_out, train

    cfg = train_config(args)
    for line in cfg.options.notes(cfg):
        print(f"assistrl: note: {line}", file=sys.stderr)
    folder = args.out or str(default_out(cfg))
    _RESUME_HINT.append(f"assistrl train --resume {folder}")
    _RUN_DIR.append(Path(folder))
    train(cfg, folder, progress=not args.quiet, tensorboard=not args.no_tensorboard, executor=executor)
    print(f"run folder: {folder}")
    return 0


def _cmd_envs(args: argparse.Namespace) -> int:
    from .assist import assisted_env_ids

    for env_id in assisted_env_ids():
        print(env_id)
    return 0


def _quiet_numerics():
    """A context in which numpy's warnings about empty or all-NaN data stay silent: a run whose members all
    failed has only NaN to summarise, and the report and the plots say so in their own words."""
    import contextlib
    import warnings

    import numpy as np

    stack = contextlib.ExitStack()
    stack.enter_context(np.errstate(all="ignore"))
    stack.enter_context(warnings.catch_warnings())
    warnings.simplefilter("ignore", RuntimeWarning)
    return stack


def _cmd_plot(args: argparse.Namespace) -> int:
    from .analysis import plot_runs

    out = Path(args.out) if args.out else Path(args.run_dirs[0])
    with _quiet_numerics():
        paths = plot_runs([Path(p) for p in args.run_dirs], out)
    for path in paths:
        print(path)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from .analysis import write_report

    out = Path(args.out) if args.out else Path(args.run_dirs[0]) / "REPORT.md"
    with _quiet_numerics():
        written = write_report([Path(p) for p in args.run_dirs], out)
    print(written)
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import available_figures, reproduce

    over = {"num_workers": args.num_workers} if args.num_workers is not None else None
    from .executors import ExecutorSpec

    executor = ExecutorSpec(shards=args.shards)
    executor.validate()
    figures = available_figures() if args.figure == "all" else [args.figure]
    done = []
    for fig in figures:
        only = "".join(f" --variant {v}" for v in args.variant or [])
        only += f" --shards {args.shards}" if args.shards else ""
        _RESUME_HINT.append(f"assistrl reproduce {args.figure} --budget {args.budget} --out {args.out}{only}")
        t = time.perf_counter()
        folder = reproduce(fig, args.budget, args.out, progress=not args.quiet, overrides=over,
                           tensorboard=not args.no_tensorboard, variants_only=args.variant, executor=executor,
                           estimate=args.budget == "paper" and not args.no_estimate)
        print(f"{fig}: {folder} ({time.perf_counter() - t:.0f} s)")
        done.append(folder)
    if len(done) > 1:
        from .analysis import write_report

        print(write_report(done, Path(args.out) / "REPORT.md",
                           command=f"assistrl reproduce all --budget {args.budget} --out {args.out}"))
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from .render import render_run

    path, ret = render_run(args.run_dir, args.out, member=args.member, repeat=args.repeat, seed=args.seed)
    print(f"{path} (return without assist: {ret:.1f})")
    return 0


def _add_import(p: argparse.ArgumentParser, reads: bool = False) -> None:
    """``--import MODULE`` (repeatable) of a command that trains a run or (``reads``) reads one."""
    what = ("the run's config.json names the plugins it used and they are imported again; this one is imported "
            "besides them" if reads else "config.json records it, so every process of the run imports it again")
    p.add_argument("--import", action="append", dest="plugins", metavar="MODULE",
                   help="import MODULE first (repeatable): a plugin that registers an algorithm, a schedule or an "
                        f"assisted environment; {what} (installed plugins, the entry points 'assistrl.plugins', "
                        "load by themselves)")


def _preimport(argv: list[str] | None) -> None:
    """Import the ``--import`` modules of ``argv`` before the parser is built: the flags of a plugin's
    schedule options are derived from the registry, so the plugin must be imported first."""
    from .plugins import import_plugins

    args = sys.argv[1:] if argv is None else list(argv)
    names = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--import"]
    names += [a.split("=", 1)[1] for a in args if a.startswith("--import=")]
    if names:
        import_plugins(names, "--import")


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train a population with an assist schedule (PBT by default)",
                       description="Train a population on an assisted environment. Defaults: the paper's "
                                   "LunarLander PBT setting (16 PPO members, 60 iterations of 4,000 steps) under "
                                   "the evidence rule (--set pbt.selection=paper: the paper's rule).")
    p.add_argument("--config", help="a TOML spec; flags given here override it")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run from its last checkpoint")
    p.add_argument("--out", help="run folder (default runs/NAME-ENV-TIME)")
    _add_import(p)
    from .spec.flags import spec_flags

    _SPEC_FLAGS[:] = spec_flags()
    groups = {"spec": p}
    for flag in _SPEC_FLAGS:  # one flag per spec field, its help the field's description
        if flag.group not in groups:
            groups[flag.group] = p.add_argument_group(flag.group)
        groups[flag.group].add_argument(flag.flag, dest=_dest(flag), type=flag.type, nargs=flag.nargs,
                                        help=flag.help.replace("%", "%%"),
                                        metavar=flag.flag.lstrip("-").replace("-", "_").upper())
    h = p.add_argument_group("algorithm (the run's algorithm table; any option: --set ALGO.KEY=VALUE)")
    default_fields = algorithm(_default_algo()).config_class().model_fields
    for name in ALGO_SHORTCUTS:
        field = default_fields[name]
        kind = field.annotation if field.annotation in (int, float) else float
        h.add_argument("--" + name.replace("_", "-"), dest=name, type=kind,
                       help=(field.description or "").replace("%", "%%"), metavar=name.upper())
    h.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="any spec field, e.g. --set ppo.update_epochs=4 --set pbt.high=10")
    b = p.add_argument_group("backend")
    b.add_argument("--backend", choices=("local", "ray"),
                   help="local: this machine's processes (default; see --shards); ray: Ray actors, each a "
                        "stacked shard of the members, on this machine or a Ray cluster (pip install "
                        "'assistrl[ray]'). The same spec gives the same results on either; a run may be resumed "
                        "on the other")
    b.add_argument("--shards", type=int,
                   help="local: processes on this machine, each holding a contiguous shard of the members and "
                        "running their environments, inference and updates (default: one per core, with 2+ members "
                        "per core and --num-workers unset, else 1: one process, its environments on worker "
                        "processes). The numbers do not depend on it")
    b.add_argument("--actors", type=int, help="ray: actors, each holding a contiguous shard of the members (default 1)")
    b.add_argument("--cpus-per-actor", type=float,
                   help="ray: CPUs each actor reserves (default: the cluster's CPUs shared evenly); with 2 or more "
                        "an actor steps its environments on that many worker processes")
    b.add_argument("--address", help="ray: the cluster to join, HOST:6379, or auto for the one `ray start` left on "
                                     "this machine (default: the RAY_ADDRESS environment variable if set, else a new "
                                     "Ray on this machine for this run alone: a Ray cluster has no authentication, so "
                                     "a run never joins one it was not told to join)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--restart", action="store_true",
                   help="with --resume: start over from iteration 0 a run whose checkpoint.pt is gone (refused "
                        "when checkpoint.pt is there: a plain --resume continues that run, and nothing is discarded)")
    p.add_argument("--no-tensorboard", action="store_true",
                   help="do not write TensorBoard event files (default: RUN_DIR/tb; tensorboard --logdir RUN_DIR/tb)")
    p.set_defaults(func=_cmd_train)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="assistrl", description="Assist curricula for deep reinforcement learning.")
    from . import __version__

    parser.add_argument("--version", action="version", version=f"assistrl {__version__}",
                        help="print the installed version and exit")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (also: ASSISTRL_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_train(sub)
    r = sub.add_parser("reproduce", help="run a paper figure's preset experiment, then plot and report it",
                       description="Reproduce a figure of the paper (fig1 ... fig6, or all), an ablation or an "
                                   "extension "
                                   "from its shipped preset.")
    r.add_argument("figure", help="fig1 ... fig6, an ablation (fig1-, fig3-, fig4-plain or -impulse), an extension "
                                    "(adaptive, adaptive-fetch, push, push-force, her-reach, mountaincar, "
                                    "mountaincar-discrete, her-push, her-pick, fig1-evidence, fig5-evidence, "
                                    "push-evidence, her-push-evidence, her-push-evidence2, fig1-evidence2, "
                                    "her-push-guide, her-pick-guide, push-guide, her-push-exploit, "
                                    "her-pick-exploit, her-push-handover, her-pick-handover, "
                                    "her-push-pbt-handover), "
                                    "all, or a preset .toml file")
    r.add_argument("--budget", default="quick", help="quick (minutes, a smoke test) or paper (the paper's budget)")
    r.add_argument("--out", default="runs", help="root folder; the figure goes to OUT/figN (default: runs)")
    r.add_argument("--num-workers", type=int, help="environment worker processes (default: one per core)")
    r.add_argument("--shards", type=int, help="processes, each holding a contiguous shard of the members and stepping "
                                              "its environments (default: one per core, as for train); the numbers do "
                                              "not depend on it")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--no-tensorboard", action="store_true", help="do not write TensorBoard event files")
    r.add_argument("--variant", action="append", metavar="NAME",
                   help="run only this variant (repeatable); e.g. two processes, one per variant, side by side")
    r.add_argument("--no-estimate", action="store_true",
                   help="with --budget paper, do not print each variant's estimated time before it trains (the "
                        "estimate times a cut of the variant's own spec: tens of seconds)")
    r.set_defaults(func=_cmd_reproduce)
    what = "write a GIF/MP4 of the best member's episode without assist"
    rd = sub.add_parser("render", help=what, description=what[0].upper() + what[1:] + ", from the run's final weights "
                        "(final_repeatR.pt, or checkpoint.pt of an unfinished run).")
    rd.add_argument("run_dir", help="a run folder")
    rd.add_argument("--out", help="output file, .gif or .mp4 (default RUN_DIR/episode_memberM.gif)")
    rd.add_argument("--member", type=int, help="member to show (default: best eval return at the last iteration)")
    rd.add_argument("--repeat", type=int, default=0, help="repeat whose checkpoint to load (default 0)")
    rd.add_argument("--seed", type=int, default=0, help="episode seed")
    _add_import(rd, reads=True)
    rd.set_defaults(func=_cmd_render)
    e = sub.add_parser("envs", help="list the environments that have an assist",
                       description="List the ids of the environments that have an assist, one per line.")
    e.set_defaults(func=_cmd_envs)
    what = "draw a run's (or figure folder's) curves as PNG files"
    pl = sub.add_parser("plot", help=what, description=what[0].upper() + what[1:] + ".")
    pl.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                    help="run folders or figure folders (a figure folder holds one run folder per variant)")
    pl.add_argument("--out", help="folder for the PNGs (default: the first run folder)")
    _add_import(pl, reads=True)
    pl.set_defaults(func=_cmd_plot)
    what = "write REPORT.md: figures and the paper's claims, held or not"
    rp = sub.add_parser("report", help=what, description=what[0].upper() + what[1:] + ", with every variant's "
                        "final numbers; the claims table lists the claims checked on the figures given.")
    rp.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                    help="run folders or figure folders (a figure folder holds one run folder per variant)")
    rp.add_argument("--out", help="path of the report (default: RUN_DIR/REPORT.md)")
    _add_import(rp, reads=True)
    rp.set_defaults(func=_cmd_report)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: nothing more is finished, the last checkpoint stays."""


def _on_sigterm(signum, frame):  # pragma: no cover - exercised through a subprocess in the tests
    """SIGTERM, handled once: the run unwinds (closing its workers, keeping the last checkpoint); a second
    SIGTERM while it does (a scheduler's repeated signal) is ignored."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _divert_ray_core_log()
    # Ray's blocking calls turn any KeyboardInterrupt raised inside them into a plain one: remember
    _TERMINATED.append(signum)
    raise Terminated()


def _divert_ray_core_log() -> None:
    """A stopping run's Ray (if this command started one) prints its C++ core's lines to Ray's logs, not
    to the terminal (:func:`assistrl.executors.ray.divert_core_log`)."""
    if "assistrl.executors.ray" in sys.modules:
        sys.modules["assistrl.executors.ray"].divert_core_log()


#: set by :func:`_on_sigterm`: the interrupt that ends the command is SIGTERM, whatever exception reports it
_TERMINATED: list[int] = []


#: what to tell a user whose command was interrupted: set by the commands once their folder is known
_RESUME_HINT: list[str] = []
#: the run folder ``assistrl train`` writes (named by a write error's message)
_RUN_DIR: list[Path] = []


def main(argv: list[str] | None = None) -> int:
    """``assistrl ...``: every failure is one line on stderr (``--debug`` or ``ASSISTRL_DEBUG=1``: the traceback).

    Exit status: 0 done, 2 refused or failed (the message says why), 130 Ctrl-C, 143 SIGTERM.
    """
    import os
    import signal

    from .errors import one_line, user_errors

    try:
        _preimport(argv)
    except ValueError as exc:
        given = sys.argv[1:] if argv is None else list(argv)
        command = next((a for a in given if not a.startswith("-")), "")  # the parser is not built yet
        where = f"assistrl {command}" if command in COMMANDS else "assistrl"
        print(f"{where}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False) or os.environ.get("ASSISTRL_DEBUG", "") not in ("", "0")
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if argv is None else None
    _RESUME_HINT.clear()
    _RUN_DIR.clear()
    _TERMINATED.clear()
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        _divert_ray_core_log()
        hint = _RESUME_HINT[-1] if _RESUME_HINT else "the same command"
        term = isinstance(exc, Terminated) or bool(_TERMINATED)
        what = "terminated (SIGTERM)" if term else "interrupted"
        print(f"assistrl {args.command}: {what}; the last finished iteration is kept; continue with {hint}",
              file=sys.stderr)
        return 143 if term else 130
    except user_errors() as exc:
        if debug:
            raise
        resume_hint = _RESUME_HINT[-1] if _RESUME_HINT else None
        print(f"assistrl {args.command}: error: {one_line(exc, _RUN_DIR[-1] if _RUN_DIR else None, resume_hint)}",
              file=sys.stderr)
        return 2
    finally:
        if "assistrl.executors.ray" in sys.modules:  # a Ray this command started stops with it
            sys.modules["assistrl.executors.ray"].shutdown()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
