"""Gymnasium environments: query selection as a decision problem."""

from prefgym.envs.query_env import QuerySelectionEnv, synthetic_pool
from prefgym.envs.registration import env_ids, register_envs, setting_ids
from prefgym.envs.vector import QuerySelectionVectorEnv

__all__ = ["QuerySelectionEnv", "QuerySelectionVectorEnv", "env_ids", "register_envs",
           "setting_ids", "synthetic_pool"]
