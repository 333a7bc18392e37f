"""The default experiment's first iterations under this tree's trainer and an earlier revision's, alternated.

    python benchmarks/versions.py --against REV [--iterations 6] [--rounds 2] [--shards 1 2]

Runs ``assistrl train --iterations N --quiet --no-tensorboard`` (the paper's LunarLander PBT run:
16 PPO members, 4,000 steps per member per iteration, 10 evaluation episodes; startup, imports and
checkpoints included) once per arm and round: the trainer of git revision ``REV`` (checked out in a
temporary worktree, imported from there) and this tree's, each with every ``--shards`` count given
(1: one process with its environment workers; K: ``--shards K``). The arms alternate within each
round, so drift in the machine's speed hits them alike. Prints each run's wall time and CPU
(user + system seconds of the process tree over wall time x cores), then each arm's median wall
time and its speed against the first arm (``REV`` in one process). Run it on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def run_once(src: Path, iterations: int, shards: int, out: Path) -> tuple[float, float]:
    """Wall seconds and CPU seconds (process tree) of one ``assistrl train`` with the package at ``src``."""
    cmd = [sys.executable, "-c", "import sys; from assistrl.cli import main; sys.exit(main(sys.argv[1:]))",
           "train", "--iterations", str(iterations), "--quiet", "--no-tensorboard", "--out", str(out)]
    if shards > 1:
        cmd += ["--shards", str(shards)]
    env = {**os.environ, "PYTHONPATH": str(src)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", metavar="REV", required=True, help="the earlier trainer's git revision")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--shards", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    if args.iterations < 1 or args.rounds < 1 or min(args.shards) < 1:
        ap.error(f"--iterations {args.iterations}, --rounds {args.rounds}, --shards {args.shards}: "
                 "every value must be an integer >= 1")
    cores = os.cpu_count() or 1
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no", "src"],
                           capture_output=True, text=True, check=True).stdout.strip()
    this = f"{head}{' + changes' if dirty else ''}"
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "trainer"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(wt), args.against], check=True,
                       stdout=subprocess.DEVNULL)
        try:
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
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], check=True)
    base = statistics.median(walls[arms[0][0]])
    print(f"\nassistrl train --iterations {args.iterations} (the default experiment), medians of {args.rounds}:")
    for name, _, _ in arms:
        med = statistics.median(walls[name])
        print(f"  {name:32} {med:7.1f} s   {base / med:5.2f}x the speed of {arms[0][0]}")


if __name__ == "__main__":
    main()
