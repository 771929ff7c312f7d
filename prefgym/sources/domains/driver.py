"""Driver: highway-env ``highway-fast-v0`` with continuous steering and acceleration.

The ego car is driven by a mix of noisy lane-following controllers (each with its own target
lane, lateral offset, target speed and gains), lane weavers and uniform random actions, so a
pool holds careful, fast, tailgating, weaving, off-road and crashing drivers.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway-env ids)
import numpy as np

from prefgym.sources.domains import Domain, mixture
from prefgym.sources.rollout import Policy, Rollout, random_policy

LANE_WIDTH = 4.0  # m
TARGET_SPEED = 25.0  # m/s, the speed the "speed" feature is measured against
PROXIMITY_SCALE = 10.0  # m, length scale of the proximity feature
ACCELERATION_RANGE = 5.0  # m/s², ContinuousAction maps [-1, 1] to [-5, 5]
STEERING_RANGE = np.pi / 4  # rad, ContinuousAction maps [-1, 1] to [-π/4, π/4]


def probe(env: gym.Env) -> dict[str, Any]:
    """Ego state after each step: lateral offset (m) and heading (rad) relative to its lane,
    speed (m/s), distance to the nearest other car (m), crashed and on-road flags."""
    road = env.unwrapped.road
    ego = env.unwrapped.vehicle
    _, lateral, angle = ego.lane_offset
    others = np.array([v.position for v in road.vehicles if v is not ego])
    nearest = float(np.min(np.linalg.norm(others - ego.position, axis=1))) if len(others) else 1e3
    return {"lateral": float(lateral), "angle": float(angle), "speed": float(ego.speed),
            "nearest": nearest, "crashed": bool(ego.crashed), "on_road": bool(ego.on_road)}


def features(rollout: Rollout) -> np.ndarray:
    """Driver features, averaged over the steps driven (the reset state excluded).

    Returns
    -------
    ndarray, shape (6,)
        - ``lane_offset``: mean |lateral distance from the centre of the nearest lane| (m),
          capped at one lane width (4 m, reached off the road); staying in lane keeps it
          near 0, driving on a lane line gives 2 m.
        - ``speed_error``: mean |speed − 25 m/s| (m/s).
        - ``heading``: mean |heading relative to the lane| (rad).
        - ``proximity``: mean exp(−d²/(2·(10 m)²)), d = centre-to-centre distance to the
          nearest car (m); 1 at d = 0 (two cars touching are ~5 m apart: ~0.88), ~0 with
          nobody within 30 m.
        - ``collision``: fraction of the horizon lost to a crash, 1 − t_crash / horizon
          (0 without a crash).
        - ``off_road``: fraction of steps with the ego car off the road.
    """
    s = {k: v[1:] for k, v in rollout.states.items()}
    crash = np.flatnonzero(s["crashed"])
    lost = 1.0 - (crash[0] + 1) / rollout.horizon if crash.size else 0.0
    return np.array([
        np.mean(np.minimum(np.abs(s["lateral"]), LANE_WIDTH)),
        np.mean(np.abs(s["speed"] - TARGET_SPEED)),
        np.mean(np.abs(s["angle"])),
        np.mean(np.exp(-s["nearest"] ** 2 / (2 * PROXIMITY_SCALE**2))),
        lost,
        np.mean(~s["on_road"]),
    ])


def lane_follower(lane: float, offset: float, speed: float, gain: float, noise: float,
                  period: float = 0.0) -> Policy:
    """A noisy lane-keeping driver.

    Steers towards lateral position ``4·lane + offset`` (m; lanes are 4 m wide, lane 0 is
    the leftmost) and accelerates towards ``speed`` (m/s); ``gain`` scales the steering,
    ``noise`` is the std of Gaussian noise on both normalised actions. With ``period`` > 0
    the target lane moves one lane to the right every ``period`` of highway-env's
    simulation frames (``env.unwrapped.steps``: 2 per env step of ``highway-fast-v0`` at
    ``policy_frequency`` 2, so every period / 2 env steps, alternately ⌊period / 2⌋ and
    ⌈period / 2⌉ for an odd period; a weaver). The bundled pools were built so; counting
    env steps would change them.
    """

    def act(observation: Any, env: gym.Env, rng: np.random.Generator) -> np.ndarray:
        ego = env.unwrapped.vehicle
        step = env.unwrapped.steps
        target_lane = (lane + (step // period if period else 0)) % 3
        error = ego.position[1] - (4.0 * target_lane + offset)
        heading = np.clip(-0.03 * error, -0.15, 0.15)
        steering = gain * (heading - ego.heading) / STEERING_RANGE
        acceleration = (speed - ego.speed) / ACCELERATION_RANGE
        action = np.array([acceleration, steering]) + noise * rng.standard_normal(2)
        return np.clip(action, -1.0, 1.0)

    return act


DOMAINS = {
    "driver": Domain(
        name="driver",
        env_id="highway-fast-v0",
        env_kwargs={"config": {"action": {"type": "ContinuousAction"}, "duration": 15,
                                       "policy_frequency": 2}},
        horizon=30,
        max_horizon=30,  # duration 15 s at policy_frequency 2
        feature_names=("lane_offset", "speed_error", "heading", "proximity", "collision",
                       "off_road"),
        features=features,
        policies={"lane_follower": lane_follower, "random": random_policy},
        sample_policy=lambda rng: mixture(rng, [
            (0.6, "lane_follower", lambda r: {
                "lane": r.integers(3), "offset": r.choice([0.0, r.uniform(-2.5, 2.5)]),
                "speed": r.uniform(15, 35), "gain": r.uniform(0.1, 0.3),
                "noise": r.choice([0.0, r.uniform(0, 0.3)])}),
            (0.3, "lane_follower", lambda r: {
                "lane": r.integers(3), "offset": 0.0, "speed": r.uniform(18, 32),
                "gain": r.uniform(0.1, 0.3), "noise": r.uniform(0, 0.2),
                "period": r.integers(3, 10)}),
            (0.1, "random", lambda r: {}),
        ]),
        packages=("gymnasium", "highway-env", "numpy"),
        probe=probe,
    ),
}
