"""TrajectorySet: construction, indexing, read-only features, .npz round trip, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from prefgym import Trajectory, TrajectorySet

FEATURES = np.array(
    [
        [1.0, 0.0, 2.0],
        [0.5, -1.0, 0.0],
        [3.0, 2.5, -0.5],
        [0.0, 0.0, 1.0],
    ]
)
METADATA = [
    {"env": "Grid-v0", "seed": 0, "actions": [0, 1, 1]},
    {"env": "Grid-v0", "seed": 1, "actions": [2]},
    {"env": "Grid-v0", "seed": 2, "actions": []},
    {"env": "Grid-v0", "seed": 3, "label": "idle"},
]
NAMES = ["speed", "safety", "comfort"]


def _steps() -> np.ndarray:
    """Per-step features (N=4, T=2, d=3) whose sum over steps is FEATURES."""
    first = np.arange(12, dtype=float).reshape(4, 3) / 10.0
    return np.stack([first, FEATURES - first], axis=1)


@pytest.fixture
def pool() -> TrajectorySet:
    return TrajectorySet(FEATURES, METADATA, NAMES, _steps())


# --------------------------------------------------------------------------- construction


def test_built_from_plain_nested_list() -> None:
    plain = TrajectorySet([[1, 2], [3, 4], [5, 6]])
    assert len(plain) == 3
    assert plain.dim == 2
    assert plain.features.dtype == np.float64
    np.testing.assert_array_equal(plain.features, [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    assert plain.metadata == [{}, {}, {}]
    assert plain.feature_names == ["f0", "f1"]
    assert plain.step_features is None


def test_len_dim_and_attributes(pool: TrajectorySet) -> None:
    assert len(pool) == 4
    assert pool.dim == 3
    np.testing.assert_array_equal(pool.features, FEATURES)
    assert pool.metadata == METADATA
    assert pool.feature_names == NAMES
    assert pool.step_features.shape == (4, 2, 3)
    np.testing.assert_allclose(pool.step_features.sum(axis=1), FEATURES)


def test_input_array_is_copied() -> None:
    source = FEATURES.copy()
    built = TrajectorySet(source)
    source[0, 0] = 99.0
    assert built.features[0, 0] == 1.0


def test_features_and_step_features_are_read_only(pool: TrajectorySet) -> None:
    with pytest.raises(ValueError, match="read-only"):
        pool.features[0, 0] = 5.0
    with pytest.raises(ValueError, match="read-only"):
        pool.step_features[0, 0, 0] = 5.0
    assert pool.features[0, 0] == 1.0


# --------------------------------------------------------------------------- indexing


@pytest.mark.parametrize("index", [2, np.int64(2), -2])
def test_int_index_gives_trajectory(pool: TrajectorySet, index) -> None:
    item = pool[index]
    assert isinstance(item, Trajectory)
    np.testing.assert_array_equal(item.features, FEATURES[2])
    assert item.metadata == METADATA[2]


def test_int_index_returns_copies(pool: TrajectorySet) -> None:
    item = pool[0]
    item.features[0] = -7.0
    item.metadata["seed"] = 42
    assert pool.features[0, 0] == 1.0
    assert pool.metadata[0]["seed"] == 0


@pytest.mark.parametrize("index", [4, -5])
def test_int_index_out_of_range(pool: TrajectorySet, index: int) -> None:
    with pytest.raises(IndexError, match="index"):
        pool[index]


@pytest.mark.parametrize("index", [True, np.bool_(False)])
def test_a_bool_index_is_refused_not_read_as_a_trajectory(pool: TrajectorySet, index) -> None:
    with pytest.raises(TypeError, match="index: .*bool"):
        pool[index]
    assert len(pool[np.array([True, False, True, False])]) == 2  # a mask still selects


@pytest.mark.parametrize("index", [1.5, "x", None, np.array([0.0, 1.0])])
def test_an_index_that_selects_nothing_sensible_is_named(pool: TrajectorySet, index) -> None:
    # numpy's IndexError "only integers, slices (`:`), ellipsis ..." named no argument
    with pytest.raises(TypeError, match=r"^index: expected an int, a slice, a mask or an index"):
        pool[index]


def test_an_empty_or_out_of_range_selection_is_named(pool: TrajectorySet) -> None:
    for empty in ([], np.array([]), slice(2, 2), np.zeros(4, dtype=bool)):  # "the pool is empty"
        with pytest.raises(ValueError, match=r"^index: selects no trajectory"):
            pool[empty]
    for outside in ([0, 4], np.array([True, False])):  # numpy's "index 4 is out of bounds"
        with pytest.raises(IndexError, match=r"^index: "):
            pool[outside]


@pytest.mark.parametrize(
    ("index", "rows"),
    [
        (slice(1, 3), [1, 2]),
        (slice(None, None, -2), [3, 1]),
        (np.array([True, False, True, True]), [0, 2, 3]),
        (np.array([3, 0]), [3, 0]),
        ([1, 1, 2], [1, 1, 2]),
    ],
    ids=["slice", "reverse-step", "mask", "array", "list-with-repeat"],
)
def test_subset_carries_metadata_and_steps(pool: TrajectorySet, index, rows) -> None:
    subset = pool[index]
    assert isinstance(subset, TrajectorySet)
    assert len(subset) == len(rows)
    np.testing.assert_array_equal(subset.features, FEATURES[rows])
    assert subset.metadata == [METADATA[i] for i in rows]
    assert subset.feature_names == NAMES
    np.testing.assert_array_equal(subset.step_features, _steps()[rows])
    with pytest.raises(ValueError, match="read-only"):
        subset.features[0, 0] = 1.0


def test_subset_without_steps(pool: TrajectorySet) -> None:
    plain = TrajectorySet(FEATURES)
    assert plain[1:3].step_features is None


# --------------------------------------------------------------------------- save / load


def test_save_load_round_trip(pool: TrajectorySet, tmp_path) -> None:
    written = pool.save(tmp_path / "pool.npz")
    assert written == tmp_path / "pool.npz"
    assert written.is_file()
    loaded = TrajectorySet.load(written)
    np.testing.assert_array_equal(loaded.features, FEATURES)
    assert loaded.features.dtype == np.float64
    assert loaded.metadata == METADATA
    assert loaded.feature_names == NAMES
    np.testing.assert_array_equal(loaded.step_features, _steps())
    with pytest.raises(ValueError, match="read-only"):
        loaded.features[0, 0] = 1.0


def test_save_load_without_step_features(tmp_path) -> None:
    plain = TrajectorySet(FEATURES)
    loaded = TrajectorySet.load(plain.save(tmp_path / "plain.npz"))
    np.testing.assert_array_equal(loaded.features, FEATURES)
    assert loaded.metadata == [{}, {}, {}, {}]
    assert loaded.feature_names == ["f0", "f1", "f2"]
    assert loaded.step_features is None


@pytest.mark.parametrize(
    ("name", "expected"), [("pool", "pool.npz"), ("pool.v1", "pool.v1.npz")]
)
def test_save_adds_npz_suffix(pool: TrajectorySet, tmp_path, name: str, expected: str) -> None:
    written = pool.save(tmp_path / name)
    assert written == tmp_path / expected
    assert written.is_file()
    assert not (tmp_path / name).exists()
    np.testing.assert_array_equal(TrajectorySet.load(written).features, FEATURES)


def test_save_refuses_a_folder_instead_of_writing_beside_it(pool, tmp_path) -> None:
    # save("results/") wrote results.npz next to the folder, not a file in it
    folder = tmp_path / "results"
    folder.mkdir()
    for given in (folder, f"{folder}/"):
        with pytest.raises(ValueError, match=f"^path: '{folder}' is a folder; expected a "
                                             f"file name$"):
            pool.save(given)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"] and not any(folder.iterdir())


def test_save_into_a_folder_that_does_not_exist_names_it(pool, tmp_path) -> None:
    # a FileNotFoundError naming a temporary file: '.../missing/.pool.npz.3f9c...tmp'
    target = tmp_path / "missing" / "pool"
    with pytest.raises(ValueError) as caught:
        pool.save(target)
    assert str(caught.value) == (f"path: cannot write '{target}.npz': no folder "
                                 f"'{tmp_path / 'missing'}'")
    assert not (tmp_path / "missing").exists()


def test_save_accepts_str_path(pool: TrajectorySet, tmp_path) -> None:
    written = pool.save(str(tmp_path / "as_str"))
    assert written == tmp_path / "as_str.npz"
    assert TrajectorySet.load(str(written)).metadata == METADATA


def test_save_and_load_name_a_path_that_is_not_one(pool: TrajectorySet) -> None:
    # Path(None) was "expected str, bytes or os.PathLike object, not NoneType", and "" was
    # "PosixPath('.') has an empty name": neither named the argument
    for bad in (None, 0, ["pool.npz"]):
        with pytest.raises(TypeError, match=r"^path: expected a file path \(a str or Path\)"):
            pool.save(bad)
        with pytest.raises(TypeError, match=r"^path: expected a file path \(a str or Path\)"):
            TrajectorySet.load(bad)
    for bad in ("", "/"):
        with pytest.raises(ValueError, match=r"^path: expected a file path"):
            pool.save(bad)


def test_load_missing_file(tmp_path) -> None:
    with pytest.raises(ValueError, match="path"):
        TrajectorySet.load(tmp_path / "nowhere.npz")


def test_load_non_trajectory_npz(tmp_path) -> None:
    other = tmp_path / "other.npz"
    np.savez(other, x=np.eye(2))
    with pytest.raises(ValueError, match="path") as caught:
        TrajectorySet.load(other)
    assert "features" in str(caught.value)


@pytest.mark.parametrize("kind", ["npy", "text"])
def test_load_file_that_is_not_npz(tmp_path, kind: str) -> None:
    target = tmp_path / f"not_a_pool.{kind}"
    if kind == "npy":
        np.save(target, np.eye(2))
    else:
        target.write_text("hello, I am not an archive")
    with pytest.raises(ValueError, match="path"):
        TrajectorySet.load(target)


def _damaged_copies(written):
    """``written`` cut short at several points, and with one byte flipped at several more."""
    data = written.read_bytes()
    for cut in (0, 10, len(data) // 2, len(data) - 1):
        yield f"cut at {cut}", data[:cut]
    for place in range(40, len(data) - 40, max(1, len(data) // 12)):
        flipped = bytearray(data)
        flipped[place] ^= 0xFF
        yield f"byte {place} flipped", bytes(flipped)


def test_load_truncated_or_corrupt_file_is_a_value_error_naming_it(pool, tmp_path) -> None:
    target = tmp_path / "damaged.npz"
    for what, data in _damaged_copies(pool.save(tmp_path / "pool.npz")):
        target.write_bytes(data)
        try:
            TrajectorySet.load(target)
        except ValueError as error:
            assert str(error).startswith(f"path: '{target}'"), (what, error)
        # a flipped byte in a stored name or padding can leave a readable pool: fine


@pytest.mark.parametrize("change, why", [
    ({"metadata": np.frombuffer(b"[" * 100_000 + b"]" * 100_000, dtype=np.uint8)},
     "nested too deeply"),  # a RecursionError traceback
    ({"format_version": np.array("two")}, "format_version: expected an integer"),
    ({"format_version": np.array([1, 2])}, "format_version: expected an integer"),
])
def test_a_file_with_unreadable_parts_is_a_value_error_naming_it(pool, tmp_path, change,
                                                                    why) -> None:
    with np.load(pool.save(tmp_path / "pool.npz")) as stored:
        arrays = {**dict(stored), **change}
    target = tmp_path / "odd.npz"
    np.savez(target, **arrays)
    with pytest.raises(ValueError, match=f"^path: '{target}' holds no valid pool .*{why}"):
        TrajectorySet.load(target)


def test_a_file_that_lost_its_shared_metadata_is_refused_not_read_short(tmp_path) -> None:
    # a damaged zip directory dropped the shared_metadata entry (and format_version): the
    # file loaded, every record short of the keys the records share
    pool = TrajectorySet(np.eye(2), [{"seed": 0, "env": "E-v0"}, {"seed": 1, "env": "E-v0"}])
    with np.load(pool.save(tmp_path / "pool.npz")) as stored:
        arrays = dict(stored)
    assert TrajectorySet.load(tmp_path / "pool.npz").metadata[1] == {"seed": 1, "env": "E-v0"}
    target = tmp_path / "odd.npz"
    for lost in (["shared_metadata"], ["format_version", "shared_metadata"]):
        np.savez(target, **{k: v for k, v in arrays.items() if k not in lost})
        with pytest.raises(ValueError) as caught:
            TrajectorySet.load(target)
        assert str(caught.value) == f"path: '{target}' is not a TrajectorySet file (missing {lost})"
    for shared in (b'{"values": {"env": "E-v0"}}', b'{"values": ["E-v0"], "order": []}'):
        np.savez(target, **{**arrays, "shared_metadata": np.frombuffer(shared, np.uint8)})
        with pytest.raises(ValueError, match=rf"^path: '{target}' holds no valid pool "
                                             r"\(shared_metadata: expected"):
            TrajectorySet.load(target)
    format_1 = {"features": arrays["features"], "feature_names": arrays["feature_names"],
                "metadata": np.array(json.dumps(pool.metadata)), "format_version": np.array(1)}
    np.savez(target, **format_1)  # a format 1 file has neither, and still loads
    assert TrajectorySet.load(target).metadata == pool.metadata


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_features(bad: float) -> None:
    features = FEATURES.copy()
    features[1, 2] = bad
    with pytest.raises(ValueError, match="features"):
        TrajectorySet(features)


@pytest.mark.parametrize(
    "features",
    [np.array([1.0, 2.0, 3.0]), np.ones((2, 3, 4)), np.float64(1.0)],
    ids=["1-D", "3-D", "scalar"],
)
def test_wrong_feature_rank(features) -> None:
    with pytest.raises(ValueError, match="features"):
        TrajectorySet(features)


def test_empty_pool() -> None:
    with pytest.raises(ValueError, match="features"):
        TrajectorySet(np.zeros((0, 3)))


def test_zero_columns() -> None:
    with pytest.raises(ValueError, match="features"):
        TrajectorySet(np.zeros((3, 0)))


def test_non_numeric_features() -> None:
    with pytest.raises(TypeError, match="features"):
        TrajectorySet([["a", "b"], ["c", "d"]])
    with pytest.raises(TypeError, match="features: expected real numbers"):  # kept .real
        TrajectorySet(np.array([[1 + 2j, 0], [3, 1j]]))


@pytest.mark.parametrize("metadata", [METADATA[:3], METADATA + [{}]])
def test_wrong_metadata_length(metadata) -> None:
    with pytest.raises(ValueError, match="^metadata: expected a sequence of 4 dicts"):
        TrajectorySet(FEATURES, metadata)


@pytest.mark.parametrize("metadata", [{"seed": 1}, "abcd", 4, True])
def test_metadata_not_a_sequence_is_a_type_error(metadata) -> None:
    # these were ValueErrors, as a sequence of the wrong length is
    with pytest.raises(TypeError, match="^metadata: expected a sequence of 4 dicts"):
        TrajectorySet(FEATURES, metadata)


@pytest.mark.parametrize("values", [(1, True), (1, 1.0), ([1], [True]), (0, False)])
def test_equal_values_of_other_json_types_keep_their_types(tmp_path, values) -> None:
    pool = TrajectorySet(np.zeros((2, 2)), [{"v": value} for value in values])
    loaded = TrajectorySet.load(pool.save(tmp_path / "p.npz"))
    assert [json.dumps(m["v"]) for m in loaded.metadata] == [json.dumps(v) for v in values]


def test_metadata_that_json_cannot_hold_is_refused_before_writing(tmp_path) -> None:
    path = tmp_path / "p.npz"
    with pytest.raises(ValueError, match="metadata: record 0's keys must be strings"):
        TrajectorySet(np.zeros((2, 2)), [{1: "a"}, {1: "a"}]).save(path)
    with pytest.raises(TypeError, match="metadata: a saved pool holds its metadata as JSON"):
        TrajectorySet(np.zeros((2, 2)), [{"x": np.int64(1)}] * 2).save(path)
    with pytest.raises(ValueError, match="keys must be strings, nested ones too.*got 1"):
        TrajectorySet(np.zeros((2, 2)), [{"a": [{"b": {1: "x"}}]}] * 2).save(path)  # loaded "1"
    with pytest.raises(TypeError, match="metadata: a saved pool holds its metadata as JSON"):
        # an array beside an equal list: `==` has no one truth value (was numpy's ValueError)
        TrajectorySet(np.zeros((2, 2)), [{"a": [1, 2]}, {"a": np.array([1, 2])}]).save(path)
    assert not list(tmp_path.iterdir())


def test_metadata_entries_must_be_dicts() -> None:
    with pytest.raises(TypeError, match="metadata"):
        TrajectorySet(FEATURES, [{}, {}, 3, {}])


@pytest.mark.parametrize("names", [["a", "b"], ["a", "b", "c", "d"], []])
def test_wrong_feature_names_length(names) -> None:
    with pytest.raises(ValueError, match="feature_names"):
        TrajectorySet(FEATURES, feature_names=names)


@pytest.mark.parametrize("names", ["abc", b"abc", 3, True, {"a": 1, "b": 2, "c": 3}, [1, 2, 3]])
def test_feature_names_that_are_not_a_sequence_of_names(names) -> None:
    # "abc" was the names a, b, c; 3 was "'int' object is not iterable"; a dict was its keys
    # and [1, 2, 3] the names "1", "2", "3" (rollout_pool refused both)
    with pytest.raises(TypeError, match="^feature_names: expected a sequence of 3 names"):
        TrajectorySet(FEATURES, feature_names=names)
    assert TrajectorySet(FEATURES, feature_names=("a", "b", "c")).feature_names == ["a", "b", "c"]


@pytest.mark.parametrize(
    "shape",
    [(4, 3), (3, 2, 3), (4, 2, 2), (4, 2, 3, 1), (5, 2, 3)],
    ids=["2-D", "wrong-N", "wrong-d", "4-D", "too-many-N"],
)
def test_bad_step_features_shape(shape) -> None:
    with pytest.raises(ValueError, match="step_features"):
        TrajectorySet(FEATURES, step_features=np.zeros(shape))


@pytest.mark.parametrize("steps, error", [(_steps() + 1j, TypeError),
                                           (np.full((4, 2, 3), "a"), TypeError)],
                         ids=["complex", "text"])
def test_non_real_step_features_name_them(steps, error) -> None:
    # complex ones lost their imaginary parts with only a ComplexWarning, text failed
    # in numpy ("could not convert string to float") — as the features are refused
    from prefgym import Preference, Query

    with pytest.raises(error, match="^step_features: "):
        TrajectorySet(FEATURES, step_features=steps)
    with pytest.raises(error, match="^step_features: "):
        Query(Preference(4), FEATURES, step_features=steps)


def test_non_finite_step_features() -> None:
    steps = _steps()
    steps[0, 1, 2] = np.nan
    with pytest.raises(ValueError, match="step_features"):
        TrajectorySet(FEATURES, step_features=steps)
