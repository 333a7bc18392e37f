"""PB2 over the assist level alpha: LunarLander-v3 with PPO, on Ray Tune, through ``assistrl.tune``.

Every Tune trial trains one PPO member; Ray Tune's PB2 (population based bandits) chooses each
trial's alpha and, every ``--interval`` iterations, replaces the worst quarter of the trials by
copies of the best quarter with new alphas from its Gaussian-process model. Trials are ranked by
``eval_return``, the evaluation without assist. PB2 models ``log10_alpha`` on ``[-4, 0]`` (alpha from
1e-4 to 1: on alpha's own linear scale its model would hardly ever try the small values).

    pip install 'assistrl[ray]' scikit-learn      # Ray Tune's PB2 needs scikit-learn
    python examples/tune_pb2.py --tiny             # 4 trials x 4 tiny iterations: a check that it runs
    python examples/tune_pb2.py                    # 8 trials x 60 iterations of 4,000 steps each

It prints each trial's final alpha and evaluation return, then re-evaluates the best trial from its
checkpoint. Tune's own files (results, checkpoints) go to ``--out`` (default ``runs/tune_pb2``).
These are Tune's semantics (see ``assistrl.tune``); ``assistrl train`` runs assistrl's own PBT.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

#: the base spec of one member: LunarLander-v3 PPO at the paper's budget (as ``assistrl train``)
FULL = dict(env="LunarLander-v3", algo="ppo", iterations=60, steps_per_iteration=4000, eval_episodes=10)
#: a tiny budget: seconds per iteration
TINY = dict(env="LunarLander-v3", algo="ppo", iterations=4, steps_per_iteration=256, eval_episodes=2, num_workers=0,
            env_kwargs={"max_episode_steps": 200}, ppo={"num_envs": 4, "num_minibatches": 4, "update_epochs": 2})
LOG10_LOW, LOG10_HIGH = -4.0, 0.0


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tiny", action="store_true", help="a tiny budget (4 trials x 4 iterations of 256 steps)")
    p.add_argument("--trials", type=int, default=None, help="number of trials (default 8, --tiny 4)")
    p.add_argument("--interval", type=int, default=1, help="iterations between PB2's perturbations (default 1)")
    p.add_argument("--cpus-per-trial", type=float, default=None,
                   help="CPUs each trial reserves (default 1; --tiny: all trials at once)")
    p.add_argument("--seed", type=int, default=0, help="the members' seed (default 0)")
    p.add_argument("--out", default="runs/tune_pb2", help="Tune's storage folder (default runs/tune_pb2)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> dict:
    """Run the example; returns ``{"best": {...}, "trials": [...]}`` (the numbers it prints)."""
    args = parse_args(argv)
    try:
        import ray
        from ray import tune
    except ImportError:
        sys.exit("this example needs Ray Tune: pip install 'assistrl[ray]'")
    try:
        import sklearn  # noqa: F401
    except ImportError:
        sys.exit("Ray Tune's PB2 needs scikit-learn, which is not installed: pip install scikit-learn")
    from ray.tune.schedulers.pb2 import PB2

    import assistrl.tune as at

    base = {**(TINY if args.tiny else FULL), "seed": args.seed}
    trials = args.trials or (4 if args.tiny else 8)
    cpus = args.cpus_per_trial or (2.0 / trials if args.tiny else 1.0)
    trainable = tune.with_resources(at.make_trainable(base), {"cpu": cpus})  # refuses a bad spec here

    pb2 = PB2(time_attr="training_iteration", perturbation_interval=args.interval,
              hyperparam_bounds={"log10_alpha": [LOG10_LOW, LOG10_HIGH]})
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2 if args.tiny else None, include_dashboard=False, log_to_driver=False)
    try:
        tuner = tune.Tuner(
            trainable,
            param_space={"log10_alpha": tune.uniform(LOG10_LOW, LOG10_HIGH)},
            tune_config=tune.TuneConfig(metric="eval_return", mode="max", scheduler=pb2, num_samples=trials,
                                        reuse_actors=True),  # an exploit restarts a trial: keep its process
            run_config=tune.RunConfig(storage_path=str(Path(args.out).resolve()), name="lunarlander_pb2",
                                      verbose=1 if not args.tiny else 0,
                                      checkpoint_config=tune.CheckpointConfig(num_to_keep=4)),
        )
        grid = tuner.fit()
        if grid.errors:
            sys.exit(f"{len(grid.errors)} trial(s) failed: {grid.errors[0]}")
        # a trial that PB2 exploited after its last report ends as a copy of its parent: its Result (metrics,
        # config, checkpoint) is then the parent's, whose member id it shows
        rows = [{"trial": k, "member": int(r.metrics["member"]), "alpha": float(r.metrics["alpha"]),
                 "eval_return": float(r.metrics["eval_return"]), "iteration": int(r.metrics["iteration"])}
                for k, r in enumerate(grid)]
        print(f"{'trial':>5} {'final alpha':>12} {'eval_return':>12}")
        for row in rows:
            copy = f"  (a copy of trial {row['member']})" if row["member"] != row["trial"] else ""
            print(f"{row['trial']:>5} {row['alpha']:>12.3g} {row['eval_return']:>12.1f}{copy}")
        best = grid.get_best_result(metric="eval_return", mode="max", scope="last")
        pop = at.load_population(best.checkpoint)
        try:
            episodes = max(10, base["eval_episodes"])
            again = float(pop.evaluate(episodes=episodes, seed_key=10**6).mean_return[0])
        finally:
            pop.close()
        summary = {"member": int(best.metrics["member"]), "alpha": float(best.metrics["alpha"]),
                   "eval_return": float(best.metrics["eval_return"]), "reevaluated": again,
                   "checkpoint": best.checkpoint.path}
        print(f"best: member {summary['member']}, alpha {summary['alpha']:.3g}, eval_return "
              f"{summary['eval_return']:.1f}; from its checkpoint, {episodes} new episodes without assist: "
              f"{again:.1f}\n      checkpoint: {summary['checkpoint']}")
        assert all(math.isfinite(row["eval_return"]) for row in rows)
        return {"best": summary, "trials": rows}
    finally:
        if started:
            ray.shutdown()


if __name__ == "__main__":
    main()
