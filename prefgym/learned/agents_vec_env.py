"""SB3's ``VecEnv`` interface over the agents of :class:`BatchSlotsEnv` copies.

PettingZoo's parallel games are trained with one shared-parameter policy by making every
agent one index of a vector env (what SuperSuit's ``pettingzoo_env_to_vec_env_v1`` does;
SuperSuit is not a dependency). :class:`AgentsVecEnv` does that for E copies of a
:class:`~prefgym.envs.batch_agents.BatchSlotsEnv` with b agents each: index ``e·b + j`` is
agent ``slot_j`` of copy e, so ``num_envs = E·b`` and the slot one-hot in each observation
tells the policy which slot it fills.

- ``reset()`` → the stacked observations (dict of (E·b, ...) arrays); after ``seed(s)``
  copy e is reset with seed s + e (its b agents share that seed);
- ``step_wait()`` → observations, float32 rewards (E·b,) (the joint reward, repeated for
  each agent of a copy), ``dones`` and one info dict per index. A copy whose episode ended
  is reset in the same step, SB3's convention: its b infos carry ``terminal_observation``
  (that agent's last observation) and ``TimeLimit.truncated``, and its first agent's the
  episode's ``episode`` statistics (joint return ``r``, steps ``l``, seconds ``t``), as
  SB3's ``Monitor`` gives them: one episode per copy, for ``rollout/ep_rew_mean``;
- ``env_method("action_masks")`` → one (C,) mask per index, what MaskablePPO asks for.

``AgentsVecEnv.make("prefgym/Synthetic-v0", num_copies=8, batch_size=3, **options)``::

    from sb3_contrib import MaskablePPO
    from prefgym.learned.agents_vec_env import AgentsVecEnv
    from prefgym.learned.slot_policy import SlotPolicy

    envs = AgentsVecEnv.make("prefgym/Synthetic-v0", num_copies=8, batch_size=3, budget=30)
    model = MaskablePPO(SlotPolicy, envs, n_steps=64, seed=0, device="cpu")
    model.learn(10_000)
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from prefgym._validation import (
    attribute_name,
    pending_actions,
    positive_int,
    reset_seed,
    vec_actions,
    vec_indices,
)
from prefgym.envs.batch_agents import BatchSlotsEnv, parallel_env


def _stack(observations: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Per-index observation dicts as one dict of arrays, shape (E·b, ...) each."""
    return {name: np.stack([observation[name] for observation in observations])
            for name in observations[0]}


