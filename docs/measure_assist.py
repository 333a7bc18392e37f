"""What alpha does to each built-in environment, measured: prints the tables of docs/assist.md.

    python docs/measure_assist.py

LunarLander-v3: mean return (and landings) of a do-nothing policy and of Gymnasium's built-in
heuristic pilot over 10 seeds, for each reading of Eq. 4-5 in READINGS (the assist's ``mode`` and
``clamp_compensation``), then how many of those steps left LunarLander's declared observation space
(what Gymnasium's environment checker warns about). FetchReach-v4 (sparse): success rate of random
actions over 20 episodes (success at the episode's last step, and at any step). FetchPush-v4 (sparse),
each reading: success of a zero policy over 20 seeds and the stage the waypoint assist ended in.
FetchPickAndPlace-v4 (sparse): success of a zero policy and of random actions over 20 seeds, with the
goals in the air (half of FetchPickAndPlace's goals, up to 0.45 m above the table) counted apart, and
the stage the assist ended in. MountainCar-v0 and MountainCarContinuous-v0: how often a car that never
pushes reaches the flag, over 20 seeds.

    python docs/measure_assist.py --only push mountaincar     # just those tables

Guide modes (``--only guide``): FetchPush-v4 and FetchPickAndPlace-v4 (sparse), success at the last of
50 steps over 20 seeds, by alpha (the guide's share: 0, 0.5, 0.8, 0.9, 0.95, 1) under ``mode="jumpstart"``
and ``mode="blend"``, beside the additive reading (``mode="waypoint"`` at alpha 0, 1, 5, 20), for five
policies: zero actions, uniform random actions, random signs (+-1 per dimension, every step), and a
biased policy that applies one random direction for the whole episode, scaled so that its largest
component is m = 0.3 or 1. Then the guide alone (alpha 1, zero actions) over 100 seeds at gains 5, 6, 8
and 10, the measurement behind the gain the guides use (``guide_gain``, 10).

When the guide solves the task (``--only solve``): FetchPush-v4 and FetchPickAndPlace-v4, the guide alone for
the whole episode (``mode="jumpstart"`` at alpha 1, zero actions) over seeds 0-99: the first step (1-based,
the number of steps taken) at which ``info["is_success"]`` holds, its percentiles over the solved episodes,
the share of episodes first solved by steps 10, 15, ..., 40, the share solved at those steps (the state a
hand-over there gives the learner) and the share solved at the last of the 50 steps.
"""

from __future__ import annotations

import argparse

import numpy as np
from gymnasium.envs.box2d.lunar_lander import heuristic

import assistrl

ALPHAS = [0.0, 1e-4, 1e-3, 1e-2, 0.1, 0.3, 1.0]

#: the readings of Eq. 4-5 measured: (label, mode, clamp_compensation)
READINGS = [
    ("(i) transient, clamp compensation (default)", "transient", True),
    ("(ii) transient, no clamp compensation", "transient", False),
    ("(iii) impulse (clamp compensation)", "impulse", True),
    ("impulse, no clamp compensation", "impulse", False),
]


def lander(alpha: float, mode: str, pilot: str, seeds=range(10), clamp_compensation: bool = True,
           outside: list | None = None) -> tuple[float, int, float]:
    """(mean return, landings, mean episode length); appends to ``outside`` the observations that left
    the observation space."""
    rets, landed, lengths = [], 0, []
    for seed in seeds:
        env = assistrl.make("LunarLander-v3", alpha=alpha, mode=mode, clamp_compensation=clamp_compensation)
        obs, _ = env.reset(seed=seed)
        total, t = 0.0, 0
        while True:
            action = 0 if pilot == "do-nothing" else heuristic(env.unwrapped, obs)
            obs, r, term, trunc, _ = env.step(action)
            if outside is not None and not env.observation_space.contains(obs):
                outside.append(obs)
            total += r
            t += 1
            if term or trunc:
                landed += bool(term and r == 100)
                break
        rets.append(total)
        lengths.append(t)
    return float(np.mean(rets)), landed, float(np.mean(lengths))


def fetch(alpha: float, episodes: int = 20) -> tuple[float, float]:
    env = assistrl.make("FetchReach-v4", alpha=alpha)
    env.action_space.seed(0)
    final = anytime = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        hit = False
        for _ in range(50):
            _, _, _, _, info = env.step(env.action_space.sample())
            hit |= info["is_success"] > 0
        final += info["is_success"] > 0
        anytime += hit
    return final / episodes, anytime / episodes


PUSH_ALPHAS = [0.0, 1.0, 3.0, 5.0, 10.0, 15.0, 20.0]
PICK_ALPHAS = [0.0, 1.0, 3.0, 5.0, 10.0, 15.0, 20.0]
CAR_ALPHAS = [0.0, 0.01, 0.1, 0.2, 0.25, 0.3, 0.5, 1.0]


