"""The batched population: one process, many members (stacked networks, sharded environments)."""

from .base import EvalResult, IterationStats, Population
from .offpolicy import OffPolicyConfig, OffPolicyPopulation
from .onpolicy import OnPolicyPopulation, Rollout
from .ppo import PPOConfig, PPOPopulation
from .vec_env import EnvSpec, PopulationVecEnv

__all__ = ["EnvSpec", "EvalResult", "IterationStats", "OffPolicyConfig", "OffPolicyPopulation", "OnPolicyPopulation",
           "PPOConfig", "PPOPopulation", "Population", "PopulationVecEnv", "Rollout"]
