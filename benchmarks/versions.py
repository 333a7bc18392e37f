"""The default experiment's first iterations under this tree's trainer and an earlier revision's, alternated.

    python benchmarks/versions.py --against REV [--iterations 6] [--rounds 2] [--shards 1 2]
    python benchmarks/versions.py --against REV --parts [--population 8] [--rounds 3]

Runs ``assistrl train --iterations N --quiet --no-tensorboard`` (the paper's LunarLander PBT run:
16 PPO members, 4,000 steps per member per iteration, 10 evaluation episodes; startup, imports and
checkpoints included) once per arm and round: the trainer of git revision ``REV`` (checked out in a
temporary worktree, imported from there) and this tree's, each with every ``--shards`` count given
(1: ``--shards 1``, one process with its environment workers; K: ``--shards K``). The arms alternate within each
round, so drift in the machine's speed hits them alike. Prints each run's wall time and CPU
(user + system seconds of the process tree over wall time x cores), then each arm's median wall
time and its speed against the first arm (``REV`` in one process). Run it on an idle machine.

``--parts`` times the pieces of a PPO iteration instead, in the shape one process of ``--shards``
runs them: a ``--population``-member LunarLander-v3 population stepping its environments in its own
process on one torch thread; after one warm-up iteration, each round times one iteration's rollout
(environment stepping and inference), its update (10 epochs x 32 minibatches) and one evaluation (10
episodes per member), once per trainer, alternating, and counts the torch operations of a rollout step
(torch's profiler, on a further 64-step rollout). Prints each round's numbers and the medians' ratios
(``REV`` over this tree).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from revision import REPO, tree_label, worktree


def run_once(src: Path, iterations: int, shards: int, out: Path) -> tuple[float, float]:
    """Wall seconds and CPU seconds (process tree) of one ``assistrl train`` with the package at ``src``."""
    cmd = [sys.executable, "-c", "import sys; from assistrl.cli import main; sys.exit(main(sys.argv[1:]))",
           "train", "--iterations", str(iterations), "--quiet", "--no-tensorboard", "--out", str(out)]
    cmd += ["--shards", str(shards)]  # named even for 1: a run that names none takes one shard per core
    env = {**os.environ, "PYTHONPATH": str(src)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


PARTS = """
import json, sys, time
import torch
from assistrl.trainer import PPOConfig, PPOPopulation
from assistrl.trainer.base import torch_threads
P = int(sys.argv[1])
pop = PPOPopulation("LunarLander-v3", P, PPOConfig(), seed=0, num_workers=0)
pop.set_alphas([0.0] * P)
pop.train_iteration()
with torch_threads(1):
    for k in pop.timings:
        pop.timings[k] = 0.0
    t = time.perf_counter()
    rollout = pop.collect_rollout(pop.venv.bufs["obs"])
    t_rollout = time.perf_counter() - t
    t = time.perf_counter()
    pop.update(rollout)
    t_update = time.perf_counter() - t
    t = time.perf_counter()
    pop.evaluate()
    t_eval = time.perf_counter() - t
    # torch operations per rollout step (both halves of the environments), counted by torch's profiler on
    # a short rollout of the same population (outside the timed part)
    pop.config.steps_per_iteration = 64 * pop.N
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        pop.collect_rollout(pop.venv.bufs["obs"])
    ops = sum(1 for e in prof.events() if e.cpu_parent is None) / 64
print(json.dumps({"rollout": t_rollout, "env": pop.timings["train_env"], "inference": pop.timings["train_policy"],
                  "update": t_update, "evaluation": t_eval, "eval env": pop.timings["eval_env"],
                  "eval inference": pop.timings["eval_policy"], "ops per step": ops}))
"""


def parts(args: argparse.Namespace, wt: Path, this: str) -> None:
    arms = [(args.against, wt / "src"), (this, REPO / "src")]
    times: dict[str, list[dict]] = {name: [] for name, _ in arms}
    for r in range(args.rounds):
        for name, src in arms:
            out = subprocess.run([sys.executable, "-c", PARTS, str(args.population)], check=True, capture_output=True,
                                 text=True, env={**os.environ, "PYTHONPATH": str(src)}).stdout
            t = json.loads(out.strip().splitlines()[-1])
            times[name].append(t)
            print(f"round {r + 1}  {name:18} rollout {t['rollout']:6.2f} s (environments {t['env']:5.2f}, "
                  f"inference {t['inference']:5.2f})  update {t['update']:6.2f} s  evaluation {t['evaluation']:5.2f} s "
                  f"(environments {t['eval env']:5.2f}, inference {t['eval inference']:5.2f})  "
                  f"{t['ops per step']:.1f} torch ops per rollout step", flush=True)
    print(f"\n{args.population} PPO members on one core, medians of {args.rounds} (ratio: {args.against} / {this}):")
    for key in ("env", "inference", "update", "eval env", "eval inference", "ops per step"):
        old = statistics.median(t[key] for t in times[args.against])
        new = statistics.median(t[key] for t in times[this])
        unit = "" if key == "ops per step" else " s"
        print(f"  {key:14} {args.against} {old:6.2f}{unit}   {this} {new:6.2f}{unit}   {old / new:5.2f}x")
    old = statistics.median(t["rollout"] + t["update"] for t in times[args.against])
    new = statistics.median(t["rollout"] + t["update"] for t in times[this])
    print(f"  {'iteration':14} {args.against} {old:6.2f} s   {this} {new:6.2f} s   {old / new:5.2f}x "
          "(rollout + update, no evaluation)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", metavar="REV", required=True, help="the earlier trainer's git revision")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--shards", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--parts", action="store_true", help="time a PPO iteration's rollout and update instead")
    ap.add_argument("--population", type=int, default=8, help="members, with --parts")
    args = ap.parse_args()
    if args.iterations < 1 or args.rounds < 1 or min(args.shards) < 1 or args.population < 1:
        ap.error(f"--iterations {args.iterations}, --rounds {args.rounds}, --shards {args.shards}, --population "
                 f"{args.population}: every value must be an integer >= 1")
    cores = os.cpu_count() or 1
    this = tree_label()
    with tempfile.TemporaryDirectory() as tmp, worktree(args.against) as wt:
        if args.parts:
            parts(args, wt, this)
            return
        arms = [(f"{args.against}, {'one process' if k == 1 else f'--shards {k}'}", wt / "src", k)
                for k in args.shards]
        arms += [(f"{this}, {'one process' if k == 1 else f'--shards {k}'}", REPO / "src", k) for k in args.shards]
        walls: dict[str, list[float]] = {name: [] for name, _, _ in arms}
        n = 0
        for r in range(args.rounds):
            for name, src, k in arms:
                n += 1
                wall, cpu = run_once(src, args.iterations, k, Path(tmp) / f"run{n}")
                walls[name].append(wall)
                print(f"round {r + 1}  {name:32} wall {wall:7.1f} s  CPU {cpu:7.1f} s  "
                      f"{100 * cpu / (wall * cores):5.1f}% of {cores} cores", flush=True)
    base = statistics.median(walls[arms[0][0]])
    print(f"\nassistrl train --iterations {args.iterations} (the default experiment), medians of {args.rounds}:")
    for name, _, _ in arms:
        med = statistics.median(walls[name])
        print(f"  {name:32} {med:7.1f} s   {base / med:5.2f}x the speed of {arms[0][0]}")


if __name__ == "__main__":
    main()
