"""Trajectory pools: the menu of behaviours a person can be shown.

A :class:`TrajectorySet` is an ``(N, d)`` feature matrix Φ (one row per trajectory) plus,
optionally, one metadata dict per trajectory that says how to replay or render it. The
reward of trajectory ``i`` under weights ``w`` is ``w · Φ[i]``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prefgym._files import replaced_atomically
from prefgym._validation import (
    as_feature_matrix,
    as_feature_names,
    as_path,
    as_step_features,
)

_FORMAT_VERSION = 2  # 2: metadata values equal in every record are stored once


@dataclass(frozen=True)
class Trajectory:
    """One trajectory of a pool.

    Attributes
    ----------
    features : ndarray, shape (d,)
        Its feature vector Φ(ξ).
    metadata : dict
        How to replay or render it (env id, reset seed, actions, ...); may be empty.
    """

    features: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)


class TrajectorySet:
    """A pool of ``N`` trajectories with ``d`` features each.

    Parameters
    ----------
    features : array_like, shape (N, d)
        Finite feature vectors, one row per trajectory (N ≥ 1, d ≥ 1).
    metadata : sequence of dict, optional
        One JSON-serialisable dict per trajectory (replay records, labels, ...).
    feature_names : sequence of str, optional
        One name per feature column.
    step_features : array_like, shape (N, T, d), optional
        Per-time-step features, for user models that weigh time steps (myopic teachers).

    Examples
    --------
    >>> pool = TrajectorySet(np.eye(3))
    >>> len(pool), pool.dim
    (3, 3)
    """

    def __init__(
        self,
        features: Any,
        metadata: Sequence[Mapping[str, Any]] | None = None,
        feature_names: Sequence[str] | None = None,
        step_features: Any = None,
    ) -> None:
        matrix = as_feature_matrix(features, "features")
        if step_features is not None:
            steps = as_step_features(step_features, *matrix.shape)
        if metadata is None:
            records = [{} for _ in range(len(matrix))]
        else:
            if isinstance(metadata, Mapping | str) or not hasattr(metadata, "__len__"):
                raise TypeError(  # True or a dict was a ValueError, as a sequence too short
                    f"metadata: expected a sequence of {len(matrix)} dicts (one per "
                    f"trajectory), got {type(metadata).__name__}")
            if len(metadata) != len(matrix):
                raise ValueError(
                    f"metadata: expected a sequence of {len(matrix)} dicts (one per trajectory)"
                )
            if not all(isinstance(m, Mapping) for m in metadata):
                raise TypeError("metadata: every entry must be a dict")
            records = [dict(m) for m in metadata]
        names = as_feature_names(feature_names, matrix.shape[1])
        if names is None:
            names = [f"f{j}" for j in range(matrix.shape[1])]
        matrix = matrix.copy()
        matrix.flags.writeable = False
        self._features = matrix
        self._metadata = records
        self._feature_names = names
        self._step_features = steps if step_features is not None else None

    @property
    def features(self) -> np.ndarray:
        """Read-only feature matrix, shape (N, d)."""
        return self._features

    @property
    def metadata(self) -> list[dict[str, Any]]:
        """Per-trajectory metadata dicts (length N)."""
        return self._metadata

    @property
    def feature_names(self) -> list[str]:
        """Names of the d feature columns."""
        return self._feature_names

    @property
    def step_features(self) -> np.ndarray | None:
        """Read-only per-step features, shape (N, T, d), or None."""
        return self._step_features

    @property
    def dim(self) -> int:
        """Feature dimension d."""
        return self._features.shape[1]

    def __len__(self) -> int:
        return self._features.shape[0]

    def __getitem__(self, index: Any) -> Trajectory | TrajectorySet:
        """An int gives a :class:`Trajectory`; a slice, mask or index array gives a subset."""
        if isinstance(index, bool | np.bool_):  # an int to Python: pool[True] was pool[1]
            raise TypeError(f"index: expected an int, a slice, a mask or an index array, "
                            f"got the bool {index!r}")
        if isinstance(index, int | np.integer):
            i = int(index)
            if not -len(self) <= i < len(self):
                raise IndexError(f"index: {i} is out of range for a pool of {len(self)}")
            return Trajectory(self._features[i].copy(), dict(self._metadata[i]))
        # numpy's IndexError for 1.5, "x" or None ("only integers, slices ..."), named nothing;
        # an empty selection was "features: the pool is empty"
        empty = "index: selects no trajectory; a pool holds at least one"
        if not isinstance(index, slice):
            array = np.asarray(index)
            if array.size == 0:  # [] or an empty float array: numpy's IndexError
                raise ValueError(empty)
            if array.dtype.kind not in "iub":
                raise TypeError(f"index: expected an int, a slice, a mask or an index array, "
                                f"got {type(index).__name__} of {array.dtype}")
        try:
            rows = np.arange(len(self))[index]
        except IndexError as error:  # out of range, a mask of another length
            raise IndexError(f"index: {error}") from None
        if rows.size == 0:
            raise ValueError(empty)
        steps = None if self._step_features is None else self._step_features[rows]
        return TrajectorySet(
            self._features[rows], [self._metadata[i] for i in rows], self._feature_names, steps
        )

    def __repr__(self) -> str:
        return f"TrajectorySet(N={len(self)}, d={self.dim}, features={self._feature_names})"

    def save(self, path: str | Path) -> Path:
        """Write the pool to a ``.npz`` file (features, names and metadata as JSON), in one
        step: a crash leaves the old file or the new one.

        A metadata value that every record holds under the same key (a built pool's
        ``pool`` info, its env id, ...) is stored once, not N times; :meth:`load` gives
        every record that same object back.
        """
        given, path = as_path(path), npz_path(path)
        if given.is_dir():  # it wrote <folder>.npz beside the folder
            raise ValueError(f"path: {str(given)!r} is a folder; expected a file name")
        if not path.parent.is_dir():  # was a FileNotFoundError naming a temporary file
            raise ValueError(f"path: cannot write {str(path)!r}: no folder {str(path.parent)!r}")
        extra = {} if self._step_features is None else {"step_features": self._step_features}
        seen: set[int] = set()  # containers shared by records (a built pool's info) once
        for number, record in enumerate(self._metadata):
            key = _non_string_key(record, seen)
            if key is not None:
                raise ValueError(f"metadata: record {number}'s keys must be strings, nested "
                                 f"ones too (a saved pool holds its metadata as JSON, which "
                                 f"would turn them into strings), got {key!r}")
        shared, own = _split_shared(self._metadata)
        try:
            texts = json.dumps(own), json.dumps(shared)
        except (TypeError, ValueError) as error:
            raise TypeError(f"metadata: a saved pool holds its metadata as JSON ({error})"
                            ) from None
        with replaced_atomically(path) as temporary, temporary.open("wb") as handle:
            np.savez_compressed(
                handle,
                **extra,
                features=self._features,
                feature_names=np.array(self._feature_names),
                metadata=_utf8(texts[0]),
                shared_metadata=_utf8(texts[1]),
                format_version=np.array(_FORMAT_VERSION),
            )
        return path

    @classmethod
    def load(cls, path: str | Path) -> TrajectorySet:
        """Read a pool written by :meth:`save`; a missing, truncated or corrupt file is a
        ValueError naming it, a ``path`` that is not a str or Path a TypeError."""
        path = as_path(path)
        if not path.is_file():
            raise ValueError(f"path: no trajectory file at {str(path)!r}")
        arrays = _read_arrays(path)
        missing = {"features", "feature_names", "metadata"} - set(arrays)
        if "metadata" in arrays and arrays["metadata"].dtype == np.uint8:
            # format 2's UTF-8 metadata leaves out what every record shares, stored apart: a
            # file whose zip directory lost that entry loaded records short of those keys
            missing |= {"format_version", "shared_metadata"} - set(arrays)
        if missing:
            raise ValueError(f"path: {str(path)!r} is not a TrajectorySet file "
                             f"(missing {sorted(missing)})")
        try:
            version = arrays.get("format_version", np.array(1))
            if version.shape != () or version.dtype.kind not in "iu":
                raise ValueError(f"format_version: expected an integer, got {version!r}")
            if int(version) > _FORMAT_VERSION:
                raise ValueError(f"path: {str(path)!r} was written by a newer prefgym (file "
                                 f"format {int(version)}; this one reads up to "
                                 f"{_FORMAT_VERSION})")
            shared = json.loads(_text(arrays.get("shared_metadata", np.array("{}"))))
            return cls(
                arrays["features"],
                _join_shared(shared, json.loads(_text(arrays["metadata"]))),
                [str(n) for n in arrays["feature_names"]],
                arrays.get("step_features"),
            )
        except RecursionError:  # JSON nested deeper than Python's stack
            raise ValueError(f"path: {str(path)!r} holds no valid pool (its metadata is "
                             f"nested too deeply)") from None
        except (ValueError, TypeError, AttributeError) as error:
            if str(error).startswith("path: "):
                raise
            raise ValueError(f"path: {str(path)!r} holds no valid pool ({error})") from None


def npz_path(path: str | Path) -> Path:
    """The file :meth:`TrajectorySet.save` writes for ``path``: ``.npz`` added unless it
    ends so (``pool`` → ``pool.npz``, ``pool.v2`` → ``pool.v2.npz``); a ``path`` that is
    not a str or Path, or names no file ("", "/"), is an error naming it (``Path(None)`` was
    "expected str, bytes or os.PathLike object", "" "PosixPath('.') has an empty name")."""
    path = as_path(path)
    if not path.name:
        raise ValueError(f"path: expected a file path, got {str(path)!r}")
    return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")


def _utf8(text: str) -> np.ndarray:
    """``text`` as UTF-8 bytes, shape (n,) uint8 (a numpy str array takes 4 bytes a char)."""
    return np.frombuffer(text.encode("utf-8"), dtype=np.uint8)


def _text(array: np.ndarray) -> str:
    """Inverse of :func:`_utf8`; format 1 stored a numpy str scalar."""
    return array.tobytes().decode("utf-8") if array.dtype == np.uint8 else str(array)


def _split_shared(records: list[dict[str, Any]]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``({"values", "order"}, own)``: ``values`` holds the keys whose value is equal in
    every record, ``order`` the first record's keys, ``own[i]`` the rest of record i."""
    first = records[0] if records else {}
    written = {key: _json_or_none(value) for key, value in first.items()}
    values = {key: value for key, value in first.items()
              if all(key in r and _same(r[key], value, written[key]) for r in records)}
    own = [{k: v for k, v in r.items() if k not in values} for r in records]
    return {"values": values, "order": list(first)}, own


