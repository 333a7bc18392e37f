"""The paper's figures as preset experiments: ``assistrl reproduce fig1 ... fig6 | all``.

Besides the paper's six figures there are the *ablation* presets of :data:`ABLATIONS`, named
``figN-<reading>``: Figure N's experiment with another reading of the assist (``fig1-plain``, ``fig3-plain``,
``fig4-plain``: the LunarLander assist without its clamp compensation; ``fig1-impulse``, ``fig3-impulse``,
``fig4-impulse``: ``mode = "impulse"``; see ``docs/assist.md``). The report checks Figure N's claims on them
too, in rows of their own. ``all`` runs the paper's figures only; run an ablation by its name.

A preset is a TOML file shipped in ``assistrl/presets/`` (copy one and edit it to make your own):
``[common]`` holds the spec every variant shares, ``[variants.NAME]`` what differs per curve of the
figure, and ``[budget.quick]`` the overrides of the smoke-test budget. ``--budget paper`` runs the
paper's budget as written in ``[common]``.

``reproduce`` writes a *figure folder* ``OUT/figN/`` with one run folder per variant, a ``figure.json``
(budget, wall time of this command and the runs' checkpointed training time, command, machine, and per variant
the commits that trained it and, for a PBT variant, the exploit rule ``pbt_selection``), the plots and
``REPORT.md``. It is resumable: a finished variant is skipped, an interrupted one is resumed from its
checkpoint. A variant whose resolved spec equals a finished run of another figure under ``OUT`` (e.g. Figure
2's PBT arm, which is Figure 1's) is copied rather than trained again.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any, cast

from .driver.experiment import run
from .executors import ExecutorSpec
from .run.atomic import atomic_write_text
from .run.folder import CHECKPOINT_FILE, CONFIG_FILE, final_file
from .run.json_files import read_run_config, write_run_config
from .run.tables import read_results_rows
from .spec.config import ExperimentConfig
from .spec.files import merge_overrides, read_config_file
from .spec.presets import has_preset, read_preset
from .system import cores_available

__all__ = ["ABLATIONS", "ATTRIBUTION_RUNS", "BUDGETS", "EVIDENCE_RERUNS", "FIGURES", "HANDOVER_RUNS", "PRESETS",
           "available_figures", "available_presets", "load_preset", "preset_configs", "reproduce"]

#: the paper's figures (``assistrl reproduce all`` runs those that have a preset)
FIGURES = ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6")
#: ablations of the paper's figures, ``figN-<reading>``: the report checks Figure N's claims on them
ABLATIONS = ("fig1-plain", "fig1-impulse", "fig3-plain", "fig3-impulse", "fig4-plain", "fig4-impulse")
#: experiments beyond the paper: ``adaptive`` and ``adaptive-fetch`` compare the population-free adaptive
#: schedule with PBT and no assist at equal compute; ``push``, ``her-reach``, ``mountaincar`` and
#: ``her-push`` test assist where plain RL fails (claims B1-B3, docs/results/README.md); ``push-force`` is
#: ``push`` with the force reading of the FetchPush assist, claim B1's ablation; ``her-pick`` and
#: ``mountaincar-discrete`` test the staged FetchPickAndPlace assist and MountainCar-v0 (claims B4, B5)
EXTENSIONS = ("adaptive", "adaptive-fetch", "push", "push-force", "her-reach", "mountaincar", "her-push", "her-pick",
              "mountaincar-discrete")
#: a preset's PBT arm rerun under PBT's evidence rule (``pbt.selection = "evidence"``), its no-assist arm the
#: preset's own (claims E1-E6, docs/results/README.md; E5 and E6 with the evidence window); the report
#: checks fig1's and fig5's claims on
#: ``fig1-evidence`` and ``fig5-evidence`` in rows of their own, as on an ablation
EVIDENCE_RERUNS = ("fig1-evidence", "push-evidence", "her-push-evidence", "fig5-evidence", "her-push-evidence2",
                   "fig1-evidence2")
#: a preset's PBT arm rerun with the assist's guide in jump-start mode (``env_kwargs.mode = "jumpstart"``, alpha
#: a share in [0, 1]), its no-assist arm the preset's own (claims G1-G3 and W, docs/results/README.md)
GUIDE_RUNS = ("her-push-guide", "her-pick-guide", "push-guide")
#: a preset's experiment with a ``pbt-no-assist`` arm beside its pbt and no-assist arms (both copied by the
#: reuse rule), so that pbt minus pbt-no-assist says what the assist adds to PBT's exploit (claims A1, A2,
#: docs/results/README.md)
ATTRIBUTION_RUNS = ("her-push-exploit", "her-pick-exploit")
#: Jump-Start RL's curriculum on the learner's own success (``schedule = "handover"`` beside a fixed decay, and
#: PBT with ``pbt.explore = "handover"``), under the jump-start guide with a horizon from the guide's measured
#: solve steps (claims J1-J3 and W2, docs/results/README.md)
HANDOVER_RUNS = ("her-push-handover", "her-pick-handover", "her-push-pbt-handover")
#: every preset name ``reproduce`` accepts
PRESETS = FIGURES + ABLATIONS + EXTENSIONS + EVIDENCE_RERUNS + GUIDE_RUNS + ATTRIBUTION_RUNS + HANDOVER_RUNS
BUDGETS = ("quick", "paper")


def available_figures() -> list[str]:
    """The paper's figures that have a preset in this version (what ``reproduce all`` runs)."""
    return [f for f in FIGURES if has_preset(f)]


