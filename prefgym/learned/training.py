"""Training a :class:`CandidatePolicy` with MaskablePPO: config, validation, checkpoints.

``train(config)`` writes to ``config.out``:

- ``model.zip`` — the final model (``prefgym.policies.load`` / ``make("ppo:PATH")``);
- ``config.json`` — the full configuration, library versions, steps and wall time (written
  at the start too, with null steps and times, so a killed run's checkpoints keep theirs);
- ``evaluations.jsonl`` — one line per validation: the learned policy's area under the
  alignment curve on held-out seeds (Kendall τ's for a non-linear person or belief:
  ``measure``), next to mutual information's over the same candidates and over the pool
  (computed once);
- ``checkpoints/model_<steps>.zip`` at every validation;
- ``progress.csv`` (sb3's logger) and TensorBoard event files when ``tensorboard`` is
  installed (``pip install prefgym[tensorboard]``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import importlib.util
import json
import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from tqdm import tqdm

from prefgym._files import (
    append_json_line,
    check_writable,
    make_folder,
    replaced_atomically,
    unwritable,
    write_text_atomically,
)
from prefgym._validation import (
    boolean,
    is_integer,
    is_real,
    plain_numbers,
    positive_int,
    renamed,
)
from prefgym.acquisition import PLANNERS
from prefgym.baselines import BaselinePolicy, InformationPerSecondPolicy, baseline
from prefgym.envs.query_kinds_env import QueryKindsEnv
from prefgym.envs.registration import check_env_id
from prefgym.evaluation import episode_auc, evaluate, rating_measure
from prefgym.learned import candidate_env_options, learned_path
from prefgym.learned.agent import LearnedPolicy
from prefgym.learned.kind_policy import KindPolicy
from prefgym.learned.sb3_policy import CandidatePolicy
from prefgym.learned.seeds import IMITATION_SEED, TEST_SEED, VALIDATION_SEED
from prefgym.stats import bootstrap_half_width, versions

_INTEGERS = ("steps", "n_envs", "hidden", "n_steps", "batch_size", "n_epochs", "eval_seeds",
             "eval_every", "seed", "imitate_decisions")
"""TrainConfig's integer fields."""


