"""The pilot that chose the adaptive schedule's rule and defaults, run exactly as docs/adaptive.md plans
it (a plan written down before any run).

    python benchmarks/adaptive_pilot.py [--out runs/adaptive-pilot] [--iterations 20]

LunarLander-v3 PPO, 16 members x 20 iterations x 4,000 steps, 1 repeat, seed 100 (not a seed of the
final comparison), for ``rule=bandit`` with exploration 0.5 and 1.0 and ``rule=progress`` with its
defaults, against ``--schedule none`` on the same seed. Criterion: the population-mean alpha-0
evaluation return over iterations 15-19 (all members, not the top half: adaptive has no selection).
Each arm is a run folder under ``--out``; an arm whose folder is finished is read, not rerun, and an
unfinished one is resumed. Prints one line per arm and the arm with the highest criterion.
"""

from __future__ import annotations

import argparse
from pathlib import Path

ARMS = {
    "none": {"schedule": "none"},
    "bandit-0.5": {"schedule": "adaptive", "adaptive": {"rule": "bandit", "exploration": 0.5}},
    "bandit-1.0": {"schedule": "adaptive", "adaptive": {"rule": "bandit", "exploration": 1.0}},
    "progress": {"schedule": "adaptive", "adaptive": {"rule": "progress"}},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/adaptive-pilot")
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--steps", type=int, default=4000)
    args = ap.parse_args()

    from assistrl.driver.experiment import run
    from assistrl.run.folder import CHECKPOINT_FILE, CONFIG_FILE
    from assistrl.run.tables import read_results_table
    from assistrl.spec.config import ExperimentConfig

    last = args.iterations
    window = range(max(0, last - 5), last)
    scores = {}
    for name, spec in ARMS.items():
        folder = Path(args.out) / name
        cfg = ExperimentConfig.from_dict({"name": name, "env": "LunarLander-v3", "algo": "ppo",
                                          "population": args.population, "iterations": args.iterations,
                                          "steps_per_iteration": args.steps, "seed": 100, **spec})
        if (folder / CONFIG_FILE).is_file():
            if (folder / CHECKPOINT_FILE).is_file():
                run(None, folder, resume=True, progress=True)
        else:
            run(cfg, folder, progress=True)
        table = read_results_table(folder)
        table = table.astype({"iteration": int, "eval_return": float, "alpha": float})
        part = table[table.iteration.isin(window)]
        scores[name] = float(part.eval_return.mean())
        alphas = table.groupby("iteration").alpha.median()
        print(f"{name:<11s} population-mean eval return, iterations {window.start}-{window.stop - 1}: "
              f"{scores[name]:8.1f}   median alpha by iteration: "
              + " ".join(f"{a:.0e}" if a else "0" for a in alphas))
    best = max(scores, key=scores.get)
    print(f"highest: {best} ({scores[best]:.1f})")


if __name__ == "__main__":
    main()
