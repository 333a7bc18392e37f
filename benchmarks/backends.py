"""Wall time of one PBT experiment on the local executor and on the Ray executor, side by side in one run.

    python benchmarks/backends.py [--population 16] [--iterations 8] [--steps 4000] [--actors 1 2]

Runs one experiment (LunarLander-v3, PPO, schedule pbt; sizes are flags) on the local executor (the
whole population stacked in this process, environments on one worker per core), then once per
``--actors K`` on the Ray executor (K Ray actors, each a stacked shard of the members, Ray started here
with one CPU per core). Prints each wall time, what Ray's start-up took, each Ray variant's ratio to
local (with and without the start-up), and whether the results agree (they must: results.csv minus
``wall_time_s`` is the same on every executor). Run folders go to a temporary directory (``--out`` keeps
them). Run it on an idle machine: nothing else may be running.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def _config(args: argparse.Namespace):
    from assistrl.spec.config import ExperimentConfig

    return ExperimentConfig.from_dict({
        "name": "bench", "env": args.env, "algo": "ppo", "schedule": "pbt", "population": args.population,
        "iterations": args.iterations, "steps_per_iteration": args.steps, "eval_episodes": args.eval_episodes,
        "seed": args.seed,
    })


def _timed(args: argparse.Namespace, folder: Path, executor) -> float:
    from assistrl.driver.experiment import run

    t = time.perf_counter()
    run(_config(args), folder, progress=False, tensorboard=False, executor=executor)
    return time.perf_counter() - t


def _table(folder: Path):
    from assistrl.run.tables import read_results_table

    return read_results_table(folder).drop(columns="wall_time_s")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="LunarLander-v3")
    p.add_argument("--population", type=int, default=16)
    p.add_argument("--iterations", type=int, default=8)
    p.add_argument("--steps", type=int, default=4000, help="environment steps per member per iteration")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--actors", type=int, nargs="+", default=[1, 2], help="Ray actor counts to time (default: 1 2)")
    p.add_argument("--out", help="keep the run folders here (default: a temporary directory)")
    args = p.parse_args()

    import ray

    from assistrl.executors import ExecutorSpec
    from assistrl.system import cores_available

    print(f"{args.env} PPO PBT: {args.population} members x {args.iterations} iterations x {args.steps} steps, "
          f"{cores_available()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        local = _timed(args, out / "local", None)
        print(f"local:            {local:8.1f} s")
        t = time.perf_counter()
        ray.init(address="local", num_cpus=cores_available(), include_dashboard=False, logging_level="ERROR")
        startup = time.perf_counter() - t
        print(f"ray.init:         {startup:8.1f} s (once per process; not counted below)")
        for k in args.actors:
            wall = _timed(args, out / f"ray{k}", ExecutorSpec("ray", actors=k))
            same = _table(out / f"ray{k}").equals(_table(out / "local"))
            print(f"ray --actors {k:<3d}  {wall:8.1f} s   ray/local {wall / local:5.2f}   "
                  f"with ray.init {(wall + startup) / local:5.2f}   results identical: {same}")
        ray.shutdown()


if __name__ == "__main__":
    main()
