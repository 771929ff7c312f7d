"""A TrajectorySet from your own Gymnasium env and feature function, in a few lines.

Here: Pendulum-v1 under random torques, three features per trajectory. Any env id (or env
instance) works the same way; see docs/sources.md.
"""

import numpy as np

import prefgym as pg
from prefgym.sources import Rollout, replay, rollout_pool, standardise


def pendulum_features(rollout: Rollout) -> np.ndarray:
    """Mean |angle from upright| (rad), mean |angular velocity| (rad/s), mean torque² (N²m²)."""
    cos, sin, velocity = rollout.observations.T
    return np.array([np.mean(np.abs(np.arctan2(sin, cos))), np.mean(np.abs(velocity)),
                     np.mean(rollout.actions**2)])


raw_pool = rollout_pool("Pendulum-v1", pendulum_features, n=50, horizon=40, seed=0,
                        feature_names=["angle", "spin", "effort"])
_, raw = replay(raw_pool.metadata[7], pendulum_features)  # re-run trajectory 7 from its record
assert np.array_equal(raw, raw_pool.features[7])

features, mean, scale = standardise(raw_pool.features)  # zero mean, unit spread per column
pool = pg.TrajectorySet(features, raw_pool.metadata, raw_pool.feature_names)

curve = pg.simulate(pool, pg.SoftmaxUser([-1.0, -0.3, -0.1]), pg.QueryOptimizer(),
                    pg.ParticleBelief(pool.dim, 200, rng=0), num_queries=10, rng=0)
print(pool, f"alignment after 10 queries: {curve.alignment[-1]:.2f}")
