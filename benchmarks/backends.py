"""Wall time of the same PBT experiment on the local backend and on the Ray backend, on this machine.

    python benchmarks/backends.py [--population 8] [--iterations 3] [--steps 4000]
                                  [--ray synch:auto asynch:auto synch:0.25 ...]

Runs one small experiment (LunarLander-v3, PPO, schedule pbt; sizes are flags) with ``assistrl``'s
local backend (the whole population in one process, environments on one worker per core), then once
per ``--ray`` variant with the Ray backend (one Ray Tune trial per member; Ray started here with one CPU
per core). A variant is ``MODE:CPUS``: ``synch`` or ``asynch`` PBT, and the CPUs each trial reserves
(``auto``: the backend's default, 1; a fraction such as ``0.25`` = cores / population lets all members
run at once on this machine, so that only clones restart). Prints each wall time, each Ray variant's
ratio to the local backend, how many times Tune (re)started a trial (a start, a resume after a pause,
a restore after an exploit) and in how many worker processes. Run folders
go to a temporary directory (``--out`` to keep them).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def _config(args: argparse.Namespace):
    from assistrl.experiment import ExperimentConfig

    return ExperimentConfig.from_dict({
        "name": "bench", "env": args.env, "algo": "ppo", "schedule": "pbt", "population": args.population,
        "iterations": args.iterations, "steps_per_iteration": args.steps, "eval_episodes": args.eval_episodes,
        "seed": args.seed,
    })


def _local(args: argparse.Namespace, out: Path) -> float:
    from assistrl.experiment import run

    t = time.perf_counter()
    run(_config(args), out / "local", progress=False)
    return time.perf_counter() - t


def _ray(args: argparse.Namespace, out: Path, variant: str) -> tuple[float, int, int]:
    from assistrl.backends.ray_tune import EVENTS_FILE, run_ray

    mode, _, cpus = variant.partition(":")
    if mode not in ("synch", "asynch"):
        raise SystemExit(f"--ray {variant!r}: the mode must be synch or asynch")
    folder = out / f"ray-{mode}-{cpus or 'auto'}"
    t = time.perf_counter()
    run_ray(_config(args), folder, synch=mode == "synch", progress=False,
            cpus_per_trial=None if cpus in ("", "auto") else float(cpus))
    wall = time.perf_counter() - t
    events = [json.loads(line) for line in (folder / "ray" / "repeat0" / EVENTS_FILE).read_text().splitlines()]
    return wall, sum(1 for e in events if e["first_report"]), len({e["pid"] for e in events})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="LunarLander-v3")
    p.add_argument("--population", type=int, default=8)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--steps", type=int, default=4000, help="environment steps per member per iteration")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ray", nargs="+", default=["synch:auto"], metavar="MODE:CPUS",
                   help="Ray variants to time (default: synch:auto, the backend's default)")
    p.add_argument("--out", help="keep the run folders here (default: a temporary directory)")
    args = p.parse_args()
    print(f"{args.env} PPO PBT: {args.population} members x {args.iterations} iterations x {args.steps} steps")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        local = _local(args, out)
        print(f"local backend:            {local:8.1f} s")
        for variant in args.ray:
            wall, starts, processes = _ray(args, out, variant)
            print(f"ray {variant:<20s}  {wall:8.1f} s   ratio ray/local {wall / local:5.2f}   "
                  f"trial (re)starts {starts:3d}   worker processes {processes}")


if __name__ == "__main__":
    main()
