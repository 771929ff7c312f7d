"""The rollout engine: run a behaviour policy in a Gymnasium env and record what happened.

A :class:`Rollout` holds everything a feature function may need: observations, actions,
rewards, ``info`` dicts and, through an optional *probe*, any simulator state read after
``reset`` and after every ``step`` (positions of other cars, body coordinates, ...).
Actions are passed through their JSON form before they are applied, so a trajectory
replayed from its recorded actions steps the simulator with bit-identical inputs.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from prefgym._validation import optional_callable, positive_int, real_array
from prefgym.sources.versions import requirement


class Policy(Protocol):
    """A behaviour policy: ``action = policy(observation, env, rng)``.

    ``env`` is the (wrapped) environment, so scripted controllers may read simulator state
    through ``env.unwrapped``; ``rng`` is the trajectory's own generator, the only source of
    randomness a policy may use (that is what makes a trajectory reproducible from its seed).
    """

    def __call__(self, observation: Any, env: gym.Env, rng: np.random.Generator) -> Any: ...


Probe = Callable[[gym.Env], Mapping[str, Any]]
FeatureFn = Callable[["Rollout"], np.ndarray]


@dataclass
class Rollout:
    """One recorded trajectory of ``T`` steps.

    Attributes
    ----------
    observations : ndarray, shape (T + 1, ...)
        The reset observation, then one per step (a Dict space's, or a Tuple space's whose
        parts numpy cannot stack: an object array of shape (T + 1,), one dict or tuple a
        step).
    actions : ndarray, shape (T, ...)
        The actions applied (after their JSON round trip), stacked as the observations.
    rewards : ndarray, shape (T,)
        The env's rewards.
    infos : list of dict, length T
        The ``info`` of every step.
    states : dict of str to ndarray, each of shape (T + 1, ...)
        What the probe read after ``reset`` and after every step (empty without a probe); a
        value whose shape changes between steps (the cars within range) as an object array
        of shape (T + 1,), one value a step.
    terminated, truncated : bool
        How the episode ended (both False when it was cut at the horizon).
    horizon : int
        The step limit it was run with (``T < horizon`` when the episode ended early).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    infos: list[dict[str, Any]] = field(default_factory=list)
    states: dict[str, np.ndarray] = field(default_factory=dict)
    terminated: bool = False
    truncated: bool = False
    horizon: int = 0

    def __len__(self) -> int:
        return len(self.rewards)


# PettingZoo renames an env (``_v9`` → ``_v10``) for any change of behaviour, and a release
# ships only the newest version. pettingzoo 1.28 renamed multiwalker_v9 to multiwalker_v10; the
# code is otherwise identical (diffed against 1.27): v10 reports the step that reaches
# ``max_cycles`` as a truncation instead of a termination. A trajectory that ends before
# ``max_cycles`` (every multiwalker domain trajectory: horizon 150 < max_cycles 500) is the same
# in both, so a record of either replays on the other — tests/test_sources_versions.py checks
# it bit for bit. (Past ``max_cycles`` only ``Rollout.terminated`` would differ, and a domain
# record's raw_features check reports it as a pettingzoo version change.)
PETTINGZOO_TWINS = {"sisl.multiwalker_v9": "sisl.multiwalker_v10",
                    "sisl.multiwalker_v10": "sisl.multiwalker_v9"}


def _pettingzoo_creator(name: str) -> tuple[str, Callable[..., Any]]:
    """``(name the installed PettingZoo has, parallel_env factory)`` for ``<family>.<env>_vN``:
    ``name`` itself or its twin."""
    try:
        import pettingzoo
    except ImportError as error:
        raise ValueError(f"env_id: 'pettingzoo:{name}' needs PettingZoo ({error}); install it "
                         "with: pip install 'prefgym[pettingzoo]'") from error
    # ≥ 1.28 makes envs through a registry (importing an env module is deprecated there);
    # 1.27 has only the modules.
    registry = hasattr(pettingzoo, "parallel_registry")
    errors: tuple[type[Exception], ...] = (ImportError,)
    if registry:
        errors += (pettingzoo.env_registry.exceptions.PettingZooRegistryError,)
    reasons = []
    for candidate in dict.fromkeys((name, PETTINGZOO_TWINS.get(name, name))):
        try:
            if registry:
                registry_id = candidate.replace(".", "/", 1)
                pettingzoo.spec("parallel", registry_id)
                return candidate, partial(pettingzoo.make, "parallel", registry_id)
            return candidate, importlib.import_module(f"pettingzoo.{candidate}").parallel_env
        except errors as error:
            reasons.append(str(error))
    wanted = requirement("pettingzoo")
    tested = f"; prefgym is tested with: pip install '{wanted}'" if wanted else ""
    raise ValueError(f"env_id: pettingzoo {pettingzoo.__version__} has no {name!r} "
                     f"({'; '.join(reasons)}){tested}")


