"""Argument checks shared by the public entry points (errors name the argument)."""

from __future__ import annotations

import difflib
import numbers
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from prefgym._numerics import rescaled


def real_array(value: Any, name: str, shape: str) -> np.ndarray:
    """``value`` as a float64 array, or a TypeError naming ``name`` and the ``shape`` wanted
    (complex numbers too: float64 would keep their real parts, with only a warning)."""
    try:
        array = np.asarray(value)
        real = not np.iscomplexobj(array)
        if real:
            array = np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"{name}: expected a numeric array of shape {shape}") from error
    if not real:
        raise TypeError(f"{name}: expected real numbers, got complex ones")
    return array


def as_feature_matrix(value: Any, name: str) -> np.ndarray:
    """A finite float64 array of shape (N, d) with N, d ≥ 1, or a ValueError/TypeError."""
    array = real_array(value, name, "(N, d)")
    if array.ndim != 2:
        raise ValueError(f"{name}: expected shape (N, d), got an array of shape {array.shape}")
    if array.shape[0] == 0:
        raise ValueError(f"{name}: the pool is empty (N = 0); expected at least one trajectory")
    if array.shape[1] == 0:
        raise ValueError(f"{name}: expected at least one feature column (d ≥ 1)")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return array


def as_step_features(value: Any, count: int, dim: int) -> np.ndarray:
    """Per-step features as a finite, read-only float64 copy of shape (``count``, T, ``dim``),
    or a ValueError/TypeError naming ``step_features`` (complex numbers too)."""
    steps = np.array(real_array(value, "step_features", f"({count}, T, {dim})"))  # a copy
    if steps.ndim != 3 or steps.shape[0] != count or steps.shape[2] != dim:
        raise ValueError(f"step_features: expected shape ({count}, T, {dim}), got {steps.shape}")
    if not np.all(np.isfinite(steps)):
        raise ValueError("step_features: contains NaN or infinite values")
    steps.flags.writeable = False
    return steps


def as_feature_rows(value: Any, dim: int | None = None, name: str = "features") -> np.ndarray:
    """A finite float64 array of feature rows, shape (..., d) — d = ``dim`` when given, else
    any d ≥ 1 — or a ValueError/TypeError (no copy of a float64 array)."""
    array = real_array(value, name, "(..., d)")
    if array.ndim == 0 or array.shape[-1] == 0 or (dim is not None and array.shape[-1] != dim):
        wanted = "d ≥ 1" if dim is None else f"d = {dim}"
        raise ValueError(f"{name}: expected shape (..., d) with {wanted}, got {array.shape}")
    if not np.all(np.isfinite(array)):  # a belief's utilities of them were NaN, silently
        raise ValueError(f"{name}: contains NaN or infinite values")
    return array


def as_feature_names(value: Any, dim: int | None = None,
                     name: str = "feature_names") -> list[str] | None:
    """``value``, one name per feature column (``dim`` of them when given, else at least
    one), as a new list of str, or None for None; else a TypeError naming ``name`` (a str,
    bytes or a dict, whose characters or keys were taken for names, something not iterable,
    or names that are not str) or a ValueError (the wrong number of names). Any iterable is
    read once: a generator, an array of str."""
    if value is None:
        return None
    wanted = "a list of names" if dim is None else f"a sequence of {dim} names"
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Iterable):
        raise TypeError(f"{name}: expected {wanted} or None, got {type(value).__name__}")
    names = list(value)
    odd = [n for n in names if not isinstance(n, str)]
    if odd:
        raise TypeError(f"{name}: expected {wanted} (each a str), got {odd[0]!r} among them")
    if dim is not None and len(names) != dim:
        raise ValueError(f"{name}: expected {dim} names, got {len(names)}")
    if not names:
        raise ValueError(f"{name}: expected a name per feature, got none")
    return [str(n) for n in names]  # an array's numpy str as a str


