"""Learned query policies: equivariance, masks, training, save/load and the commands."""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
import subprocess
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import prefgym_in_process

pytest.importorskip("sb3_contrib")
torch = pytest.importorskip("torch")

import prefgym  # noqa: E402
from prefgym.learned import TrainConfig, load_policy, train  # noqa: E402
from prefgym.learned.agent import LearnedPolicy  # noqa: E402
from prefgym.learned.invariants import candidate_invariants  # noqa: E402
from prefgym.learned.kind_policy import KindScorer  # noqa: E402
from prefgym.learned.sb3_policy import CandidatePolicy  # noqa: E402
from prefgym.learned.scorer import EquivariantScorer  # noqa: E402
from prefgym.policies import make  # noqa: E402

torch.set_num_threads(1)
SMALL = {"budget": 8, "num_candidates": 12, "pool_size": 30, "num_samples": 100,
         "resample_pool": True}


_SPACE_ENV = gym.make("prefgym/Synthetic-v0")
SPACES = (_SPACE_ENV.observation_space, _SPACE_ENV.action_space)


def fresh_policy(env: gym.Env, seed: int = 0) -> CandidatePolicy:
    torch.manual_seed(seed)
    return CandidatePolicy(env.observation_space, env.action_space, lambda _: 3e-4)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple:
    out = tmp_path_factory.mktemp("run")
    config = TrainConfig(steps=2048, out=str(out), env_options=SMALL, n_envs=4, n_steps=64,
                         batch_size=128, n_epochs=2, eval_every=1024, eval_seeds=2)
    return train(config, progress=False), config


def test_logits_permute_with_the_candidates_and_ignore_slate_order():
    env = gym.make("prefgym/Synthetic-v0", query_size=3, **SMALL)
    observation, _ = env.reset(seed=3)
    env.step(0)
    observation = env.unwrapped.observation()
    policy = fresh_policy(env)
    for parameter in policy.parameters():  # a random, non-trivial network
        torch.nn.init.normal_(parameter, std=0.5)
    logits = policy.candidate_logits(observation)[0]
    rng = np.random.default_rng(0)
    order = rng.permutation(len(logits))
    permuted = {**observation, "candidates": observation["candidates"][order],
                "utilities": observation["utilities"][order],
                "action_mask": observation["action_mask"][order]}
    np.testing.assert_allclose(policy.candidate_logits(permuted)[0], logits[order], rtol=1e-5,
                               atol=1e-6)
    shuffled = {**observation, "candidates": observation["candidates"][:, [2, 0, 1]],
                "utilities": observation["utilities"][:, [2, 0, 1]]}
    np.testing.assert_allclose(policy.candidate_logits(shuffled)[0], logits, atol=1e-4)
    assert np.ptp(logits) > 1e-3  # the check is not vacuous


def test_chunked_scoring_equals_the_training_forward_pass(monkeypatch):
    from prefgym.learned import sb3_policy

    env = gym.make("prefgym/Synthetic-v0", **SMALL)
    observation, _ = env.reset(seed=2)
    policy = fresh_policy(env)
    tensors, _ = policy.obs_to_tensor(observation)
    with torch.no_grad():
        reference = policy.get_distribution(tensors).distribution.logits[0].numpy()
    monkeypatch.setattr(sb3_policy, "_CHUNK", 5)
    logits = policy.candidate_logits(observation)[0]
    np.testing.assert_allclose(logits - logits.max(), reference - reference.max(), atol=1e-5)


def test_invariants_match_numpy_and_do_not_depend_on_rotating_the_features():
    env = gym.make("prefgym/Synthetic-v0", dim=5, **SMALL)
    env.reset(seed=1)
    for action in range(3):
        observation, *_ = env.step(action)
    base = env.unwrapped
    tensors = [torch.as_tensor(observation[key][None], dtype=torch.float64)
               for key in ("belief", "candidates", "utilities", "action_mask")]
    members = candidate_invariants(*tensors).members[0].numpy()
    # For a linear belief with β = 1 the utility statistics are m·c and √(cᵀΣc).
    features = base.trajectories.features[base.candidate_slates]
    centred = features - features.mean(axis=1, keepdims=True)
    covariance = base.belief.covariance
    mean = base.belief.mean * np.sqrt(1 - np.trace(covariance))
    np.testing.assert_allclose(members[..., 0], centred @ mean, atol=1e-5)
    np.testing.assert_allclose(members[..., 1] ** 2,
                               np.einsum("ckd,de,cke->ck", centred, covariance, centred),
                               atol=1e-5)
    np.testing.assert_allclose(members[..., 2], np.linalg.norm(centred, axis=2), atol=1e-5)
    globals_ = candidate_invariants(*tensors).globals[0].numpy()
    np.testing.assert_allclose(globals_[0], np.trace(covariance), atol=1e-5)
    # Rotating the feature space (and the belief with it) changes none of the invariants.
    rotation, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((5, 5)))
    rotated_belief = np.concatenate([base.belief.mean @ rotation.T,
                                     (rotation @ covariance @ rotation.T)[np.triu_indices(5)],
                                     tensors[0][0, -2:].numpy()])
    rotated = candidate_invariants(torch.as_tensor(rotated_belief[None]),
                                   torch.as_tensor((features @ rotation.T)[None]),
                                   tensors[2], tensors[3])
    np.testing.assert_allclose(rotated.members[0].numpy(), members, atol=1e-6)
    np.testing.assert_allclose(rotated.globals[0].numpy(), globals_, atol=1e-6)


