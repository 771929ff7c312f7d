"""Built-in domains: a simulator, its feature function and a mix of behaviour policies.

Each domain lives in its own module (imported only when asked for, so listing the domains
never imports a simulator) and exposes a module-level ``DOMAIN``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from prefgym._validation import choice
from prefgym.sources.rollout import FeatureFn, Policy, Probe

_MODULES = {  # domain name -> (module, pip extra that installs its simulator)
    "driver": ("driver", "driver"),
    "mountaincar": ("classic", "sources"),
    "lunarlander": ("classic", "box2d"),
    "swimmer": ("mujoco", "mujoco"),
    "halfcheetah": ("mujoco", "mujoco"),
    "reacher": ("mujoco", "mujoco"),
    "multiwalker": ("multiwalker", "pettingzoo"),
}
DOMAIN_NAMES: tuple[str, ...] = tuple(_MODULES)


@dataclass(frozen=True)
class Domain:
    """A trajectory source.

    Attributes
    ----------
    name : str
        Short name (``prefgym build-pool <name>``).
    env_id : str
        What :func:`prefgym.sources.rollout.make_env` makes.
    env_kwargs : dict
        Keyword arguments for the env.
    horizon : int
        Default number of steps per trajectory.
    feature_names : tuple of str
        The d raw feature names (units in the feature function's docstring).
    features : callable
        ``features(rollout) -> ndarray of shape (d,)``.
    policies : dict of str to callable
        Behaviour policy factories, ``factory(**params) -> Policy``.
    sample_policy : callable
        ``sample_policy(rng) -> (name, params)``: the behaviour mix of a pool.
    packages : tuple of str
        The distributions whose versions the rollouts depend on (recorded in built pools).
    probe : callable, optional
        Simulator state recorded after reset and every step.
    max_horizon : int, optional
        The most steps an episode of the env runs, where its registration does not say
        (``max_episode_steps``): longer horizons are refused, since features scaled by the
        horizon would mean something else.
    """

    name: str
    env_id: str
    env_kwargs: dict[str, Any]
    horizon: int
    feature_names: tuple[str, ...]
    features: FeatureFn
    policies: Mapping[str, Callable[..., Policy]]
    sample_policy: Callable[[np.random.Generator], tuple[str, dict[str, Any]]]
    packages: tuple[str, ...]
    probe: Probe | None = None
    max_horizon: int | None = None


def get_domain(name: str) -> Domain:
    """The built-in domain called ``name`` (imports its simulator)."""
    choice(name, "domain", DOMAIN_NAMES, what="domain")  # a list was "unhashable"
    module_name, extra = _MODULES[name]
    try:
        module = importlib.import_module(f"prefgym.sources.domains.{module_name}")
    except ImportError as error:
        raise ValueError(f"domain: {name!r} needs its simulator ({error}); "
                         f"install it with: pip install 'prefgym[{extra}]'") from error
    return module.DOMAINS[name]


def mixture(rng: np.random.Generator, options: list[tuple[float, str, Callable[..., dict]]]
            ) -> tuple[str, dict[str, Any]]:
    """Pick one ``(weight, name, draw_params)`` option by weight; ``draw_params(rng)`` → params.

    Parameters are rounded to 4 decimals so the JSON replay record is short and exact.
    """
    weights = np.array([w for w, _, _ in options], dtype=float)
    _, name, draw = options[int(rng.choice(len(options), p=weights / weights.sum()))]
    params = {k: round(float(v), 4) for k, v in draw(rng).items()}
    return name, params