@dataclass
class TrainConfig:
    """Everything a training run depends on (saved as ``config.json``).

    Attributes
    ----------
    env_id : str
    steps : int
        Environment steps (queries asked) to train for, rounded up to whole rollouts
        (:func:`planned_steps`).
    out : str
        Output folder: new or empty (a run never overwrites another).
    seed : int
    env_options : dict
        Passed to ``gym.make`` for training and validation.
    n_envs : int
        Environments stepped together (one process).
    hidden : int
        Scorer width.
    learning_rate, n_steps, batch_size, n_epochs, gamma, gae_lambda, clip_range, ent_coef
        MaskablePPO's (``n_steps`` per env per update).
    eval_every : int
        Validate (and checkpoint) every this many steps; 0 = only at the end.
    eval_seeds : int
        Validation episodes, seeds ``VALIDATION_SEED …``.
    agents : bool
        Train the PettingZoo view of a batch env (``batch_size`` b ≥ 2 in ``env_options``):
        every slot of the batch is one agent of
        :class:`~prefgym.envs.batch_agents.BatchSlotsEnv`, all acting with one shared
        :class:`~prefgym.learned.slot_policy.SlotPolicy` (one logit head per slot), over
        :class:`~prefgym.learned.agents_vec_env.AgentsVecEnv` (``n_envs`` copies × b agents).
        Validation runs the policy in the batch env itself.
    imitate : str or None
        A baseline (:func:`prefgym.baselines.baseline` name) whose decisions the policy is
        first cloned from (:mod:`prefgym.learned.imitation`), before PPO; validated once
        after cloning (step 0).
    imitate_decisions : int
        How many of the baseline's decisions to clone from.
    """

    env_id: str = "prefgym/Synthetic-v0"
    steps: int = 100_000
    out: str = "runs/ppo"
    seed: int = 0
    env_options: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 8
    hidden: int = 16
    learning_rate: float = 3e-4
    n_steps: int = 128
    batch_size: int = 256
    n_epochs: int = 5
    gamma: float = 0.95
    gae_lambda: float = 0.9
    clip_range: float = 0.2
    ent_coef: float = 0.0
    eval_every: int = 20_000
    eval_seeds: int = 10
    agents: bool = False
    imitate: str | None = None
    imitate_decisions: int = 20_000

    def __post_init__(self) -> None:
        # numpy numbers count as the plain ones they are (config.json is written as JSON)
        plain_numbers(self, _INTEGERS, ("learning_rate", "gamma", "gae_lambda", "clip_range",
                                        "ent_coef"), ("env_options",))

    def validate(self) -> None:
        """Raise ValueError/TypeError naming the first bad field."""
        check_env_id(self.env_id, "env_id")
        if not isinstance(self.out, str):
            raise TypeError(f"out: expected a folder path as a str, got {type(self.out).__name__}")
        if not self.out:  # Path("") is the current folder, trained into when it was empty
            raise ValueError("out: expected a folder name, got ''")
        for name in ("steps", "n_envs", "hidden", "n_steps", "batch_size", "n_epochs",
                     "eval_seeds"):  # "10" or 1.5 a TypeError, 0 a ValueError (both were one)
            positive_int(getattr(self, name), name)
        positive_int(self.eval_every, "eval_every", minimum=0)
        if self.n_envs > VALIDATION_SEED:  # no seed was left: "seed: ... in 0..-10000"
            raise ValueError(f"n_envs: expected at most {VALIDATION_SEED}, so that the "
                             f"training envs (seeds seed … seed + n_envs − 1) never play the "
                             f"validation episodes (seeds {VALIDATION_SEED} …), got "
                             f"{self.n_envs}")
        if self.eval_seeds > TEST_SEED - VALIDATION_SEED:
            raise ValueError(f"eval_seeds: expected at most {TEST_SEED - VALIDATION_SEED}, so "
                             f"that validation never plays a report's test seeds ({TEST_SEED} "
                             f"…), got {self.eval_seeds}")
        batch_size = positive_int(candidate_env_options(self.env_options).get("batch_size", 1),
                                  "env_options['batch_size']")
        for name in ("learning_rate", "gamma", "gae_lambda", "clip_range", "ent_coef"):
            value = getattr(self, name)
            if not is_real(value):
                raise TypeError(f"{name}: expected a number, got {value!r}")
            if not (0 <= value < math.inf if name == "ent_coef" else 0 < value <= 1):  # NaN too
                bound = "finite and >= 0" if name == "ent_coef" else "in (0, 1]"
                raise ValueError(f"{name}: expected a number {bound}, got {value!r}")
        last = VALIDATION_SEED - self.n_envs  # training envs are seeded seed … seed + n_envs − 1
        if not is_integer(self.seed):  # 1.5 or "0" was a ValueError, as -1 is
            raise TypeError(f"seed: expected an integer, got {type(self.seed).__name__}")
        if not 0 <= self.seed <= last:
            raise ValueError(f"seed: expected an integer in 0..{last}, so that training never "
                             f"plays the validation episodes (seeds {VALIDATION_SEED} …) or a "
                             f"report's test seeds, got {self.seed!r}")
        for entry in dataclasses.fields(self):  # config.json records them all
            try:
                json.dumps(getattr(self, entry.name))
            except (TypeError, ValueError) as error:
                raise TypeError(f"{entry.name}: expected JSON values (a path as a str): "
                                f"{error}") from None
        boolean(self.agents, "agents")  # before the imitate check reads it
        if learned_path(self.imitate) is not None:
            raise ValueError(f"imitate: behaviour cloning copies a built-in baseline, not a "
                             f"learned policy ({self.imitate!r})")
        if self.imitate is not None:
            try:  # a clear error for an unknown name, before any work
                expert = baseline(self.imitate)
            except ValueError as error:
                raise ValueError(f"imitate: {error}") from None
            if getattr(expert, "acquisition", None) in PLANNERS:
                raise ValueError(f"imitate: {self.imitate!r} plans slates from the whole pool; "
                                 "a learned policy chooses among the env's candidates, where "
                                 "it makes no decisions to clone")
            positive_int(self.imitate_decisions, "imitate_decisions")
            if batch_size > 1 and not self.agents:
                raise ValueError("imitate: cloning a batch policy is done slot by slot, in "
                                 "the PettingZoo view of the batch; add agents=True (--agents)")
        if self.agents and batch_size < 2:
            raise ValueError("agents: the PettingZoo view has one agent per batch slot; it "
                             "needs a batch_size of 2 or more")
        rollout = _rollout(self)  # cut into minibatches
        if min(self.batch_size, rollout) < 2 or rollout % self.batch_size == 1:
            raise ValueError(f"batch_size: PPO normalises each minibatch's advantages, which "
                             f"a minibatch of one step makes NaN; expected minibatches of 2 "
                             f"or more steps from the {rollout} of each update (n_envs × "
                             f"{'b agents × ' if self.agents else ''}n_steps), got "
                             f"batch_size {self.batch_size}")


