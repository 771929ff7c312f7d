"""Classic control: MountainCarContinuous and LunarLanderContinuous (Box2D).

Behaviour mixes: uniform random actions plus noisy scripted controllers (energy pumping,
constant pushes and rocking for the car; the Gymnasium landing heuristic aimed at shifted
targets with scaled thrust, hovering and spinning for the lander).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from prefgym.sources.domains import Domain, mixture
from prefgym.sources.rollout import Policy, Rollout, random_policy


def mountaincar_features(rollout: Rollout) -> np.ndarray:
    """MountainCar features over all visited states (reset state included).

    Returns
    -------
    ndarray, shape (3,)
        ``min_position`` and ``max_position`` of the car (track units, −1.2 … 0.6; the valley
        floor is near −0.52, the goal at 0.45) and ``mean_speed``, mean |velocity|
        (track units per step, at most 0.07) — the features of APReL's MountainCar example.
    """
    position, velocity = rollout.observations[:, 0], rollout.observations[:, 1]
    return np.array([position.min(), position.max(), np.mean(np.abs(velocity))])


def car_controller(pump: float, bias: float, amplitude: float, period: float,
                   noise: float) -> Policy:
    """Force = pump·sign(velocity) + bias + amplitude·sin(2πt/period) + Gaussian noise, clipped
    to [−1, 1]: energy pumping (pump > 0), constant pushing (bias) or open-loop rocking.
    Make a new one per trajectory (it counts its steps t)."""

    steps = 0

    def act(observation: Any, env: gym.Env, rng: np.random.Generator) -> np.ndarray:
        nonlocal steps
        force = (pump * np.sign(observation[1]) + bias
                 + amplitude * np.sin(2 * np.pi * steps / period) + noise * rng.standard_normal())
        steps += 1
        return np.clip([force], -1.0, 1.0)

    return act


def lander_probe(env: gym.Env) -> dict[str, Any]:
    """Whether the lander has crashed (hull touched the ground or it left the screen)."""
    lander = env.unwrapped
    return {"crashed": bool(lander.game_over or abs(lander.lander.position.x - 10.0) >= 10.0)}


def lunarlander_features(rollout: Rollout) -> np.ndarray:
    """LunarLander features from the observations (x, y, vx, vy, angle, ...; positions in
    half-screen units with the pad centre at (0, 0), velocities in the env's scaled units).

    Returns
    -------
    ndarray, shape (6,)
        - ``mean_angle``: mean |body angle| over every observation, the reset one included
          (rad; Box2D's angle, not wrapped: a full spin adds 2π).
        - ``final_distance``: distance from the pad centre at the end (half-screen units).
        - ``total_rotation``: Σ |Δ angle| over the flight (rad).
        - ``path_length``: Σ ‖Δ position‖ (half-screen units).
        - ``final_vertical_speed``: |vertical velocity| at the end (scaled units).
        - ``crash_time``: step of the crash / horizon (1 without a crash).
    """
    obs = rollout.observations
    crashed = rollout.terminated and bool(rollout.states["crashed"][-1])
    return np.array([
        np.mean(np.abs(obs[:, 4])),
        np.linalg.norm(obs[-1, :2]),
        np.sum(np.abs(np.diff(obs[:, 4]))),
        np.sum(np.linalg.norm(np.diff(obs[:, :2], axis=0), axis=1)),
        abs(obs[-1, 3]),
        len(rollout) / rollout.horizon if crashed else 1.0,
    ])


def lander_heuristic(target: float, thrust: float, noise: float) -> Policy:
    """Gymnasium's landing heuristic aimed at x = ``target`` (half-screen units), its engine
    commands scaled by ``thrust``, plus Gaussian noise (clipped to [−1, 1])."""
    from gymnasium.envs.box2d.lunar_lander import heuristic

    def act(observation: Any, env: gym.Env, rng: np.random.Generator) -> np.ndarray:
        shifted = np.array(observation, dtype=np.float64)
        shifted[0] -= target
        action = thrust * np.asarray(heuristic(env.unwrapped, shifted), dtype=np.float64)
        return np.clip(action + noise * rng.standard_normal(2), -1.0, 1.0)

    return act


def lander_constant(main: float, side: float, noise: float) -> Policy:
    """Constant main/side engine commands (hovering, drifting, spinning) plus noise."""

    def act(observation: Any, env: gym.Env, rng: np.random.Generator) -> np.ndarray:
        return np.clip(np.array([main, side]) + noise * rng.standard_normal(2), -1.0, 1.0)

    return act


DOMAINS = {
    "mountaincar": Domain(
        name="mountaincar",
        env_id="MountainCarContinuous-v0",
        env_kwargs={},
        horizon=200,
        feature_names=("min_position", "max_position", "mean_speed"),
        features=mountaincar_features,
        policies={"controller": car_controller, "random": random_policy},
        sample_policy=lambda rng: mixture(rng, [
            (0.4, "controller", lambda r: {"pump": r.uniform(0, 1), "bias": r.uniform(-.3, .3),
                                           "amplitude": 0.0, "period": 1.0,
                                           "noise": r.uniform(0, 0.5)}),
            (0.2, "controller", lambda r: {"pump": 0.0, "bias": r.uniform(-1, 1),
                                           "amplitude": 0.0, "period": 1.0,
                                           "noise": r.uniform(0, 0.5)}),
            (0.3, "controller", lambda r: {"pump": 0.0, "bias": 0.0,
                                           "amplitude": r.uniform(0.2, 1),
                                           "period": r.uniform(20, 150),
                                           "noise": r.uniform(0, 0.5)}),
            (0.1, "random", lambda r: {}),
        ]),
        packages=("gymnasium", "numpy"),
    ),
    "lunarlander": Domain(
        name="lunarlander",
        env_id="LunarLander-v3",
        env_kwargs={"continuous": True},
        horizon=300,
        feature_names=("mean_angle", "final_distance", "total_rotation", "path_length",
                       "final_vertical_speed", "crash_time"),
        features=lunarlander_features,
        policies={"heuristic": lander_heuristic, "constant": lander_constant,
                  "random": random_policy},
        sample_policy=lambda rng: mixture(rng, [
            (0.6, "heuristic", lambda r: {"target": r.uniform(-0.6, 0.6),
                                          "thrust": r.uniform(0.5, 1.2),
                                          "noise": r.uniform(0, 0.6)}),
            (0.25, "constant", lambda r: {"main": r.uniform(-1, 1), "side": r.uniform(-1, 1),
                                          "noise": r.uniform(0, 0.5)}),
            (0.15, "random", lambda r: {}),
        ]),
        packages=("gymnasium", "box2d", "numpy"),
        probe=lander_probe,
    ),
}
