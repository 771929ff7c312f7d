"""Sessions with a real person that never lose an answer and resume exactly.

A session is a JSON-lines file. Its first line (``"kind": "header"``) holds the
:class:`SessionConfig` (env id, policy, budget, query type, held-out count, seed), the web
token and a fingerprint of the pool. Then, for every query, a ``"query"`` line is appended
before it is shown and an ``"answer"`` line as soon as it is answered, each flushed and
fsynced before anything else happens — so a kill at any moment loses at most the answer
being typed.

Resuming replays the file: a fresh environment is reset with the recorded seed and the
recorded answers are fed back through the same policy, which therefore makes the same
decisions and leaves the same belief; each recomputed query is checked against the file.
The next query is then exactly the one an uninterrupted session would have asked, and no
answered query is asked again. (The cost is one policy decision per recorded answer.)

Queries are chosen by a policy acting in a :class:`~prefgym.envs.query_env.QuerySelectionEnv`
(``reward="info_gain"``: a person has no known true weights). Each slate is shown in an
order shuffled per query (recorded), so screen position is not confounded with pool order.
After the budget, ``holdout`` random unasked queries are asked that the belief never sees;
:mod:`prefgym.human.report` scores the estimate on them.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import secrets
import time
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import prefgym
from prefgym import policies
from prefgym._validation import choice, positive_int
from prefgym.envs.registration import env_ids
from prefgym.queries import QUERY_TYPES, Query, QueryType
from prefgym.trajectories import TrajectorySet

FORMAT = "prefgym-session"
VERSION = 1


class StaleAnswer(ValueError):
    """An answer for a query that is not the one waiting (answered already, or never asked)."""


@dataclass(frozen=True)
class SessionConfig:
    """What a session asks and how it chooses.

    Attributes
    ----------
    env : str
        A registered env id, e.g. ``prefgym/Synthetic-v0`` or ``prefgym/Driver-v0``.
    policy : str
        A baseline policy name (``mutual_information``, ``random``, ...) or ``ppo:PATH``.
    budget : int
        Queries that teach the belief.
    query_type : str
        ``preference``, ``weak`` or ``ranking``.
    query_size : int
        K (2 for ``weak``).
    holdout : int
        Extra random queries asked after the budget, never shown to the belief.
    num_samples : int
        Belief samples M.
    candidates : int or None
        Random candidate queries a baseline policy scores per decision (None: every
        K-subset of the pool — slow for big pools or K > 2).
    seed : int or None
        Seed of everything the session draws; None draws one (recorded in the file).
    participant : str
        Free-form participant id, recorded in the file.
    """

    env: str = "prefgym/Synthetic-v0"
    policy: str = "mutual_information"
    budget: int = 10
    query_type: str = "preference"
    query_size: int = 2
    holdout: int = 0
    num_samples: int = 200
    candidates: int | None = 5_000
    seed: int | None = None
    participant: str = ""

    def __post_init__(self) -> None:
        choice(self.env, "env", env_ids())
        if not isinstance(self.policy, str):
            raise TypeError("policy: expected a policy name such as 'mutual_information'")
        positive_int(self.budget, "budget")
        choice(self.query_type, "query_type", QUERY_TYPES)
        positive_int(self.query_size, "query_size", minimum=2)
        positive_int(self.holdout, "holdout", minimum=0)
        positive_int(self.num_samples, "num_samples")
        if self.candidates is not None:
            positive_int(self.candidates, "candidates")
        if self.seed is not None:
            positive_int(self.seed, "seed", minimum=0)
        if not isinstance(self.participant, str):
            raise TypeError("participant: expected a string")

    def env_options(self) -> dict[str, Any]:
        """The ``gym.make`` options of this session's environment."""
        return {"budget": self.budget, "query_type": self.query_type,
                "query_size": self.query_size, "num_samples": self.num_samples,
                "reward": "info_gain"}


@dataclass(frozen=True)
class PendingQuery:
    """The query waiting for an answer.

    Attributes
    ----------
    number : int
        Its number in the session, from 1 (held-out queries continue the count).
    query : Query
        As shown, left to right; answers refer to these positions.
    holdout : bool
        A held-out query (its answer does not update the belief).
    order : tuple of int
        ``query.slate[i]`` is the env's slate member ``order[i]``.
    """

    number: int
    query: Query
    holdout: bool
    order: tuple[int, ...]