def push(alpha: float, mode: str, seeds=range(20)) -> tuple[float, np.ndarray]:
    """Success rate of a zero policy on FetchPush-v4 at the end of its 50 steps, and the count of
    episodes that ended in each waypoint stage."""
    success, stages = 0, np.zeros(4, int)
    for seed in seeds:
        env = assistrl.make("FetchPush-v4", alpha=alpha, mode=mode)
        env.reset(seed=seed)
        zero = np.zeros(env.action_space.shape, env.action_space.dtype)
        while True:
            _, _, term, trunc, info = env.step(zero)
            if term or trunc:
                break
        success += info["is_success"] > 0
        stages[info["stage"]] += 1
    return success / len(seeds), stages


def pick(alpha: float, policy: str, seeds=range(20)) -> tuple[int, int, int, int, np.ndarray]:
    """A zero policy's (``policy="zero"``) or random actions' (``"random"``, the action space seeded with
    the episode's seed) episodes on FetchPickAndPlace-v4: (successes at the end of the 50 steps, episodes,
    successes with the goal in the air, episodes with the goal in the air, count of episodes that ended in
    each stage). A goal is in the air when it is above the block's height on the table."""
    success = air = air_success = 0
    stages = np.zeros(4, int)
    for seed in seeds:
        env = assistrl.make("FetchPickAndPlace-v4", alpha=alpha)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        in_air = bool(obs["desired_goal"][2] > env.unwrapped.height_offset)
        zero = np.zeros(env.action_space.shape, env.action_space.dtype)
        while True:
            action = zero if policy == "zero" else env.action_space.sample()
            _, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        hit = bool(info["is_success"] > 0)
        success += hit
        air += in_air
        air_success += hit and in_air
        stages[info["stage"]] += 1
    return success, len(seeds), air_success, air, stages


def mountain_car(alpha: float, env_id: str, seeds=range(20)) -> tuple[float, float]:
    """How often a car that never pushes reaches the flag, and the mean episode length."""
    reached, lengths = 0, []
    for seed in seeds:
        env = assistrl.make(env_id, alpha=alpha)
        env.reset(seed=seed)
        idle = 1 if env_id == "MountainCar-v0" else np.zeros(1, np.float32)
        t = 0
        while True:
            _, _, term, trunc, _ = env.step(idle)
            t += 1
            if term or trunc:
                break
        reached += bool(term)
        lengths.append(t)
    return reached / len(seeds), float(np.mean(lengths))


def push_tables() -> None:
    print("| FetchPush-v4, zero policy, 20 seeds | " + " | ".join(f"alpha {a:g}" for a in PUSH_ALPHAS) + " |")
    print("| --- | " + " | ".join("---" for _ in PUSH_ALPHAS) + " |")
    for mode in ("waypoint", "force"):
        res = [push(a, mode) for a in PUSH_ALPHAS]
        print(f"| `mode=\"{mode}\"`: success | " + " | ".join(f"{f:.2f}" for f, _ in res) + " |")
        if mode == "waypoint":
            print("| final stage (lift/over/down/push) | " + " | ".join("/".join(map(str, st)) for _, st in res) + " |")


def pick_tables() -> None:
    print("| FetchPickAndPlace-v4, 20 seeds | " + " | ".join(f"alpha {a:g}" for a in PICK_ALPHAS) + " |")
    print("| --- | " + " | ".join("---" for _ in PICK_ALPHAS) + " |")
    for policy in ("zero", "random"):
        res = [pick(a, policy) for a in PICK_ALPHAS]
        label = "zero policy" if policy == "zero" else "random actions"
        print(f"| {label}: success | " + " | ".join(f"{s / n:.2f}" for s, n, _, _, _ in res) + " |")
        print(f"| {label}: goal in the air | " + " | ".join(f"{sa}/{na}" for _, _, sa, na, _ in res) + " |")
        print(f"| {label}: goal on the table | "
              + " | ".join(f"{s - sa}/{n - na}" for s, n, sa, na, _ in res) + " |")
        print(f"| {label}: final stage (over/down/close/carry) | "
              + " | ".join("/".join(map(str, st)) for *_, st in res) + " |")


def car_tables() -> None:
    print("| car that never pushes, 20 seeds | " + " | ".join(f"alpha {a:g}" for a in CAR_ALPHAS) + " |")
    print("| --- | " + " | ".join("---" for _ in CAR_ALPHAS) + " |")
    for env_id in ("MountainCar-v0", "MountainCarContinuous-v0"):
        res = [mountain_car(a, env_id) for a in CAR_ALPHAS]
        print(f"| {env_id}: reached the flag (mean steps) | "
              + " | ".join(f"{f:.2f} ({n:.0f})" for f, n in res) + " |")


