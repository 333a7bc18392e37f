"""The batched population: one process, many members (stacked networks, sharded environments).

==================  ===============================================================================
``base``            what every population shares (:class:`~.base.Population`): environments, alphas,
                    evaluation, member state
``onpolicy``        the base of an on-policy algorithm; ``ppo`` PPO on it, ``ppo_grad`` its update
``offpolicy``       DDPG and TD3, with ``buffers`` (replay, hindsight relabelling)
``nets``            stacked networks and optimiser, one slice per member
``config``          what the algorithms' configs share (a typed options table)
``population_env``  a population's ``P x N`` environments stepped on worker processes
``vec_env``         what a worker runs: a shard of environments, written to shared memory
``shards``          a population's state split into shards and merged back (the executors' shards)
``device``, ``rng`` the device and precision of a population, each member's random streams
==================  ===============================================================================

The trainer imports the assists (``assist``), :mod:`assistrl.validation` and torch, and this machine's
memory (``system``) only inside the check that needs it; it never imports the spec, the run folder or
the executors, which hand it plain options and states. The algorithm registry names its classes by
string, so importing the package's front ends imports no torch until a population is built. Inside,
``vec_env`` imports nothing of the package, ``population_env`` imports ``vec_env``, ``base`` both, and
the algorithms ``base``.
"""

from .base import EvalResult, IterationStats, Population
from .offpolicy import OffPolicyConfig, OffPolicyPopulation
from .onpolicy import OnPolicyPopulation, Rollout
from .population_env import PopulationVecEnv
from .ppo import PPOConfig, PPOPopulation
from .vec_env import EnvSpec

__all__ = ["EnvSpec", "EvalResult", "IterationStats", "OffPolicyConfig", "OffPolicyPopulation", "OnPolicyPopulation",
           "PPOConfig", "PPOPopulation", "Population", "PopulationVecEnv", "Rollout"]