class _Validation:
    """Validation episodes of the learned policy and the mutual-information baselines: MI
    choosing among the same candidates, and MI scoring every pair of the pool (in an env
    of several kinds of question: greedy MI per second, and MI asking pairs only)."""

    def __init__(self, config: TrainConfig) -> None:
        self.env = gym.make(config.env_id, **config.env_options)
        self.seeds = list(range(VALIDATION_SEED, VALIDATION_SEED + config.eval_seeds))
        if isinstance(self.env.unwrapped, QueryKindsEnv):
            runs = {"mi_candidates": (InformationPerSecondPolicy(), self.env),
                    "mi_pairs": (InformationPerSecondPolicy("preference"), self.env)}
        else:
            mi = BaselinePolicy("mutual_information")
            # how the candidates are drawn is no option of MI over the pool (slate mode)
            pool_options = {key: value for key, value in config.env_options.items()
                            if key not in ("candidate_search", "focus_candidates")}
            pool_env = gym.make(config.env_id, **{**pool_options, "action_mode": "slates"})
            runs = {"mi_candidates": (mi, self.env), "mi_pool": (mi, pool_env)}
        self.measure = rating_measure(self.env)
        self.baselines = {name: float(episode_auc(evaluate(policy, env, self.seeds), env,
                                                  self.measure).mean())
                          for name, (policy, env) in runs.items()}

    def __call__(self, policy: CandidatePolicy, steps: int) -> dict[str, Any]:
        result = evaluate(LearnedPolicy(policy), self.env, self.seeds)
        auc = episode_auc(result, self.env, self.measure)
        half = float(bootstrap_half_width(auc))
        return {"steps": steps, "measure": self.measure, "auc": float(auc.mean()),
                "auc_ci95": half if math.isfinite(half) else None,  # one seed: no interval
                f"{self.measure}_final": float(getattr(result, self.measure)[:, -1].mean()),
                "invalid_actions": int(result.invalid_actions.sum()),
                **{f"auc_{name}": value for name, value in self.baselines.items()}}


def _rollout(config: TrainConfig) -> int:
    """Steps per PPO update: ``n_steps`` of every env MaskablePPO steps together
    (``n_envs``, or with ``agents`` every agent of the ``n_envs`` copies, b each)."""
    agents = config.env_options["batch_size"] if config.agents else 1
    return config.n_envs * agents * config.n_steps