def _outside_cell(obs: list, steps: float) -> str:
    """``k of n`` steps, and the observation entry that overshot its bound most (by the bound's width)."""
    if not obs:
        return "0"
    space = assistrl.make("LunarLander-v3").observation_space
    over = [np.maximum(space.low - o, o - space.high) / (space.high - space.low) for o in obs]
    j = int(np.argmax([x.max() for x in over]))
    k = int(np.argmax(over[j]))
    side = space.high[k] if obs[j][k] > space.high[k] else space.low[k]
    return f"{len(obs)} of {steps:.0f} (obs[{k}] = {obs[j][k]:.1f}, bound {side:g})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    tables = ["lander", "reach", "push", "pick", "mountaincar", "guide", "solve"]
    parser.add_argument("--only", nargs="+", choices=tables, default=tables,
                        help="the tables to measure")
    only = parser.parse_args().only
    if "lander" in only:
        lander_tables()
    if "reach" in only:
        reach_table()
    if "push" in only:
        print()
        push_tables()
    if "pick" in only:
        print()
        pick_tables()
    if "mountaincar" in only:
        print()
        car_tables()
    if "guide" in only:
        print()
        guide_tables()
    if "solve" in only:
        print()
        solve_table()


def lander_tables() -> None:
    print("| reading | pilot | " + " | ".join(f"alpha {a:g}" for a in ALPHAS) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in ALPHAS) + " |")
    outside_rows = []
    for label, mode, compensation in READINGS:
        for pilot in ("do-nothing", "heuristic"):
            cells, outside_cells = [], []
            for a in ALPHAS:
                outside: list = []
                ret, landed, length = lander(a, mode, pilot, clamp_compensation=compensation, outside=outside)
                cells.append(f"{ret:.0f} ({landed}/10 landed, {length:.0f} steps)")
                outside_cells.append(_outside_cell(outside, 10 * length))
            print(f"| {label} | {pilot} | " + " | ".join(cells) + " |")
            outside_rows.append(f"| {label} | {pilot} | " + " | ".join(outside_cells) + " |")
    print()
    print("Steps whose observation left LunarLander-v3's observation space (the same episodes; the largest"
          " excess, relative to its bound):")
    print()
    print("| reading | pilot | " + " | ".join(f"alpha {a:g}" for a in ALPHAS) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in ALPHAS) + " |")
    print("\n".join(outside_rows))


def reach_table() -> None:
    print()
    print("| FetchReach-v4, random actions | " + " | ".join(f"alpha {a:g}" for a in (0, 1, 3, 10, 30)) + " |")
    print("| --- | " + " | ".join("---" for _ in range(5)) + " |")
    res = [fetch(a) for a in (0, 1, 3, 10, 30)]
    print("| success at the last step | " + " | ".join(f"{f:.2f}" for f, _ in res) + " |")
    print("| success at any step | " + " | ".join(f"{x:.2f}" for _, x in res) + " |")


#: the policies of the guide tables: name -> (seeded generator, step) -> action
GUIDE_POLICIES = ("zero", "uniform random", "random signs", "biased m = 0.3", "biased m = 1")
GUIDE_ALPHAS = (0.0, 0.5, 0.8, 0.9, 0.95, 1.0)
ADDITIVE_ALPHAS = (0.0, 1.0, 5.0, 20.0)


def _policy(name: str, rng: np.random.Generator, dim: int):
    """A function of the step giving the action of policy ``name`` (a biased policy draws its direction once)."""
    if name.startswith("biased"):
        m = float(name.split("=")[1])
        d = rng.normal(size=dim)
        d = m * d / np.max(np.abs(d))
        return lambda t: d
    if name == "zero":
        return lambda t: np.zeros(dim)
    if name == "uniform random":
        return lambda t: rng.uniform(-1, 1, dim)
    return lambda t: np.sign(rng.uniform(-1, 1, dim))


def guided_success(env_id: str, mode: str, alpha: float, policy: str, seeds=range(20)) -> float:
    """Success rate at the last of 50 steps of ``policy`` under ``mode`` at ``alpha``."""
    wins = 0
    for seed in seeds:
        env = assistrl.make(env_id, alpha=alpha, mode=mode)
        rng = np.random.default_rng(seed)
        act = _policy(policy, rng, env.action_space.shape[0])
        env.reset(seed=seed)
        info: dict = {}
        for t in range(50):
            _, _, _, _, info = env.step(act(t).astype(np.float32))
        wins += bool(info.get("is_success"))
    return wins / len(seeds)