def invariant_inputs(batch=2, count=4, size=2, dim=3) -> list:
    """Zero tensors of the shapes candidate_invariants takes."""
    return [torch.zeros(batch, dim + dim * (dim + 1) // 2 + 2),
            torch.zeros(batch, count, size, dim), torch.zeros(batch, count, size, 2),
            torch.ones(batch, count)]


@pytest.mark.parametrize("mask_shape", [(2, 5), (2,), (1, 4), (2, 4, 1)])
def test_invariants_name_a_mask_of_another_shape(mask_shape):
    # a mask of any other shape was taken as it was
    belief, candidates, utilities, _ = invariant_inputs()
    with pytest.raises(ValueError, match=r"^mask: expected shape \(2, 4\), got "
                                         + re.escape(str(mask_shape))):
        candidate_invariants(belief, candidates, utilities, torch.ones(mask_shape))


@pytest.mark.parametrize("shape", [(4, 2, 3), (2, 4, 2, 3, 1), ()])
def test_invariants_name_candidates_that_are_not_4_d(shape):
    # was "not enough values to unpack (expected 4, got 3)"
    belief, _, utilities, mask = invariant_inputs()
    with pytest.raises(ValueError, match=r"^candidates: expected shape \(B, C, K, d\), got "
                                         + re.escape(str(shape))):
        candidate_invariants(belief, torch.zeros(shape), utilities, mask)


@pytest.mark.parametrize("batch_size", [1, 3])
@pytest.mark.parametrize("deterministic", [True, False])
def test_the_policy_never_picks_a_masked_candidate(batch_size, deterministic):
    env = gym.make("prefgym/Synthetic-v0", batch_size=batch_size, **SMALL)
    observation, _ = env.reset(seed=0)
    policy = LearnedPolicy(fresh_policy(env), deterministic=deterministic, seed=0)
    base, rng = env.unwrapped, np.random.default_rng(1)
    for _ in range(200):
        legal = rng.permutation(base.num_candidates)[: rng.integers(batch_size, 4)]
        mask = np.zeros(base.num_candidates, dtype=np.int8)
        mask[legal] = 1
        picks = np.atleast_1d(policy({**observation, "action_mask": mask}, env))
        assert set(picks.tolist()) <= set(legal.tolist())
        assert len(set(picks.tolist())) == batch_size


def test_smoke_training_saves_loads_and_evaluates(trained):
    path, config = trained
    summary = json.loads((path.parent / "config.json").read_text())
    assert summary["trained_steps"] == 2048 and summary["config"]["env_options"] == SMALL
    lines = (path.parent / "evaluations.jsonl").read_text().splitlines()
    assert [json.loads(line)["steps"] for line in lines] == [1024, 2048]
    assert {"auc", "auc_mi_candidates", "auc_mi_pool"} <= set(json.loads(lines[-1]))
    assert (path.parent / "checkpoints" / "model_2048.zip").is_file()
    policy = make(f"ppo:{path}")
    assert policy.name == f"ppo:{path}"
    result = prefgym.evaluate(policy, "prefgym/Synthetic-v0", [5, 6], **SMALL)
    assert result.alignment.shape == (2, SMALL["budget"] + 1)
    assert result.invalid_actions.sum() == 0
    assert np.isfinite(result.alignment).all() and result.alignment[:, -1].mean() > 0.2


def test_save_load_round_trip_gives_identical_actions(trained, tmp_path):
    from sb3_contrib import MaskablePPO

    path, _ = trained
    model = MaskablePPO.load(path, device="cpu")
    model.save(tmp_path / "again.zip")
    first, second = LearnedPolicy(model.policy), load_policy(tmp_path / "again.zip")
    env = gym.make("prefgym/Synthetic-v0", **SMALL)
    for seed in range(3):
        observation, _ = env.reset(seed=seed)
        for _ in range(SMALL["budget"]):
            action = first(observation, env)
            assert second(observation, env) == action
            observation, *_ = env.step(action)


def test_a_policy_trained_at_d4_acts_on_other_pools_and_all_pairs(trained):
    policy = load_policy(trained[0].parent)
    env = gym.make("prefgym/Synthetic-v0", dim=6, pool_size=25, num_candidates=None, budget=3)
    result = prefgym.evaluate(policy, env, 1)
    assert env.unwrapped.num_candidates == 300 and result.invalid_actions.sum() == 0


def test_bad_arguments_name_the_argument(tmp_path):
    with pytest.raises(ValueError, match="gamma"):
        train(TrainConfig(steps=10, out=str(tmp_path), gamma=1.5))
    with pytest.raises(ValueError, match="env_id"):
        train(TrainConfig(steps=10, out=str(tmp_path), env_id="prefgym/Nope-v0"))
    with pytest.raises(ValueError, match="imitate: policy: unknown value 'nosuch'"):
        train(TrainConfig(steps=10, out=str(tmp_path), imitate="nosuch"))
    with pytest.raises(ValueError, match="imitate: cloning a batch policy .* agents=True"):
        train(TrainConfig(steps=10, out=str(tmp_path), imitate="mutual_information",
                          env_options={"batch_size": 2}))
    assert not list(tmp_path.iterdir())  # refused before anything was written
    with pytest.raises(ValueError, match="path"):
        load_policy(tmp_path / "missing.zip")
    with pytest.raises(TypeError, match="policy"):
        LearnedPolicy(object())
    env = gym.make("prefgym/Synthetic-v0", action_mode="slates", budget=2)
    observation, _ = env.reset(seed=0)
    learned = LearnedPolicy(fresh_policy(gym.make("prefgym/Synthetic-v0")))
    with pytest.raises(ValueError, match="action_mode='candidates'"):
        learned(observation, env)


def test_learned_policy_names_a_name_that_is_not_a_str():
    with pytest.raises(TypeError, match=r"^name: expected a str, got int"):  # 5 was taken
        LearnedPolicy(fresh_policy(_SPACE_ENV), name=5)


def test_learned_policy_names_an_env_that_is_not_one():
    env = gym.make("prefgym/Synthetic-v0", **SMALL)
    observation, _ = env.reset(seed=0)
    # was "'str' object has no attribute 'unwrapped'"
    with pytest.raises(TypeError, match=r"^env: expected the gymnasium.Env .*, got str"):
        LearnedPolicy(fresh_policy(env))(observation, "x")


@pytest.mark.parametrize("count", [11, 13])
def test_learned_policy_names_a_mask_of_another_length(count):
    # was numpy's "operands could not be broadcast together", naming nothing
    env = gym.make("prefgym/Synthetic-v0", **SMALL)
    observation, _ = env.reset(seed=0)
    wrong = {**observation, "action_mask": np.ones(count, dtype=np.int8)}
    with pytest.raises(ValueError, match=r"^observation\['action_mask'\]: expected shape "
                                         rf"\(12,\) \(the env's actions\), got \({count},\)"):
        LearnedPolicy(fresh_policy(env))(wrong, env)


class Where:
    """A path-like object that is not a Path (what os.fspath takes)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __fspath__(self) -> str:
        return str(self.path)


def test_load_policy_takes_a_path_like_object(tmp_path):
    # it was refused ("path: expected a str or Path"), though model_file takes one
    from sb3_contrib import MaskablePPO

    env = gym.make("prefgym/Synthetic-v0", **SMALL)
    MaskablePPO(CandidatePolicy, env, n_steps=16, batch_size=16, device="cpu").save(
        tmp_path / "model.zip")
    policy = load_policy(Where(tmp_path))
    assert policy.name == f"ppo:{tmp_path}" and isinstance(policy.policy, CandidatePolicy)
    with pytest.raises(TypeError, match=r"^path: expected a file path \(a str or Path\), got int"):
        load_policy(5)


@pytest.mark.parametrize("deterministic", ["yes", None])
def test_load_policy_names_a_bad_deterministic_before_reading_the_path(tmp_path, deterministic):
    # it was checked after loading: a missing model was named first, a good one read first
    with pytest.raises(TypeError, match=r"^deterministic: expected True or False"):
        load_policy(tmp_path / "missing.zip", deterministic=deterministic)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """``prefgym *args``, in this process."""
    return prefgym_in_process(*args)


def test_train_command_writes_the_model_and_its_config_and_never_overwrites(tmp_path):
    args = ("train", "--steps", "300", "--out", str(tmp_path), "--n-envs", "2",
            "--eval-every", "0", "--eval-seeds", "2", "--budget", "4", "--num-candidates", "8",
            "--pool-size", "20", "--resample-pool", "--seed", "7")
    result = run_cli(*args)
    assert result.returncode == 0, result.stderr
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["config"]["seed"] == 7 and config["trained_steps"] == 512  # 2 rollouts
    assert config["config"]["env_options"] == {"budget": 4, "num_candidates": 8,
                                               "pool_size": 20, "resample_pool": True}
    assert (tmp_path / "model.zip").is_file() and "(512 steps)" in result.stdout
    # The bar counts to the steps trained: 300 rounded up to whole rollouts of 2 × 128.
    assert "512/512" in result.stderr and "/300" not in result.stderr
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    again = run_cli(*args, "--quiet")
    assert again.returncode == 2 and again.stderr.splitlines() == [
        f"prefgym: error: --out: '{tmp_path}' is not empty (a previous run?); prefgym train "
        "never overwrites one: use another folder, or delete it"]
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_a_full_disk_during_training_is_one_line(tmp_path, disk_room, capsys):
    # an OSError traceback from the first checkpoint
    from prefgym import cli

    out = tmp_path / "run"
    assert cli.main(["train", "--steps", "128", "--out", str(out), "--n-envs", "1",
                     "--eval-seeds", "1", "--budget", "3", "--num-candidates", "8",
                     "--pool-size", "20", "--quiet"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"prefgym: error: --out: cannot write into '{out}' (No space left on device)"]
    assert not list((out / "checkpoints").iterdir()) and not (out / "model.zip").exists()


def test_an_oserror_that_is_not_the_disk_is_not_called_one(tmp_path, monkeypatch):
    # every OSError of training was reported as "--out: cannot write into ..."
    import errno
    import os

    def broken_pipe(descriptor):
        raise OSError(errno.EPIPE, "Broken pipe")

    monkeypatch.setattr(os, "fsync", broken_pipe)
    config = TrainConfig(steps=128, out=str(tmp_path / "run"), n_envs=1, eval_seeds=1,
                         env_options={"budget": 3, "num_candidates": 8, "pool_size": 20})
    with pytest.raises(BrokenPipeError):
        train(config, progress=False)


@pytest.mark.parametrize("args, message", [
    (("train", "--steps", "0", "--out", "x"), "argument --steps"),
    (("train", "--steps", "10"), "the following arguments are required: --out"),
    (("train", "--steps", "10", "--out", "x", "--gamma", "2"), "--gamma: expected a number"),
    (("train", "--steps", "10", "--out", "x", "--env", "prefgym/Nope-v0"),
     "--env: unknown id 'prefgym/Nope-v0'"),
    (("train", "--steps", "10", "--out", "x", "--query-type", "essay"),
     "argument --query-type: invalid choice: 'essay'"),
    (("train", "--steps", "10", "--out", "x", "--reward", "money"),
     "argument --reward: invalid choice: 'money'"),
    (("train", "--steps", "10", "--out", "x", "--query-size", "1"),
     "--query-size: expected an integer ≥ 2"),
    (("learned", "report", "--model", "missing.zip"), "--model: no saved model at"),
    (("learned", "timing", "--model", "missing.zip"), "--model: no saved model at"),
    (("train", "--steps", "10", "--out", "x", "--budget", str(10**30)),
     "argument --budget: expected a positive integer up to 2,147,483,647"),
    (("train", "--steps", "10", "--out", "x", "--hidden", "100000"),
     "argument --hidden: expected an integer from 1 to 4096"),
    (("train", "--steps", "10", "--out", "x", "--seed", "-1"),
     "argument --seed: expected an integer from 0 to 4294967295"),
    (("train", "--steps", "10", "--out", ""), "argument --out: expected a file or folder name"),
])
def test_bad_command_lines_print_one_line_and_exit_2(args, message, tmp_path):
    result = prefgym_in_process(*args, cwd=tmp_path)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"prefgym: error: {message}"), lines
    assert not list(tmp_path.iterdir())  # nothing written


def test_learned_report_names_pool_for_a_missing_pool_file(trained, tmp_path):
    # it said --model (the report maps the model loader's "path" to --model)
    path, _ = trained
    missing = tmp_path / "missing.npz"
    result = run_cli("learned", "report", "--model", str(path), "--seeds", "2", "--pool",
                     str(missing))
    assert result.returncode == 2 and result.stderr.splitlines() == [
        f"prefgym: error: --pool: no trajectory file at '{missing}'"]


def test_learned_report_warns_that_few_seeds_give_too_narrow_intervals(trained):
    path, _ = trained
    result = run_cli("learned", "report", "--model", str(path), "--seeds", "2", "--budget", "3",
                     "--num-candidates", "12", "--pool-size", "30", "--num-samples", "100")
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-1].startswith(
        "Only 2 seeds: these 95 % intervals are too narrow to support a claim")


def test_learned_timing_takes_budget_and_the_old_queries_with_a_warning(tmp_path):
    result = run_cli("learned", "timing", "--model", str(tmp_path / "missing.zip"),
                     "--queries", "3")
    assert result.returncode == 2 and result.stderr.splitlines() == [
        "prefgym: warning: --queries is deprecated; use --budget",
        f"prefgym: error: --model: no saved model at '{tmp_path / 'missing.zip'}'"]
    assert "--budget T" in run_cli("learned", "timing", "--help").stdout


def test_learned_timing_names_env_for_an_env_without_every_pair_as_candidates(tmp_path):
    # it said "num_candidates: …", an option the command does not have
    result = run_cli("learned", "timing", "--model", str(tmp_path / "missing.zip"), "--env",
                     "prefgym/QueryKinds-v0")
    assert result.returncode == 2 and result.stderr.splitlines() == [
        "prefgym: error: --env: timing makes every K-subset of the pool a candidate, which "
        "prefgym/QueryKinds-v0 cannot (expected C random candidates per kind (an int))"]


@pytest.mark.parametrize("folder", [False, True])  # ppo:DIR was never checked
def test_compare_refuses_episodes_of_a_replaced_model(trained, tmp_path, folder):
    import shutil

    from prefgym.benchmark import CompareConfig, compare

    path, _ = trained
    model = tmp_path / "model.zip"
    shutil.copy(path, model)
    spec = f"ppo:{tmp_path if folder else model}"
    config = CompareConfig(envs=("prefgym/Synthetic-v0",), policies=(spec,),
                           seeds=1, budget=3, num_candidates=12,
                           env_options={"pool_size": 30, "num_samples": 100})
    first = compare(config, tmp_path / "out", progress=False)
    assert first[0]["model_sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()
    assert compare(config, tmp_path / "out", progress=False) == first  # the same file: kept
    shutil.copy(path.parent / "checkpoints" / "model_1024.zip", model)  # retrained
    with pytest.raises(ValueError, match="policies: the model file of .* is not the one"):
        compare(config, tmp_path / "out", progress=False)  # reported the old model's results


def test_compare_refuses_one_model_under_two_spellings(trained):
    from prefgym.benchmark import CompareConfig

    path, _ = trained
    for specs in ((f"ppo:{path.parent}", f"ppo:{path}"),
                  (f"ppo:{path}", f"ppo:{path.parent}/./model.zip")):
        with pytest.raises(ValueError, match="policies: .* are the same policy"):
            CompareConfig(envs=("prefgym/Synthetic-v0",), policies=specs, seeds=1,
                          budget=3).validate()


def test_each_checkpoint_is_the_policy_after_its_steps(tmp_path):
    # validations ran mid-rollout, before that rollout's update: model_512.zip (and the
    # final validation) held the policy one update before model.zip
    config = TrainConfig(steps=512, out=str(tmp_path / "run"), env_options=SMALL, n_envs=2,
                         n_steps=128, batch_size=128, n_epochs=1, eval_every=256,
                         eval_seeds=2)
    path = train(config, progress=False)
    final = load_policy(path).policy.state_dict()
    checkpoint = load_policy(path.parent / "checkpoints" / "model_512.zip").policy.state_dict()
    assert all(torch.equal(final[name], checkpoint[name]) for name in final)
    first = load_policy(path.parent / "checkpoints" / "model_256.zip").policy.state_dict()
    assert not all(torch.equal(final[name], first[name]) for name in final)  # trained on
    assert "eval/auc" in (path.parent / "progress.csv").read_text().splitlines()[0]


def test_a_folder_in_use_by_another_run_is_refused_and_a_failed_run_leaves_none(tmp_path):
    from prefgym.learned.training import _claimed

    out = tmp_path / "run"
    with _claimed(out):  # a run in progress: a second one started now mixed their files
        with pytest.raises(ValueError, match="out: .*(in use by another|not empty)"):
            train(TrainConfig(steps=256, out=str(out), env_options=SMALL))
    assert not out.exists()  # made, left empty, removed
    with pytest.raises(ValueError), _claimed(out):
        raise ValueError("a run that fails before writing anything")
    assert not out.exists()


@pytest.mark.parametrize("options, error, name", [
    ({"ent_coef": float("nan")}, ValueError, "ent_coef"),  # died mid-training
    ({"ent_coef": float("inf")}, ValueError, "ent_coef"),  # so did this
    ({"out": 5}, TypeError, "out"),  # a bare TypeError from pathlib
    ({"learning_rate": "0.001"}, TypeError, "learning_rate"),
    ({"seed": -1}, ValueError, "seed"), ({"seed": 1.5}, TypeError, "seed"),
    ({"seed": "0"}, TypeError, "seed"),  # a wrong type was a ValueError, as -1 is
    ({"steps": "256"}, TypeError, "steps"), ({"n_envs": 1.5}, TypeError, "n_envs"),
    ({"hidden": 0}, ValueError, "hidden"), ({"n_epochs": True}, TypeError, "n_epochs"),
    ({"seed": 10_000}, ValueError, "seed"),  # trained on the validation episodes
    ({"n_envs": 10_001}, ValueError, "n_envs"),  # "seed: ... in 0..-1", for seed 0
    ({"env_options": {**SMALL, "trajectories": Path("pool.npz")}}, TypeError, "env_options"),
    ({"eval_seeds": 10_001}, ValueError, "eval_seeds"),  # validated on the test seeds
    ({"env_options": {**SMALL, 1: 2}}, TypeError, "env_options"),  # "keywords must be strings"
    ({"env_options": {**SMALL, "action_mode": "slates"}}, ValueError,  # crashed after work
     r"env_options\['action_mode'\]"),
    ({"env_options": {**SMALL, "batch_size": "5"}, "imitate": "random"}, TypeError,
     r"env_options\['batch_size'\]"),  # a bare TypeError comparing str and int
    ({"batch_size": 1}, ValueError, "batch_size"),  # NaN advantages: died mid-training
    ({"n_envs": 1, "n_steps": 1}, ValueError, "batch_size"),  # one step per update
    ({"n_envs": 1, "n_steps": 17, "batch_size": 16}, ValueError, "batch_size"),  # 16 + 1
])
def test_bad_training_options_are_named_before_any_work(tmp_path, options, error, name):
    with pytest.raises(error, match=f"^{name}: "):
        train(TrainConfig(**{"steps": 256, "out": str(tmp_path / "run"), "env_options": SMALL,
                             **options}))
    assert not (tmp_path / "run").exists()


def test_numpy_numbers_in_a_train_config_count_as_the_plain_ones(tmp_path):
    # the integers passed positive_int, then the JSON check refused them ("seed: expected
    # JSON values ... int64 is not JSON serializable"): no run from np.arange(...) seeds
    options = {**SMALL, "budget": np.int64(SMALL["budget"])}  # as CompareConfig takes them
    config = TrainConfig(steps=np.int64(64), out=str(tmp_path / "run"), env_options=options,
                         seed=np.int64(3), n_envs=np.int64(2), n_steps=np.int64(32),
                         batch_size=np.int64(64), n_epochs=np.int64(1), eval_every=np.int64(0),
                         eval_seeds=np.int64(2), learning_rate=np.float32(1e-3))
    path = train(config, progress=False)
    saved = json.loads((path.parent / "config.json").read_text())["config"]
    assert (saved["seed"], saved["steps"], saved["n_envs"], saved["eval_seeds"]) == (3, 64, 2, 2)
    assert saved["learning_rate"] == float(np.float32(1e-3))
    assert type(config.seed) is int and type(config.learning_rate) is float
    assert saved["env_options"] == SMALL and type(config.env_options["budget"]) is int


@pytest.mark.parametrize("draw", [{"focus_candidates": 10}, {"candidate_search": True}])
def test_training_on_focused_or_searched_candidates_validates_against_mi_over_the_pool(
        tmp_path, draw):
    # the pool baseline's slate-mode env was made with these candidate-mode options and
    # refused them: no run could train on the candidates it would be used with
    options = {**SMALL, **draw}
    config = TrainConfig(steps=64, out=str(tmp_path / "run"), env_options=options, n_envs=2,
                         n_steps=32, batch_size=64, n_epochs=1, eval_every=0, eval_seeds=2)
    path = train(config, progress=False)
    record = json.loads((path.parent / "evaluations.jsonl").read_text().splitlines()[-1])
    pool = gym.make("prefgym/Synthetic-v0", **{**SMALL, "action_mode": "slates"})
    result = prefgym.evaluate(make("mutual_information"), pool, [10_000, 10_001])
    assert record["auc_mi_pool"] == pytest.approx(
        float(prefgym.evaluation.episode_auc(result, pool).mean()))


def test_training_with_a_non_linear_person_rates_by_kendall_tau_in_strict_json(tmp_path):
    # alignment does not apply: the AUCs were NaN, and evaluations.jsonl / config.json held
    # NaN, which strict JSON parsers refuse
    options = {**SMALL, "person": "gp"}
    config = TrainConfig(steps=64, out=str(tmp_path / "run"), env_options=options, n_envs=2,
                         n_steps=32, batch_size=64, n_epochs=1, eval_every=0, eval_seeds=2)
    path = train(config, progress=False)
    strict = {"parse_constant": lambda name: pytest.fail(f"{name} in the JSON")}
    record = json.loads((path.parent / "evaluations.jsonl").read_text().splitlines()[-1],
                        **strict)
    json.loads((path.parent / "config.json").read_text(), **strict)
    assert record["measure"] == "kendall_tau" and "kendall_tau_final" in record
    pool = gym.make("prefgym/Synthetic-v0", **{**options, "action_mode": "slates"})
    result = prefgym.evaluate(make("mutual_information"), pool, [10_000, 10_001])
    assert record["auc_mi_pool"] == pytest.approx(
        float(prefgym.evaluation.episode_auc(result, pool, "kendall_tau").mean()))
    assert np.isfinite([record["auc"], record["auc_mi_candidates"]]).all()


def test_the_learned_report_rates_by_kendall_tau_for_a_non_linear_person(trained):
    # it failed with "every baseline's mean is NaN" (the areas under alignment curves)
    from prefgym.learned_report import auc_table

    path, _ = trained
    rows = {row["policy"]: row for row in auc_table(str(path), "prefgym/Synthetic-v0", 2,
                                                    person="gp", **SMALL)}
    assert {row["measure"] for row in rows.values()} == {"kendall_tau"}
    assert np.isfinite([row["auc"] for row in rows.values()]).all()
    assert rows[rows["learned"]["best"]]["minus_best"] == 0.0


def test_the_learned_report_never_plays_the_imitation_seeds(trained):
    from prefgym.learned_report import auc_table

    path, _ = trained
    with pytest.raises(ValueError, match=r"^seeds: expected at most 10000, so that the test "
                                         r"never plays the imitation episodes"):
        auc_table(str(path), "prefgym/Synthetic-v0", 10_001, **SMALL)


def test_the_learned_reports_name_their_model_argument(tmp_path):
    # the loader's "path: no saved model at ..." named an argument they do not have
    from prefgym.learned_report import auc_table, decision_times

    missing = str(tmp_path / "model.zip")
    for report in (auc_table, decision_times):
        with pytest.raises(ValueError, match="^model: no saved model at"):
            report(missing, "prefgym/Synthetic-v0")


def test_the_learned_report_names_its_model_when_the_model_cannot_act_in_the_env(trained):
    # compare's check of the policy it cannot run named "policies", which the report (and
    # `prefgym learned report`, whose flag is --model) has not
    from prefgym.learned_report import auc_table

    path = str(trained[0])
    with pytest.raises(ValueError, match=rf"^model: 'ppo:{re.escape(path)}' cannot act in "
                                         r"prefgym/QueryKinds-v0 .*another kind of env"):
        auc_table(path, "prefgym/QueryKinds-v0", 2, pool_size=30, num_candidates=4)
    result = prefgym_in_process("learned", "report", "--model", path, "--env",
                                "prefgym/QueryKinds-v0", "--seeds", "2", "--pool-size", "30")
    assert result.returncode == 2
    assert result.stderr.startswith(f"prefgym: error: --model: 'ppo:{path}' cannot act in "
                                    "prefgym/QueryKinds-v0"), result.stderr


@pytest.mark.parametrize("path", [None, 5, ["model.zip"]])
def test_model_file_names_a_path_that_is_not_one(path):
    # it was Path()'s "expected str, bytes or os.PathLike object, not NoneType"
    from prefgym.learned import model_file

    with pytest.raises(TypeError, match=r"^path: expected a file path"):
        model_file(path)


@pytest.mark.parametrize("make, name", [
    (lambda value: CandidatePolicy(*SPACES, lambda _: 3e-4, hidden=value), "hidden"),
    (lambda value: EquivariantScorer(4, value), "heads"),
    (lambda value: KindScorer(value), "hidden"),
])
def test_a_bool_scorer_size_is_named_and_a_numpy_one_is_taken(make, name):
    # True was torch's "empty(): argument 'size' ... must be tuple of ints", naming nothing;
    # np.int64(4) was "hidden: expected a positive int, got np.int64(4)"
    with pytest.raises(TypeError, match=rf"^{name}: expected an integer, got bool"):
        make(True)
    make(np.int64(4))


@pytest.mark.parametrize("seed, error", [("x", TypeError), (True, TypeError),
                                         (1.5, TypeError), (-1, ValueError)])
def test_a_policy_seed_that_is_not_one_is_named(seed, error):
    # int() made True seed 1 and 1.5 seed 1; 'x' was "invalid literal for int()", -1
    # numpy's "expected non-negative integer"
    from prefgym.baselines import BaselinePolicy

    with pytest.raises(error, match=r"^seed: expected an int ≥ 0 or None"):
        LearnedPolicy(fresh_policy(_SPACE_ENV), seed=seed)
    with pytest.raises(error, match=r"^seed: expected an int ≥ 0 or None"):
        BaselinePolicy("random").reset(seed)


def test_an_empty_out_is_refused_not_read_as_the_current_folder(tmp_path, monkeypatch):
    # Path("") is "."; an empty current folder was trained into, another one was called
    # "out: '.' is not empty (a previous run?)"
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"^out: expected a folder name, got ''$"):
        train(TrainConfig(steps=64, out="", env_options=SMALL, n_envs=1, n_steps=64,
                          batch_size=64, n_epochs=1, eval_every=0, eval_seeds=1),
              progress=False)
    assert not list(tmp_path.iterdir())


def test_train_names_a_config_or_progress_that_is_not_one(tmp_path):
    # a dict was "'dict' object has no attribute 'validate'"; progress="no" showed the bar
    with pytest.raises(TypeError, match=r"^config: expected a TrainConfig, got dict"):
        train({"steps": 64, "out": str(tmp_path / "run")})
    with pytest.raises(TypeError, match=r"^progress: expected True or False, got str"):
        train(TrainConfig(steps=64, out=str(tmp_path / "run"), env_options=SMALL),
              progress="no")
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="lists open files on Linux")
def test_training_leaves_no_file_of_its_run_open(tmp_path):
    # sb3's logger was never closed: progress.csv stayed open until the garbage collector
    # found the model (a ResourceWarning; on Windows the run could not be deleted)
    import gc
    import os

    out = tmp_path / "run"
    gc.disable()
    try:
        train(TrainConfig(steps=64, out=str(out), env_options=SMALL, n_envs=1, n_steps=64,
                          batch_size=64, n_epochs=1, eval_every=0, eval_seeds=1),
              progress=False)
        opened = []
        for descriptor in os.listdir("/proc/self/fd"):
            with contextlib.suppress(OSError):  # the listing's own descriptor is gone
                opened.append(os.readlink(f"/proc/self/fd/{descriptor}"))
    finally:
        gc.enable()
    assert not [name for name in opened if name.startswith(str(out))]


def test_an_empty_model_path_is_refused_not_read_as_the_current_folder(
        trained, tmp_path, monkeypatch, capsys):
    # Path("") is "."; the current folder's model.zip was loaded, and `learned report
    # --model ''` reported on it
    import shutil

    from prefgym import cli

    shutil.copy(trained[0], tmp_path / "model.zip")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"^path: expected a model file or its folder, got ''"):
        load_policy("")
    assert cli.main(["learned", "timing", "--model", ""]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "prefgym: error: --model: expected a model file or its folder, got ''"]


def test_the_learned_report_refuses_slate_mode_rather_than_play_candidates(trained):
    # action_mode='slates' was dropped: the table was of candidate mode, as if asked for
    from prefgym.learned_report import auc_table

    with pytest.raises(ValueError, match=r"^env_options\['action_mode'\]: a learned policy "
                                         r"chooses among candidates"):
        auc_table(str(trained[0]), "prefgym/Synthetic-v0", 2, action_mode="slates", **SMALL)


def test_learned_policy_names_an_observation_that_is_not_a_dict():
    # was "'NoneType' object is not iterable", naming nothing
    env = gym.make("prefgym/Synthetic-v0", **SMALL)
    with pytest.raises(TypeError, match=r"^observation: expected the env's observation \(a "
                                        r"dict\), got NoneType"):
        LearnedPolicy(fresh_policy(env))(None, env)


def test_a_killed_runs_checkpoints_keep_their_config(tmp_path, monkeypatch):
    # config.json was written only at the end: a run killed after hours of checkpoints left
    # no record of the env options, seed or versions they were trained with
    from sb3_contrib import MaskablePPO

    def killed(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(MaskablePPO, "learn", killed)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(TrainConfig(steps=256, out=str(out), env_options=SMALL, seed=3), progress=False)
    summary = json.loads((out / "config.json").read_text())
    assert summary["config"]["seed"] == 3 and summary["config"]["env_options"] == SMALL
    assert summary["trained_steps"] is None and summary["final_validation"] is None
    assert summary["versions"]["prefgym"] == prefgym.__version__
