"""Tender from Python: the worker-station coverage world as a PettingZoo ``ParallelEnv``
(:func:`parallel_env`), a vectorized form stepped in Rust (:class:`VectorEnv`), the planners of
``tender run`` (:class:`Planner`), and agent processes for a live cluster (``python -m tender.agent``).

    import tender
    env = tender.parallel_env("star", seed=0, energy="soft")
    observations, infos = env.reset()
"""

from ._tender import GIVE_UP_CHECK_STEPS, TenderError, scenario_names
from .env import Planner, TenderParallelEnv, VectorEnv, parallel_env, split_observation

__all__ = [
    "GIVE_UP_CHECK_STEPS",
    "Planner",
    "TenderError",
    "TenderParallelEnv",
    "VectorEnv",
    "parallel_env",
    "scenario_names",
    "split_observation",
]