class _Script:
    """The env's user inside a session: hands over, in order, answers the person gave."""

    def __init__(self) -> None:
        self.answers: deque[tuple[tuple[int, ...], Any]] = deque()

    def respond(self, query: Query, rng: Any = None) -> Any:
        slate, answer = self.answers.popleft()
        assert query.slate == slate, "the env asked a different query than the one answered"
        return answer


def pool_fingerprint(pool: TrajectorySet) -> str:
    """A short hash of the pool's features (a resumed session must see the same pool)."""
    return hashlib.sha256(np.ascontiguousarray(pool.features).tobytes()).hexdigest()[:16]


def canonical_answer(query_type: QueryType, answer: Any) -> Any:
    """``answer`` validated and in the library's form (a tuple for a ranking)."""
    return query_type.answer(query_type.response_index(answer))


def _to_env_order(answer: Any, order: tuple[int, ...]) -> Any:
    """An answer about the shown slate, restated about the env's slate."""
    if isinstance(answer, tuple):
        return tuple(order[i] for i in answer)
    if isinstance(answer, int):
        return order[answer]
    return answer  # EQUAL


def _json_answer(answer: Any) -> Any:
    return list(answer) if isinstance(answer, tuple) else answer


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def read_records(path: Path, repair: bool) -> list[dict[str, Any]]:
    """The records of a session file; a partly written last line is ignored (and cut off
    when ``repair``)."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if repair and end < len(data):
        with path.open("r+b") as handle:
            handle.truncate(end)
    records = []
    for number, line in enumerate(data[:end].decode("utf-8").splitlines(), start=1):
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            raise ValueError(f"session: {str(path)!r} line {number} is not JSON") from None
        if not isinstance(record, dict) or "kind" not in record:
            raise ValueError(f"session: {str(path)!r} line {number} is not a session record")
        records.append(record)
    if not records or records[0].get("format") != FORMAT:
        raise ValueError(f"session: {str(path)!r} is not a prefgym session file")
    if records[0].get("version") != VERSION:
        raise ValueError(f"session: {str(path)!r} has format version "
                         f"{records[0].get('version')}; this prefgym reads {VERSION}")
    return records


class Session:
    """One participant's session: the journal, the environment, the policy and the belief.

    Use :meth:`create`, :meth:`resume` or :meth:`open`; then show :attr:`pending` and pass
    the person's answer to :meth:`submit` until :attr:`done`.

    Parameters
    ----------
    path : Path
    records : list of dict
        The file's records, header first.
    read_only : bool
        Never write (for reports); the file need not be complete.
    """

    def __init__(self, path: Path, records: list[dict[str, Any]], read_only: bool) -> None:
        self.path = path
        self.header = records[0]
        try:
            self.config = SessionConfig(**self.header["config"])
        except (KeyError, TypeError) as error:
            raise ValueError(f"session: {str(path)!r} has a malformed header ({error})") from None
        self.token: str = self.header["token"]
        self.read_only = read_only
        self._handle = None if read_only else self._lock(path)
        self.env = gym.make(self.config.env, **self.config.env_options())
        base = self.env.unwrapped
        self.pool: TrajectorySet = base.trajectories
        if pool_fingerprint(self.pool) != self.header["pool"]["sha256"]:
            raise ValueError(f"session: {str(path)!r} was recorded on a different "
                             f"{self.config.env} pool; it cannot be resumed exactly")
        self.query_type: QueryType = base.query_type
        self.policy = policies.make(self.config.policy, num_candidates=self.config.candidates)
        self._script = _Script()
        self.env.reset(seed=self.config.seed, options={"user": self._script})
        self.history: list[dict[str, Any]] = []
        self._queries = {r["number"]: r for r in records if r["kind"] == "query"}
        self._answers = {r["number"]: r for r in records if r["kind"] == "answer"}
        self._decision: Any = None
        self._slates: list[tuple[int, ...]] = []
        self._given: list[Any] = []
        self._asked: set[tuple[int, ...]] = set()
        self._env_done = False
        self.pending: PendingQuery | None = None
        self._shown_at = time.monotonic()
        self._advance()

    # ------------------------------------------------------------------ opening
    @classmethod
    def create(cls, path: str | Path, config: SessionConfig | None = None) -> Session:
        """Start a new session file at ``path`` (which must not exist or be empty)."""
        path = Path(path)
        config = SessionConfig() if config is None else config
        if not isinstance(config, SessionConfig):
            raise TypeError("config: expected a SessionConfig")
        if path.exists() and path.stat().st_size > 0:
            raise ValueError(f"path: {str(path)!r} already holds a session; resume it instead")
        if config.seed is None:
            config = SessionConfig(**{**asdict(config), "seed": secrets.randbits(31)})
        pool = gym.make(config.env, **config.env_options()).unwrapped.trajectories
        policies.make(config.policy, num_candidates=config.candidates)  # fail before writing
        header = {
            "kind": "header", "format": FORMAT, "version": VERSION, "config": asdict(config),
            "token": secrets.token_urlsafe(16), "prefgym": prefgym.__version__,
            "created": _now(),
            "pool": {"size": len(pool), "dim": pool.dim, "feature_names": pool.feature_names,
                     "sha256": pool_fingerprint(pool)},
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".new")
        partial.write_text(json.dumps(header) + "\n")
        os.replace(partial, path)  # the file appears complete or not at all
        return cls(path, [header], read_only=False)

    @classmethod
    def resume(cls, path: str | Path, read_only: bool = False) -> Session:
        """Reopen the session at ``path`` exactly where it stopped."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"path: no session file at {str(path)!r}")
        return cls(path, read_records(path, repair=not read_only), read_only)

    @classmethod
    def open(cls, path: str | Path, config: SessionConfig | None = None) -> Session:
        """Resume ``path`` if it holds a session, else create one there with ``config``."""
        path = Path(path)
        if path.exists() and path.stat().st_size > 0:
            return cls.resume(path)
        return cls.create(path, config)

    @staticmethod
    def _lock(path: Path) -> Any:
        handle = path.open("a", encoding="utf-8")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise ValueError(f"session: {str(path)!r} is open in another prefgym process "
                             "(one participant per session)") from None
        return handle

    def close(self) -> None:
        """Release the session file and the environment."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None
        self.env.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ state
    @property
    def total(self) -> int:
        """Queries in the whole session: the budget plus the held-out ones."""
        return self.config.budget + self.config.holdout

    @property
    def done(self) -> bool:
        """Nothing is left to ask."""
        return self.pending is None

    @property
    def belief(self) -> Any:
        """The current belief over the person's reward weights."""
        return self.env.unwrapped.belief

    @property
    def estimate(self) -> np.ndarray:
        """The belief's mean reward weights (unit length), shape (d,)."""
        return self.belief.mean

    def best_trajectory(self) -> int:
        """Index of the pool trajectory with the highest reward under :attr:`estimate`."""
        return int(np.argmax(self.pool.features @ self.estimate))

    # ------------------------------------------------------------------ answering
    def submit(self, number: int, answer: Any) -> None:
        """Record the person's ``answer`` to query ``number`` and move on to the next one.

        Parameters
        ----------
        number : int
            :attr:`PendingQuery.number` of the query answered (guards against replays).
        answer : int, "equal", sequence of int, or None
            About the slate as shown: a position, :data:`~prefgym.queries.EQUAL`, a ranking
            best first, or None for "skip" (no update).

        Raises
        ------
        StaleAnswer
            ``number`` is not the waiting query. Nothing changes.
        ValueError
            The answer is invalid for the query. Nothing changes.
        """
        if self.read_only:
            raise ValueError("session: opened read-only; nothing can be answered")
        if self.pending is None:
            raise StaleAnswer("number: the session is complete; no query is waiting")
        if isinstance(number, bool) or not isinstance(number, int) or (
                number != self.pending.number):
            raise StaleAnswer(f"number: query {number!r} is not the one waiting "
                              f"(query {self.pending.number}); was it answered already?")
        if answer is not None:
            answer = canonical_answer(self.pending.query.query_type, answer)
        self._accept(answer, None)
        self._advance()

    def _accept(self, answer: Any, recorded: dict[str, Any] | None) -> None:
        pending = self.pending
        assert pending is not None
        if recorded is None:
            recorded = {"kind": "answer", "number": pending.number,
                        "answer": _json_answer(answer),
                        "seconds": round(time.monotonic() - self._shown_at, 2), "time": _now()}
            self._append(recorded)
        self.history.append({**self._queries[pending.number], **recorded, "answer": answer,
                             "kind": "answer"})
        if pending.holdout:
            return
        env_answer = None if answer is None else _to_env_order(answer, pending.order)
        self._given.append(env_answer)
        if len(self._given) == len(self._slates):
            self._script.answers.extend(zip(self._slates, self._given, strict=True))
            _, _, terminated, _, _ = policies.carry_out(self._decision, self.env)
            self._script.answers.clear()  # answers past the budget are not used
            self._slates, self._given = [], []
            self._env_done = bool(terminated)

    def _advance(self) -> None:
        """Show the next query; while the file already holds its answer, feed it and repeat."""
        while True:
            self.pending = self._next()
            if self.pending is None:
                return
            number = self.pending.number
            self._log_query(self.pending)
            self._shown_at = time.monotonic()
            if number not in self._answers:
                return
            stored = self._answers[number]
            answer = stored["answer"]
            if answer is not None:
                answer = canonical_answer(self.pending.query.query_type, answer)
            self._accept(answer, stored)

    def _log_query(self, pending: PendingQuery) -> None:
        slate = list(pending.query.slate)
        recorded = self._queries.get(pending.number)
        if recorded is not None:
            if recorded["slate"] != slate:
                raise ValueError(
                    f"session: query {pending.number} in {str(self.path)!r} showed "
                    f"{recorded['slate']} but replaying it gives {slate}; the file was made by "
                    "a different prefgym version, policy or pool and cannot be resumed exactly")
            return
        record = {"kind": "query", "number": pending.number, "slate": slate,
                  "holdout": pending.holdout, "time": _now()}
        self._queries[pending.number] = record
        if not self.read_only:
            self._append(record)

    def _append(self, record: dict[str, Any]) -> None:
        assert self._handle is not None
        self._handle.write(json.dumps(record) + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())

    # ------------------------------------------------------------------ choosing
    def _next(self) -> PendingQuery | None:
        number = len(self.history) + 1
        if not self._env_done and not self._slates:
            self._decide()
        if not self._env_done:
            slate = self._slates[len(self._given)]
            order = tuple(int(i) for i in self._rng(number).permutation(len(slate)))
            shown = [slate[i] for i in order]
            return PendingQuery(number, Query.from_pool(self.query_type, shown, self.pool),
                                False, order)
        done_holdout = sum(1 for entry in self.history if entry["holdout"])
        if done_holdout >= self.config.holdout:
            return None
        slate = self._holdout_slate(number)
        if slate is None:  # every slate of a tiny pool has been asked
            return None
        self._asked.add(tuple(sorted(slate)))
        order = tuple(range(len(slate)))
        return PendingQuery(number, Query.from_pool(self.query_type, slate, self.pool), True,
                            order)

    def _rng(self, number: int) -> np.random.Generator:
        """The stream for query ``number``'s shuffling or drawing, fixed by the seed."""
        return np.random.default_rng([self.config.seed, number])

    def _decide(self) -> None:
        """Let the policy decide; a decision that asks nothing spends budget, so decide again."""
        base = self.env.unwrapped
        while not self._env_done:
            decision = self.policy(self.env)
            if isinstance(decision, policies.Ask):
                chosen = [tuple(int(i) for i in s) for s in np.atleast_2d(decision.slates)]
            else:
                actions = np.atleast_1d(np.asarray(decision)).astype(int).tolist()
                legal = [a for a in dict.fromkeys(actions)
                         if 0 <= a < len(base.candidate_mask) and base.candidate_mask[a]]
                chosen = [tuple(int(i) for i in base.candidate_slates[a]) for a in legal]
            chosen = chosen[: base.budget - base.num_queries]
            if chosen:
                self._decision, self._slates = decision, chosen
                self._asked.update(tuple(sorted(s)) for s in chosen)
                return
            _, _, terminated, _, _ = policies.carry_out(decision, self.env)
            self._env_done = bool(terminated)

    def _holdout_slate(self, number: int) -> list[int] | None:
        size, pool_size = self.query_type.size, len(self.pool)
        if math.comb(pool_size, size) <= len(self._asked):
            return None
        rng = self._rng(number)
        while True:
            slate = [int(i) for i in rng.choice(pool_size, size=size, replace=False)]
            if tuple(sorted(slate)) not in self._asked:
                return slate

    def __repr__(self) -> str:
        return (f"Session({str(self.path)!r}, answered={len(self.history)}/{self.total}, "
                f"done={self.done})")
