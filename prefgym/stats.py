"""Statistics of learning curves — the one place they are computed — and the library
versions that results are reported with.

Intervals are 95 % percentile-bootstrap intervals over seeds (2,000 resamples, fixed seed);
a difference between two methods is paired by seed (the same person, pool and answer
noise for both, see :mod:`prefgym.streams`).
"""

from __future__ import annotations

import platform
from collections.abc import Mapping, Sequence
from importlib import metadata
from typing import Any

import numpy as np

from prefgym._validation import is_real, positive_float, positive_int, real_array, renamed

MARKS = (10, 20, 30)
"""Query counts at which alignment is reported (those within the budget, and the budget)."""


def _curves(value: Any, name: str) -> np.ndarray:
    """Curves (S, T + 1) with T ≥ 1 as float64 (NaN allowed: a measure that does not
    apply), or a ValueError/TypeError naming ``name``."""
    curves = real_array(value, name, "(S, T + 1)")
    if curves.ndim != 2 or curves.shape[0] == 0 or curves.shape[1] < 2:
        raise ValueError(f"{name}: expected curves of shape (S, T + 1) with S ≥ 1 and "
                         f"T ≥ 1, got shape {curves.shape}")
    return curves


def marks_within(budget: int) -> list[int]:
    """The query counts to report for episodes of ``budget`` queries: the :data:`MARKS` it
    reaches, and the budget itself (the end)."""
    budget = positive_int(budget, "budget")  # 2.5 was a mark, None a TypeError of "<="
    return sorted({mark for mark in MARKS if mark <= budget} | {budget})

_BOOTSTRAP_RESAMPLES = 2000
_VERSIONED = ("prefgym", "numpy", "scipy", "gymnasium", "highway-env", "mujoco", "pettingzoo",
              "stable-baselines3", "sb3-contrib", "torch", "ray")


