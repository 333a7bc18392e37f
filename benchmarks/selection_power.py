"""The evidence rule's power and false-copy rate, simulated with the package's own test and window.

    python benchmarks/selection_power.py [--trials 2000] [--seed 0] [--episodes 10 20 40] [--windows 1 2 3 4]
    python benchmarks/selection_power.py --drift docs/results/her-push-evidence/pbt

**Pairs.** One bottom-quantile member and the parent drawn for it, evaluated at alpha 0 from shared
starting states, ``--episodes`` episodes per member and iteration, over ``window`` iterations without a
copy; the test is :class:`assistrl.schedules.evidence.EvidenceWindow` ``.pooled`` then
:func:`assistrl.schedules.evidence.better_on`, as
:meth:`assistrl.schedules.pbt.PBT.step` calls them (level 0.05, the paired test). ``window = 1`` is the rule
without a window: the current iteration's test half alone. Two kinds of episode:

* **goal** (FetchPush-like): success is Bernoulli (the parent 0.45, the member 0.10; equal members both
  0.10). A successful episode ends at a distance uniform on [0.01, 0.05]; a failed one at the episode's
  starting distance, uniform on [0.06, 0.33] and shared by every member (the same starting state), plus
  normal noise of sd 0.04, at least 0.05. These are the quantiles of the failed and successful episodes
  of ``docs/results/her-push-evidence/pbt/episodes.csv`` (failed: 5% 0.066, median 0.184, 95% 0.32; sd
  between members of one starting state 0.039; successful: 0.013-0.048).
* **returns** (LunarLander-like): the return is the member's mean (the parent 160, the member 100;
  equal members both 100), plus a starting-state effect of sd 60 shared by every member, plus the
  episode's own noise of sd 80.

Each row prints, per ``eval_episodes`` and window, the episodes each side of the test compares
(``E - E // 2`` of the current iteration, ``E`` of each earlier one), the share of trials that copy
the better parent (power) and the share that copy an equal one (false copies).

**Population.** 16 equal members (goal, success 0.10; and returns) for 40 iterations under
:meth:`assistrl.schedules.pbt.PBT.step` itself (ranking on the first half, one drawn parent per bottom member,
copies restarting windows): the share of the bottom members' decisions that copied, which the rule
keeps below the level.

**Drift** (``--drift RUN``): how far a member's policy moves between two evaluations, from a run folder
of the evidence rule: for every member and pair of consecutive iterations with no copy into it between
them, the change in its mean evaluation success (or return), its variance against the variance that
sampling alone gives (``p(1-p)/n`` per side with ``p`` the pair's pooled mean, or the episodes' own
variance for returns). A ratio near 1 says the policy moves little per iteration against the noise of
its episodes, the bet the window makes.

Prints the tables; changes no file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from assistrl.schedules.evidence import Evidence, EvidenceWindow, better_on
from assistrl.schedules.pbt import PBT
from assistrl.schedules.pbt_config import PBTConfig

LEVEL = 0.05
GOAL = {"better": 0.45, "member": 0.10}
RETURNS = {"better": 160.0, "member": 100.0, "start_sd": 60.0, "noise_sd": 80.0}


def goal_episodes(rng: np.random.Generator, rates: list[float], n: int) -> Evidence:
    """One iteration's evaluation of members with success ``rates``, ``n`` shared starting states."""
    start = rng.uniform(0.06, 0.33, size=n)
    success = (rng.random((len(rates), n)) < np.asarray(rates)[:, None]).astype(float)
    failed = np.maximum(start[None, :] + rng.normal(0.0, 0.04, size=(len(rates), n)), 0.05)
    distance = np.where(success == 1, rng.uniform(0.01, 0.05, size=(len(rates), n)), failed)
    return Evidence(-distance, success, distance)


def return_episodes(rng: np.random.Generator, means: list[float], n: int) -> Evidence:
    """One iteration's evaluation of members with mean returns ``means``, ``n`` shared starting states."""
    start = rng.normal(0.0, RETURNS["start_sd"], size=n)
    noise = rng.normal(0.0, RETURNS["noise_sd"], size=(len(means), n))
    return Evidence(np.asarray(means)[:, None] + start[None, :] + noise)


def pair_rate(kind: str, better: bool, episodes: int, window: int, trials: int, rng: np.random.Generator) -> float:
    """The share of ``trials`` in which the parent (member 0) is copied into the member (member 1)."""
    if kind == "goal":
        rates = [GOAL["better"] if better else GOAL["member"], GOAL["member"]]
    else:
        means = [RETURNS["better"] if better else RETURNS["member"], RETURNS["member"]]
    copies = 0
    for _ in range(trials):
        w = EvidenceWindow(window)
        for it in range(window):
            w.add(it, goal_episodes(rng, rates, episodes) if kind == "goal" else return_episodes(rng, means, episodes))
        a, b = w.pooled(0, 1, window - 1, "paired")
        copies += better_on(a, b, LEVEL, "paired")[0]
    return copies / trials


