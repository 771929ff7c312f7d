"""Library versions in built pools, PettingZoo's renamed envs, and version-mismatch errors."""

from __future__ import annotations

import re
import warnings
from importlib.metadata import version

import numpy as np
import pytest

from prefgym.cli import main
from prefgym.sources import build, build_pool, load_pool, replay
from prefgym.sources.replay import REPLAY_TOLERANCE
from prefgym.sources.rollout import make_env, resolve_env_id
from prefgym.trajectories import TrajectorySet

# The versions under which each bundled pool's replays reproduced its raw features bit for
# bit (docs/sources.md, "Bundled pools").
BASE = {"gymnasium": "1.4.0", "numpy": "2.4.6"}
MUJOCO = {"gymnasium": "1.4.0", "mujoco": "4.0.1", "numpy": "2.4.6"}
BUNDLED_VERSIONS = {
    "mountaincar": BASE,
    "lunarlander": {"gymnasium": "1.4.0", "box2d": "2.3.10", "numpy": "2.4.6"},
    "swimmer": MUJOCO,
    "halfcheetah": MUJOCO,
    "reacher": MUJOCO,
    "driver": {"gymnasium": "1.4.0", "highway-env": "1.12.1", "numpy": "2.4.6"},
    "multiwalker": {"pettingzoo": "1.27.0", "box2d": "2.3.10", "gymnasium": "1.4.0",
                    "numpy": "2.4.6"},
}

# halfcheetah.npz record 123 replayed under mujoco 4.1.0 (gymnasium 1.4.0, numpy 2.4.6): the
# raw features a pool built with mujoco 4.1 holds (record: [-0.0235, 0.0857, 1.7259, ...]).
HALFCHEETAH_123_MUJOCO_4_1 = [-0.5961791452016659, 0.08452937455082583, 1.7259098291397095,
                              0.03124021313111923, 0.7675246243150917]

# build_pool("multiwalker", n=8, seed=7) records 0, 2 and 5 under pettingzoo 1.28.0, where the
# env is sisl.multiwalker_v10 (the bundled pool was built with 1.27.0's multiwalker_v9).
MULTIWALKER_V10 = [
    (1665772333, {"name": "random", "params": {}}, 60,
     [0.35370922088623047, 0.008153226554562328, 9.238504179318745, 0.2281287421252475,
      4.125926494598389, 0.4]),
    (483628757, {"name": "gait", "params": {"amplitude": 0.2215, "frequency": 0.0439,
                                            "lag": 1.65, "bias": 0.025, "noise": 0.0824}}, 86,
     [-0.30164432525634766, 0.010430247431518077, 9.164287644763325, 0.13992791799124504,
      0.37563616037368774, 0.5733333333333334]),
    (1342382288, {"name": "gait", "params": {"amplitude": 0.7112, "frequency": 0.0646,
                                             "lag": 2.4471, "bias": 0.0247, "noise": 0.1434}},
     76, [0.592742919921875, 0.046055930654371253, 9.064434051513672, 0.22045072050675293,
          3.263671398162842, 0.5066666666666667]),
]


def with_pool_info(record: dict, **changes) -> dict:
    """A copy of ``record`` with ``changes`` made to its ``pool`` dict."""
    return {**record, "pool": {**record["pool"], **changes}}


# --- what pools record ------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(BUNDLED_VERSIONS))
def test_bundled_pools_record_the_versions_they_replay_under(name):
    pool = load_pool(name)
    assert all(record["pool"]["versions"] == BUNDLED_VERSIONS[name] for record in pool.metadata)


def test_built_pools_record_the_installed_versions():
    pool = build_pool("mountaincar", n=2, horizon=5, progress=False, cache=False)
    assert pool.metadata[1]["pool"]["versions"] == {"gymnasium": version("gymnasium"),
                                                   "numpy": version("numpy")}


