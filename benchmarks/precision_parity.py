"""Learning parity of the off-policy update in bf16 against fp32: the same spec, the same seeds, both precisions.

    python benchmarks/precision_parity.py [--task reach-ddpg reach-td3 push-td3] [--seeds 8]
                                          [--iterations N] [--last 3] [--shards 2] [--out DIR]

Each task is a committed preset's no-assist variant (alpha 0 throughout, no PBT, so that its members are
independent runs: the seeds), cut to ``--iterations`` (default: the task's own below) with ``population``
set to ``--seeds``, and trained once with ``precision = "fp32"`` and once with ``"bf16"``:

* ``reach-ddpg``: her-reach's no-assist (FetchReach-v4, DDPG + HER, 400-300, batch 256), 12 iterations of
  1,000 steps (its committed run's success leaves 0 at iteration 6 and passes 0.8 at 9);
* ``reach-td3``: the same with ``algo = "td3"``;
* ``push-td3``: her-push's no-assist (FetchPush-v4, TD3 + HER, observation normalisation), 30 iterations
  (its committed run's members reach 0.1-0.3 success between iterations 9 and 45, so the return, the
  steps at the goal, is printed beside).

A seed is the same member in both runs: the same initial weights, exploration and replay samples, so a
difference is the precision's. Each seed's final is its mean evaluation success (alpha 0, deterministic)
over the last ``--last`` iterations; printed per task and precision: every seed's final, their mean and
a 95% t-interval, and the paired difference bf16 - fp32 with its 95% interval. The decision rule (stated before
any run): bf16 may become the default of the off-policy
presets only if no task's bf16 mean falls outside that task's fp32 interval. The wall time of each run is
printed too, but it is not a speed measurement (``benchmarks/offpolicy_speed.py`` is); say when it ran
under load.

bf16 is refused on a CPU without bf16 instructions (``trainer/device.py``), and so is this benchmark.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

#: task -> (preset, variant, algorithm, default iterations)
TASKS = {
    "reach-ddpg": ("her-reach", "no-assist", "ddpg", 12),
    "reach-td3": ("her-reach", "no-assist", "td3", 12),
    "push-td3": ("her-push", "no-assist", "td3", 30),
}


def interval(x: np.ndarray) -> tuple[float, float]:
    """The mean of ``x`` and the half-width of its 95% t-interval (0 for a single value)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    if len(x) < 2:
        return float(x.mean()), 0.0
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    return float(x.mean()), float(half)


def spec_for(task: str, precision: str, seeds: int, iterations: int):
    from assistrl.reproduce import preset_configs

    preset, variant, algo, _ = TASKS[task]
    cfg = next(c for c in preset_configs(preset, "paper") if c.name == variant)
    d = cfg.to_dict()
    table = dict(d.pop(cfg.algo))
    table["precision"] = precision
    if algo != cfg.algo:
        table["algo"] = algo
    d.update(algo=algo, population=seeds, iterations=iterations, repeats=1, name=f"{task}-{precision}")
    d[algo] = {k: v for k, v in table.items() if k != "algo"}
    from assistrl.spec.config import ExperimentConfig

    return ExperimentConfig.from_dict(d)


def finals(run_dir: Path, last: int) -> tuple[np.ndarray, np.ndarray]:
    """Each member's mean evaluation success and return over the last ``last`` iterations."""
    import pandas as pd

    df = pd.read_csv(run_dir / "results.csv")
    tail = df[df["iteration"] > df["iteration"].max() - last]
    g = tail.groupby("member")
    return g["eval_success"].mean().to_numpy(), g["eval_return"].mean().to_numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument("--seeds", type=int, default=8, help="members, i.e. seeds (>= 2; default 8)")
    ap.add_argument("--iterations", type=int, default=None, help="iterations of 1,000 steps (default: the task's)")
    ap.add_argument("--last", type=int, default=3, help="iterations the final is averaged over (default 3)")
    ap.add_argument("--shards", type=int, default=None, help="shard processes (assistrl train --shards)")
    ap.add_argument("--out", default=None, help="keep the run folders here (default: a temporary folder)")
    args = ap.parse_args()
    if args.seeds < 2:
        ap.error(f"--seeds {args.seeds}: must be >= 2 (an interval needs two seeds)")
    if args.iterations is not None and args.iterations < 1:
        ap.error(f"--iterations {args.iterations}: must be >= 1")
    if args.last < 1:
        ap.error(f"--last {args.last}: must be >= 1")

    from assistrl.driver.experiment import run
    from assistrl.executors import ExecutorSpec
    from assistrl.trainer.device import check_precision

    try:
        check_precision("bf16", "cpu")
    except ValueError as exc:
        ap.exit(2, f"precision_parity.py: {exc}\n")
    tmp = tempfile.TemporaryDirectory() if args.out is None else None
    root = Path(tmp.name if tmp is not None else args.out)
    decisions = []
    try:
        for task in args.task:
            iterations = args.iterations or TASKS[task][3]
            last = min(args.last, iterations)
            res = {}
            for precision in ("fp32", "bf16"):
                cfg = spec_for(task, precision, args.seeds, iterations)
                out = root / f"{task}-{precision}"
                t = time.perf_counter()
                resume = (out / "checkpoint.pt").exists()
                if not (out / "results.csv").exists() or resume:
                    run(None if resume else cfg, out, resume=resume, progress=False, tensorboard=False,
                        executor=ExecutorSpec(shards=args.shards))
                res[precision] = (*finals(out, last), time.perf_counter() - t)
            preset, variant, algo, _ = TASKS[task]
            print(f"\n{task}: {preset}'s {variant} spec as {algo}, {args.seeds} seeds x {iterations} iterations; "
                  f"final = eval success, mean of the last {last} iterations")
            for precision, (succ, ret, wall) in res.items():
                m, h = interval(succ)
                rm, rh = interval(ret)
                print(f"  {precision}: success {m:.3f} +- {h:.3f} (95%), return {rm:.2f} +- {rh:.2f}; seeds "
                      + " ".join(f"{v:.2f}" for v in succ) + f"; {wall:.0f} s")
            d, dh = interval(res["bf16"][0] - res["fp32"][0])
            m32, h32 = interval(res["fp32"][0])
            m16 = float(res["bf16"][0].mean())
            inside = m32 - h32 - 1e-12 <= m16 <= m32 + h32 + 1e-12
            decisions.append((task, inside))
            print(f"  paired bf16 - fp32: {d:+.3f} +- {dh:.3f} (95%); bf16's mean {m16:.3f} is "
                  f"{'inside' if inside else 'OUTSIDE'} fp32's interval [{m32 - h32:.3f}, {m32 + h32:.3f}]")
    finally:
        if tmp is not None:
            tmp.cleanup()
    ok = all(inside for _, inside in decisions)
    print("\ndecision: " + ("bf16 holds parity on every task run" if ok else
                            "bf16 falls outside fp32's interval on " + ", ".join(t for t, i in decisions if not i)))


if __name__ == "__main__":
    main()