def guide_tables() -> None:
    for env_id in ("FetchPush-v4", "FetchPickAndPlace-v4"):
        print(f"| {env_id}: policy | mode | " + " | ".join(f"alpha {a:g}" for a in GUIDE_ALPHAS) + " |")
        print("| --- | --- | " + " | ".join("---" for _ in GUIDE_ALPHAS) + " |")
        for policy in GUIDE_POLICIES:
            for mode in ("jumpstart", "blend"):
                cells = [f"{guided_success(env_id, mode, a, policy):.2f}" for a in GUIDE_ALPHAS]
                print(f"| {policy} | {mode} | " + " | ".join(cells) + " |", flush=True)
            cells = [f"{a:g}: {guided_success(env_id, 'waypoint', a, policy):.2f}" for a in ADDITIVE_ALPHAS]
            print(f"| {policy} | additive (waypoint), alpha " + " / ".join(cells) + " | | | | | |", flush=True)
        print()
    from assistrl.assist.fetch_pick import FetchPickAndPlaceAssist
    from assistrl.assist.fetch_push import FetchPushAssist

    print("| the guide alone (alpha 1, zero actions), 100 seeds | gain 5 | gain 6 | gain 8 | gain 10 |")
    print("| --- | --- | --- | --- | --- |")
    for cls, env_id in ((FetchPushAssist, "FetchPush-v4"), (FetchPickAndPlaceAssist, "FetchPickAndPlace-v4")):
        kept = cls.guide_gain
        cells = []
        try:
            for gain in (5.0, 6.0, 8.0, 10.0):
                cls.guide_gain = gain
                cells.append(f"{guided_success(env_id, 'jumpstart', 1.0, 'zero', seeds=range(1000, 1100)):.2f}")
        finally:
            cls.guide_gain = kept
        print(f"| {env_id} | " + " | ".join(cells) + " |", flush=True)


SOLVE_BY = (10, 15, 20, 25, 30, 35, 40)
SOLVE_PERCENTILES = (10, 25, 50, 75, 90)


def solve_steps(env_id: str, seeds=range(100)) -> tuple[list[int | None], np.ndarray]:
    """The guide alone for the whole episode (``mode="jumpstart"``, alpha 1, zero actions): for each seed, the
    first step (1-based) after which ``info["is_success"]`` holds (``None``: never within the episode), and
    a (seeds, T) array of whether it holds after each step. Checks that every step is the guide's: the
    hand-over at alpha 1 is at step T, and ``info["guided"]`` is true for every step before it."""
    from assistrl.assist.base import handover_step

    firsts: list[int | None] = []
    solved_rows = []
    for seed in seeds:
        env = assistrl.make(env_id, alpha=1.0, mode="jumpstart")
        limit = env.spec.max_episode_steps
        assert handover_step(1.0, limit) == limit == 50, (handover_step(1.0, limit), limit)
        env.reset(seed=seed)
        zero = np.zeros(env.action_space.shape, env.action_space.dtype)
        row = []
        for t in range(1, limit + 1):
            _, _, term, trunc, info = env.step(zero)
            assert info["guided"] is True, (env_id, seed, t)
            row.append(bool(info["is_success"] > 0))
            assert not term and trunc == (t == limit), (env_id, seed, t, term, trunc)
        firsts.append(row.index(True) + 1 if any(row) else None)
        solved_rows.append(row)
    return firsts, np.array(solved_rows)


def solve_table() -> None:
    envs = ("FetchPush-v4", "FetchPickAndPlace-v4")
    res = {env_id: solve_steps(env_id) for env_id in envs}
    print("| the guide alone (jumpstart, alpha 1, zero actions), seeds 0-99 | " + " | ".join(envs) + " |")
    print("| --- | " + " | ".join("---" for _ in envs) + " |")
    rows: list[tuple[str, list[str]]] = []
    steps = {e: np.array([f for f in res[e][0] if f is not None]) for e in envs}
    rows.append(("solved at some step (of 100)", [f"{len(steps[e])}" for e in envs]))
    rows.append(("first solved step: min", [f"{steps[e].min()}" if len(steps[e]) else "-" for e in envs]))
    for q in SOLVE_PERCENTILES:
        rows.append((f"first solved step: {q}th percentile",
                     [f"{np.percentile(steps[e], q):g}" if len(steps[e]) else "-" for e in envs]))
    rows.append(("first solved step: max", [f"{steps[e].max()}" if len(steps[e]) else "-" for e in envs]))
    n = {e: len(res[e][0]) for e in envs}
    for k in SOLVE_BY:
        rows.append((f"first solved by step {k}", [f"{np.sum(steps[e] <= k) / n[e]:.2f}" for e in envs]))
    for k in SOLVE_BY:
        rows.append((f"solved at step {k}", [f"{res[e][1][:, k - 1].mean():.2f}" for e in envs]))
    rows.append(("solved at step 50 (the last)", [f"{res[e][1][:, -1].mean():.2f}" for e in envs]))
    for label, cells in rows:
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