def resolve_env_id(env_id: str) -> str:
    """The id :func:`make_env` actually makes for ``env_id`` with the installed libraries:
    ``env_id`` itself, or for a renamed PettingZoo env its twin (:data:`PETTINGZOO_TWINS`)."""
    if env_id.startswith("pettingzoo:"):
        return "pettingzoo:" + _pettingzoo_creator(env_id.removeprefix("pettingzoo:"))[0]
    return env_id


def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None,
             render_mode: str | None = None) -> gym.Env:
    """Create an env from its id: a Gymnasium id (``"module:Id"`` imports ``module`` first) or
    ``"pettingzoo:<family>.<name>"`` for a PettingZoo ParallelEnv (wrapped as one agent; a
    renamed env is made under the name the installed PettingZoo has, see
    :data:`PETTINGZOO_TWINS`)."""
    if not isinstance(env_id, str) or not env_id:
        raise TypeError(f"env_id: expected a non-empty string, got {env_id!r}")
    if env_kwargs is not None and not isinstance(env_kwargs, Mapping):
        raise TypeError(f"env_kwargs: expected a dict of keyword arguments, got {env_kwargs!r}")
    if render_mode is not None and not isinstance(render_mode, str):  # True was gymnasium's
        raise TypeError(f"render_mode: expected a render mode name (e.g. 'rgb_array') or "
                        f"None, got {type(render_mode).__name__}")  # AttributeError 'endswith'
    kwargs = dict(env_kwargs or {})
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    if env_id.startswith("pettingzoo:"):
        from prefgym.sources.parallel import TeamEnv

        _, create = _pettingzoo_creator(env_id.removeprefix("pettingzoo:"))
        return TeamEnv(create(**kwargs))
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as error:
        raise ValueError(f"env_id: {error}") from error
    except ModuleNotFoundError as error:  # "module:Id" names a module that is not installed
        raise ValueError(f"env_id: {env_id!r}: {error}") from None


def encode_action(action: Any, space: gym.Space) -> Any:
    """The JSON-serialisable form of ``action`` (a number or nested list; a dict or list of
    its parts' for a Dict or Tuple space)."""
    if isinstance(space, gym.spaces.Dict):
        return {key: encode_action(action[key], part) for key, part in space.spaces.items()}
    if isinstance(space, gym.spaces.Tuple):
        return [encode_action(a, part) for a, part in zip(action, space.spaces, strict=True)]
    dtype = getattr(space, "dtype", None)
    return np.asarray(action, dtype=dtype).tolist()


def decode_action(value: Any, space: gym.Space) -> Any:
    """The action the env is stepped with, from its JSON form."""
    if isinstance(space, gym.spaces.Dict):
        return {key: decode_action(value[key], part) for key, part in space.spaces.items()}
    if isinstance(space, gym.spaces.Tuple):
        return tuple(decode_action(v, part) for v, part in zip(value, space.spaces, strict=True))
    if isinstance(space, gym.spaces.Discrete):
        return int(value)
    return np.asarray(value, dtype=getattr(space, "dtype", None))


def random_policy() -> Policy:
    """The ``"random"`` policy of every domain: :func:`uniform_random` actions."""
    return uniform_random


def uniform_random(observation: Any, env: gym.Env, rng: np.random.Generator) -> Any:
    """Uniform random actions over a Box or Discrete action space (drawn from ``rng``)."""
    space = env.action_space
    if isinstance(space, gym.spaces.Box):
        return rng.uniform(space.low, space.high).astype(space.dtype)
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start + rng.integers(space.n))
    raise TypeError(f"policy: uniform_random supports Box and Discrete spaces, not {space}")


def run_episode(
    env: gym.Env,
    horizon: int,
    seed: int,
    policy: Policy | None = None,
    probe: Probe | None = None,
    actions: Sequence[Any] | None = None,
    on_step: Callable[[gym.Env], None] | None = None,
) -> Rollout:
    """Reset ``env`` with ``seed`` and run for at most ``horizon`` steps.

    The actions come from ``policy`` (its generator is seeded from ``seed``), or, to replay a
    recorded trajectory, from ``actions`` (a list of JSON-form actions). ``on_step`` is called
    after the reset and after every step (used to grab rendered frames).
    """
    if actions is None and policy is None:
        raise ValueError("policy: give a policy or a list of recorded actions")
    horizon = positive_int(horizon, "horizon")  # 0 or −3 ran nothing; 2.5 failed in range()
    seed = positive_int(seed, "seed", minimum=0)  # 2.5 ran seed 2; inf was an OverflowError
    for name, value in (("policy", policy), ("probe", probe), ("on_step", on_step)):
        optional_callable(value, name)
    if actions is not None and (isinstance(actions, str | bytes | Mapping)
                                or not isinstance(actions, Sequence | np.ndarray)):
        raise TypeError(f"actions: expected a list of recorded actions, got "
                        f"{type(actions).__name__}")
    rng = policy_generator(seed)
    observation, _ = env.reset(seed=seed)
    observations, applied, rewards, infos = [observation], [], [], []
    states = [_probed(probe, env, None)] if probe else []
    if on_step:
        on_step(env)
    terminated = truncated = False
    steps = horizon if actions is None else min(horizon, len(actions))
    check_action = _action_check(env.action_space) if actions is None else None
    for t in range(steps):
        if actions is None:
            chosen = policy(observation, env, rng)
            if check_action:
                check_action(chosen, t)
        else:
            chosen = actions[t]
        action = decode_action(encode_action(chosen, env.action_space), env.action_space)
        observation, reward, terminated, truncated, info = env.step(action)
        observations.append(observation)
        applied.append(action)
        rewards.append(float(reward))
        infos.append(info)
        if probe:
            states.append(_probed(probe, env, states[0], t + 1))
        if on_step:
            on_step(env)
        if terminated or truncated:
            break
    stacked = {key: _stack([s[key] for s in states]) for key in states[0]} if states else {}
    return Rollout(_stack(observations), _stack(applied), np.asarray(rewards), infos,
                   stacked, bool(terminated), bool(truncated), int(horizon))


