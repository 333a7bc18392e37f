"""How often PBT's evidence rule copies a parent that is no better than the member (the false-copy rate).

    python benchmarks/selection_null.py [--populations 500] [--members 16] [--episodes 10] [--level 0.05]

Draws populations of equal members (every member's episode return = a starting-state effect shared by
all members + noise of its own), runs one exploit step of ``pbt.selection = "evidence"`` on each, and
prints the share of the bottom-quantile decisions that copied. Beside it, the same test applied the
naive way: the members ranked and tested on the same episodes. The rule's rate should be near the
level; the naive one shows why the rule ranks on half of the episodes and tests on the other half
(docs/training.md, "Selection on evidence"). Changes no file.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--populations", type=int, default=500, help="populations drawn (default 500)")
    ap.add_argument("--members", type=int, default=16, help="members per population (default 16)")
    ap.add_argument("--episodes", type=int, default=10, help="evaluation episodes per member (default 10)")
    ap.add_argument("--level", type=float, default=0.05, help="the test's level (default 0.05)")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()

    from assistrl.schedules.evidence import TESTS, Evidence
    from assistrl.schedules.pbt import PBT
    from assistrl.schedules.pbt_config import PBTConfig, paper_alpha_space

    rng = np.random.default_rng(args.seed)
    P, E = args.members, args.episodes
    q = PBTConfig().quantile_size(P)
    hp = [{"alpha": 0.01} for _ in range(P)]
    for test in TESTS:
        pbt = PBT(paper_alpha_space()[0], PBTConfig(selection="evidence", level=args.level, test=test), seed=0)
        rule = naive = decisions = 0
        for _ in range(args.populations):
            returns = rng.normal(0.0, 50.0, E)[None] + rng.normal(0.0, 30.0, (P, E))
            out = pbt.step(list(returns.mean(1)), hp, evidence=Evidence(returns))
            rule += sum(e.copied for e in out)
            decisions += len(out)
            order = np.argsort(-returns.mean(1))
            for m in order[-q:]:
                parent = order[:q][rng.integers(q)]
                naive += TESTS[test](returns[parent], returns[m]) < args.level
        print(f"{test:>6}: {P} equal members x {E} episodes, {args.populations} populations, {decisions} decisions "
              f"at level {args.level:g}: the rule copies {rule / decisions:.3f}; ranking and testing on the same "
              f"episodes would copy {naive / decisions:.3f}")


if __name__ == "__main__":
    main()
