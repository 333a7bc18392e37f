"""Watch a trained member: one episode without assist, written as a GIF (or MP4).

``assistrl render RUN_DIR`` picks the best member of the last iteration (highest ``eval_return`` in
``results.csv``) of the chosen repeat, loads the population saved at the end of that repeat
(``final_repeat{r}.pt``, or the latest ``checkpoint.pt`` of an unfinished run), and plays one episode
with ``alpha = 0`` and the evaluation's deterministic actions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .executors.local import make_population
from .run.checkpoint import load_checkpoint
from .run.folder import CHECKPOINT_FILE, CONFIG_FILE, final_file
from .run.json_files import read_run_config
from .run.lineage import best_final_member
from .run.tables import read_results_rows
from .spec.config import ExperimentConfig
from .trainer.vec_env import flatten_obs
from .validation import check_int

__all__ = ["render_run"]


def render_run(run_dir: str | Path, out: str | Path | None = None, member: int | None = None, repeat: int = 0,
               seed: int = 0, fps: int = 30, max_steps: int = 1000) -> tuple[Path, float]:
    """Render one episode of ``member`` (default: the best final one); returns the file and its return.

    :param seed: the episode's seed, an integer in ``[0, 2**32)`` (what Gymnasium's ``reset`` takes)
    :raises ValueError: a value that is not allowed, in one line naming it
    """
    from .assist import make

    seed = check_int("seed", seed, minimum=0, maximum=2**32 - 1)
    repeat = check_int("repeat", repeat, minimum=0)
    member = None if member is None else check_int("member", member, minimum=0)
    fps = check_int("fps", fps, minimum=1)
    max_steps = check_int("max_steps", max_steps, minimum=1)
    run_dir = Path(run_dir)
    if out is not None:
        suffix = Path(out).suffix.lower()
        if suffix not in (".gif", ".mp4"):
            raise ValueError(f"out = {str(out)!r} is not allowed: the file must end in .gif or .mp4")
        if suffix == ".mp4":
            try:
                import imageio_ffmpeg  # noqa: F401
            except ImportError:
                raise ValueError("MP4 output needs ffmpeg for imageio: pip install -e '.[video]' "
                                 "(or write a .gif, which needs nothing extra)") from None
    cfg_path = run_dir / CONFIG_FILE
    if not cfg_path.is_file():
        raise FileNotFoundError(f"{str(run_dir)!r} is not a run folder: it has no config.json")
    cfg = ExperimentConfig.from_dict(read_run_config(cfg_path), source=str(cfg_path), recorded=True)
    final = run_dir / final_file(repeat)
    if final.is_file():
        state = load_checkpoint(final)["population"]
    elif (run_dir / CHECKPOINT_FILE).is_file():
        ck = load_checkpoint(run_dir / CHECKPOINT_FILE)
        if ck.get("population") is None or int(ck["repeat"]) != repeat:
            raise FileNotFoundError(f"no saved population for repeat {repeat} in {run_dir}")
        state = ck["population"]
    else:
        raise FileNotFoundError(f"{run_dir} has no final_repeat{repeat}.pt or checkpoint.pt to load a policy from")
    if member is None:
        member = best_final_member(read_results_rows(run_dir), repeat=repeat)
    if not 0 <= member < cfg.population:
        raise ValueError(f"member = {member} is not allowed: must be in [0, {cfg.population})")
    cfg.num_workers = 0
    pop = make_population(cfg, cfg.seed, device="cpu")  # one episode's inference: the CPU, on any machine
    try:
        pop.load_state_dict(state)
        env = make(cfg.env, alpha=0.0, render_mode="rgb_array", **cfg.env_kwargs)
        obs, _ = env.reset(seed=seed)
        frames: list[Any] = [env.render()]
        total = 0.0
        for _ in range(max_steps):
            x = np.zeros((pop.P, 1, pop.obs_dim), dtype=np.float32)
            x[member, 0] = flatten_obs(obs)
            action = pop.act(x, deterministic=True)[member, 0]
            if pop.discrete:
                action = int(action)
            obs, r, term, trunc, _ = env.step(action)
            total += float(r)
            frames.append(env.render())
            if term or trunc:
                break
        env.close()
    finally:
        pop.close()
    out = Path(out) if out else run_dir / f"episode_member{member}.gif"
    import imageio.v2 as imageio

    if out.suffix.lower() == ".mp4":
        imageio.mimsave(out, frames, fps=fps)
    else:
        imageio.mimsave(out, frames, duration=1000 / fps, loop=0)
    return out, total
