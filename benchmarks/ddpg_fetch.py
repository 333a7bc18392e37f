"""DDPG on sparse FetchReach-v4 with a fixed alpha, with and without hindsight experience replay.

    python benchmarks/ddpg_fetch.py [--iterations 20] [--alpha 3]

Two populations of 4 DDPG members (1,000 environment steps per member per iteration): members 0-1
train without assist, members 2-3 with a constant ``alpha``; one population learns from plain replay,
the other with HER ("future", k = 4) — the combination the paper proposes as future work. Prints,
per iteration, every group's evaluation success rate (10 episodes without assist).
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--alpha", type=float, default=3.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    pops = {}
    for her in (False, True):
        cfg = OffPolicyConfig(algo="ddpg", her=her, normalize_obs=True)
        pop = OffPolicyPopulation("FetchReach-v4", 4, cfg, seed=7, num_workers=args.workers, eval_episodes=10)
        pop.set_alphas([0.0, 0.0, args.alpha, args.alpha])
        pops[her] = pop
    print("FetchReach-v4 (sparse), DDPG, eval success without assist (mean of 2 members x 10 episodes)")
    print(f"{'iter':>4} {'alpha 0':>9} {f'alpha {args.alpha:g}':>10} {'HER a 0':>9} {f'HER a {args.alpha:g}':>10}")
    for i in range(args.iterations):
        cells = []
        for her in (False, True):
            pops[her].train_iteration()
            s = pops[her].evaluate().success
            cells += [np.mean(s[:2]), np.mean(s[2:])]
        print(f"{i:4d} " + " ".join(f"{c:9.2f} " for c in cells), flush=True)
    for p in pops.values():
        p.close()


if __name__ == "__main__":
    main()
