"""Boolean parameters at the public boundary take True or False (numpy's bool too), not any
truthy object: ``store_actions="False"`` was taken as True."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import prefgym  # noqa: F401  (registers the envs)
from prefgym._validation import boolean
from prefgym.benchmark import CompareConfig, compare
from prefgym.human.session import Session
from prefgym.sources import build_pool, rollout_pool


def _train(folder: Path, progress: Any) -> Any:
    pytest.importorskip("sb3_contrib")
    from prefgym.learned import TrainConfig, train

    config = TrainConfig(steps=4, out=str(folder / "run"), n_envs=1, n_steps=4, batch_size=4,
                         n_epochs=1, eval_every=0, eval_seeds=1,
                         env_options={"budget": 2, "num_candidates": 4, "pool_size": 10})
    return train(config, progress=progress)


def _agents(agents: Any) -> None:
    pytest.importorskip("sb3_contrib")
    from prefgym.learned import TrainConfig

    # agents was checked after the imitate check read it: 0 was "add agents=True"
    TrainConfig(agents=agents, imitate="mutual_information",
                env_options={"batch_size": 2}).validate()


BOUNDARIES = {  # each with one flag set to the value; a small run where the value was taken
    "build_pool(store_actions)": lambda folder, value: build_pool(
        "mountaincar", n=1, horizon=1, progress=False, cache=False, store_actions=value),
    "build_pool(cache)": lambda folder, value: build_pool(
        "mountaincar", n=1, horizon=1, progress=False, cache=value),
    "build_pool(progress)": lambda folder, value: build_pool(
        "mountaincar", n=1, horizon=1, progress=value, cache=False),
    "rollout_pool(progress)": lambda folder, value: rollout_pool(
        "MountainCar-v0", lambda rollout: rollout.rewards[:1], n=1, horizon=1, progress=value),
    "compare(progress)": lambda folder, value: compare(
        CompareConfig(envs=("prefgym/Synthetic-v0",), policies=("random",), seeds=1, budget=1,
                      num_candidates=4), progress=value),
    "Session.resume(read_only)": lambda folder, value: Session.resume(
        folder / "session.jsonl", read_only=value),
    "train(progress)": lambda folder, value: _train(folder, progress=value),
    "TrainConfig(agents)": lambda folder, value: _agents(value),
}


@pytest.mark.parametrize("value", ["False", 0, None])
@pytest.mark.parametrize("boundary", BOUNDARIES)
def test_a_flag_that_is_not_a_bool_is_refused(boundary, value, tmp_path, monkeypatch):
    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(tmp_path / "cache"))
    name = boundary.split("(")[1].rstrip(")")
    with pytest.raises(TypeError, match=f"^{name}: expected True or False, got "
                                        f"{type(value).__name__}$"):
        BOUNDARIES[boundary](tmp_path, value)


def test_numpy_bools_are_flags_too():
    assert boolean(np.True_, "flag") is True and boolean(np.False_, "flag") is False
