"""MuJoCo v5 locomotion and reaching: Swimmer, HalfCheetah, Reacher.

Behaviour mixes: uniform random torques plus noisy open-loop gaits (a sine wave per joint
with its own amplitude, frequency, phase lag between joints and bias) for the swimmer and
the cheetah, and a noisy Jacobian-transpose reaching controller (aimed at the target or
a point next to it, with its own gain and damping) for the arm.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from prefgym.sources.domains import Domain, mixture
from prefgym.sources.rollout import Policy, Rollout, random_policy

TIMESTEP = {"swimmer": 0.04, "halfcheetah": 0.05, "reacher": 0.02}  # s per env step
ARM = (0.1, 0.11)  # m, Reacher link lengths (shoulder→elbow, elbow→fingertip)


def body_probe(env: gym.Env) -> dict[str, Any]:
    """Generalised positions and velocities (``qpos``, ``qvel``) after each step."""
    data = env.unwrapped.data
    return {"qpos": data.qpos.copy(), "qvel": data.qvel.copy()}


def reacher_probe(env: gym.Env) -> dict[str, Any]:
    """Fingertip and target positions (m, in the arm's plane)."""
    robot = env.unwrapped
    return {"fingertip": robot.get_body_com("fingertip")[:2].copy(),
            "target": robot.get_body_com("target")[:2].copy()}


def effort(rollout: Rollout) -> float:
    """Mean squared torque per step, Σ_j a_j² averaged over steps (normalised torque units²)."""
    return float(np.mean(np.sum(rollout.actions**2, axis=1)))


def swimmer_features(rollout: Rollout) -> np.ndarray:
    """Swimmer features (``qpos`` = [x, y, body angle, joint angles]).

    Returns
    -------
    ndarray, shape (4,)
        ``forward_progress`` x_T − x_0 (m), ``lateral_drift`` |y_T − y_0| (m),
        ``control_effort`` (see :func:`effort`) and ``turn_rate``, mean |body angular
        velocity| (rad/s).
    """
    q, v = rollout.states["qpos"], rollout.states["qvel"]
    return np.array([q[-1, 0] - q[0, 0], abs(q[-1, 1] - q[0, 1]), effort(rollout),
                     np.mean(np.abs(v[1:, 2]))])


def halfcheetah_features(rollout: Rollout) -> np.ndarray:
    """HalfCheetah features (``qpos`` = [x, z, pitch, joint angles], ``qvel`` likewise).

    Returns
    -------
    ndarray, shape (5,)
        ``forward_progress`` x_T − x_0 (m), ``mean_pitch`` mean |torso pitch| (rad; the
        hinge angle, not wrapped: > π/2 when flipped on its back, ~2π after a somersault),
        ``control_effort`` (see :func:`effort`), ``mean_height``
        mean torso height z relative to the start (m) and ``speed_variability``, the std of
        the forward velocity over the steps (m/s).
    """
    q, v = rollout.states["qpos"], rollout.states["qvel"]
    return np.array([q[-1, 0] - q[0, 0], np.mean(np.abs(q[1:, 2])), effort(rollout),
                     np.mean(q[1:, 1] - q[0, 1]), np.std(v[1:, 0])])


def reacher_features(rollout: Rollout) -> np.ndarray:
    """Reacher features from fingertip and target positions (m).

    Returns
    -------
    ndarray, shape (4,)
        ``final_distance`` and ``mean_distance`` fingertip–target (m), ``control_effort``
        (see :func:`effort`) and ``path_length`` of the fingertip (m).
    """
    tip, target = rollout.states["fingertip"], rollout.states["target"]
    distance = np.linalg.norm(tip - target, axis=1)
    return np.array([distance[-1], np.mean(distance[1:]), effort(rollout),
                     np.sum(np.linalg.norm(np.diff(tip, axis=0), axis=1))])


def gait(amplitude: float, frequency: float, lag: float, bias: float, noise: float) -> Policy:
    """Open-loop gait: joint j gets amplitude·sin(2π·frequency·t − j·lag) + bias + noise
    (t in env steps, frequency in cycles per step), clipped to [−1, 1]. Make one per
    trajectory (it counts its steps)."""
    steps = 0

    def act(observation: Any, env: gym.Env, rng: np.random.Generator) -> np.ndarray:
        nonlocal steps
        joints = np.arange(env.action_space.shape[0])
        wave = amplitude * np.sin(2 * np.pi * frequency * steps - lag * joints)
        steps += 1
        return np.clip(wave + bias + noise * rng.standard_normal(len(joints)), -1.0, 1.0)

    return act


def reach(gain: float, damping: float, aim_x: float, aim_y: float, noise: float) -> Policy:
    """Jacobian-transpose reaching: torque = gain·Jᵀ(goal − fingertip) − damping·q̇ + noise,
    goal = target + (aim_x, aim_y) (m)."""

    def act(observation: Any, env: gym.Env, rng: np.random.Generator) -> np.ndarray:
        robot = env.unwrapped
        q, qdot = robot.data.qpos[:2], robot.data.qvel[:2]
        s1, c1, s12, c12 = np.sin(q[0]), np.cos(q[0]), np.sin(q.sum()), np.cos(q.sum())
        jacobian = np.array([[-ARM[0] * s1 - ARM[1] * s12, -ARM[1] * s12],
                             [ARM[0] * c1 + ARM[1] * c12, ARM[1] * c12]])
        goal = robot.get_body_com("target")[:2] + np.array([aim_x, aim_y])
        error = goal - robot.get_body_com("fingertip")[:2]
        torque = gain * jacobian.T @ error - damping * qdot + noise * rng.standard_normal(2)
        return np.clip(torque, -1.0, 1.0)

    return act


def _gait_mix(rng: np.random.Generator) -> tuple[str, dict[str, Any]]:
    return mixture(rng, [
        (0.85, "gait", lambda r: {"amplitude": r.uniform(0, 1), "frequency": r.uniform(0.01, 0.2),
                                  "lag": r.uniform(-np.pi, np.pi), "bias": r.uniform(-0.3, 0.3),
                                  "noise": r.uniform(0, 0.5)}),
        (0.15, "random", lambda r: {}),
    ])


def _reach_mix(rng: np.random.Generator) -> tuple[str, dict[str, Any]]:
    return mixture(rng, [
        (0.8, "reach", lambda r: {"gain": r.uniform(5, 100), "damping": r.uniform(0, 0.5),
                                  "aim_x": r.choice([0, r.uniform(-0.1, 0.1)]),
                                  "aim_y": r.choice([0, r.uniform(-0.1, 0.1)]),
                                  "noise": r.uniform(0, 0.5)}),
        (0.2, "random", lambda r: {}),
    ])


_GAITS = {"gait": gait, "random": random_policy}
PACKAGES = ("gymnasium", "mujoco", "numpy")  # the models are gymnasium's XML files
DOMAINS = {
    "swimmer": Domain("swimmer", "Swimmer-v5", {}, 200,
                      ("forward_progress", "lateral_drift", "control_effort", "turn_rate"),
                      swimmer_features, _GAITS, _gait_mix, PACKAGES, body_probe),
    "halfcheetah": Domain("halfcheetah", "HalfCheetah-v5", {}, 200,
                          ("forward_progress", "mean_pitch", "control_effort", "mean_height",
                           "speed_variability"),
                          halfcheetah_features, _GAITS, _gait_mix, PACKAGES, body_probe),
    "reacher": Domain("reacher", "Reacher-v5", {}, 50,
                      ("final_distance", "mean_distance", "control_effort", "path_length"),
                      reacher_features, {"reach": reach, "random": random_policy}, _reach_mix,
                      PACKAGES, reacher_probe),
}