def planned_steps(config: TrainConfig) -> int:
    """The steps a run trains for: ``config.steps`` rounded up to whole rollouts
    (``n_steps`` of every env stepped together), as MaskablePPO collects them. With
    ``agents`` a step is one agent's pick: one query."""
    rollout = _rollout(config)
    return -(-config.steps // rollout) * rollout


def _training_envs(config: TrainConfig) -> tuple[Any, type[CandidatePolicy]]:
    """The vector env MaskablePPO trains on, and the policy class for it."""
    if config.agents:
        from prefgym.learned.agents_vec_env import AgentsVecEnv
        from prefgym.learned.slot_policy import SlotPolicy

        options = {k: v for k, v in config.env_options.items() if k != "batch_size"}
        return (AgentsVecEnv.make(config.env_id, config.n_envs,
                                  config.env_options["batch_size"], **options), SlotPolicy)
    # env i is seeded seed + i by MaskablePPO(seed=...) on its first reset
    envs = DummyVecEnv([lambda: Monitor(gym.make(config.env_id, **config.env_options))]
                       * config.n_envs)
    kinds = isinstance(envs.envs[0].unwrapped, QueryKindsEnv)
    return envs, (KindPolicy if kinds else CandidatePolicy)


_MARKER = ".prefgym-train-running"


def _check_new_folder(out: Path) -> None:
    """A ValueError unless ``out`` is missing, or an empty folder that can be written (a run
    never overwrites another)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"out: {str(out)!r} is a file, not a folder")
    if out.is_dir():
        if any(out.iterdir()):
            raise ValueError(f"out: {str(out)!r} is not empty (a previous run?); prefgym "
                             "train never overwrites one: use another folder, or delete it")
        check_writable(out, "out")


def _imitate(policy: CandidatePolicy, config: TrainConfig) -> dict[str, float]:
    """Clone ``policy`` from ``config.imitate``'s decisions; how well and how long."""
    from prefgym.learned.imitation import clone, expert_decisions

    start = time.perf_counter()
    try:
        data = expert_decisions(config.imitate, config.env_id, config.env_options,
                                config.imitate_decisions, IMITATION_SEED, agents=config.agents)
    except ValueError as error:  # a baseline names itself "policy"; here it is imitate's
        raise renamed(error, "policy", "imitate") from None
    fit = clone(policy, *data, seed=config.seed)
    return {**fit, "decisions": len(data[1]), "seconds": round(time.perf_counter() - start, 1)}


@contextlib.contextmanager
def _claimed(out: Path) -> Iterator[Path]:
    """``out`` held by this run alone: checked (:func:`_check_new_folder`), made, and marked
    with a file a second run cannot make too (two runs at once mixed their files). The
    marker goes at the end; on a failure, so does a folder this run made and left empty."""
    _check_new_folder(out)
    made = not out.exists()
    out = make_folder(out, "out")
    check_writable(out, "out")
    marker = out / _MARKER
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        raise ValueError(f"out: {str(out)!r} is in use by another prefgym train run") from None
    try:
        yield out
    finally:
        marker.unlink(missing_ok=True)
        if made and not any(out.iterdir()):
            out.rmdir()


_DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)
"""The errors of a disk that takes no more (full, over quota or a file-size limit, read-only)."""


def train(config: TrainConfig, *, progress: bool = True) -> Path:
    """Train a policy as ``config`` says; returns the path of the saved ``model.zip``."""
    if not isinstance(config, TrainConfig):  # a dict was "'dict' object has no attribute"
        raise TypeError(f"config: expected a TrainConfig, got {type(config).__name__}")
    progress = boolean(progress, "progress")
    config.validate()
    with _claimed(Path(config.out)) as out:
        try:
            return _train(config, out, progress)
        except OSError as error:  # a full disk: each checkpoint is whole or absent
            if error.errno not in _DISK_FULL:  # not --out's (a closed stderr, ...)
                raise
            raise unwritable(out, "out", error) from None


