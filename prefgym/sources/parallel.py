"""A PettingZoo ParallelEnv seen as one Gymnasium env controlled by the whole team."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class TeamEnv(gym.Env):
    """All agents of a ParallelEnv as one agent.

    Observations and actions are the agents' Box spaces concatenated in
    ``possible_agents`` order; the reward is the team's sum. The episode ends when every
    agent is done (or the agent list empties). The ParallelEnv is ``self.parallel_env``.

    Parameters
    ----------
    parallel_env : pettingzoo.ParallelEnv
        With Box observation and action spaces for every agent.
    """

    def __init__(self, parallel_env: Any) -> None:
        self.parallel_env = parallel_env
        self.agents = list(parallel_env.possible_agents)
        act = [parallel_env.action_space(a) for a in self.agents]
        obs = [parallel_env.observation_space(a) for a in self.agents]
        if not all(isinstance(s, gym.spaces.Box) for s in act + obs):
            raise TypeError("parallel_env: TeamEnv needs Box action and observation spaces")
        self._sizes = np.cumsum([int(np.prod(s.shape)) for s in act])[:-1]
        self.action_space = gym.spaces.Box(np.concatenate([s.low.ravel() for s in act]),
                                           np.concatenate([s.high.ravel() for s in act]),
                                           dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            np.concatenate([s.low.ravel() for s in obs]),
            np.concatenate([s.high.ravel() for s in obs]), dtype=np.float32)
        self._shapes = [s.shape for s in act]
        self.render_mode = getattr(parallel_env, "render_mode", None)
        self._last: dict[str, np.ndarray] = {}

    def _join(self, observations: dict[str, Any]) -> np.ndarray:
        self._last.update(observations)
        return np.concatenate([np.asarray(self._last[a], np.float32).ravel()
                               for a in self.agents])

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        observations, infos = self.parallel_env.reset(seed=seed, options=options)
        self._last = {}
        return self._join(observations), {"agents": infos}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        parts = np.split(np.asarray(action, np.float32), self._sizes)
        live = set(self.parallel_env.agents)
        actions = {a: p.reshape(shape) for a, p, shape in
                   zip(self.agents, parts, self._shapes, strict=True) if a in live}
        observations, rewards, terms, truncs, infos = self.parallel_env.step(actions)
        done = not self.parallel_env.agents
        terminated = done and any(terms.values()) or all(terms.values())
        truncated = not terminated and (done or any(truncs.values()))
        info = {"rewards": {a: float(r) for a, r in rewards.items()}, "agents": infos}
        return self._join(observations), float(sum(rewards.values())), terminated, truncated, info

    def render(self) -> Any:
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()