def available_presets() -> list[str]:
    """Every preset name that has a preset file in this version: the paper's figures, the ablations,
    then the extensions."""
    return [f for f in PRESETS if has_preset(f)]


def load_preset(figure: str) -> dict:
    """The preset of ``figure`` as a dict (or of a TOML file path given instead of a name)."""
    path = Path(figure)
    if path.suffix == ".toml":
        return read_config_file(path, what="preset file")
    if figure not in PRESETS:
        raise ValueError(f"unknown figure {figure!r}; available: {', '.join(available_presets())}, all, "
                         "or a preset .toml file")
    table = read_preset(figure)
    if table is None:
        raise ValueError(f"figure {figure!r} has no preset in this version; "
                         f"available: {', '.join(available_presets())}")
    return table


def preset_configs(figure: str, budget: str = "paper", overrides: dict | None = None) -> list[ExperimentConfig]:
    """One validated :class:`ExperimentConfig` per variant of the figure, at ``budget``."""
    if budget not in BUDGETS:
        raise ValueError(f"budget = {budget!r} is not allowed: must be one of {', '.join(BUDGETS)}")
    preset = load_preset(figure)
    unknown = sorted(set(preset) - {"figure", "title", "common", "variants", "budget"})
    if unknown:
        raise ValueError(f"preset {figure}: unknown key(s) {unknown}")
    name = preset.get("figure", figure)
    common = preset.get("common", {})
    if budget != "paper":
        common = merge_overrides(common, preset.get("budget", {}).get(budget, {}))
    out = []
    for variant, spec in preset.get("variants", {}).items():
        merged = merge_overrides(merge_overrides(common, spec), overrides or {})
        merged.update(name=variant, figure=name)
        out.append(ExperimentConfig.from_dict(merged, source=f"preset {figure}, variant {variant}"))
    if not out:
        raise ValueError(f"preset {figure}: no [variants.*] tables")
    return out


def _finished(run_dir: Path, cfg: ExperimentConfig) -> bool:
    """Every row of the spec is in ``results.csv``, and nothing is left to write: either the last
    repeat's final checkpoint exists, or there is no ``checkpoint.pt`` either.

    The second case is a result folder without its (git-ignored) checkpoints, e.g. the committed
    ``docs/results`` in a fresh clone: its tables are complete and are all there is, so it is reported
    and reused, never retrained. A folder with ``checkpoint.pt`` but no final checkpoint was stopped
    between the last row and the final save, and resuming it writes the final checkpoint.
    """
    try:
        rows = read_results_rows(run_dir)
    except FileNotFoundError:
        return False
    if len(rows) != cfg.repeats * cfg.iterations * cfg.population:
        return False
    return (run_dir / final_file(cfg.repeats - 1)).is_file() or not (run_dir / CHECKPOINT_FILE).is_file()


