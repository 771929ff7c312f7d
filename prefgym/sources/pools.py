"""Bundled trajectory pools (``prefgym/sources/data/<name>.npz``).

Importing this module imports no simulator: a bundled pool is features plus replay records,
so ``gym.make("prefgym/Driver-v0")`` needs neither highway-env nor MuJoCo.
"""

from __future__ import annotations

from importlib import resources

from prefgym.trajectories import TrajectorySet

#: env-id stem (``prefgym/<stem>-v0``) → bundled pool name.
BUNDLED_POOLS: dict[str, str] = {
    "Driver": "driver",
    "MountainCar": "mountaincar",
    "LunarLander": "lunarlander",
    "Swimmer": "swimmer",
    "HalfCheetah": "halfcheetah",
    "Reacher": "reacher",
    "MultiWalker": "multiwalker",
}


def load_pool(name: str) -> TrajectorySet:
    """The bundled pool ``name`` (a value of :data:`BUNDLED_POOLS`), standardised features."""
    if name not in BUNDLED_POOLS.values():
        raise ValueError(f"name: unknown bundled pool {name!r}; "
                         f"expected one of {sorted(BUNDLED_POOLS.values())}")
    resource = resources.files("prefgym.sources") / "data" / f"{name}.npz"
    with resources.as_file(resource) as path:
        return TrajectorySet.load(path)