def _json_or_none(value: Any) -> str | None:
    try:
        return json.dumps(value, sort_keys=True)
    except (TypeError, ValueError):  # not JSON: save refuses the pool
        return None


def _same(value: Any, reference: Any, written: str | None) -> bool:
    """Whether ``value`` is ``reference`` (JSON ``written``) as a saved pool holds it: equal
    and written alike (1, 1.0 and True are ``==`` but three values)."""
    if value is reference:
        return True
    if written is None:
        return False
    try:
        equal = bool(value == reference)
    except (TypeError, ValueError):  # an array has no one truth value (and is not JSON)
        return False
    return equal and _json_or_none(value) == written


def _non_string_key(value: Any, seen: set[int]) -> Any:
    """The first dict key anywhere in ``value`` (dicts, lists, tuples) that is not a string,
    or None; containers whose id is in ``seen`` are skipped, the others added to it."""
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, dict | list | tuple):
            if id(item) in seen:
                continue
            seen.add(id(item))
        if isinstance(item, dict):
            for key, inner in item.items():
                if not isinstance(key, str):
                    return key
                stack.append(inner)
        elif isinstance(item, list | tuple):
            stack.extend(item)
    return None


def _join_shared(shared: dict[str, Any], own: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Inverse of :func:`_split_shared`, keys in the first record's order (a record that
    had its keys in another order comes back equal, in that order); every record gets the
    same shared objects, not copies."""
    values, order = shared.get("values", {}), shared.get("order", [])
    if not isinstance(values, dict) or not isinstance(order, list) or not set(values) <= set(order):
        raise ValueError('shared_metadata: expected {"values": {...}, "order": [...]}, every '
                         'key of values in order')
    if not values:
        return own
    return [{**{k: r[k] if k in r else values[k] for k in order if k in r or k in values}, **r}
            for r in own]


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` file at ``path``, or a ValueError naming the file."""
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("not an .npz archive")
        with data:
            return {name: data[name] for name in data.files}
    except Exception as error:  # zipfile, zlib and numpy's header parser each raise their own
        raise ValueError(f"path: {str(path)!r} is not a readable TrajectorySet file, "
                         f"truncated or corrupt? ({error})") from None
