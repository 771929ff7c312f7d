"""SB3's ``VecEnv`` interface over a Gymnasium ``VectorEnv``, such as prefgym's native one.

Stable-Baselines3 (and sb3-contrib's MaskablePPO) take only their own ``VecEnv``.
:class:`VectorEnvAdapter` wraps a Gymnasium 1.x vector env that resets an env in the step
it ends (``autoreset_mode=AutoresetMode.SAME_STEP``, SB3's own convention):

- ``reset()`` → the batched observation (dict of (E, ...) arrays), seeded by
  ``seed(s)`` (env e gets s + e) as SB3's vec envs are, with the options of
  ``set_options(dict)`` (one dict for every env);
- ``step_wait()`` → observations, float32 rewards (E,), ``dones`` = terminated or
  truncated, and a list of E info dicts; an env whose episode ended has its last step's
  info (``final_info``) with ``terminal_observation`` (``final_obs``) and
  ``TimeLimit.truncated``, and its new episode's info in ``reset_infos``, as SB3's own
  vec envs;
- ``env_method("action_masks")`` → one mask per env, what MaskablePPO asks for (a sync
  or async vector env's, such as ``QueryKinds-v0``'s, from each env's own ``action_masks``).

``VectorEnvAdapter.make("prefgym/Synthetic-v0", num_envs=16, **options)`` builds one
over the native vector env::

    from sb3_contrib import MaskablePPO
    from prefgym.learned.sb3_policy import CandidatePolicy
    from prefgym.learned.vec_env import VectorEnvAdapter

    envs = VectorEnvAdapter.make("prefgym/Synthetic-v0", num_envs=16, budget=30)
    model = MaskablePPO(CandidatePolicy, envs, n_steps=64, seed=0, device="cpu")
    model.learn(10_000)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from prefgym._validation import (
    attribute_name,
    pending_actions,
    reset_seed,
    vec_actions,
    vec_indices,
)


class VectorEnvAdapter(VecEnv):
    """A Gymnasium ``VectorEnv`` with ``SAME_STEP`` autoreset, as an SB3 ``VecEnv``.

    Parameters
    ----------
    env : gymnasium.vector.VectorEnv
        Its ``metadata["autoreset_mode"]`` must be ``AutoresetMode.SAME_STEP``. Attributes
        and methods asked for by name (``get_attr``, ``env_method``) are the vector env's
        own, the same for every index (``action_masks`` is split per env).
    """

    def __init__(self, env: VectorEnv) -> None:
        if not isinstance(env, VectorEnv):
            raise TypeError(f"env: expected a gymnasium.vector.VectorEnv, got "
                            f"{type(env).__name__}")
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"env: SB3 resets an env in the step its episode ends; make the "
                             f"vector env with autoreset_mode=AutoresetMode.SAME_STEP (it has "
                             f"{mode})")
        self.env = env  # before VecEnv's constructor, which reads render_mode from it
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    @classmethod
    def make(cls, env_id: str, num_envs: int, **options: Any) -> VectorEnvAdapter:
        """The adapter over ``gym.make_vec(env_id, num_envs, "vector_entry_point")``."""
        return cls(gym.make_vec(env_id, num_envs=num_envs,
                                vectorization_mode="vector_entry_point",
                                autoreset_mode=AutoresetMode.SAME_STEP, **options))

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Env e is reset with ``seed + e`` at the next :meth:`reset` (None: SB3 draws a
        seed)."""
        return super().seed(reset_seed(seed))  # "x" was a bare TypeError, True was seed 1

    def reset(self) -> dict[str, np.ndarray]:
        seeds = None if all(seed is None for seed in self._seeds) else list(self._seeds)
        observation, infos = self.env.reset(seed=seeds, options=self._options[0] or None)
        self.reset_infos = self._split(infos)
        self._reset_seeds()
        self._reset_options()
        return observation

    def set_options(self, options: dict[str, Any] | None = None) -> None:
        """``options`` for the next :meth:`reset`: one dict for every env (a Gymnasium
        vector env resets all its envs with the same options)."""
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options: expected one dict for every env (a Gymnasium vector "
                            f"env takes no options per env), got {type(options).__name__}")
        super().set_options(options)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = vec_actions(actions, self.num_envs, self.action_space.shape)

    def step_wait(self) -> VecEnvStepReturn:
        actions, self._actions = pending_actions(self._actions), None
        observation, rewards, terminated, truncated, infos = self.env.step(actions)
        dones = terminated | truncated
        split = self._split(infos)
        rows = np.flatnonzero(dones).tolist()
        ended = self._split(infos["final_info"]) if rows else []
        for row in rows:  # SB3's convention: the episode's last info, the next one's aside
            # (over the step's own: a vector wrapper's keys, such as "episode", are kept)
            self.reset_infos[row], split[row] = split[row], {**split[row], **ended[row]}
            split[row]["terminal_observation"] = infos["final_obs"][row]
            split[row]["TimeLimit.truncated"] = bool(truncated[row] and not terminated[row])
        return observation, rewards.astype(np.float32), dones, split

    def _split(self, infos: dict[str, Any]) -> list[dict[str, Any]]:
        """Gymnasium's batched infos (arrays with ``_key`` masks; a dict of them for an
        info that is a dict, such as RecordEpisodeStatistics' ``episode``, whose keys may
        have no masks of their own) as one dict per env."""
        split: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for name, values in infos.items():
            if name.startswith("_") or name in ("final_obs", "final_info"):
                continue
            if isinstance(values, dict):
                values = self._split(values)
            mask = infos.get(f"_{name}")
            for row in range(self.num_envs) if mask is None else np.flatnonzero(mask).tolist():
                split[row][name] = values[row]
        return split

    def close(self) -> None:
        self.env.close()

    def action_masks(self) -> np.ndarray:
        """Every env's legal actions, (E, …) booleans: the native vector env's, or each
        env's own ``action_masks()`` in a sync or async vector env."""
        if hasattr(self.env, "action_masks"):
            return self.env.action_masks()
        return np.stack(self.env.call("action_masks"))

    def _indices(self, indices: VecEnvIndices) -> Sequence[int]:
        return vec_indices(indices, self.num_envs)

    def has_attr(self, attr_name: str) -> bool:
        return (attribute_name(attr_name, "attr_name") == "action_masks"
                or hasattr(self.env, attr_name))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.env, attribute_name(attr_name, "attr_name"))
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        attribute_name(attr_name, "attr_name")
        raise AttributeError(f"attr_name: the envs of a vector env share their attributes; "
                             f"set {attr_name!r} on the vector env itself")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        attribute_name(method_name, "method_name")
        rows = self._indices(indices)
        if method_name == "action_masks":
            masks = self.action_masks()
            return [masks[row] for row in rows]
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in rows]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]
