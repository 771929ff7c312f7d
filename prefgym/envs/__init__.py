"""Gymnasium environments: query selection as a decision problem."""

from prefgym.envs.query_env import QuerySelectionEnv, synthetic_pool
from prefgym.envs.registration import env_ids, register_envs

__all__ = ["QuerySelectionEnv", "env_ids", "register_envs", "synthetic_pool"]