def _train(config: TrainConfig, out: Path, progress: bool) -> Path:
    """:func:`train` into the claimed folder ``out``."""
    torch.set_num_threads(1)
    vec_env, policy_class = _training_envs(config)
    model = MaskablePPO(
        policy_class, vec_env, learning_rate=config.learning_rate, n_steps=config.n_steps,
        batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
        gae_lambda=config.gae_lambda, clip_range=config.clip_range, ent_coef=config.ent_coef,
        policy_kwargs={"hidden": config.hidden}, seed=config.seed, device="cpu", verbose=0,
    )
    validation = _Validation(config)
    start = time.perf_counter()  # wall time: imitation and training
    if config.imitate is not None:  # before any file: a baseline that cannot act here fails now
        imitation = _imitate(model.policy, config)
    formats = ["csv"] + (["tensorboard"] if importlib.util.find_spec("tensorboard") else [])
    bar = tqdm(total=planned_steps(config), disable=not progress, unit="step", desc="train")
    record: dict[str, Any] = {}
    (out / "checkpoints").mkdir(exist_ok=True)
    timing = {"validation_seconds": 0.0}
    _write_summary(out, config)  # now: the checkpoints of a killed run keep their config

    def validate(steps: int) -> None:
        start = time.perf_counter()
        record.update(validation(model.policy, steps))
        timing["validation_seconds"] += time.perf_counter() - start
        append_json_line(log, record)
        for key, value in record.items():
            model.logger.record(f"eval/{key}", value)
        _save(model, out / "checkpoints" / f"model_{steps}.zip")
        bar.set_postfix(auc=f"{record['auc']:.3f}", mi=f"{record['auc_mi_candidates']:.3f}")

    class Progress(BaseCallback):
        """The bar, and a validation once ``eval_every`` more steps have been trained on: at
        the start of a rollout, after the update of the last (during a rollout the policy
        is the one before it, so a checkpoint named N held an older policy)."""

        def _on_step(self) -> bool:
            bar.update(self.training_env.num_envs)
            return True

        def _on_rollout_start(self) -> None:
            done = record.get("steps", 0) // config.eval_every if config.eval_every else 0
            if config.eval_every and self.num_timesteps // config.eval_every > done:
                validate(self.num_timesteps)

    # the log unbuffered (append_json_line then leaves no part of a refused line in it); the
    # logger closed at the end (progress.csv stayed open until the garbage collector ran)
    with (out / "evaluations.jsonl").open("ab", buffering=0) as log, bar, contextlib.closing(
            configure(str(out), formats)) as logger:
        model.set_logger(logger)
        if config.imitate is not None:
            timing["imitation"] = imitation
            validate(0)
        model.learn(total_timesteps=config.steps, callback=Progress())
        if record.get("steps") != model.num_timesteps:  # the final policy, always
            validate(model.num_timesteps)
            model.logger.dump(model.num_timesteps)  # into progress.csv and TensorBoard too
    seconds = time.perf_counter() - start
    path = out / "model.zip"
    _save(model, path)
    _write_summary(out, config, trained_steps=model.num_timesteps,
                   wall_seconds=round(seconds, 1),
                   validation_seconds=round(timing["validation_seconds"], 1),
                   imitation=timing.get("imitation"), final_validation=record)
    return path


def _write_summary(out: Path, config: TrainConfig, **done: Any) -> None:
    """``config.json``: the configuration and versions, with the ``done`` run's steps, times
    and final validation (null while it trains)."""
    summary = {"config": dataclasses.asdict(config), "trained_steps": None,
               "wall_seconds": None, "validation_seconds": None, "imitation": None,
               "final_validation": None, **done, "versions": versions()}
    write_text_atomically(out / "config.json", json.dumps(summary, indent=2) + "\n")


def _save(model: MaskablePPO, path: Path) -> None:
    """``model`` at ``path`` in one step: a run killed while saving leaves no cut-off zip."""
    with replaced_atomically(path) as temporary, temporary.open("wb") as handle:
        model.save(handle)
