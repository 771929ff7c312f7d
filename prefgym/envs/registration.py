"""Registers the prefgym environment ids with Gymnasium (idempotent)."""

from __future__ import annotations

import gymnasium as gym

ENTRY_POINT = "prefgym.envs.query_env:QuerySelectionEnv"
# A guard only: every env terminates itself when its query budget is spent.
MAX_EPISODE_STEPS = 1000


def _pools() -> dict[str, str]:
    """Env-id stem → pool name: the synthetic pool, then every bundled one."""
    try:
        from prefgym.sources.pools import BUNDLED_POOLS
    except ImportError:
        BUNDLED_POOLS = {}
    return {"Synthetic": "synthetic", **BUNDLED_POOLS}


def env_ids() -> list[str]:
    """Every id that :func:`register_envs` registers."""
    return [f"prefgym/{stem}-v0" for stem in _pools()]


def register_envs() -> None:
    """Register ``prefgym/Synthetic-v0`` and one id per bundled trajectory pool."""
    for stem, pool in _pools().items():
        env_id = f"prefgym/{stem}-v0"
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=ENTRY_POINT, kwargs={"trajectories": pool},
                         max_episode_steps=MAX_EPISODE_STEPS)
