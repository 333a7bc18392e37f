"""What presets cost at their paper budget on this machine, before they run, beside what their committed runs took.

    python benchmarks/estimate_cost.py PRESET [PRESET ...] | all  [--precision fp32 bf16] [--shards 2]
                                       [--results docs/results] [--markdown] [--full-iterations N]

For each variant of each preset: the estimate of ``assistrl.driver.costs.estimate`` (the variant's own spec at
its paper budget, timed on a cut of about 5% of an iteration's steps after an untimed cut, scaled to
every iteration and repeat; a jump-start guide's hidden steps run and are timed as they are), once per
``--precision`` for an algorithm that has one (DDPG, TD3; PPO runs in fp32 only), and the time its
committed run took (``train_time_s`` of ``RESULTS/<figure>/figure.json``; a variant reused from another
figure is marked so and not timed again). A variant whose spec is the same as one already estimated in
this call is not timed again either.

``--full-iterations N`` times N whole iterations of the paper budget instead of the cut (the first one
not counted: it fills an off-policy replay with random steps), as a check of the cut's estimate: minutes
per variant. ``--markdown`` prints the table docs/performance.md keeps. Run it on an otherwise idle
machine: the estimate of a loaded machine is the time under that load.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def committed(results: Path, figure: str, variant: str) -> tuple[float | None, str]:
    """(train_time_s of the committed variant, a note: "reused from X" or "")."""
    meta = results / figure / "figure.json"
    if not meta.is_file():
        return None, ""
    info = json.loads(meta.read_text()).get("variants", {}).get(variant, {})
    t = info.get("train_time_s")
    note = f"reused from {info['reused_from']}" if info.get("reused_from") else ""
    return (float(t) if t is not None else None), note


def full_estimate(cfg, iterations: int, shards: int | None) -> float:
    """Seconds of the whole variant from ``iterations`` whole iterations timed (the first not counted)."""
    import pandas as pd

    from assistrl.driver.experiment import run
    from assistrl.executors import ExecutorSpec

    short = cfg.model_copy(update={"iterations": iterations, "repeats": 1})
    with tempfile.TemporaryDirectory() as tmp:
        out = run(short, Path(tmp) / "run", progress=False, tensorboard=False, executor=ExecutorSpec(shards=shards))
        per = pd.read_csv(out / "results.csv").groupby("iteration")["wall_time_s"].max().diff()
    return float(per.iloc[1:].mean()) * cfg.iterations * cfg.repeats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("presets", nargs="+", help="preset names, or all (assistrl reproduce --help lists them)")
    ap.add_argument("--precision", nargs="+", default=["fp32"], choices=["fp32", "bf16"])
    ap.add_argument("--shards", type=int, default=None, help="shard processes (default: one per core, as a run)")
    ap.add_argument("--results", default="docs/results", help="the committed figures (default docs/results)")
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    ap.add_argument("--full-iterations", type=int, default=None, help="time whole iterations instead (>= 2)")
    args = ap.parse_args()
    if args.full_iterations is not None and args.full_iterations < 2:
        ap.error(f"--full-iterations {args.full_iterations}: must be >= 2 (the first iteration is not counted)")
    if args.shards is not None and args.shards < 1:
        ap.error(f"--shards {args.shards}: must be >= 1")

    from assistrl.driver.costs import estimate
    from assistrl.executors import ExecutorSpec
    from assistrl.reproduce import _spec_key, available_presets, preset_configs
    from assistrl.trainer.device import check_precision

    presets = available_presets() if args.presets == ["all"] else args.presets
    known = set(available_presets())
    unknown = [p for p in presets if p not in known and not p.endswith(".toml")]
    if unknown:
        ap.error(f"unknown preset(s) {', '.join(unknown)}; the presets are {', '.join(sorted(known))}")
    if "bf16" in args.precision:
        try:
            check_precision("bf16", "cpu")
        except ValueError as exc:
            ap.exit(2, f"estimate_cost.py: {exc} (use --precision fp32)\n")
    executor = ExecutorSpec(shards=args.shards)
    seen: dict[tuple[str, str], tuple[float, str]] = {}
    rows = []
    for preset in presets:
        for cfg in preset_configs(preset, "paper"):
            t_comm, note = committed(Path(args.results), str(cfg.figure), str(cfg.name))
            cells = {}
            for precision in args.precision:
                table = cfg.algo_config()
                if not hasattr(table, "precision"):
                    if precision != "fp32":
                        continue
                    spec = cfg
                else:
                    d = cfg.to_dict()
                    d[cfg.algo] = {**d[cfg.algo], "precision": precision}
                    spec = type(cfg).from_dict(d)
                key = (_spec_key(spec), precision)
                if key in seen:
                    cells[precision] = seen[key]
                    continue
                t = time.perf_counter()
                if args.full_iterations:
                    secs = full_estimate(spec, args.full_iterations, args.shards)
                else:
                    secs = estimate(spec, executor).seconds
                seen[key] = (secs, f"{time.perf_counter() - t:.0f} s to time")
                cells[precision] = seen[key]
            rows.append((preset, cfg.name, cfg.algo, cfg.env, cells, t_comm, note))
            line = ", ".join(f"{p} {s / 3600:.2f} h" for p, (s, _) in cells.items())
            comm = f"{t_comm / 3600:.2f} h" if t_comm is not None else "not run"
            print(f"{preset} / {cfg.name} ({cfg.algo}, {cfg.env}): estimate {line}; committed {comm}"
                  + (f" ({note})" if note else ""), flush=True)
    if args.markdown:
        head = " | ".join(f"estimate {p}" for p in args.precision)
        print(f"\n| preset | variant | algorithm, task | {head} | committed run |")
        print("| --- | --- | --- | " + " | ".join("---" for _ in args.precision) + " | --- |")
        for preset, name, algo, env, cells, t_comm, note in rows:
            est = " | ".join(f"{cells[p][0] / 3600:.2f} h" if p in cells else "" for p in args.precision)
            comm = f"{t_comm / 3600:.2f} h" if t_comm is not None else "not run"
            comm += f" ({note})" if note else ""
            print(f"| `{preset}` | {name} | {algo}, {env} | {est} | {comm} |")


if __name__ == "__main__":
    main()