class AgentsVecEnv(VecEnv):
    """Every agent of E :class:`BatchSlotsEnv` copies as one index of an SB3 ``VecEnv``.

    Parameters
    ----------
    envs : BatchSlotsEnv or sequence of BatchSlotsEnv
        The E copies, with the same agents and spaces. Attributes and methods asked for by
        name (``get_attr``, ``set_attr``, ``env_method``) are those of the index's copy
        (``action_masks`` is split per agent).
    """

    def __init__(self, envs: BatchSlotsEnv | Sequence[BatchSlotsEnv]) -> None:
        copies = [envs] if isinstance(envs, BatchSlotsEnv) else list(envs)
        if not copies or not all(isinstance(env, BatchSlotsEnv) for env in copies):
            raise TypeError("envs: expected a BatchSlotsEnv or a non-empty sequence of them")
        agents = copies[0].possible_agents
        first = copies[0].observation_space(agents[0]), copies[0].action_space(agents[0])
        for env in copies[1:]:
            if (env.possible_agents != agents
                    or (env.observation_space(agents[0]), env.action_space(agents[0])) != first):
                raise ValueError("envs: every copy needs the same agents and spaces (the same "
                                 "env options)")
        self.envs = copies  # before VecEnv's constructor, which reads render_mode from them
        self.agents_per_env = len(agents)
        super().__init__(len(copies) * len(agents), *first)
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(len(copies))  # each copy's episode so far: joint return,
        self._lengths = np.zeros(len(copies), dtype=np.int64)  # steps
        self._started = time.perf_counter()

    @classmethod
    def make(cls, env_id: str = "prefgym/Synthetic-v0", num_copies: int = 1,
             batch_size: int = 5, **options: Any) -> AgentsVecEnv:
        """``num_copies`` copies of ``parallel_env(env_id, batch_size, **options)``."""
        copies = positive_int(num_copies, "num_copies")
        return cls([parallel_env(env_id, batch_size, **options) for _ in range(copies)])

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy e is reset with ``seed + e`` at the next :meth:`reset` (every agent of a
        copy shares its seed); None: unseeded. The seed of each index, (E·b,)."""
        seed = reset_seed(seed)  # "x" was a bare TypeError at seed + e, True was seed 1
        self._seeds = [None if seed is None else seed + row // self.agents_per_env
                       for row in range(self.num_envs)]
        return self._seeds

    def reset(self) -> dict[str, np.ndarray]:
        observations, infos = [], []
        for copy, env in enumerate(self.envs):
            first = copy * self.agents_per_env
            observation, info = env.reset(seed=self._seeds[first], options=self._options[first])
            observations += observation.values()
            infos += info.values()
        self.reset_infos = infos
        self._returns[:], self._lengths[:] = 0.0, 0
        self._reset_seeds()
        self._reset_options()
        return _stack(observations)

    def step_async(self, actions: np.ndarray) -> None:
        picks = vec_actions(actions, self.num_envs)
        self._actions = picks.reshape(len(self.envs), self.agents_per_env)

    def step_wait(self) -> VecEnvStepReturn:
        actions, self._actions = pending_actions(self._actions), None
        observations, rewards, dones, infos = [], [], [], []
        for copy, (env, picks) in enumerate(zip(self.envs, actions, strict=True)):
            agents = env.agents
            observation, reward, terminated, truncated, info = env.step(
                dict(zip(agents, picks, strict=True)))
            ended = [terminated[agent] or truncated[agent] for agent in agents]
            self._returns[copy] += reward[agents[0]]  # the joint reward, the same for all
            self._lengths[copy] += 1
            if any(ended):  # agents of one copy end together (one base env)
                for agent in agents:
                    info[agent]["terminal_observation"] = observation[agent]
                    info[agent]["TimeLimit.truncated"] = truncated[agent] and not terminated[agent]
                info[agents[0]]["episode"] = {
                    "r": float(self._returns[copy]), "l": int(self._lengths[copy]),
                    "t": round(time.perf_counter() - self._started, 6)}
                self._returns[copy], self._lengths[copy] = 0.0, 0
                observation, _ = env.reset()
            observations += [observation[agent] for agent in agents]
            rewards += [reward[agent] for agent in agents]
            dones += ended
            infos += [info[agent] for agent in agents]
        return (_stack(observations), np.array(rewards, dtype=np.float32), np.array(dones),
                infos)

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def _rows(self, indices: VecEnvIndices) -> list[tuple[int, str]]:
        """Each index's copy number and agent."""
        agents = self.envs[0].possible_agents
        return [(row // self.agents_per_env, agents[row % self.agents_per_env])
                for row in vec_indices(indices, self.num_envs)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        attribute_name(attr_name, "attr_name")
        return [getattr(self.envs[copy], attr_name) for copy, _ in self._rows(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        attribute_name(attr_name, "attr_name")
        for copy in {copy for copy, _ in self._rows(indices)}:
            setattr(self.envs[copy], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call the method once on each copy the indices name; each index gets its copy's
        result (of ``action_masks``: its agent's mask, (C,))."""
        attribute_name(method_name, "method_name")
        rows = self._rows(indices)
        results = {copy: getattr(self.envs[copy], method_name)(*method_args, **method_kwargs)
                   for copy in dict.fromkeys(copy for copy, _ in rows)}
        if method_name == "action_masks":
            return [results[copy][agent] for copy, agent in rows]
        return [results[copy] for copy, _ in rows]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._rows(indices)]