def test_the_cache_is_not_reused_under_other_versions(tmp_path, monkeypatch):
    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(tmp_path))
    build_pool("mountaincar", n=2, horizon=5, progress=False)
    other = {"gymnasium": "1.0.0", "numpy": "1.26.4"}  # not what is installed
    monkeypatch.setattr(build, "installed_versions", lambda packages: other)
    rebuilt = build_pool("mountaincar", n=2, horizon=5, progress=False)
    assert len(list(tmp_path.glob("mountaincar-*.npz"))) == 2
    assert rebuilt.metadata[0]["pool"]["versions"] == other


# --- PettingZoo's multiwalker_v9 (1.27) and multiwalker_v10 (1.28) --------------------------


def installed_multiwalker() -> str:
    pettingzoo = pytest.importorskip("pettingzoo")
    minor = tuple(int(part) for part in pettingzoo.__version__.split(".")[:2])
    return f"pettingzoo:sisl.multiwalker_v{10 if minor >= (1, 28) else 9}"


def test_either_multiwalker_name_makes_the_installed_env_without_deprecation():
    installed = installed_multiwalker()
    for env_id in ("pettingzoo:sisl.multiwalker_v9", "pettingzoo:sisl.multiwalker_v10"):
        assert resolve_env_id(env_id) == installed
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            make_env(env_id, {"n_walkers": 3}).close()
        assert not [w for w in caught if "make function" in str(w.message)]
    assert build_pool("multiwalker", n=1, horizon=3, progress=False,
                      cache=False).metadata[0]["env"] == installed
    with pytest.raises(ValueError, match=r"^env_id: pettingzoo 1\.2[78]\.0 has no "
                                         r"'sisl\.multiwalker_v8' \(.+\); prefgym is tested "
                                         r"with: pip install 'pettingzoo\[sisl\][^']+'$"):
        make_env("pettingzoo:sisl.multiwalker_v8")


@pytest.mark.parametrize("index", [0, 1, 2])
def test_multiwalker_v10_records_replay_bit_for_bit(index):
    installed_multiwalker()
    template = load_pool("multiwalker").metadata[0]
    seed, policy, steps, raw = MULTIWALKER_V10[index]
    record = with_pool_info({**template, "env": "pettingzoo:sisl.multiwalker_v10", "seed": seed,
                             "policy": policy, "steps": steps, "raw_features": raw},
                            versions={**template["pool"]["versions"], "pettingzoo": "1.28.0"})
    rollout, replayed = replay(record)
    assert len(rollout) == steps
    np.testing.assert_array_equal(replayed, raw)


@pytest.mark.parametrize("index", [0, 500, 999])
def test_multiwalker_v9_records_replay_bit_for_bit(index):
    installed_multiwalker()
    record = load_pool("multiwalker").metadata[index]
    assert record["env"] == "pettingzoo:sisl.multiwalker_v9"
    rollout, replayed = replay(record)
    assert len(rollout) == record["steps"]
    np.testing.assert_array_equal(replayed, record["raw_features"])


# --- replays that do not reproduce their record -----------------------------------------------


def test_a_pool_from_another_mujoco_names_the_version_it_needs():
    pytest.importorskip("mujoco")
    bundled = load_pool("halfcheetah").metadata[123]
    record = with_pool_info({**bundled, "raw_features": HALFCHEETAH_123_MUJOCO_4_1},
                            versions={**bundled["pool"]["versions"], "mujoco": "4.1.0"})
    if version("mujoco") == "4.1.0":
        np.testing.assert_array_equal(replay(record)[1], HALFCHEETAH_123_MUJOCO_4_1)
        return
    installed = re.escape(version("mujoco"))
    with pytest.raises(ValueError, match=(
            r"^record: the replayed raw features differ from its raw_features \(largest "
            r"difference 0\.573\); it was built with .*mujoco 4\.1\.0.* and .*mujoco "
            rf"{installed}.* installed; install the recorded versions?: pip install "
            r".*'mujoco==4\.1\.0'")):
        replay(record)