def _check_same_spec(run_dir: Path, cfg: ExperimentConfig) -> None:
    """Refuse to skip or resume a variant folder that was started from a different spec (an edited
    preset, other overrides): its results would be reported as this preset's."""
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        return
    try:
        spec = read_run_config(path)
    except ValueError as exc:
        raise ValueError(f"{exc}; move the folder away to rerun the variant") from None
    try:
        old = ExperimentConfig.from_dict(spec, source=str(path), recorded=True)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path} is not a valid run spec ({exc}); move the folder away to rerun the variant") from None
    if _spec_key(old) != _spec_key(cfg):
        a, b = json.loads(_spec_key(old)), json.loads(_spec_key(cfg))
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise ValueError(f"{run_dir} holds a run of a different spec (differs in: {', '.join(diff)}); "
                         f"use another --out, or move that folder away to rerun the variant")


def _spec_key(cfg: ExperimentConfig) -> str:
    d = cfg.to_dict()
    d.pop("name")
    d.pop("figure")
    d.pop("num_workers")
    return json.dumps(d, sort_keys=True)


def _find_reusable(root: Path, cfg: ExperimentConfig, exclude: Path) -> Path | None:
    """A finished run under ``root`` of the same spec as ``cfg``, to copy instead of training: a run that
    was trained where it is (its ``figure.json`` records no ``reused_from``) before a copy of one, since a
    copy may be of an older run that its source folder has since replaced; among equals, the first
    folder by name."""
    key = _spec_key(cfg)
    found: list[tuple[bool, Path]] = []
    for cfg_path in sorted(root.glob(f"*/*/{CONFIG_FILE}")):
        run_dir = cfg_path.parent
        if run_dir == exclude:
            continue
        try:
            other = ExperimentConfig.from_dict(read_run_config(cfg_path), recorded=True)
        except (ValueError, TypeError):
            continue
        if _spec_key(other) == key and _finished(run_dir, other):
            found.append((_is_copy(run_dir), run_dir))
    return min(found, key=lambda f: f[0])[1] if found else None


def _is_copy(run_dir: Path) -> bool:
    """Whether the figure.json beside ``run_dir`` says it was copied from another figure's run."""
    meta = run_dir.parent / "figure.json"
    try:
        variants = json.loads(meta.read_text()).get("variants", {}) if meta.is_file() else {}
    except (OSError, ValueError):
        return False
    return bool(variants.get(run_dir.name, {}).get("reused_from"))


def _print_estimate(run_dir: Path, cfg: ExperimentConfig, executor: ExecutorSpec | None, enabled: bool) -> None:
    """Print the estimated wall time of the iterations ``run_dir`` has left to train (stderr), if ``enabled``."""
    if not enabled:
        return
    from .driver.costs import estimate

    try:
        done = len(read_results_rows(run_dir)) // cfg.population
    except FileNotFoundError:
        done = 0
    left = cfg.iterations * cfg.repeats - done
    if left <= 0:
        return
    est = estimate(cfg, executor, iterations_left=left)
    print(f"assistrl: {run_dir}: {est.line()}", file=sys.stderr, flush=True)


def _figures_root(out: Any) -> Path:
    """``out`` as the folder the figures go to; an empty path (which would train into the current folder
    without naming it) is refused in one line."""
    if not isinstance(out, (str, os.PathLike)) or not str(out).strip():
        raise ValueError(f"--out {out!r} is not allowed: must be the folder the figures go to (default: runs)")
    return Path(out)


