"""Batch query selection as a cooperative PettingZoo game: one agent per slot of the batch.

Needs the ``pettingzoo`` extra (``pip install 'prefgym[pettingzoo]'``)::

    from prefgym.envs.batch_agents import parallel_env

    env = parallel_env("prefgym/Synthetic-v0", batch_size=3, budget=30)
    observations, infos = env.reset(seed=0)
    while env.agents:
        actions = {agent: env.action_space(agent).sample(mask=observations[agent]["action_mask"])
                   for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)
"""

from __future__ import annotations

import copy
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

try:
    from pettingzoo import ParallelEnv
except ImportError as error:
    raise ImportError(f"prefgym.envs.batch_agents needs PettingZoo ({error}); install it "
                      "with: pip install 'prefgym[pettingzoo]'") from error

from prefgym._validation import is_integer, reset_options
from prefgym.envs.query_env import RESET_OPTIONS, QuerySelectionEnv
from prefgym.envs.registration import check_env_id


def _check_batch_size(batch_size: Any, name: str) -> int:
    if not is_integer(batch_size):
        raise TypeError(f"{name}: expected an integer, got {type(batch_size).__name__}")
    if batch_size < 2:
        raise ValueError(f"{name}: a batch of agents needs b ≥ 2 slots, got {batch_size} "
                         "(b = 1 is the single-agent QuerySelectionEnv itself)")
    return int(batch_size)


def _one_hot(slot: int, size: int) -> np.ndarray:
    """Slot ``slot`` of ``size`` as a read-only float32 one-hot, shape (size,)."""
    vector = np.zeros(size, dtype=np.float32)
    vector[slot] = 1.0
    vector.flags.writeable = False
    return vector