def _probed(probe: Probe, env: gym.Env, first: Mapping[str, Any] | None,
            step: int = 0) -> dict[str, Any]:
    """``probe(env)`` after ``step`` as a dict with the keys of ``first``, what it returned
    after the reset (None: this is it), else an error naming ``probe``: a list was dict()'s
    "cannot convert dictionary update sequence", a key first seen after a step was dropped
    and one missing there a KeyError. Its arrays are copied: a view of the simulator's state
    (MuJoCo's ``data.qpos``) changes in place, and every step read as the last one."""
    state = probe(env)
    if not isinstance(state, Mapping):
        when = "the reset" if first is None else f"step {step}"
        raise TypeError(f"probe: expected a dict of simulator state, got "
                        f"{type(state).__name__} after {when}")
    if first is not None and state.keys() != first.keys():
        raise ValueError(f"probe: expected the keys it returned after the reset "
                         f"({', '.join(map(repr, first))}) after every step, got "
                         f"{', '.join(map(repr, state)) or 'none'} after step {step}")
    return {key: value.copy() if isinstance(value, np.ndarray) else value
            for key, value in state.items()}


def _action_check(space: gym.Space) -> Callable[[Any, int], None] | None:
    """``check(action, step)`` raising a TypeError or ValueError naming ``policy`` unless a
    policy's ``action`` is one of a Discrete ``space``'s or has a Box ``space``'s shape: the
    JSON round trip cast 1.7 or "1" to the action 1, and two torques for Pendulum's one
    stepped it with the first (bounds are the env's to apply). None for other spaces."""
    if isinstance(space, gym.spaces.Box):
        shape = space.shape

        def check_box(action: Any, step: int) -> None:
            got = action.shape if type(action) is np.ndarray else np.shape(action)
            if got != shape:
                raise ValueError(f"policy: expected an action of shape {shape} for {space}, "
                                 f"got shape {got} at step {step}")
        return check_box
    if isinstance(space, gym.spaces.Discrete):
        low, high = int(space.start), int(space.start + space.n)

        def check_discrete(action: Any, step: int) -> None:
            value = (action.item() if isinstance(action, np.ndarray) and action.shape == ()
                     and action.dtype.kind in "iu" else action)
            if not isinstance(value, int | np.integer):
                raise TypeError(f"policy: expected an integer action for {space}, got "
                                f"{action!r} at step {step}")
            if not low <= value < high:
                raise ValueError(f"policy: expected an action in {space}, got {action!r} at "
                                 f"step {step}")
        return check_discrete
    return None


def _stack(values: list[Any]) -> np.ndarray:
    """Observations, actions or a probe's values as one array; a Tuple space's with parts of
    other shapes, or values of shapes that change (numpy cannot stack them), one object a
    step, as a Dict space's are."""
    try:
        return np.asarray(values)
    except ValueError:  # "inhomogeneous shape"
        stacked = np.empty(len(values), dtype=object)
        for t, value in enumerate(values):
            stacked[t] = value
        return stacked


def feature_values(features: FeatureFn, rollout: Rollout) -> np.ndarray:
    """``features(rollout)``, one trajectory's d features (d,), as a new float64 array, or a
    TypeError naming ``features``: complex values lost their imaginary parts (a warning only),
    a str or a dict was numpy's unnamed "could not convert". A copy: an array the function
    refills and returns every time made every row of a pool the last trajectory's."""
    return np.array(real_array(features(rollout), "features", "(d,)"))


def policy_generator(seed: int) -> np.random.Generator:
    """The behaviour policy's generator for the trajectory with reset seed ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 1]))


def trajectory_seeds(seed: int, n: int) -> list[int]:
    """``n`` distinct per-trajectory reset seeds derived from one pool seed."""
    # None drew other seeds every call; -3, 2.5 and "abc" were numpy's unnamed errors
    seed, n = positive_int(seed, "seed", minimum=0), positive_int(n, "n", minimum=0)
    return [int(s) for s in np.random.default_rng(seed).choice(2**31 - 1, size=n, replace=False)]
