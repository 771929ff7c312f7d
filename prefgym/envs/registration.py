"""Registers the prefgym environment ids with Gymnasium (idempotent).

The ids carry no ``TimeLimit``: every env terminates itself when its query budget is spent,
so ``gym.spec(id).max_episode_steps`` is None rather than a second, disagreeing limit.
Every id also has a native vector env: ``gym.make_vec(id, num_envs=E,
vectorization_mode="vector_entry_point")`` is a
:class:`~prefgym.envs.vector.QuerySelectionVectorEnv`.
"""

from __future__ import annotations

import gymnasium as gym

from prefgym.sources.pools import BUNDLED_POOLS

ENTRY_POINT = "prefgym.envs.query_env:QuerySelectionEnv"
VECTOR_ENTRY_POINT = "prefgym.envs.vector:QuerySelectionVectorEnv"


def _pools() -> dict[str, str]:
    """Env-id stem → pool name: the synthetic pool, then every bundled one."""
    return {"Synthetic": "synthetic", **BUNDLED_POOLS}


def env_ids() -> list[str]:
    """Every id that :func:`register_envs` registers."""
    return [f"prefgym/{stem}-v0" for stem in _pools()]


def register_envs() -> None:
    """Register ``prefgym/Synthetic-v0`` and one id per bundled trajectory pool."""
    for stem, pool in _pools().items():
        env_id = f"prefgym/{stem}-v0"
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                         kwargs={"trajectories": pool})