class BatchSlotsEnv(ParallelEnv[str, dict[str, np.ndarray], int]):
    """Choose a batch of b queries together: agent j fills slot j of the batch.

    ## Description
    A cooperative view of a :class:`~prefgym.envs.query_env.QuerySelectionEnv` made with
    ``batch_size=b`` and ``action_mode="candidates"``. Each step every agent ``slot_j``
    picks one of the C shared candidate queries; the b picks, in agent order, are the base
    env's ``MultiDiscrete([C] * b)`` action, and the base env asks them all at once. The
    agents share everything but their slot, and all of them get the batch's joint reward.

    ## Observation Space
    Per agent, a ``Dict``: the base env's candidate-mode observation (``belief``,
    ``candidates`` (C, K, d), ``utilities`` (C, K, 2), ``action_mask`` (C,); the same
    for every agent) and ``slot``: ``Box(0, 1, (b,), float32)``, the one-hot of the
    agent's slot.

    ## Action Space
    Per agent, ``Discrete(C)``: an index into the candidate list. As in the base env any
    index may be sent: a masked candidate, or one another agent picked earlier in agent
    order (a duplicate), wastes its slot — the query is spent and nothing is asked — and
    is counted in ``info["invalid_actions"]``.

    ## Rewards
    Every agent gets the base env's step reward: the joint gain of the whole batch (change
    in alignment, Kendall's τ, or the batch's expected information; see the base env's
    ``reward`` option). A wasted slot adds nothing.

    ## Starting State
    ``reset(seed=..., options=...)`` resets the base env with the same seed, so all the
    randomness (person, answers, belief, candidates) flows from it. The base env's reset
    options (``true_weights``, ``user``) are passed on; PettingZoo's API test sends others,
    which are ignored with a warning.

    ## Info
    Per agent, a copy of the base env's info (``alignment``, ``num_queries``, the step's
    ``query`` and ``answer`` lists, ``invalid_actions``, ``action_mask``, ...).

    ## Episode End
    Every agent terminates (or truncates) when the base env does: when the ``budget`` is
    spent. ``agents`` is then empty, as PettingZoo expects; ``possible_agents`` stays.

    ## Arguments
    ``env``: the :class:`QuerySelectionEnv` to wrap (``batch_size ≥ 2``, candidate mode);
    :func:`parallel_env` makes one from an env id. ``render()`` is the base env's.
    """

    metadata = {"name": "prefgym_batch_slots_v0",
                "render_modes": QuerySelectionEnv.metadata["render_modes"],
                "render_fps": QuerySelectionEnv.metadata["render_fps"]}

    def __init__(self, env: QuerySelectionEnv) -> None:
        if not isinstance(env, QuerySelectionEnv):
            raise TypeError(f"env: expected a QuerySelectionEnv (gym.make(...).unwrapped), "
                            f"got {type(env).__name__}")
        if env.action_mode != "candidates":
            raise ValueError(f"env: agents pick from the candidate list; make the env with "
                             f"action_mode='candidates', not {env.action_mode!r}")
        size = _check_batch_size(env.batch_size, "env.batch_size")
        self.env = env
        self.render_mode = env.render_mode
        self.possible_agents = [f"slot_{slot}" for slot in range(size)]
        self.agents: list[str] = []
        self._slots = {agent: _one_hot(slot, size)
                       for slot, agent in enumerate(self.possible_agents)}
        self._action_spaces = {agent: spaces.Discrete(env.num_candidates)
                               for agent in self.possible_agents}
        slot_space = spaces.Box(0.0, 1.0, (size,), dtype=np.float32)
        self._observation_spaces = {  # copies: seeding one agent's space leaves the others'
            agent: spaces.Dict({**copy.deepcopy(env.observation_space.spaces),
                                "slot": copy.deepcopy(slot_space)})
            for agent in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Dict:
        """Agent ``agent``'s observation space (the same object every call)."""
        return self._observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Discrete:
        """Agent ``agent``'s action space, ``Discrete(C)`` (the same object every call)."""
        return self._action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self._slots:
            raise ValueError(f"agent: expected one of {', '.join(self.possible_agents)}, "
                             f"got {agent!r}")
        return agent

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        """Reset the base env with ``seed``: every agent's observation and info."""
        options = reset_options(options)
        # The base env refuses unknown reset options; PettingZoo's parallel_api_test sends
        # one ({"options": 1}) to check that reset takes them, so they are dropped here —
        # loudly, as a misspelt "true_weights" would otherwise go unnoticed.
        ignored = sorted(set(options) - set(RESET_OPTIONS))
        if ignored:
            warnings.warn(f"options: ignoring unknown reset option(s) {ignored}; the base "
                          f"env takes {', '.join(RESET_OPTIONS)}", stacklevel=2)
        observation, info = self.env.reset(
            seed=seed, options={name: options[name] for name in options if name not in ignored})
        self.agents = list(self.possible_agents)
        return self._observations(observation, self.agents), self._infos(info, self.agents)

    def step(self, actions: dict[str, Any]) -> tuple[
        dict[str, dict[str, np.ndarray]], dict[str, float], dict[str, bool], dict[str, bool],
        dict[str, dict[str, Any]]
    ]:
        """Ask the agents' picks as one batch.

        Parameters
        ----------
        actions : dict
            One candidate index in ``Discrete(C)`` for every agent.

        Returns
        -------
        observations, rewards, terminations, truncations, infos : dict
            Keyed by agent; the reward, termination, truncation and info are the base
            env's, the same for every agent.
        """
        if not self.agents:
            raise RuntimeError("step: no episode is running; call reset() first")
        picks = self._picks(actions)
        observation, reward, terminated, truncated, info = self.env.step(picks)
        agents = self.agents
        if terminated or truncated:
            self.agents = []
        return (self._observations(observation, agents), dict.fromkeys(agents, float(reward)),
                dict.fromkeys(agents, bool(terminated)), dict.fromkeys(agents, bool(truncated)),
                self._infos(info, agents))

    def _picks(self, actions: Any) -> np.ndarray:
        """The agents' actions, in agent order, as the base env's action (b,)."""
        if not isinstance(actions, dict) or set(actions) != set(self.agents):
            given = sorted(actions) if isinstance(actions, dict) else type(actions).__name__
            raise ValueError(f"actions: expected a dict with an action for each of "
                             f"{', '.join(self.agents)}, got {given}")
        for agent in self.agents:
            if (isinstance(actions[agent], bool | np.bool_)  # Discrete.contains lets True in
                    or not self._action_spaces[agent].contains(actions[agent])):
                raise ValueError(f"actions[{agent!r}]: expected a candidate index in "
                                 f"0..{self.env.num_candidates - 1}, got {actions[agent]!r}")
        return np.array([actions[agent] for agent in self.agents], dtype=np.int64)

    def _observations(self, observation: dict[str, np.ndarray], agents: list[str]
                      ) -> dict[str, dict[str, np.ndarray]]:
        """The base env's observation with each agent's slot one-hot."""
        return {agent: {**observation, "slot": self._slots[agent]} for agent in agents}

    def _infos(self, info: dict[str, Any], agents: list[str]) -> dict[str, dict[str, Any]]:
        return {agent: dict(info) for agent in agents}

    def action_masks(self) -> dict[str, np.ndarray]:
        """Each live agent's legal picks: the candidate mask as (C,) booleans."""
        mask = self.env.candidate_mask.astype(bool)
        return {agent: mask.copy() for agent in self.agents}

    def render(self) -> str | np.ndarray | None:
        """The base env's picture (``render_mode`` ``"ansi"`` or ``"rgb_array"``)."""
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def parallel_env(
    env_id: str = "prefgym/Synthetic-v0", batch_size: int = 5, **options: Any
) -> BatchSlotsEnv:
    """A :class:`BatchSlotsEnv` over ``gym.make(env_id, batch_size=batch_size, **options)``.

    Parameters
    ----------
    env_id : str
        A prefgym env id (``prefgym.envs.env_ids()``).
    batch_size : int
        b ≥ 2: the number of agents, one per query of the batch.
    **options
        The env's options (:meth:`QuerySelectionEnv.default_config`) and ``render_mode``;
        ``action_mode`` may only be ``"candidates"``, and ``max_episode_steps`` is refused
        (the budget ends every episode).
    """
    check_env_id(env_id, "env_id")  # 'x' was Gymnasium's NameNotFound, None its unnamed TypeError
    batch_size = _check_batch_size(batch_size, "batch_size")
    if options.get("max_episode_steps") is not None:  # a TimeLimit, lost with .unwrapped
        raise ValueError(f"max_episode_steps: the agents step the base env itself, so a "
                         f"TimeLimit would never truncate an episode; the budget ends every "
                         f"one (give budget=), got {options['max_episode_steps']!r}")
    if options.get("action_mode", "candidates") != "candidates":
        raise ValueError(f"action_mode: agents pick from the candidate list; expected "
                         f"'candidates', got {options['action_mode']!r}")
    return BatchSlotsEnv(gym.make(env_id, batch_size=batch_size, **options).unwrapped)
