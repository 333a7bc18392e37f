"""The PPO update on 1 torch thread against 2 (or more), side by side in one run, and whether they agree.

    python benchmarks/update_threads.py [--population 16] [--threads 1 2] [--rounds 3]

During the PPO update the environment workers sit idle, so the update could use every core. This
measures what that would buy: one rollout of a ``P``-member LunarLander-v3 population (the paper's
4,000 steps per member), then the same update (10 epochs x 32 minibatches, from the same weights,
optimiser state and random streams) once per ``--threads`` count, alternating over ``--rounds``
rounds so that drift in the machine's speed hits every count alike. Prints each count's median time,
its ratio to the first count, and whether the updated weights are bit-for-bit those of the first
count (a member's numbers must not depend on where it runs; see ``trainer/base.py:torch_threads``).
Run it on an idle machine: nothing else may be running.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    if args.population < 1 or args.rounds < 1 or min(args.threads) < 1:
        ap.error(f"--population {args.population}, --rounds {args.rounds}, --threads {args.threads}: "
                 "every value must be an integer >= 1")

    from assistrl.trainer import PPOConfig, PPOPopulation
    from assistrl.trainer.base import torch_threads

    P = args.population
    pop = PPOPopulation("LunarLander-v3", P, PPOConfig(), seed=0, num_workers=0)
    pop.set_alphas([0.0] * P)
    pop.venv.reset(list(range(P * pop.N)))
    with torch_threads(1):
        rollout = pop.collect_rollout(pop.venv.bufs["obs"])
    start = copy.deepcopy(pop.state_dict())
    start["envs"] = None  # the update touches weights, optimiser and random streams only
    times: dict[int, list[float]] = {n: [] for n in args.threads}
    weights: dict[int, list] = {}
    for _ in range(args.rounds):
        for n in args.threads:
            pop.load_state_dict(copy.deepcopy(start))
            with torch_threads(n):
                t = time.perf_counter()
                pop.update(rollout)
                times[n].append(time.perf_counter() - t)
            weights[n] = [p.detach().clone() for p in pop.params]
    pop.close()
    ref = args.threads[0]
    base = statistics.median(times[ref])
    for n in args.threads:
        med = statistics.median(times[n])
        same = all(bool((a == b).all()) for a, b in zip(weights[ref], weights[n]))
        print(f"{n} thread(s): update {med:6.2f} s (median of {args.rounds}; all: "
              f"{', '.join(f'{x:.2f}' for x in times[n])})   speed-up vs {ref}: {base / med:4.2f}x   "
              f"weights identical to {ref} thread(s): {same}")


if __name__ == "__main__":
    main()
