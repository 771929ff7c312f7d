"""Registers the prefgym environment ids with Gymnasium (idempotent).

The ids carry no ``TimeLimit``: every env terminates itself when its query budget is spent,
so ``gym.spec(id).max_episode_steps`` is None rather than a second, disagreeing limit.
Every pool's id also has a native vector env: ``gym.make_vec(id, num_envs=E,
vectorization_mode="vector_entry_point")`` is a
:class:`~prefgym.envs.vector.QuerySelectionVectorEnv`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from prefgym._validation import choice
from prefgym.sources.pools import BUNDLED_POOLS, env_id
from prefgym.users import TIRING_TEACHER

ENTRY_POINT = "prefgym.envs.query_env:QuerySelectionEnv"
VECTOR_ENTRY_POINT = "prefgym.envs.vector:QuerySelectionVectorEnv"
KINDS_ENTRY_POINT = "prefgym.envs.query_kinds_env:QueryKindsEnv"


def _pools() -> dict[str, str]:
    """Env-id stem → pool name: the synthetic pool, then every bundled one."""
    return {"Synthetic": "synthetic", **BUNDLED_POOLS}


def _settings() -> dict[str, tuple[str, dict[str, Any]]]:
    """Env-id stem → entry point and options of the settings where greedy selection is
    weak (synthetic pools; no native vector env)."""
    return {"TiringTeacher": (ENTRY_POINT, {"trajectories": "synthetic",
                                            "teacher": dict(TIRING_TEACHER)}),
            "QueryKinds": (KINDS_ENTRY_POINT, {"trajectories": "synthetic"})}


def env_ids() -> list[str]:
    """The pools' ids that :func:`register_envs` registers (``prefgym compare``'s default
    envs): Synthetic, then every bundled pool."""
    return [env_id(stem) for stem in _pools()]


def setting_ids() -> list[str]:
    """The settings' ids that :func:`register_envs` registers: ``prefgym/TiringTeacher-v0``
    and ``prefgym/QueryKinds-v0`` (:class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`)."""
    return [env_id(stem) for stem in _settings()]


def registered_ids() -> list[str]:
    """Every ``prefgym/`` id in Gymnasium's registry (pools and settings, and any a user
    registered under the namespace), sorted."""
    return sorted(i for i in gym.registry if i.startswith("prefgym/"))


def check_env_id(value: Any, name: str) -> str:
    """``value`` if it is a registered prefgym env id, else a ValueError naming ``name``
    and listing every one (:func:`registered_ids`) and the closest."""
    return choice(value, name, registered_ids(), what="id")  # an array's `in` was ambiguous


def register_envs() -> None:
    """Register ``prefgym/Synthetic-v0``, one id per bundled trajectory pool, and the
    settings: ``prefgym/TiringTeacher-v0`` (Synthetic with
    :data:`~prefgym.users.TIRING_TEACHER`) and ``prefgym/QueryKinds-v0`` (Synthetic, every
    kind of question under a time budget)."""
    for stem, pool in _pools().items():
        if env_id(stem) not in gym.registry:
            gym.register(env_id(stem), entry_point=ENTRY_POINT,
                         vector_entry_point=VECTOR_ENTRY_POINT, kwargs={"trajectories": pool})
    for stem, (entry_point, options) in _settings().items():
        if env_id(stem) not in gym.registry:
            gym.register(env_id(stem), entry_point=entry_point, kwargs=options)
