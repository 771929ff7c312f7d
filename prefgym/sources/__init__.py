"""Trajectory sources: simulators turned into TrajectorySets (rollouts, features, bundled pools).

- :func:`rollout_pool`: your own Gymnasium env + feature function + policy → TrajectorySet.
- :func:`build_pool`: a built-in domain (``DOMAIN_NAMES``) → standardised, cached pool (built
  in resumable shards, on local processes or Ray).
- :func:`load_pool`: a bundled pool (no simulator needed).
- :func:`replay`, :func:`render_clip`: re-run a trajectory from its record, show it.

Simulators are imported only when a domain is used.
"""

from prefgym.sources.build import build_pool, cache_dir, rollout_pool, standardise
from prefgym.sources.domains import DOMAIN_NAMES, Domain, get_domain
from prefgym.sources.pools import BUNDLED_POOLS, load_pool
from prefgym.sources.replay import render_clip, render_frames, replay, save_clip
from prefgym.sources.rollout import (
    Policy,
    Rollout,
    make_env,
    run_episode,
    trajectory_seeds,
    uniform_random,
)

__all__ = [
    "BUNDLED_POOLS",
    "DOMAIN_NAMES",
    "Domain",
    "Policy",
    "Rollout",
    "build_pool",
    "cache_dir",
    "get_domain",
    "load_pool",
    "make_env",
    "render_clip",
    "render_frames",
    "replay",
    "rollout_pool",
    "run_episode",
    "save_clip",
    "standardise",
    "trajectory_seeds",
    "uniform_random",
]