def as_vector(value: Any, name: str, dim: int | None = None) -> np.ndarray:
    """A finite float64 vector, optionally of length ``dim``."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"{name}: expected a numeric vector") from error
    if array.ndim != 1 or (dim is not None and array.shape[0] != dim):
        want = f"({dim},)" if dim is not None else "(d,)"
        raise ValueError(f"{name}: expected shape {want}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return array


def as_unit_vector(value: Any, name: str, dim: int | None = None) -> np.ndarray:
    """A vector rescaled to unit length (must be non-zero)."""
    # one far from unit scale first by a power of two (exact): its squares overflowed (norm
    # inf: the unit vector came out 0) or underflowed (a non-zero vector read as zero)
    vector, _ = rescaled(as_vector(value, name, dim))
    norm = np.linalg.norm(vector)
    if norm == 0:
        raise ValueError(f"{name}: must be a non-zero vector")
    return vector / norm


def renamed(error: Exception, old: str, new: str) -> Exception:
    """``error`` with its leading ``old: `` read ``new: `` (an error of the same type), for a
    check made under another name than the caller's; one naming something else, as it is."""
    text = str(error)
    if not text.startswith(f"{old}: "):
        return error
    return type(error)(f"{new}: {text.removeprefix(f'{old}: ')}")


def check_distinct(values: Sequence[Any], name: str) -> None:
    """A ValueError naming ``name`` when some of ``values`` repeat: the same env, policy or
    seed again would play the same episodes, and count them as more seeds."""
    twice = sorted({value for value in values if values.count(value) > 1})
    if twice:
        raise ValueError(f"{name}: {', '.join(map(repr, twice))} given twice; each would run "
                         "the same episodes again and count them as more seeds")


