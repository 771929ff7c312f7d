"""Comparing query-selection policies: every (env, policy, seed) episode, resumably.

The one evaluation harness: ``prefgym compare``, ``prefgym bench efficiency`` and
``prefgym learned report`` all run through :func:`compare`. A :class:`CompareConfig` names
the envs, policies, seeds and options. :func:`compare` runs the episodes that ``out_dir``
does not hold yet — in this process, over local worker processes, or on a Ray cluster —
appending each finished episode to ``out_dir/episodes.jsonl`` (flushed and fsynced) as it
arrives, so an interrupted run resumes without redoing or losing any. The same seeds give
the same curves on every backend.

**Common random numbers.** Seed s is the same person for every policy, with the same
answer noise query by query (:mod:`prefgym.streams`): differences between policies are
paired, seed by seed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import IO, Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from prefgym import acquisition as acq
from prefgym._backends import check_backend, run_tasks
from prefgym._files import (
    append_json_line,
    check_writable,
    lock_file,
    make_folder,
    recipe_digest,
    unwritable,
    write_text_atomically,
)
from prefgym._validation import (
    boolean,
    check_distinct,
    choice,
    is_integer,
    option_dict,
    optional_callable,
    plain_numbers,
    positive_int,
)
from prefgym.batch import BATCH_METHODS
from prefgym.belief_factory import BELIEFS
from prefgym.envs.actions import ACTION_MODES
from prefgym.envs.registration import check_env_id
from prefgym.evaluation import MAX_SEEDS
from prefgym.learned import learned_path, model_file
from prefgym.loop import MEASURES
from prefgym.queries import QUERY_TYPES
from prefgym.report import REPORT_FILES

EPISODES_FILE = "episodes.jsonl"
CONFIG_FILE = "config.json"
LOCK_FILE = ".compare.lock"
"""Held (``flock``) by the one process that writes a results folder."""


CONFIG_OPTIONS = {"budget": "budget", "batch_size": "batch_size", "query_type": "query_type",
                  "query_size": "query_size", "num_candidates": "num_candidates",
                  "action_mode": "action_mode", "belief": "beliefs", "person": "person"}
"""Env options a :class:`CompareConfig` sets from its own fields (option → field)."""


@dataclass(frozen=True)
class CompareConfig:
    """What to compare.

    Attributes
    ----------
    envs : tuple of str
        Registered env ids (``prefgym/...``).
    policies : tuple of str
        Acquisition names or ``ppo:PATH`` learned policies.
    seeds : int
        Episodes per (env, policy): seeds 0..seeds−1 (the same people for every policy), at
        most :data:`~prefgym.evaluation.MAX_SEEDS`.
    budget, batch_size, query_type, query_size : env options
    batch_method : str
        For the baselines.
    num_candidates : int or None
        Random candidate slates a baseline scores per decision (None: every K-subset); in
        candidate mode, the env's candidate list.
    action_mode : str or None
        The env's action mode for every policy (``"slates"`` or ``"candidates"``); None:
        each policy's own (baselines: slates, learned policies: candidates).
    first_seed : int
        Seeds run are ``first_seed … first_seed + seeds − 1``.
    beliefs : tuple of str
        Every (env, policy, seed) is run with each of these beliefs
        (:data:`prefgym.belief_factory.BELIEFS`); seed s meets the same person with the same
        answer noise under every belief, so beliefs are compared paired by seed too.
    person : str
        The simulated people (:data:`prefgym.people.PEOPLE`; ``"linear"``: w* on the sphere).
    env_options : dict
        Any further env options (JSON-serialisable).
    """

    envs: tuple[str, ...]
    policies: tuple[str, ...]
    seeds: int = 20
    budget: int = 30
    batch_size: int = 1
    batch_method: str = "greedy"
    query_type: str = "preference"
    query_size: int = 2
    num_candidates: int | None = 1000
    action_mode: str | None = None
    first_seed: int = 0
    beliefs: tuple[str, ...] = ("particles",)
    person: str = "linear"
    env_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # numpy integers count as the plain ints they are (the config is written as JSON)
        plain_numbers(self, ("seeds", "budget", "batch_size", "query_size", "num_candidates",
                             "first_seed"), mappings=("env_options",))

    def validate(self) -> None:
        """Check every name and option, and that each policy can act in each env (one
        decision each, no episodes)."""
        from prefgym.policies import make

        for name in ("envs", "policies", "beliefs"):  # a str would be a tuple of letters
            value = getattr(self, name)
            if isinstance(value, str):
                raise TypeError(f"{name}: expected a tuple of names, got the str {value!r} "
                                f"(one name is ({value!r},))")
        if not self.envs:
            raise ValueError("envs: expected at least one env id")
        if not self.policies:
            raise ValueError("policies: expected at least one policy")
        if not self.beliefs:
            raise ValueError("beliefs: expected at least one belief")
        for belief in self.beliefs:
            choice(belief, "belief", BELIEFS)
        _check_env_options(self.env_options)
        own = sorted(set(self.env_options) & set(CONFIG_OPTIONS))
        if own:  # the episodes would be labelled with the field, and played with the option
            raise ValueError(f"env_options: {', '.join(own)} "
                             f"{'is' if len(own) == 1 else 'are'} set by the config's "
                             f"{', '.join(CONFIG_OPTIONS[name] for name in own)}; give "
                             f"{'it' if len(own) == 1 else 'them'} there")
        for name in ("envs", "policies", "beliefs"):
            check_distinct(list(getattr(self, name)), name)
        positive_int(self.seeds, "seeds", maximum=MAX_SEEDS)
        positive_int(self.first_seed, "first_seed", minimum=0)
        if self.action_mode is not None:
            choice(self.action_mode, "action_mode", ACTION_MODES)
        positive_int(self.budget, "budget")
        positive_int(self.batch_size, "batch_size")
        choice(self.batch_method, "batch_method", BATCH_METHODS)
        choice(self.query_type, "query_type", QUERY_TYPES)
        if self.num_candidates is not None:
            positive_int(self.num_candidates, "num_candidates")
            if self.num_candidates < self.batch_size:
                raise ValueError(f"batch_size: {self.batch_size} is more than the "
                                 f"{self.num_candidates} candidates")
        for env_id in self.envs:
            check_env_id(env_id, "envs")
        policies = {spec: make(spec, self.batch_method, num_candidates=self.num_candidates)
                    for spec in self.policies}
        names: dict[str, str] = {}
        for spec, policy in policies.items():  # one policy under two names runs twice
            path = learned_path(spec)  # ppo:runs/a and ppo:runs/a/model.zip: one model
            same = policy.name if path is None else str(model_file(path).resolve())
            if same in names:
                raise ValueError(f"policies: {names[same]!r} and {spec!r} are the same "
                                 f"policy ({policy.name}); give it once")
            names[same] = spec
        for env_id, belief, (spec, policy) in itertools.product(self.envs, self.beliefs,
                                                                policies.items()):
            try:
                env = gym.make(env_id, **self.env_kwargs(policy.action_mode, belief))
            except ValueError as error:  # the policy's own mode, not a typed action_mode
                if self.action_mode is not None or not str(error).startswith("action_mode:"):
                    raise
                raise ValueError(f"policies: {spec!r} cannot act in {env_id} ({error})") from None
            try:
                observation, _ = env.reset(seed=self.first_seed)
                policy.reset(self.first_seed)
                env.step(policy(observation, env))
            except (ValueError, TypeError) as error:
                raise ValueError(f"policies: {spec!r} cannot act in {env_id} with belief "
                                 f"{belief!r} and these options ({error})") from None
            finally:
                env.close()

    def env_kwargs(self, action_mode: str, belief: str | None = None) -> dict[str, Any]:
        """Keyword arguments of ``gym.make`` for a policy meant for ``action_mode`` (this
        config's ``action_mode`` wins when set), with ``belief`` (default: the first)."""
        mode = self.action_mode or action_mode
        candidates = {"num_candidates": self.num_candidates} if mode == "candidates" else {}
        return {"budget": self.budget, "batch_size": self.batch_size,
                "query_type": self.query_type, "query_size": self.query_size,
                "action_mode": mode, "belief": belief or self.beliefs[0],
                "person": self.person, **candidates, **self.env_options}

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def settings(self) -> dict[str, Any]:
        """Everything that changes an episode's outcome (all but which envs, policies and
        seeds)."""
        return {k: v for k, v in self.as_dict().items()
                if k not in ("envs", "policies", "seeds", "first_seed", "beliefs")}

    def key(self) -> str:
        """A short hash of :meth:`settings`."""
        return recipe_digest(self.settings())

    def tasks(self) -> list[dict[str, Any]]:
        """One task per (env, belief, policy, seed), in a fixed order."""
        return [
            {"env": env_id, "belief": belief, "policy": spec, "seed": seed}
            for env_id in self.envs for belief in self.beliefs for spec in self.policies
            for seed in range(self.first_seed, self.first_seed + self.seeds)
        ]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CompareConfig:
        """Inverse of :meth:`as_dict`."""
        data = dict(data)
        data["envs"], data["policies"] = tuple(data["envs"]), tuple(data["policies"])
        data["beliefs"] = tuple(data["beliefs"])
        return cls(**data)


def _check_env_options(options: Any) -> None:
    """A TypeError naming ``env_options`` unless it is a dict of JSON values by option name
    (the config is written as JSON: None was "not iterable", a set or an object the "not
    JSON serializable" of the first config.json, after each policy's trial decision)."""
    option_dict(options)
    try:
        json.dumps(options)
    except (TypeError, ValueError) as error:
        raise TypeError(f"env_options: expected JSON values (numbers, str, lists, dicts), "
                        f"as the config is written as JSON ({error})") from None


@lru_cache(maxsize=32)
def _policy(spec: str, batch_method: str, num_candidates: int | None,
            model: str | None = None) -> Any:
    """The policy of ``spec`` (``model``: its file's digest, so a replaced file loads anew)."""
    from prefgym.policies import make

    return make(spec, batch_method, num_candidates=num_candidates)


def model_digest(spec: str) -> str | None:
    """The SHA-256 of a ``ppo:PATH`` policy's model file, or None (a baseline, or no file);
    read once per version of the file (path, size and modification time), not per episode."""
    learned = learned_path(spec)
    if learned is None:
        return None
    path = model_file(learned).resolve()
    try:
        stat = path.stat()
        return _file_digest(path, stat.st_size, stat.st_mtime_ns)
    except OSError:
        return None


@lru_cache(maxsize=32)
def _file_digest(path: Path, size: int, modified: int) -> str:
    """The SHA-256 of the file at ``path`` as it is at that ``size`` and ``modified`` time."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_episode(config: dict[str, Any], task: dict[str, Any]) -> dict[str, Any]:
    """One episode of ``task`` under ``config`` (both JSON-ready); returns its record."""
    from prefgym.evaluation import evaluate

    settings = CompareConfig.from_dict(config)
    digest = model_digest(task["policy"])
    policy = _policy(task["policy"], settings.batch_method, settings.num_candidates, digest)
    env = gym.make(task["env"], **settings.env_kwargs(policy.action_mode, task["belief"]))
    result = evaluate(policy, env, seeds=[task["seed"]])
    env.close()
    record = {
        **task,
        "config_key": settings.key(),
        **{name: _json_numbers(getattr(result, name)[0]) for name in MEASURES},
        "heldout_accuracy": _json_numbers(result.heldout_accuracy[:1])[0],
        "expected_bits": result.expected_bits[0].tolist(),
        "seconds": result.seconds[0].tolist(),
        "invalid_actions": int(result.invalid_actions[0]),
        "max_bits": env.unwrapped.max_bits,  # the bits/query ceiling of this env's questions
    }
    if digest is not None:  # which model played it: a replaced file is not these episodes'
        record["model_sha256"] = digest
    time_budget = getattr(env.unwrapped, "time_budget", None)
    if time_budget is not None:  # an env that counts the person's time
        record["person_seconds"] = _json_numbers(result.person_seconds[0])
        record["time_budget"] = time_budget
    return record


def _json_numbers(values: Any) -> list[float | None]:
    """A float array as a JSON list, NaN (a measure that does not apply) as null."""
    return [None if np.isnan(v) else float(v) for v in np.asarray(values, dtype=np.float64)]


def _task_id(record: dict[str, Any]) -> tuple[str, str, str, int]:
    return record["env"], record["belief"], record["policy"], int(record["seed"])


_RECORD_FIELDS = ("env", "belief", "policy", "seed", "config_key", *MEASURES,
                  "heldout_accuracy", "expected_bits", "seconds", "invalid_actions")


def _is_record(value: Any) -> bool:
    return (isinstance(value, dict) and all(name in value for name in _RECORD_FIELDS)
            and is_integer(value["seed"]))


def check_config(config: Any) -> CompareConfig:
    """``config`` if it is a :class:`CompareConfig`, else a TypeError naming it (before any
    folder is made: None was an AttributeError on ``.key()`` after ``out`` was created)."""
    if not isinstance(config, CompareConfig):
        raise TypeError(f"config: expected a CompareConfig, got {type(config).__name__}")
    return config


class EpisodeStore:
    """``out_dir/episodes.jsonl``: finished episodes, appended and fsynced one at a time.

    A last line cut short by a crash is dropped (that episode is simply run again); any
    other line that is not an episode record of this configuration, and a ``config.json``
    that cannot be read, are refused with an error naming the file. A ``config.json`` of
    other settings is refused while the journal holds episodes, and replaced when it holds
    none (a run stopped before its first episode). ``config.json`` and the repaired journal
    are written atomically (a temporary file renamed into place).

    One process at a time: the store holds :data:`LOCK_FILE`'s lock until :meth:`close`
    (or the end of its ``with`` block), and a second store of the folder is refused — two
    runs of other settings wrote their episodes into one journal that no resume could read.
    """

    def __init__(self, out_dir: str | Path, config: CompareConfig) -> None:
        check_config(config)
        self.out_dir = make_folder(out_dir, "out")
        check_writable(self.out_dir, "out")
        for name in (EPISODES_FILE, CONFIG_FILE, *REPORT_FILES):
            if (self.out_dir / name).is_dir():
                raise ValueError(f"out: {str(self.out_dir / name)!r} is a folder; the report "
                                 "writes a file there")
        self._lock = _lock_folder(self.out_dir)
        try:
            self._open(config)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Let another process write the folder."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> EpisodeStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _open(self, config: CompareConfig) -> None:
        self.path = self.out_dir / EPISODES_FILE
        config_path = self.out_dir / CONFIG_FILE
        stored = _read_config(config_path) if config_path.exists() else None
        if stored is not None and stored.get("key") != config.key() and self._has_episodes():
            raise ValueError(
                f"out: {str(self.out_dir)!r} holds results of a different configuration "
                f"({_differences(stored.get('settings'), config.settings())}); use "
                "another --out, or the options it was run with"
            )
        try:
            if stored is None or stored.get("key") != config.key():  # a run that stored
                write_text_atomically(config_path, json.dumps(  # nothing claims nothing
                    {"key": config.key(), "settings": config.settings()}, indent=2))
            self.records = self._read(config.key())
        except OSError as error:  # a full disk: the files are as they were
            raise unwritable(self.out_dir, "out", error) from None

    def _has_episodes(self) -> bool:
        """Whether the journal holds any line (a record, or one to be refused)."""
        if not self.path.exists():
            return False
        with self.path.open("rb") as handle:
            return any(line.strip() for line in handle)

    def _read(self, key: str) -> dict[tuple[str, str, int], dict[str, Any]]:
        records: dict[tuple[str, str, int], dict[str, Any]] = {}
        if not self.path.exists():
            return records
        lines = self.path.read_text(encoding="utf-8", errors="replace").splitlines(
            keepends=True)
        good = []
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                if number == len(lines) and not line.endswith("\n"):
                    continue  # cut short by a crash: that episode is run again
                record = None
            where = f"out: {str(self.path)!r} line {number}"
            if not _is_record(record):
                raise ValueError(f"{where} is not an episode record of prefgym compare; "
                                 "remove that line, or use another --out")
            if record["config_key"] != key:
                raise ValueError(f"{where} holds an episode of a different configuration; "
                                 "use another --out")
            records[_task_id(record)] = record
            good.append(line if line.endswith("\n") else line + "\n")
        if len(good) != len(lines):
            write_text_atomically(self.path, "".join(good))
        return records

    def add(self, record: dict[str, Any]) -> None:
        """Append one finished episode durably; where the disk refuses it, a ValueError
        naming ``out`` (the episodes before it stay in the journal)."""
        # unbuffered: an append the disk refuses is cut back and leaves no rest in a buffer
        # for the close to write after it (a fragment line that every resume refused)
        try:
            with self.path.open("ab", buffering=0) as handle:
                append_json_line(handle, record)
        except OSError as error:
            raise ValueError(f"out: cannot save an episode in {str(self.path)!r} "
                             f"({error.strerror}); the episodes before it are saved: once "
                             "it can be written, run the same command again to resume"
                             ) from None
        self.records[_task_id(record)] = record


def _lock_folder(folder: Path) -> IO[bytes] | None:
    """``folder``'s :data:`LOCK_FILE`, opened and locked by this process, or a ValueError
    when another holds it; None where there is no ``flock`` (not POSIX: no lock)."""
    try:
        handle = (folder / LOCK_FILE).open("ab")
    except OSError as error:
        raise unwritable(folder, "out", error) from None
    try:
        taken = lock_file(handle)
    except ImportError:
        handle.close()
        return None
    if not taken:
        handle.close()
        raise ValueError(f"out: another prefgym compare is writing into {str(folder)!r}; "
                         "wait for it to finish (then run this again to add to its "
                         "episodes), or use another --out")
    return handle


def _differences(old: Any, new: dict[str, Any]) -> str:
    """The settings that differ, as ``name old → new``."""
    if not isinstance(old, dict):
        return "its settings are not recorded"
    changed = [f"{name} {old.get(name)!r} → {new.get(name)!r}"
               for name in dict.fromkeys([*new, *old]) if old.get(name) != new.get(name)]
    return ", ".join(changed) or "written by another prefgym version"


def _read_config(path: Path) -> dict[str, Any]:
    """The stored ``config.json``, or a ValueError naming the file and what to do."""
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        stored = error
    if not isinstance(stored, dict) or "key" not in stored:
        raise ValueError(f"out: {str(path)!r} cannot be read as a prefgym compare configuration; "
                         "delete it to start a new run in this folder, or use another --out")
    return stored


def compare(
    config: CompareConfig,
    out_dir: str | Path | None = None,
    *,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    on_episode: Callable[[dict[str, Any]], None] | None = None,
    on_finish: Callable[[list[dict[str, Any]]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every episode of ``config`` that ``out_dir`` lacks; return all its episodes.

    Parameters
    ----------
    config : CompareConfig
    out_dir : path, optional
        Holds ``episodes.jsonl`` and ``config.json`` (created if absent); None keeps the
        episodes in memory only (nothing to resume).
    workers : int
        Local processes (or Ray CPUs for a local Ray instance).
    backend : str
        ``"local"`` or ``"ray"``.
    ray_address : str, optional
        An existing Ray cluster (backend ``"ray"`` only); default starts a local one.
    progress : bool
        Show a tqdm bar.
    on_episode : callable, optional
        Called with each newly finished episode record (after it is stored).
    on_finish : callable, optional
        Called once the last episode is stored, with every episode ``out_dir`` holds for
        ``config``'s settings (this run's, when ``out_dir`` is None) — in ``config``'s order,
        then the others in the order they were run —, while
        ``out_dir`` is still locked: what it writes there (``prefgym compare``'s report), no
        other compare can add episodes to in between.
    """
    workers = check_backend(workers, backend, ray_address)
    progress = boolean(progress, "progress")
    optional_callable(on_episode, "on_episode")  # it was called after the first episode
    optional_callable(on_finish, "on_finish")
    check_config(config)
    config.validate()
    store = None if out_dir is None else EpisodeStore(out_dir, config)
    with contextlib.nullcontext() if store is None else store:  # the folder is this run's
        records = {} if store is None else store.records
        models = {spec: model_digest(spec) for spec in config.policies}
        for record in records.values():
            stored = record.get("model_sha256")
            if stored is not None and record["policy"] in models and stored != models[
                    record["policy"]]:
                raise ValueError(f"policies: the model file of {record['policy']!r} is not the one "
                                 f"{str(store.path)!r} was run with (its SHA-256 changed); use "
                                 "another --out, or the model it was run with")
        wanted = config.tasks()
        todo = [t for t in wanted if _task_id(t) not in records]
        payload = config.as_dict()
        runner = run_tasks(run_episode, [(payload, task) for task in todo], workers, backend,
                           ray_address)
        with tqdm(total=len(wanted), initial=len(wanted) - len(todo), disable=not progress,
                  desc="episodes", unit="ep") as bar, contextlib.closing(runner):
            for record in runner:
                if store is None:
                    records[_task_id(record)] = record
                else:
                    store.add(record)
                bar.update()
                if on_episode is not None:
                    on_episode(record)
        if on_finish is not None:
            on_finish(_in_config_order(list(records.values()), config))
        return [records[_task_id(t)] for t in wanted]


def _in_config_order(records: list[dict[str, Any]], config: CompareConfig
                     ) -> list[dict[str, Any]]:
    """``records`` — every episode a folder holds for ``config``'s settings, of all the envs,
    policies and seeds ever run there — in ``config``'s order, then the rest in the order
    they were run."""
    envs = {name: rank for rank, name in enumerate(dict.fromkeys(
        [*config.envs, *(r["env"] for r in records)]))}
    beliefs = {name: rank for rank, name in enumerate(dict.fromkeys(
        [*config.beliefs, *(r["belief"] for r in records)]))}
    policies = {name: rank for rank, name in enumerate(dict.fromkeys(
        [*config.policies, *(r["policy"] for r in records)]))}
    return sorted(records, key=lambda r: (envs[r["env"]], beliefs[r["belief"]],
                                          policies[r["policy"]], r["seed"]))


DEFAULT_POLICIES = tuple(name for name in acq.ACQUISITIONS if name != "ranking_error_reduction")
"""The default run's policies: every acquisition but ``ranking_error_reduction``, which costs
about 10× mutual information per decision, would double the default run and is level with
MI but on one rough person (docs/nonlinear.md). ``--policies`` names it."""


def default_config() -> CompareConfig:
    """The embedded default: every registered env, :data:`DEFAULT_POLICIES`, 20 seeds."""
    from prefgym.envs import env_ids

    return CompareConfig(envs=tuple(env_ids()), policies=DEFAULT_POLICIES)
