"""The same short DDPG run on the CPU and, where torch sees a GPU, on CUDA: speeds and differences.

    python benchmarks/device.py [--iterations 2] [--steps 1000] [--members 4] [--eval-episodes 10]

A run shaped like Figure 6's (DDPG with assistrl's defaults on sparse FetchReach-v4, alphas spread
over [0, 10] as PBT's range there): ``--members`` members, ``--iterations`` iterations of ``--steps``
environment steps per member (the first 1,000 steps of every member are random, ``learning_starts``),
each followed by an evaluation of ``--eval-episodes`` episodes without assist. Built once per device
with the same seed (``OffPolicyPopulation(..., device=...)``), so the two start from the same weights
and draw the same random numbers (drawn on CPU whatever the device, ``trainer/rng.py``).

Prints, per device, the training speed (environment steps of all members per second of
``train_iteration``'s wall time), the seconds spent training and evaluating, and each member's final
evaluation return; then, when both ran, the largest absolute difference between the two devices of
the members' final weights (every floating-point tensor of the population's state) and of their
evaluation returns. The devices round differently (other kernels, other summation orders), so the
weights differ by float rounding grown over the updates, and the returns may differ where a member's
actions do. On a machine without a GPU it prints the CPU line, says that CUDA was not measured, and
exits 0.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

ENV = "FetchReach-v4"


def run_on(device: str, args: argparse.Namespace) -> dict:
    """Train and evaluate the population on ``device``; its speed, timings, returns and final state."""
    from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation

    cfg = OffPolicyConfig(algo="ddpg", steps_per_iteration=args.steps)
    pop = OffPolicyPopulation(ENV, args.members, cfg, seed=args.seed, num_workers=args.workers,
                              eval_episodes=args.eval_episodes, device=device)
    try:
        pop.set_alphas(list(np.linspace(0.0, 10.0, args.members)))
        # the first call of each kernel on a GPU starts CUDA and cuBLAS: not part of the measured time
        pop.act(np.zeros((pop.P, 1, pop.obs_dim), dtype=np.float32))
        if pop.device.type == "cuda":
            torch.cuda.synchronize(pop.device)
        train_s = eval_s = 0.0
        for _ in range(args.iterations):
            t = time.perf_counter()
            pop.train_iteration()
            train_s += time.perf_counter() - t
            t = time.perf_counter()
            ev = pop.evaluate()
            eval_s += time.perf_counter() - t
        state = pop.state_dict()
        return {"device": str(pop.device), "steps_per_s": int(pop.env_steps.sum()) / train_s, "train_s": train_s,
                "eval_s": eval_s, "returns": ev.mean_return, "tensors": state["tensors"]}
    finally:
        pop.close()


def largest_weight_difference(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    """The largest ``|a - b|`` over every floating-point tensor of two population states."""
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a if a[k].is_floating_point())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--steps", type=int, default=1000, help="environment steps per member per iteration")
    ap.add_argument("--members", type=int, default=4)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--workers", type=int, default=0, help="environment worker processes (0: in this process)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"DDPG on {ENV}: {args.members} members, {args.iterations} iteration(s) x {args.steps:,} steps per member, "
          f"{args.eval_episodes} evaluation episodes; torch {torch.__version__}, {torch.get_num_threads()} CPU "
          "thread(s) (training and evaluation run torch on 1)")
    print(f"{'device':<8} {'steps/s':>9} {'train s':>8} {'eval s':>7}  final evaluation return per member")
    results = [run_on("cpu", args)]
    if torch.cuda.is_available():
        results.append(run_on("cuda", args))
    for r in results:
        returns = " ".join(f"{x:7.2f}" for x in r["returns"])
        print(f"{r['device']:<8} {r['steps_per_s']:9.0f} {r['train_s']:8.1f} {r['eval_s']:7.1f}  {returns}")
    if len(results) == 1:
        print("cuda     not measured: no GPU here (torch.cuda.is_available() is False)")
        return
    cpu, gpu = results
    print(f"cuda / cpu speed: {gpu['steps_per_s'] / cpu['steps_per_s']:.2f}x")
    print(f"largest |cpu - cuda|: final weights {largest_weight_difference(cpu['tensors'], gpu['tensors']):.3g}, "
          f"evaluation returns {float(np.max(np.abs(cpu['returns'] - gpu['returns']))):.3g}")


if __name__ == "__main__":
    main()
