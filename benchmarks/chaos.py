"""Chaos and soak figures of ``assistrl train``: a small run killed at random moments and resumed each time
ends exactly as the run left alone, and a long run's memory does not grow.

    python benchmarks/chaos.py [--kills 25] [--seed 0] [--soak-iterations 60] [--out DIR]

The run: LunarLander-v3, PPO, schedule pbt, population 2 (so PBT exploits every iteration and
``lineage.csv`` has rows), 2 environment worker processes, TensorBoard on; ``--iterations`` (default
``3 * kills``, at least 10) iterations of 64 steps.

1. **SIGKILL.** The run is started, then killed with SIGKILL to its whole process group at a random
   moment (seeded): with probability 1/4 during the command's start (uniform over the time the run left
   alone took to its first checkpoint), else while it trains (once it has written one or two more
   iterations, uniformly, then after a uniform fraction of an iteration's time: anywhere in an
   iteration, its checkpoint write included); resumed with ``assistrl train --resume`` and killed again,
   ``--kills`` times, then resumed to the end. A kill before ``config.json`` exists leaves nothing to
   resume: the start is repeated, as a user would. The result is
   compared with the same run left alone: ``results.csv`` (without ``wall_time_s``), ``lineage.csv``,
   ``metrics.csv`` (without ``steps_per_s``) and every tensor of ``final_repeat*.pt``.
2. **SIGTERM.** The same with SIGTERM to the process group (what ``timeout``, ``docker stop`` and Slurm
   send); every interrupted process must end with exit status 143 and at most one line on stderr, or,
   when the signal lands before the command has installed its handler (during its imports), be ended by
   the signal itself (status -15) without output (or 0: the run ended as the signal came).
3. **Soak.** A ``--soak-iterations`` run (default 60; 0 skips it): the resident memory (VmRSS from
   ``/proc``, summed over the process and its environment workers) after iteration 5 and at the last
   iteration, and the growth between them.

Prints one line per figure, and exits 1 if a kill-and-resume run differs from the run left alone, a
SIGTERM'd process printed a traceback, or the memory grew by more than 10%. ``tests/test_chaos.py`` runs
parts 1 and 2 with a few kills. Linux only (reads ``/proc``). Run it on an idle machine.
"""

from __future__ import annotations

import argparse
import csv
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: the run's flags (the folder and the iterations are added per call)
FLAGS = ["--env", "LunarLander-v3", "--schedule", "pbt", "--population", "2", "--steps-per-iteration", "64",
         "--eval-episodes", "1", "--num-workers", "2", "--set", "env_kwargs.max_episode_steps=100",
         "--set", "ppo.num_envs=2", "--set", "ppo.num_minibatches=2", "--set", "ppo.update_epochs=1",
         "--seed", "3", "--quiet"]
#: the columns that differ between a resumed run and the run left alone (clock times)
TIMING = ("wall_time_s", "steps_per_s")
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def train_cmd(out: Path, iterations: int, resume: bool = False) -> list[str]:
    """``assistrl train`` of the run in ``out`` (``resume``: continue it)."""
    if resume:
        return [sys.executable, "-m", "assistrl.cli", "train", "--resume", str(out), "--quiet"]
    return [sys.executable, "-m", "assistrl.cli", "train", *FLAGS, "--iterations", str(iterations), "--out", str(out)]


