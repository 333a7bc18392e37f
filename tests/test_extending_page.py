"""The Extending page's examples run as written (``docs/extending.md``): each door's ``python`` blocks
become a module of their own, which is imported (its registration runs, as a plugin's does), and what
it registers is trained by ``assistrl.train`` at a tiny budget and read back by ``assistrl.load``."""

from __future__ import annotations

import importlib
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import assistrl
from assistrl.algorithms import algorithm_names, unregister_algorithm
from assistrl.assist import unregister_assist
from assistrl.schedules.facts import schedule_facts
from assistrl.spec import config
from assistrl.spec.config import unregister_schedule

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"

#: the doors, each a section of the page with its example
DOORS = ("An assisted environment", "An algorithm", "A schedule")

TINY = dict(population=2, iterations=2, steps_per_iteration=64, eval_episodes=2, num_workers=0,
            env_kwargs={"max_episode_steps": 40})
TINY_PPO = {"num_envs": 2, "num_minibatches": 2, "update_epochs": 1}


def page_examples(text: str) -> dict[str, str]:
    """``{section title: the code of its python blocks, joined}`` of a Markdown page, in page order.

    >>> page_examples("## A\\n```python\\nx = 1\\n```\\ntext\\n## B\\n```toml\\nk = 1\\n```\\n")
    {'A': 'x = 1\\n'}
    """
    out: dict[str, str] = {}
    section, block = "", None
    for line in text.splitlines():
        if block is None and line.startswith("## "):
            section = line[3:].strip()
        elif block is None and re.fullmatch(r"\s*```python\s*", line):
            block = []
        elif block is not None and line.strip() == "```":
            out[section] = out.get(section, "") + "\n".join(block) + "\n"
            block = None
        elif block is not None:
            block.append(line)
    return out


EXAMPLES = page_examples(PAGE.read_text())


def test_every_door_of_the_page_has_an_example():
    assert list(EXAMPLES) == list(DOORS)


@pytest.fixture
def door(tmp_path, monkeypatch):
    """Import one door's example as a module of its own (``extending_page_<n>``), as a plugin is imported;
    yields the module, and removes it and what it registered afterwards."""
    names: list[str] = []

    def open_door(title: str):
        name = f"extending_page_{DOORS.index(title)}"
        (tmp_path / f"{name}.py").write_text(EXAMPLES[title])
        monkeypatch.syspath_prepend(str(tmp_path))
        names.append(name)
        return importlib.import_module(name)

    yield open_door
    for name in names:
        sys.modules.pop(name, None)


def _not_taken(taken: bool, what: str) -> None:
    if taken:
        pytest.skip(f"{what} is registered in this process already (an installed plugin)")


def test_the_pages_assisted_environment_trains_and_reads_back(door, tmp_path):
    _not_taken("Pendulum-v1" in assistrl.assisted_env_ids(), "Pendulum-v1")
    try:
        module = door("An assisted environment")
        env = assistrl.make("Pendulum-v1", alpha=1.0, max_episode_steps=5)
        obs, _ = env.reset(seed=0)
        _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
        assert info["assist"][0] == pytest.approx(-np.arctan2(obs[1], obs[0]), rel=1e-6)  # toward upright
        run = assistrl.train(dict(TINY, env="Pendulum-v1", schedule="constant", alpha=[0.0, 1.0], ppo=TINY_PPO),
                             tmp_path / "run", progress=False, tensorboard=False)
        assert run.results["eval_return"].notna().all() and set(run.results["alpha"]) == {0.0, 1.0}
        again = assistrl.load(run.path)
        assert again.config.env == "Pendulum-v1" and module.__name__ in again.config.plugins
    finally:
        unregister_assist("Pendulum-v1")


def test_the_pages_algorithm_trains_and_reads_back(door, tmp_path):
    _not_taken("hillclimb" in algorithm_names(), "hillclimb")
    try:
        door("An algorithm")
        run = assistrl.train(dict(TINY, algo="hillclimb", schedule="constant", alpha=[0.0]), tmp_path / "run",
                             progress=False, tensorboard=False)
        assert run.results["eval_return"].notna().all()
        metrics = pd.read_csv(run.path / "metrics.csv")
        assert metrics["best_reward"].notna().all()
        assert assistrl.load(run.path).config.algo_table()["sigma"] == 0.5
    finally:
        unregister_algorithm("hillclimb")


def test_the_pages_schedule_sets_alpha_and_reads_back(door, tmp_path):
    _not_taken("halving" in config.SCHEDULES, "halving")
    try:
        door("A schedule")
        assert schedule_facts("halving").alpha_plot == "members"
        run = assistrl.train(dict(TINY, iterations=3, schedule="halving", halving_first=0.4, ppo=TINY_PPO),
                             tmp_path / "run", progress=False, tensorboard=False)
        alphas = run.results.pivot(index="iteration", columns="member", values="alpha")
        assert (alphas.iloc[0] == 0.4).all()
        ratios = (alphas.iloc[:-1].to_numpy() / alphas.iloc[1:].to_numpy()).round(9)
        assert set(ratios.ravel()) <= {1.0, 2.0} and 2.0 in ratios  # kept, or halved after an improvement
        assert assistrl.load(run.path).config.halving_first == 0.4
    finally:
        unregister_schedule("halving")