@pytest.mark.filterwarnings("ignore:.*LunarLander-v2 is out of date")
def test_a_missing_env_id_names_the_recorded_version():
    pytest.importorskip("Box2D")
    bundled = load_pool("lunarlander").metadata[3]
    record = with_pool_info({**bundled, "env": "LunarLander-v2"}, versions={"gymnasium": "0.29.1"})
    message = ("env_id: Environment version v2 for `LunarLander` is deprecated. Please use "
               "`LunarLander-v3` instead; it was built with gymnasium 0.29.1 and gymnasium "
               f"{version('gymnasium')} is installed; install the recorded version: "
               "pip install 'gymnasium==0.29.1'")
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        replay(record)


def test_mismatches_that_no_version_explains():
    pool = build_pool("mountaincar", n=1, horizon=5, progress=False, cache=False)
    record = {**pool.metadata[0]}
    record["raw_features"] = [record["raw_features"][0] + 1e-9, *record["raw_features"][1:]]
    differ = ("record: the replayed raw features differ from its raw_features (largest "
              "difference 1e-09)")
    rebuild = "rebuild the pool: prefgym build-pool mountaincar --pool-size 1 --horizon 5 --seed 0"
    same = (f"{differ} under the library versions it was built with (gymnasium "
            f"{version('gymnasium')}, numpy {version('numpy')}): the record was altered or "
            "this simulator is not deterministic here")
    cases = [
        (record, same),
        (with_pool_info(record, recipe_version=0),
         f"{differ}; it was built by feature recipe 0 and this prefgym computes recipe 1; "
         f"{rebuild}"),
        ({**record, "pool": {k: v for k, v in record["pool"].items() if k != "versions"}},
         f"{differ}; it does not record the library versions it was built with; {rebuild}"),
    ]
    for bad, message in cases:
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            replay(bad)
    replay(pool.metadata[0])  # the untouched record replays


def test_render_of_a_mismatching_record_is_one_line_and_exit_2(tmp_path, capsys):
    pool = build_pool("mountaincar", n=1, horizon=5, progress=False, cache=False)
    record = with_pool_info(pool.metadata[0], versions={"gymnasium": "0.29.1",
                                                        "numpy": version("numpy")})
    record["raw_features"] = [0.0, 0.0, 0.0]
    path = TrajectorySet(pool.features, [record]).save(tmp_path / "pool.npz")
    assert main(["render", str(path), "0", "-o", str(tmp_path / "clip.gif")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("prefgym: error: record: the replayed raw features differ")
    assert err.endswith("; install the recorded version: pip install 'gymnasium==0.29.1'\n")
    assert err.count("\n") == 1 and not (tmp_path / "clip.gif").exists()


def test_rounding_noise_within_the_tolerance_replays():
    pool = build_pool("mountaincar", n=4, horizon=5, progress=False, cache=False)
    record = {**pool.metadata[1]}
    raw = np.array(record["raw_features"])
    scale = np.array(record["pool"]["scale"])
    record["raw_features"] = (raw + 0.5 * REPLAY_TOLERANCE * scale).tolist()  # a few ulps
    np.testing.assert_array_equal(replay(record)[1], raw)  # the replay's own features
    record["raw_features"] = (raw + 2 * REPLAY_TOLERANCE * scale).tolist()
    with pytest.raises(ValueError, match="differ from its raw_features"):
        replay(record)


def test_bundled_driver_trajectories_replay_under_the_installed_highway_env():
    pytest.importorskip("highway_env")
    pool = load_pool("driver")
    for index in (0, 24, 45):  # a few ulps apart under highway-env 1.12.2 (built with 1.12.1)
        raw = replay(pool.metadata[index])[1]
        np.testing.assert_allclose(raw, pool.metadata[index]["raw_features"], rtol=0,
                                   atol=1e-14)