def run_alone(out: Path, iterations: int) -> tuple[float, float]:
    """Run to the end, uninterrupted; ``(seconds to the first checkpoint, seconds in all)``."""
    t0 = time.perf_counter()
    p = subprocess.Popen(train_cmd(out, iterations), env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    first = None
    while p.poll() is None:
        if first is None and (out / "checkpoint.pt").exists():
            first = time.perf_counter() - t0
        time.sleep(0.02)
    if p.returncode != 0:
        raise RuntimeError(f"the uninterrupted run failed ({p.returncode}): {p.stderr.read() if p.stderr else ''}")
    total = time.perf_counter() - t0
    return (first if first is not None else total), total


def _next_command(out: Path, iterations: int) -> list[str]:
    # before config.json exists there is nothing to resume: the user starts the run again
    return train_cmd(out, iterations, resume=(out / "config.json").is_file())


def kill_moment(rng: random.Random, startup: float, per_iteration: float) -> tuple[int, float]:
    """When to send the signal after a start: ``(iterations, seconds)``, wait until the process has
    written ``iterations`` more iterations, then ``seconds`` more. During the start-up (1 in 4:
    ``(0, uniform(0, startup))``), else while training (``(1 or 2, uniform(0, per_iteration))``)."""
    if rng.random() < 0.25:
        return 0, rng.uniform(0.0, startup)
    return rng.choice((1, 2)), rng.uniform(0.0, per_iteration)


def kill_and_resume(out: Path, iterations: int, kills: int, sig: int, rng: random.Random, startup: float,
                    per_iteration: float, timeout: float = 600.0) -> dict[str, Any]:
    """Start the run, signal its process group ``sig`` at a :func:`kill_moment`, and again after each
    resume, ``kills`` times (fewer if the run ends first); then resume it to the end.

    :return: ``{"kills": signals sent to a running process, "statuses": exit status of each interrupted
        process, "stderr": their stderr texts, "iterations_at_kill": iterations on disk after each kill}``
    """
    statuses, errs, done_at = [], [], []
    sent = 0
    while sent < kills:
        p = subprocess.Popen(_next_command(out, iterations), env=ENV, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True, preexec_fn=os.setsid)
        more, seconds = kill_moment(rng, startup, per_iteration)
        target = _iterations_on_disk(out) + more
        while more and p.poll() is None and _iterations_on_disk(out) < target:
            time.sleep(0.005)
        deadline = time.monotonic() + seconds
        while p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if p.poll() is not None:  # it finished before the moment came: nothing is left to interrupt
            errs.append(p.stderr.read() if p.stderr else "")
            break
        os.killpg(p.pid, sig)
        sent += 1
        try:
            _, err = p.communicate(timeout=timeout)
        finally:
            _kill_group(p.pid)
        statuses.append(p.returncode)
        errs.append(err)
        done_at.append(_iterations_on_disk(out))
    final = subprocess.run(_next_command(out, iterations), env=ENV, capture_output=True, text=True, timeout=timeout)
    if final.returncode != 0:
        raise RuntimeError(f"the last resume failed ({final.returncode}): {final.stderr.strip()}")
    return {"kills": sent, "statuses": statuses, "stderr": errs, "iterations_at_kill": done_at}


def _kill_group(pgid: int) -> None:
    """SIGKILL whatever of the process group is left (nothing, when the run cleaned up after itself)."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _iterations_on_disk(out: Path) -> int:
    path = out / "results.csv"
    if not path.is_file():
        return 0
    with open(path, newline="") as f:
        return len({(r["repeat"], r["iteration"]) for r in csv.DictReader(f)})


def _table(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


def _same(a: Any, b: Any, where: str, out: list[str]) -> None:
    import torch

    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        if a.shape != b.shape or a.dtype != b.dtype or not torch.equal(a, b):
            out.append(f"{where}: tensors differ")
    elif isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            out.append(f"{where}: keys differ ({sorted(set(a) ^ set(b))})")
        for k in sorted(set(a) & set(b), key=str):
            _same(a[k], b[k], f"{where}.{k}", out)
    elif isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            out.append(f"{where}: lengths differ ({len(a)} vs {len(b)})")
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]", out)
    elif a != b:
        out.append(f"{where}: {a!r} vs {b!r}")


def differences(run: Path, ref: Path) -> list[str]:
    """What differs between run folder ``run`` and ``ref``: the tables without clock columns, and every
    tensor (and other value) of each ``final_repeat*.pt``; ``[]`` when they are the same."""
    from assistrl.run.checkpoint import load_checkpoint

    out = []
    for name in ("results.csv", "lineage.csv", "metrics.csv"):
        if _table(run / name) != _table(ref / name):
            out.append(f"{name} differs")
    finals = sorted(p.name for p in ref.glob("final_repeat*.pt"))
    if finals != sorted(p.name for p in run.glob("final_repeat*.pt")):
        out.append(f"final files differ: {finals} vs {sorted(p.name for p in run.glob('final_repeat*.pt'))}")
    for name in finals:
        _same(load_checkpoint(run / name), load_checkpoint(ref / name), name, out)
    return out


def _process_tree(root: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (FileNotFoundError, ProcessLookupError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d))
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo.extend(children.get(pid, []))
    return tree


def tree_rss(root: int) -> int:
    """Resident memory of process ``root`` and every process below it, bytes (VmRSS of ``/proc``)."""
    total = 0
    for pid in _process_tree(root):
        try:
            with open(f"/proc/{pid}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024
        except (FileNotFoundError, ProcessLookupError):
            pass
    return total


def soak(out: Path, iterations: int, early: int = 5) -> tuple[int, int]:
    """Run ``iterations`` iterations; the process tree's resident memory once ``early`` iterations are
    on disk, and at the last iteration (the largest value seen once all but one are on disk)."""
    p = subprocess.Popen(train_cmd(out, iterations), env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    at_early, at_end = 0, 0
    while p.poll() is None:
        done = _iterations_on_disk(out)
        rss = tree_rss(p.pid)
        if done >= early and not at_early:
            at_early = rss
        if done >= iterations - 1:
            at_end = max(at_end, rss)
        time.sleep(0.05)
    if p.returncode != 0:
        raise RuntimeError(f"the soak run failed ({p.returncode}): {p.stderr.read() if p.stderr else ''}")
    return at_early, at_end


def traceback_count(texts: list[str]) -> int:
    return sum("Traceback" in t for t in texts)


def _chaos(name: str, sig: int, root: Path, iterations: int, kills: int, seed: int, ref: Path,
           startup: float, per_iteration: float) -> bool:
    folder = root / name
    t = time.perf_counter()
    info = kill_and_resume(folder, iterations, kills, sig, random.Random(seed), startup, per_iteration)
    diff = differences(folder, ref)
    statuses = sorted(set(info["statuses"]))
    ok = not diff
    line = (f"{name}: {info['kills']} kills at random moments (seed {seed}), iterations on disk after each "
            f"{info['iterations_at_kill']}, exit statuses {statuses}; after the last resume "
            f"{'identical to' if not diff else 'DIFFERENT from'} the run left alone "
            f"(results, lineage, metrics, final weights) in {time.perf_counter() - t:.0f} s")
    if sig == signal.SIGTERM:
        tracebacks = traceback_count(info["stderr"])
        long = sum(len([ln for ln in e.splitlines() if ln.strip()]) > 1 for e in info["stderr"])
        ok = ok and not tracebacks and not long and set(statuses) <= {0, 143, -signal.SIGTERM}
        line += f"; tracebacks on stderr: {tracebacks}, stderr of more than one line: {long}"
    print(line + ("" if not diff else f" ({'; '.join(diff[:5])})"))
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=25, help="kills per signal (default 25)")
    ap.add_argument("--iterations", type=int, help="the run's iterations (default 3 * kills, at least 10)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the kill moments")
    ap.add_argument("--signals", nargs="+", choices=("kill", "term"), default=["kill", "term"])
    ap.add_argument("--soak-iterations", type=int, default=60, help="the soak run's iterations (0: no soak)")
    ap.add_argument("--out", help="keep the run folders here (default: a temporary folder)")
    args = ap.parse_args(argv)
    iterations = args.iterations or max(10, 3 * args.kills)
    with tempfile.TemporaryDirectory(prefix="assistrl-chaos-") as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        ref = root / "alone"
        startup, total = run_alone(ref, iterations)
        per_iteration = max(total - startup, 1e-3) / max(iterations - 1, 1)
        print(f"left alone: {iterations} iterations in {total:.1f} s ({startup:.1f} s to the first checkpoint, "
              f"{per_iteration:.2f} s per iteration)")
        ok = True
        for name in args.signals:
            sig = signal.SIGKILL if name == "kill" else signal.SIGTERM
            ok &= _chaos(f"sig{name}", sig, root, iterations, args.kills, args.seed, ref, startup, per_iteration)
        if args.soak_iterations:
            early, end = soak(root / "soak", args.soak_iterations)
            growth = (end - early) / early if early else float("nan")
            ok &= growth <= 0.10
            print(f"soak: resident memory of the run and its workers {early / 2**20:.0f} MiB after iteration 5, "
                  f"{end / 2**20:.0f} MiB at iteration {args.soak_iterations} ({growth:+.1%})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
