"""MultiWalker (PettingZoo ``sisl.multiwalker_v10``, ``_v9`` before 1.28): three bipeds carrying a
package.

The ParallelEnv is driven as one team (:class:`~prefgym.sources.parallel.TeamEnv`, actions of
the walkers concatenated). Behaviour mix: uniform random torques, noisy open-loop gaits (a
hip/knee sine pattern with its own amplitude, frequency, phase lag between walkers and
bias) and noisy standing still.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from prefgym.sources.domains import Domain, mixture
from prefgym.sources.rollout import Policy, Rollout, random_policy

JOINT_PHASE = np.array([0.0, np.pi / 2, np.pi, 3 * np.pi / 2])  # hip1, knee1, hip2, knee2


def probe(env: gym.Env) -> dict[str, Any]:
    """Package x (m) and angle (rad), every walker's hull x (m) and angle (rad)."""
    world = env.unwrapped.parallel_env.unwrapped.env
    return {"package_x": float(world.package.position.x),
            "package_angle": float(world.package.angle),
            "hull_x": np.array([w.hull.position.x for w in world.walkers]),
            "hull_angle": np.array([w.hull.angle for w in world.walkers])}


def features(rollout: Rollout) -> np.ndarray:
    """Team-level MultiWalker features (Box2D world units, ~m; angles in rad).

    Returns
    -------
    ndarray, shape (6,)
        - ``package_progress``: package x_T − x_0 (m).
        - ``package_tilt``: mean |package angle| (rad).
        - ``walker_spread``: mean distance between the first and last walker's hull (m).
        - ``hull_tilt``: mean |hull angle| over walkers and steps (rad).
        - ``control_effort``: mean Σ a² over the team's 12 torques per step.
        - ``survival``: steps before the episode ended / horizon (1 if nobody fell and the
          package stayed up).
    """
    s = rollout.states
    hull_x = s["hull_x"][1:]
    return np.array([
        s["package_x"][-1] - s["package_x"][0],
        np.mean(np.abs(s["package_angle"][1:])),
        np.mean(hull_x.max(axis=1) - hull_x.min(axis=1)),
        np.mean(np.abs(s["hull_angle"][1:])),
        np.mean(np.sum(rollout.actions**2, axis=1)),
        len(rollout) / rollout.horizon if rollout.terminated else 1.0,
    ])


def team_gait(amplitude: float, frequency: float, lag: float, bias: float,
              noise: float) -> Policy:
    """Walker k, joint j: amplitude·sin(2π·frequency·t + JOINT_PHASE[j] − k·lag) + bias +
    noise (t in steps, frequency in cycles per step), clipped to [−1, 1]; amplitude 0 is
    standing still. Make one per trajectory (it counts its steps)."""
    steps = 0

    def act(observation: Any, env: gym.Env, rng: np.random.Generator) -> np.ndarray:
        nonlocal steps
        walkers = env.action_space.shape[0] // len(JOINT_PHASE)
        phase = 2 * np.pi * frequency * steps + JOINT_PHASE[None, :] - lag * np.arange(
            walkers)[:, None]
        steps += 1
        action = amplitude * np.sin(phase).ravel() + bias
        return np.clip(action + noise * rng.standard_normal(action.shape), -1.0, 1.0)

    return act


DOMAINS = {
    "multiwalker": Domain(
        name="multiwalker",
        env_id="pettingzoo:sisl.multiwalker_v10",  # _v9 under pettingzoo 1.27 (PETTINGZOO_TWINS)
        env_kwargs={"n_walkers": 3, "max_cycles": 500, "remove_on_fall": False},
        horizon=150,
        max_horizon=500,  # max_cycles
        feature_names=("package_progress", "package_tilt", "walker_spread", "hull_tilt",
                       "control_effort", "survival"),
        features=features,
        policies={"gait": team_gait, "random": random_policy},
        sample_policy=lambda rng: mixture(rng, [
            (0.7, "gait", lambda r: {"amplitude": r.uniform(0.1, 1),
                                     "frequency": r.uniform(0.01, 0.1),
                                     "lag": r.uniform(-np.pi, np.pi),
                                     "bias": r.uniform(-0.3, 0.3), "noise": r.uniform(0, 0.4)}),
            (0.15, "gait", lambda r: {"amplitude": 0.0, "frequency": 0.0, "lag": 0.0,
                                      "bias": r.uniform(-0.2, 0.2), "noise": r.uniform(0, 0.3)}),
            (0.15, "random", lambda r: {}),
        ]),
        packages=("pettingzoo", "box2d", "gymnasium", "numpy"),
        probe=probe,
    ),
}