def reset_options(options: Any) -> dict[str, Any]:
    """A reset's ``options`` as a new dict (None: none), or a TypeError naming them (a str
    or an int was ``dict()``'s "not iterable", an array numpy's "truth value ... ambiguous")."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(f"options: expected a dict of reset options or None, got "
                        f"{type(options).__name__}")
    return dict(options)


def reset_seed(seed: Any, name: str = "seed") -> int | None:
    """A reset's ``seed``: None or an int ≥ 0 (a numpy integer as the int it is), else an
    error naming it (Gymnasium's own refusal, ``error.Error``, names no argument, and True
    was seed 1)."""
    if seed is None:
        return None
    if not is_integer(seed):
        raise TypeError(f"{name}: expected an int ≥ 0 or None, got {type(seed).__name__}")
    if seed < 0:
        raise ValueError(f"{name}: expected an int ≥ 0 or None, got {seed}")
    return int(seed)


def policy_env(env: Any) -> Any:
    """The env a policy is called with, unwrapped, or a TypeError naming ``env`` (a str was
    "'str' object has no attribute 'unwrapped'")."""
    if not isinstance(env, gym.Env):
        raise TypeError(f"env: expected the gymnasium.Env the observation is of, got "
                        f"{type(env).__name__}")
    return env.unwrapped


def observed_mask(observation: Any, base: Any) -> np.ndarray:
    """The ``action_mask`` of an ``observation`` of the unwrapped env ``base`` (candidate
    mode), as booleans: the observation a dict or any mapping (else a TypeError) with the
    env's keys, each value of its space's shape (else a ValueError naming the observation
    or the entry; they were a KeyError and numpy's broadcast error, naming nothing)."""
    try:  # a dict or any mapping (its keys and shapes, at no cost to a decision)
        keys = observation.keys()
    except AttributeError:
        raise TypeError(f"observation: expected the env's observation (a dict), got "
                        f"{type(observation).__name__}") from None
    spaces = base.observation_space.spaces
    if not spaces.keys() <= keys:
        raise ValueError(f"observation: expected the env's keys {sorted(spaces)}, got "
                         f"{sorted(keys)} (not this env's observation)")
    for key, space in spaces.items():
        value = observation[key]  # np.shape of an array alone costs ~1 µs a key
        shape = value.shape if isinstance(value, np.ndarray) else np.shape(value)
        if shape != space.shape:
            whose = "the env's actions" if key == "action_mask" else "the env's"
            raise ValueError(f"observation[{key!r}]: expected shape {space.shape} ({whose}), "
                             f"got {shape}")
    return np.asarray(observation["action_mask"], dtype=bool)


def vec_actions(actions: Any, count: int, shape: tuple[int, ...] = ()) -> np.ndarray:
    """An SB3 vec env's ``actions`` as an array of ``count`` actions (one per index) of
    ``shape`` each, or a ValueError naming them (numpy's reshape error, or zip's "argument 2
    is longer than argument 1" in a sync vector env, named nothing)."""
    picks = np.asarray(actions)
    if picks.shape != (count, *shape):
        each = f" of shape {shape}" if shape else ""
        raise ValueError(f"actions: expected {count} actions{each} (one per index), got an "
                         f"array of shape {picks.shape}")
    return picks


def pending_actions(actions: np.ndarray | None) -> np.ndarray:
    """The actions an SB3 vec env's ``step_async`` stored, for its ``step_wait``, or a
    RuntimeError: none stored, or taken by a step already (the adapter's vector env was
    stepped with None, "expected integers, got None", or the last actions again)."""
    if actions is None:
        raise RuntimeError("step_wait: call step_async(actions) first")
    return actions


def vec_indices(indices: Any, count: int) -> list[int]:
    """An SB3 vec env's ``indices`` (None: all ``count``, an int, or ints) as a list of
    indices in 0..count-1 (a negative one counts from the end, as Python's), or an error
    naming them (7 of 3 was numpy's or a list's IndexError, or taken; "a" was taken)."""
    if indices is None:
        return list(range(count))
    rows = [indices] if is_integer(indices) else indices
    if not isinstance(rows, Iterable) or isinstance(rows, str | bytes):
        raise TypeError(f"indices: expected None, an int or ints, got {type(indices).__name__}")
    rows = list(rows)
    if not all(is_integer(row) for row in rows):
        raise TypeError(f"indices: expected None, an int or ints, got {indices!r}")
    if not all(-count <= row < count for row in rows):
        raise ValueError(f"indices: expected indices in 0..{count - 1}, got {indices!r}")
    return [int(row) % count for row in rows]


def is_integer(value: Any) -> bool:
    """An int or a numpy integer, not a bool (which Python counts as an int)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value: Any) -> bool:
    """A real number (int, float, a numpy scalar, a Fraction), not a bool (which Python
    counts as one)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def plain_numbers(config: Any, integers: Iterable[str], reals: Iterable[str] = (),
                  mappings: Iterable[str] = ()) -> None:
    """Make ``config``'s fields ``integers`` that hold a numpy integer plain ints, its
    ``reals`` that hold another real (a numpy float, a Fraction) floats, and the numpy
    scalars in its mapping fields ``mappings`` (copied into a dict) Python's: the numbers
    they count as, which JSON writes (a frozen dataclass too). Other values are left to its
    checks."""
    for name in integers:
        value = getattr(config, name)
        if is_integer(value) and not isinstance(value, int):
            object.__setattr__(config, name, int(value))
    for name in reals:
        value = getattr(config, name)
        if is_real(value) and not isinstance(value, (int, float)):
            object.__setattr__(config, name, float(value))
    for name in mappings:
        value = getattr(config, name)
        if isinstance(value, Mapping):
            object.__setattr__(config, name, {
                key: item.item() if isinstance(item, np.generic) else item
                for key, item in value.items()})


def positive_float(value: Any, name: str) -> float:
    """A finite float > 0."""
    if not is_real(value):
        raise TypeError(f"{name}: expected a positive number, got {type(value).__name__}")
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name}: expected a finite number > 0, got {value}")
    return float(value)


def non_negative_float(value: Any, name: str) -> float:
    """A finite float ≥ 0."""
    if not is_real(value):
        raise TypeError(f"{name}: expected a number ≥ 0, got {type(value).__name__}")
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"{name}: expected a finite number ≥ 0, got {value}")
    return float(value)


def probability(value: Any, name: str, *, allow_one: bool = False) -> float:
    """A float in [0, 1) (or [0, 1] with ``allow_one``)."""
    if not is_real(value):
        raise TypeError(f"{name}: expected a number in [0, 1), got {type(value).__name__}")
    upper_ok = value <= 1 if allow_one else value < 1
    if not (0 <= value and upper_ok):
        bound = "[0, 1]" if allow_one else "[0, 1)"
        raise ValueError(f"{name}: expected a number in {bound}, got {value}")
    return float(value)