def reproduce(figure: str, budget: str = "paper", out: str | Path = "runs", progress: bool = True,
              overrides: dict | None = None, plots: bool = True, tensorboard: bool = True,
              variants_only: list[str] | None = None, executor: ExecutorSpec | None = None,
              estimate: bool = False) -> Path:
    """Run every variant of ``figure`` (skipping finished ones), then plot and report; returns the folder.

    :param estimate: before a variant trains, print (stderr) its estimated wall time on this machine,
        from a timed cut of its own spec on ``executor`` (:func:`assistrl.driver.costs.estimate`; ``assistrl
        reproduce --budget paper`` does, unless ``--no-estimate``)

    :param executor: where the variants train (e.g. ``ExecutorSpec(shards=2)``); the numbers do not depend
        on it, so it is not part of the preset

    :param variants_only: run only these variants (``--variant``), e.g. to train two variants in two
        processes side by side; the plots and the report are written once every variant is finished.
        Each variant's run folder has its own lock, and ``figure.json`` is updated under a lock of its
        own, so such processes never write over each other.
    """
    configs = preset_configs(figure, budget, overrides)
    fig_name = cast(str, configs[0].figure)  # every preset names its figure
    if variants_only:
        names = [cast(str, c.name) for c in configs]
        unknown = [v for v in variants_only if v not in names]
        if unknown:
            raise ValueError(f"--variant {', '.join(unknown)}: {figure} has the variants {', '.join(names)}")
    root = _figures_root(out)
    fig_dir = root / fig_name
    fig_dir.mkdir(parents=True, exist_ok=True)
    meta_path = fig_dir / "figure.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    if meta.get("budget") not in (None, budget):
        raise ValueError(f"{fig_dir} holds a {meta['budget']!r}-budget run; use another --out for budget {budget!r}")
    variants = meta.get("variants", {})
    for cfg in configs:
        name = cast(str, cfg.name)  # set by the spec's validation
        run_dir = fig_dir / name
        _check_same_spec(run_dir, cfg)
        info = variants.get(name, {"wall_time_s": 0.0})
        if _finished(run_dir, cfg):
            info.setdefault("train_time_s", _train_time(run_dir))
            if cfg.selection_rule is not None:
                info.setdefault("pbt_selection", cfg.selection_rule)  # the same spec: the rule it trained under
            variants = _update_meta(meta_path, fig_name, budget, name, info)
            continue
        if variants_only and name not in variants_only:
            continue
        t0 = time.perf_counter()
        source = None if run_dir.exists() else _find_reusable(root, cfg, run_dir)
        if cfg.selection_rule is not None:
            info["pbt_selection"] = cfg.selection_rule  # the exploit rule it trains under (a reused one: the same spec)
        if source is not None:
            _copy_reused(source, run_dir, cfg, info)
        else:
            _note_commit(info)
            trained_before = _checkpoints(run_dir)
            _print_estimate(run_dir, cfg, executor, estimate)
            try:
                if (run_dir / CONFIG_FILE).is_file():
                    run(None, run_dir, resume=True, progress=progress, tensorboard=tensorboard, executor=executor)
                else:
                    run(cfg, run_dir, progress=progress, tensorboard=tensorboard, executor=executor)
            except BaseException:
                # stopped (SIGTERM, Ctrl-C) or failed after some iterations: figure.json still records the
                # commit that trained them, and the time spent. A call that checkpointed no iteration (a
                # refused resume, a stop within the first iteration it ran) made none of the numbers and
                # changes no file.
                if _checkpoints(run_dir) != trained_before:
                    info["wall_time_s"] = round(float(info.get("wall_time_s", 0.0)) + time.perf_counter() - t0, 1)
                    info["train_time_s"] = _train_time(run_dir)
                    _update_meta(meta_path, fig_name, budget, name, info, made=True)
                raise
        info["wall_time_s"] = round(float(info.get("wall_time_s", 0.0)) + time.perf_counter() - t0, 1)
        info["train_time_s"] = _train_time(run_dir)
        variants = _update_meta(meta_path, fig_name, budget, name, info, made=True)
    variants = _update_meta(meta_path, fig_name, budget)
    pending = [cast(str, c.name) for c in configs if not _finished(fig_dir / cast(str, c.name), c)]
    if pending:
        print(f"{fig_dir}: variant(s) {', '.join(pending)} not finished yet; the plots and REPORT.md are written "
              "when every variant is", file=sys.stderr)
        return fig_dir
    if plots:
        from .analysis import write_report

        write_report([fig_dir], fig_dir / "REPORT.md",
                     command=f"assistrl reproduce {figure} --budget {budget} --out {root}")
    return fig_dir


