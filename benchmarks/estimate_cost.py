"""What a preset costs at the paper budget on this machine, from a short timed run of its own spec.

    python benchmarks/estimate_cost.py her-push [--iterations 2] [--variant pbt] [--shards 2]

Runs the first ``--iterations`` iterations of one variant of the preset at its paper budget (the same
spec: members, steps, evaluation; only ``iterations`` cut short, ``repeats`` 1) in a scratch folder,
and prints each iteration's wall time (from results.csv) and the estimate of the whole preset: the
mean time of the iterations after the first (the first one of an off-policy run collects its
``learning_starts`` steps without updates) x iterations x repeats, per variant and in all.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("preset", help="a preset name (assistrl reproduce --help lists them)")
    ap.add_argument("--iterations", type=int, default=2, help="iterations to time (>= 2; default 2)")
    ap.add_argument("--variant", default=None, help="the variant to time (default: the preset's first)")
    ap.add_argument("--shards", type=int, default=None, help="shard processes (assistrl train --shards)")
    args = ap.parse_args()
    if args.iterations < 2:
        ap.error(f"--iterations {args.iterations}: must be >= 2 (the first iteration is not counted)")

    import pandas as pd

    from assistrl.executors import ExecutorSpec
    from assistrl.experiment import run
    from assistrl.reproduce import preset_configs

    configs = preset_configs(args.preset, "paper")
    names = [c.name for c in configs]
    name = args.variant or names[0]
    if name not in names:
        ap.error(f"--variant {name!r}: {args.preset} has the variants {', '.join(names)}")
    cfg = next(c for c in configs if c.name == name)
    short = cfg.model_copy(update={"iterations": args.iterations, "repeats": 1})
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        out = run(short, Path(tmp) / "run", progress=False, tensorboard=False,
                  executor=ExecutorSpec(shards=args.shards))
        wall = time.perf_counter() - t
        per = pd.read_csv(out / "results.csv").groupby("iteration")["wall_time_s"].max().diff()
    times = per.iloc[1:].to_numpy()
    mean = float(times.mean())
    print(f"{args.preset} / {name}: {cfg.population} members x {cfg.steps_per_iteration} steps per iteration, "
          f"{cfg.algo}, {cfg.env}; shards {args.shards or 1}")
    print(f"timed {args.iterations} iterations in {wall:.0f} s; iterations after the first: "
          + ", ".join(f"{x:.1f} s" for x in times))
    total = 0.0
    for c in configs:
        est = mean * c.iterations * c.repeats
        total += est
        print(f"estimate, variant {c.name}: {c.iterations} iterations x {c.repeats} repeat(s) x {mean:.1f} s = "
              f"{est / 3600:.2f} h")
    print(f"estimate, the whole preset: {total / 3600:.2f} h (every variant taken to cost what {name} costs)")


if __name__ == "__main__":
    main()