def boolean(value: Any, name: str) -> bool:
    """True or False (numpy's bool too) — not any truthy object: ``"False"`` is refused."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name}: expected True or False, got {type(value).__name__}")
    return bool(value)


def positive_int(value: Any, name: str, minimum: int = 1, maximum: int | None = None) -> int:
    """An int ≥ ``minimum`` (and ≤ ``maximum``, when given)."""
    if not is_integer(value):
        raise TypeError(f"{name}: expected an integer, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name}: expected an integer ≥ {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name}: expected an integer ≤ {maximum:,}, got {value:,}")
    return int(value)


def optional_callable(value: Any, name: str) -> Any:
    """``value`` if it is None or callable, else a TypeError naming ``name`` (before any work:
    a str was "'str' object is not callable" where it was first called)."""
    if value is not None and not callable(value):
        raise TypeError(f"{name}: expected a callable or None, got {type(value).__name__}")
    return value


def attribute_name(value: Any, name: str) -> str:
    """``value`` if it is a str (an attribute or method name), else a TypeError naming
    ``name`` (getattr's was "attribute name must be string", naming nothing)."""
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected a name (a str), got {type(value).__name__}")
    return value


def option_dict(value: Any, name: str = "env_options") -> dict[str, Any]:
    """``value`` if it is a dict of options by name (str keys: ``**`` takes no other), else
    a TypeError naming ``name`` (None was "not iterable", a list "not a mapping", an int key
    "keywords must be strings", all where the env was made, after work)."""
    if not isinstance(value, dict):
        raise TypeError(f"{name}: expected a dict of env options, got {type(value).__name__}")
    keys = [key for key in value if not isinstance(key, str)]
    if keys:
        raise TypeError(f"{name}: expected option names (str), got {keys[0]!r}")
    return value


def as_path(value: Any, name: str = "path") -> Path:
    """A ``Path`` from a str or path-like ``value``, or a TypeError naming ``name`` (``Path(None)``
    was "expected str, bytes or os.PathLike object", naming nothing)."""
    if not isinstance(value, str | os.PathLike):
        raise TypeError(f"{name}: expected a file path (a str or Path), got {type(value).__name__}")
    return Path(value)


def did_you_mean(value: Any, valid: Iterable[str]) -> str:
    """``"; did you mean X?"`` naming the one of the ``valid`` names closest to ``value``
    (difflib's, ignoring case), else ``""`` (none close, or ``value`` no str). A name is
    also matched by its part after a namespace: ``Synthetic-v0`` suggests
    ``prefgym/Synthetic-v0``, and a flag by its name: ``sedes`` suggests ``--seeds``."""
    if not isinstance(value, str):
        return ""
    names: dict[str, str] = {}
    for option in valid:
        names.setdefault(option.lower(), option)
        names.setdefault(option.rpartition("/")[2].lower(), option)
        names.setdefault(option.lstrip("-").lower(), option)
    close = difflib.get_close_matches(value.lower(), list(names), n=1)
    return f"; did you mean {names[close[0]]}?" if close else ""


def choice(value: Any, name: str, valid: Iterable[str], what: str = "value") -> str:
    """One of the ``valid`` names, else a ValueError naming ``name``: "unknown ``what``",
    the valid names and the closest."""
    options = list(valid)
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{name}: unknown {what} {value!r}; expected one of "
                         f"{', '.join(options)}{did_you_mean(value, options)}")
    return value


def as_generator(rng: Any, name: str = "rng") -> np.random.Generator:
    """A ``numpy.random.Generator`` (an int or None seeds a new one)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or is_integer(rng):  # -1 was numpy's "expected non-negative integer"
        return np.random.default_rng(reset_seed(rng, name))
    raise TypeError(f"{name}: expected a numpy.random.Generator, an int seed or None, got "
                    f"{type(rng).__name__}")
