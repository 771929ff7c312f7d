"""Bundled trajectory pools (``prefgym/sources/data/<name>.npz``).

Importing this module imports no simulator: a bundled pool is features plus replay records,
so ``gym.make("prefgym/Driver-v0")`` needs neither highway-env nor MuJoCo.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from prefgym._validation import choice, renamed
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


def env_id(stem: str) -> str:
    """The prefgym env id of an id stem: ``prefgym/<stem>-v0``."""
    return f"prefgym/{stem}-v0"


def is_synthetic(source: object) -> bool:
    """Whether ``source`` names the synthetic pool: ``"synthetic"`` or
    ``prefgym/Synthetic-v0`` (a str or a Path) — a random pool the env draws, with no
    stored trajectories."""
    return isinstance(source, str | Path) and str(source) in ("synthetic", env_id("Synthetic"))


def load_pool(name: str) -> TrajectorySet:
    """The bundled pool ``name`` (a value of :data:`BUNDLED_POOLS`), standardised features."""
    if not isinstance(name, str):  # an array was numpy's "truth value ... is ambiguous"
        raise TypeError(f"name: expected a bundled pool name (a str), got {type(name).__name__}")
    choice(name, "name", sorted(BUNDLED_POOLS.values()), what="bundled pool")
    resource = resources.files("prefgym.sources") / "data" / f"{name}.npz"
    with resources.as_file(resource) as path:
        return TrajectorySet.load(path)


def resolve_pool(source: str | Path, name: str = "pool") -> TrajectorySet:
    """A pool from a bundled pool name (``driver``), its env id (``prefgym/Driver-v0``) or a
    ``.npz`` path — what every command and option that takes a pool accepts. Errors name
    ``name``."""
    if not isinstance(source, str | Path):
        raise TypeError(f"{name}: expected a bundled pool name, an env id or a .npz path, "
                        f"got {type(source).__name__}")
    text = str(source)
    if text.endswith(".npz"):
        try:
            return TrajectorySet.load(source)
        except (ValueError, TypeError) as error:  # its "path: …" is this argument
            raise renamed(error, "path", name) from None
    stem = text.removeprefix("prefgym/").removesuffix("-v0")
    if text == env_id(stem) and stem in BUNDLED_POOLS:  # not -v1, -vX or no version
        return load_pool(BUNDLED_POOLS[stem])
    if text in BUNDLED_POOLS.values():
        return load_pool(text)
    if is_synthetic(text):  # the env draws it: nothing stored
        raise ValueError(f"{name}: {text!r} is a random pool the env draws, with no stored "
                         f"trajectories; give a bundled pool or a .npz file")
    ids = [env_id(stem) for stem in BUNDLED_POOLS]
    raise ValueError(f"{name}: {text!r} is not a .npz file, a bundled pool "
                     f"({', '.join(BUNDLED_POOLS.values())}) or an env id ({', '.join(ids)})")