def bootstrap_mean(values: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over the first axis and its 95% percentile-bootstrap interval.

    Parameters
    ----------
    values : ndarray, shape (S, ...)

    Returns
    -------
    mean, low, high : ndarrays, shape (...)
        With one value there is no interval: NaN bounds (not a zero-width interval, which
        reads as certain).
    """
    # -1 or 1.5 were numpy's unnamed errors; True, None or [] drew with another seed
    seed = positive_int(seed, "seed", minimum=0)
    values = real_array(values, "values", "(S, ...)")
    if values.ndim == 0 or len(values) == 0:  # an AxisError; "Mean of empty slice"
        raise ValueError(f"values: expected shape (S, ...) with S ≥ 1 seeds, got "
                         f"{values.shape}")
    mean = values.mean(axis=0)
    if len(values) < 2:
        return mean, np.full_like(mean, np.nan), np.full_like(mean, np.nan)
    rng = np.random.default_rng(seed)
    picks = rng.integers(len(values), size=(_BOOTSTRAP_RESAMPLES, len(values)))
    means = values[picks].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5], axis=0)
    return mean, low, high


def half_width(low: Any, high: Any) -> Any:
    """Half the width of the interval [low, high]: the ``±`` the tables print."""
    return (high - low) / 2


def bootstrap_half_width(values: np.ndarray) -> np.ndarray | float:
    """:func:`half_width` of :func:`bootstrap_mean`'s 95% interval of ``values`` (S, ...)
    over seeds: a float, or (...)."""
    _, low, high = bootstrap_mean(values)
    return half_width(low, high)


def paired_difference(values: np.ndarray, reference: np.ndarray
                      ) -> tuple[float, float, float]:
    """Mean of ``values − reference`` (both (S,), paired by seed) and its 95% bootstrap
    interval: (mean, low, high)."""
    # a str or a list of episode dicts was "could not convert string to float: 'x'" or
    # "float() argument must be ... not 'dict'", naming neither
    values = real_array(values, "values", "(S,)")
    reference = real_array(reference, "reference", "(S,)")
    if values.ndim != 1 or not len(values):
        raise ValueError(f"values: expected one value per seed, shape (S,), got shape "
                         f"{values.shape}")
    if reference.shape != values.shape:  # a (1,) reference was paired with every seed
        raise ValueError(f"reference: expected the shape of values {values.shape} (one per "
                         f"seed, paired), got {reference.shape}")
    mean, low, high = bootstrap_mean(values - reference)
    return float(mean), float(low), float(high)


def against_best(values: Mapping[str, np.ndarray], baselines: Sequence[str]
                 ) -> tuple[str, dict[str, tuple[float, float, float]]]:
    """The baseline with the highest mean (of ``values[name]``, (S,) paired by seed) and
    every entry's :func:`paired_difference` to it: (best, {name: (mean, low, high)}).
    A baseline whose mean is NaN (a measure that does not apply) is never the best."""
    unknown = [name for name in baselines if name not in values]
    if not baselines or unknown:
        raise ValueError(f"baselines: expected names of values ({', '.join(values)}), got "
                         f"{list(baselines)}")
    means = {name: float(np.mean(values[name])) for name in baselines}
    measured = [name for name in baselines if not np.isnan(means[name])]
    if not measured:
        raise ValueError("values: every baseline's mean is NaN; nothing to compare with")
    best = max(measured, key=means.__getitem__)
    return best, {name: paired_difference(value, values[best]) for name, value in values.items()}


def area_under_curve(alignment: np.ndarray) -> np.ndarray:
    """Area under each alignment curve over its T queries (trapezoid), divided by T.

    Parameters
    ----------
    alignment : ndarray, shape (S, T + 1)

    Returns
    -------
    ndarray, shape (S,)
    """
    alignment = _curves(alignment, "alignment")  # (S,) was IndexError, (S, 1) 0 / 0
    return np.trapezoid(alignment, axis=1) / (alignment.shape[1] - 1)


def area_under_time_curve(values: np.ndarray, seconds: np.ndarray, horizon: float
                          ) -> np.ndarray:
    """Area under each curve over the person's time (trapezoid), divided by ``horizon``.

    Query t of an episode ends ``seconds[:, t]`` into it; after the last query (NaN
    seconds onwards) the curve holds its last value up to ``horizon``, the time budget.

    Parameters
    ----------
    values : ndarray, shape (S, T + 1)
        The measure before any query and after each (held after the episode's end).
    seconds : ndarray, shape (S, T)
        Seconds used after each query, NaN after the episode's end.
    horizon : float

    Returns
    -------
    ndarray, shape (S,)
    """
    values = _curves(values, "values")
    seconds = real_array(seconds, "seconds", "(S, T)")
    if seconds.shape != (values.shape[0], values.shape[1] - 1):
        raise ValueError(f"seconds: expected shape {(values.shape[0], values.shape[1] - 1)} "
                         f"(S, T: one per query of values), got {seconds.shape}")
    horizon = positive_float(horizon, "horizon")
    asked = np.isfinite(seconds)
    last = asked.sum(axis=1)  # queries asked per episode
    rows = np.arange(len(values))
    columns = np.arange(values.shape[1])
    held = np.where(columns[None, :] > last[:, None], values[rows, last][:, None], values)
    times = np.concatenate([np.zeros((len(values), 1)), np.where(asked, seconds, horizon),
                            np.full((len(values), 1), horizon)], axis=1)
    curve = np.concatenate([held, held[rows, last][:, None]], axis=1)
    return np.trapezoid(curve, times, axis=1) / horizon


def curve_areas(values: np.ndarray, seconds: np.ndarray | None = None,
                horizon: float | None = None) -> np.ndarray:
    """Area under each curve (S, T + 1): over its queries (:func:`area_under_curve`), or,
    with a time budget ``horizon``, over the person's time (``seconds`` (S, T),
    :func:`area_under_time_curve`)."""
    if horizon is None:
        try:
            return area_under_curve(values)
        except (TypeError, ValueError) as error:  # named as this function's argument
            raise renamed(error, "alignment", "values") from None
    if seconds is None:
        raise ValueError("seconds: a time budget (horizon) needs the seconds used after "
                         "each query, shape (S, T)")
    return area_under_time_curve(values, seconds, horizon)


def queries_to_reach(alignment: np.ndarray, level: float) -> np.ndarray:
    """First query count at which each curve (S, T+1) reaches ``level`` (NaN if never)."""
    alignment = _curves(alignment, "alignment")
    if not is_real(level) or np.isnan(level):
        raise TypeError(f"level: expected a number, got {level!r}")
    reached = alignment >= level
    first = np.argmax(reached, axis=1).astype(np.float64)
    first[~reached.any(axis=1)] = np.nan
    return first


def installed_version(package: str) -> str | None:
    """The installed version of distribution ``package``, or None when it is not installed."""
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def installed_versions(packages: Sequence[str]) -> dict[str, str]:
    """``{package: installed version}`` for the installed ones of ``packages``."""
    found = {package: installed_version(package) for package in packages}
    return {package: v for package, v in found.items() if v is not None}


def versions() -> dict[str, str]:
    """Installed versions of Python, prefgym and the libraries that shape its results."""
    return {"python": platform.python_version(), **installed_versions(_VERSIONED)}