def population_false_rate(kind: str, episodes: int, window: int, iterations: int, seed: int) -> tuple[float, int]:
    """``(share of copies, decisions)`` among 16 equal members under :meth:`PBT.step`."""
    rng = np.random.default_rng(seed)
    pbt = PBT({}, PBTConfig(selection="evidence", evidence_window=window, level=LEVEL), seed=seed)
    hp = pbt.initial(16)
    copies = decisions = 0
    for it in range(iterations):
        ev = (goal_episodes(rng, [GOAL["member"]] * 16, episodes) if kind == "goal"
              else return_episodes(rng, [RETURNS["member"]] * 16, episodes))
        for e in pbt.step([0.0] * 16, hp, evidence=ev, iteration=it):
            decisions += 1
            copies += e.copied
    return copies / max(decisions, 1), decisions


def drift(run: Path) -> None:
    """Print the drift table of the run folder ``run`` (see the module docstring)."""
    import pandas as pd

    ep = pd.read_csv(run / "episodes.csv")
    sel = pd.read_csv(run / "selection.csv") if (run / "selection.csv").is_file() else None
    copied = set()
    if sel is not None:
        for r in sel.itertuples():
            if r.decided in ("evidence", "failed"):
                copied.add((int(r.repeat), int(r.iteration), int(r.member)))
    goal = ep["success"].notna().any()
    col = "success" if goal else "return"
    g = ep.groupby(["repeat", "member", "iteration"])[col]
    mean, var, n = g.mean(), g.var(ddof=1), g.count()
    moves, noise = [], []
    for (rep, m, it), v in mean.items():
        nxt = (rep, m, it + 1)
        if nxt not in mean.index or (rep, it, m) in copied:
            continue
        moves.append(mean[nxt] - v)
        if goal:
            p = (v + mean[nxt]) / 2
            noise.append(p * (1 - p) / n[(rep, m, it)] + p * (1 - p) / n[nxt])
        else:
            noise.append(var[(rep, m, it)] / n[(rep, m, it)] + var[nxt] / n[nxt])
    moves_a, noise_a = np.asarray(moves), np.asarray(noise)
    observed, expected = float(np.mean(moves_a ** 2)), float(np.mean(noise_a))
    print(f"drift of {run} ({col}, {len(moves_a)} pairs of consecutive iterations without a copy):")
    print(f"  mean change {np.mean(moves_a):+.4f}, mean squared change {observed:.4f}, "
          f"sampling alone {expected:.4f}, ratio {observed / expected:.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, nargs="+", default=[10, 20, 40])
    ap.add_argument("--windows", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--iterations", type=int, default=40, help="iterations of the population part")
    ap.add_argument("--drift", type=Path, nargs="*", help="run folders to measure the drift of (then nothing else)")
    args = ap.parse_args(argv)
    if args.trials < 1 or any(e < 4 for e in args.episodes) or any(w < 1 for w in args.windows):
        ap.error("--trials must be >= 1, --episodes >= 4 each and --windows >= 1 each")
    if args.drift:
        for run in args.drift:
            if not (run / "episodes.csv").is_file():
                ap.error(f"--drift {run}: no episodes.csv there")
            drift(run)
        return 0
    rng = np.random.default_rng(args.seed)
    print(f"pairs: {args.trials} trials per cell, level {LEVEL}, the paired test "
          f"(goal: success {GOAL['better']} against {GOAL['member']}; returns: {RETURNS['better']:g} against "
          f"{RETURNS['member']:g})")
    print("| kind | eval_episodes | window | episodes tested per side | power | false copies |")
    print("| --- | --- | --- | --- | --- | --- |")
    for kind in ("goal", "returns"):
        for e in args.episodes:
            for w in args.windows:
                power = pair_rate(kind, True, e, w, args.trials, rng)
                false = pair_rate(kind, False, e, w, args.trials, rng)
                print(f"| {kind} | {e} | {w} | {e - e // 2 + (w - 1) * e} | {power:.3f} | {false:.3f} |", flush=True)
    print(f"\npopulation: 16 equal members, {args.iterations} iterations under PBT.step")
    print("| kind | eval_episodes | window | decisions | share copied |")
    print("| --- | --- | --- | --- | --- |")
    for kind in ("goal", "returns"):
        for e in args.episodes[:1]:
            for w in args.windows:
                share, n = population_false_rate(kind, e, w, args.iterations, args.seed)
                print(f"| {kind} | {e} | {w} | {n} | {share:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
