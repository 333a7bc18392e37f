"""What the training diagnostics and their logging cost per iteration, measured side by side.

    python benchmarks/logging_overhead.py [--iterations 2] [--rounds 2]

Runs the default experiment's shape (LunarLander-v3 PPO, 16 members, 4,000 steps per member per
iteration, 10 evaluation episodes) through ``assistrl.driver.experiment.run`` in two settings, alternating
A B A B ... in one process so that drift hits both alike:

  (A) everything off: no per-minibatch diagnostics (``PPOPopulation.diagnostics = False``), no
      TensorBoard files (metrics.csv still written, with NaN diagnostics);
  (B) the defaults: diagnostics on, metrics.csv and TensorBoard event files written every iteration;

and prints the mean seconds per iteration of each and the overhead (B - A) / A. Absolute times drift
on a shared machine; the ratio is the number to read (run it with nothing else running).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path


def one(iterations: int, diagnostics: bool, folder: Path, seed: int) -> float:
    from assistrl.driver.experiment import run
    from assistrl.run.tables import read_results_rows
    from assistrl.spec.config import ExperimentConfig
    from assistrl.trainer.ppo import PPOPopulation

    PPOPopulation.diagnostics = diagnostics
    cfg = ExperimentConfig.from_dict({"iterations": iterations, "seed": seed, "schedule": "pbt"})
    run(cfg, folder, progress=False, tensorboard=diagnostics)
    walls = sorted({float(r["wall_time_s"]) for r in read_results_rows(folder)})
    # per-iteration time from the run's own clock, without the start-up before iteration 0
    return (walls[-1] - walls[0]) / (len(walls) - 1) if len(walls) > 1 else walls[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=3, help="iterations per run (>= 2)")
    ap.add_argument("--rounds", type=int, default=2, help="A/B pairs")
    args = ap.parse_args()
    times: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for diag in (False, True):
                t = one(args.iterations, diag, Path(tmp) / f"r{r}-{int(diag)}", seed=r)
                times[diag].append(t)
                print(f"round {r} {'B (diagnostics + TensorBoard)' if diag else 'A (off)'}: {t:.2f} s/iteration",
                      flush=True)
    a, b = statistics.mean(times[False]), statistics.mean(times[True])
    print(f"(A) off: {a:.2f} s/iteration; (B) defaults: {b:.2f} s/iteration; overhead (B - A) / A = {(b - a) / a:+.1%}")


if __name__ == "__main__":
    main()