def _copy_reused(source: Path, run_dir: Path, cfg: ExperimentConfig, info: dict) -> None:
    """Copy the finished run ``source`` of the same spec into ``run_dir`` (tables, config.json renamed to
    this variant), and record where it came from and the commits that trained it in ``info``."""
    shutil.copytree(source, run_dir, ignore=shutil.ignore_patterns("*.png", "REPORT.md", "tb"))
    copied = read_run_config(run_dir)
    copied.update(name=cfg.name, figure=cfg.figure)
    write_run_config(run_dir, copied)
    # relative to this figure folder (``../fig1/pbt``): the record names no path of this machine and stays
    # true wherever the results folder is copied
    info["reused_from"] = Path(os.path.relpath(source, run_dir.parent)).as_posix()
    src_meta = source.parent / "figure.json"
    if src_meta.is_file():
        src_info = json.loads(src_meta.read_text()).get("variants", {}).get(source.name, {})
        if src_info.get("commits"):
            info["commits"] = list(src_info["commits"])


def _note_commit(info: dict) -> None:
    commits = info.setdefault("commits", [])
    version = code_version()
    if not commits or commits[-1] != version:
        commits.append(version)


def code_version() -> str:
    """The git commit of the assistrl code that is running (``+dirty`` when it has uncommitted
    changes), or ``assistrl X.Y.Z`` when the package is not a git checkout. Recorded per variant in
    ``figure.json`` (``commits``: one entry per code version that trained part of the variant)."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no", "--", "."],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        from . import __version__

        return f"assistrl {__version__}"
    return head + ("+dirty" if dirty else "")


def _checkpoints(run_dir: Path) -> dict[str, tuple[int, int, int]]:
    """Each checkpoint file of the run (``checkpoint.pt``, ``final_repeat*.pt``) as ``(inode, mtime_ns,
    size)``: every checkpointed iteration replaces one (atomically, a new inode), so the snapshot changes
    exactly when a call has trained and kept an iteration."""
    out = {}
    for p in sorted(run_dir.glob("*.pt")):
        try:
            st = p.stat()
        except OSError:
            continue
        out[p.name] = (st.st_ino, st.st_mtime_ns, st.st_size)
    return out


def _train_time(run_dir: Path) -> float:
    """Training clock of a run from its ``results.csv``: the sum over repeats of the last ``wall_time_s``.

    ``wall_time_s`` in ``figure.json`` is this command's own clock, so the part of an interrupted run
    done before the interruption is missing from it; the run's checkpointed clock is not, which makes
    this the figure to quote for a run that was resumed (time lost after the last checkpoint excluded).
    """
    last: dict[int, float] = {}
    for row in read_results_rows(run_dir):
        r = int(row["repeat"])
        last[r] = max(last.get(r, 0.0), float(row["wall_time_s"]))
    return round(sum(last.values()), 1)


def _update_meta(path: Path, figure: str, budget: str, name: str | None = None, info: dict | None = None,
                 made: bool = False) -> dict:
    """Re-read ``figure.json``, set variant ``name``'s entry to ``info`` and write it back, under the
    figure folder's lock (another ``reproduce --variant`` may be updating it); returns the variants.

    :param made: this call trained (or copied) variant ``name``: ``command`` and ``machine`` become this
        call's. A call that finds everything finished and only redraws keeps the ones of the call that made
        the numbers, and every other key of the file (a ``note`` on how a run was made) stays as it is.
    """
    import fcntl

    with open(path.parent / ".figure.lock", "a+") as lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        meta = json.loads(path.read_text()) if path.is_file() else {}
        variants = meta.get("variants", {})
        if name is not None:
            variants[name] = info
        meta.update(figure=figure, budget=budget,
                    wall_time_s=round(sum(float(v.get("wall_time_s", 0.0)) for v in variants.values()), 1),
                    train_time_s=round(sum(float(v.get("train_time_s", 0.0)) for v in variants.values()), 1),
                    variants=variants)
        if made or "command" not in meta:
            cli = bool(sys.argv) and sys.argv[0].endswith("assistrl")
            meta["command"] = " ".join(["assistrl", *sys.argv[1:]]) if cli else None
        if made or "machine" not in meta:
            meta["machine"] = {"platform": platform.platform(), "python": platform.python_version(),
                               "cpus": cores_available(), "processor": platform.processor() or platform.machine()}
        atomic_write_text(path, json.dumps(meta, indent=2) + "\n")
    return variants
