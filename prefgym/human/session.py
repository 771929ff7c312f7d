"""Sessions with a real person that never lose an answer and resume exactly.

A session is a JSON-lines file, private to its owner (mode 0600: it holds the web token).
Its first line (``"kind": "header"``) holds the :class:`SessionConfig` (env id, policy,
budget, query type, held-out count, seed), the web token, the prefgym and numpy versions and
a fingerprint of the pool. Then, for every query, a ``"query"`` line is appended before it is
shown and an ``"answer"`` line as soon as it is answered, each flushed and fsynced before
anything else happens — so a kill at any moment loses at most the answer being typed. Every
line carries ``check``, a hash chained over it and all lines before it, so an edited line can
be named.

One process writes a session: it holds an exclusive ``flock`` on the file from before its
first byte is written (creating) or read (resuming) until it closes, and a file is only ever
changed once it is known to be a session and locked. It writes only while the path still names
that file: once another program has replaced, moved or removed it (an editor saving a copy
over it), answers are refused rather than written where no path leads.

Queries are asked through the env like any other: the policy's action goes to
``env.step``, whose person is a :class:`~prefgym.users.RecordedUser` holding the answers
given to that action's slates (which the env itself names, :meth:`slates_for`). Resuming
replays the file the same way: a fresh environment is reset with the recorded seed and the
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

import errno
import hashlib
import json
import math
import os
import secrets
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, BinaryIO

import gymnasium as gym
import numpy as np

from prefgym import policies
from prefgym._files import append_json_line, lock_file, sync_directory
from prefgym._validation import as_path, boolean, choice, is_integer, positive_int
from prefgym._version import __version__
from prefgym.envs.registration import env_ids
from prefgym.queries import QUERY_TYPES, Query, QueryType
from prefgym.trajectories import TrajectorySet
from prefgym.users import RecordedUser

FORMAT = "prefgym-session"
VERSION = 2  # 2: every line has a check


class StaleAnswer(ValueError):
    """An answer for a query that is not the one waiting (answered already, or never asked)."""


class SessionFileReplaced(OSError):
    """The session's path no longer names the file this session holds open: another program
    replaced, moved or removed it (an editor saving it, a sync tool). Nothing more is
    written, since whatever was written would be in no file at that path."""


class NextQueryUnsaved(OSError):
    """The answer is saved, but the file refused the next query (a full disk): resuming the
    session shows that query again."""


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
        choice(self.query_type, "query_type", QUERY_TYPES)
        # checked and made plain ints (numpy integers are written to the file as JSON)
        counts = {"budget": 1, "query_size": 2, "holdout": 0, "num_samples": 1,
                  "candidates": 1, "seed": 0}
        for name, minimum in counts.items():
            value = getattr(self, name)
            if value is not None or name not in ("candidates", "seed"):
                object.__setattr__(self, name, positive_int(value, name, minimum=minimum))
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


def json_answer(answer: Any) -> Any:
    """An answer as a session file holds it: a ranking (a tuple) as a list."""
    return list(answer) if isinstance(answer, tuple) else answer


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _check(previous: str, record: dict[str, Any]) -> str:
    """The ``check`` of ``record`` after a line whose check is ``previous`` ("" for the header)."""
    body = json.dumps({k: v for k, v in record.items() if k != "check"}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(f"{previous}{body}".encode()).hexdigest()[:16]


def _first_edited(records: list[dict[str, Any]]) -> int | None:
    """Index of the first record that is not as prefgym wrote it, or None."""
    previous = ""
    for index, record in enumerate(records):
        if record.get("check") != _check(previous, record):
            return index
        previous = record["check"]
    return None


def _what(record: dict[str, Any], index: int) -> str:
    """What line ``index`` (``record``) of a session file holds, in words."""
    return ("the header" if index == 0 else
            f"query {record.get('number')}" if record.get("kind") == "query" else
            f"the answer to query {record.get('number')}")


def _json_line(line: bytes) -> Any:
    try:
        return json.loads(line)
    except (ValueError, RecursionError):  # not JSON, not UTF-8, or nested absurdly deep
        return None


def parse_records(data: bytes, path: Path) -> tuple[list[dict[str, Any]], int]:
    """The records in a session file's bytes ``data``, and where its complete lines end (a
    partly written last line is not a record; a whole record whose newline is missing is,
    and ends at the end of ``data``). Reads only; ``path`` names the file in errors."""
    end = data.rfind(b"\n") + 1
    tail = _json_line(data[end:]) if end < len(data) else None
    if isinstance(tail, dict) and "kind" in tail:  # only its "\n" was not written
        end = len(data)
    lines = data[:end].splitlines()
    header = _json_line(lines[0]) if lines else None
    if not isinstance(header, dict) or header.get("format") != FORMAT or (
            header.get("kind") != "header"):
        raise ValueError(f"session: {str(path)!r} is not a prefgym session file")
    if header.get("version") != VERSION:
        raise ValueError(f"session: {str(path)!r} has format version "
                         f"{header.get('version')}; this prefgym reads {VERSION}")
    records = [header]
    for number, line in enumerate(lines[1:], start=2):
        record = _json_line(line)
        if not _is_record(record):
            raise ValueError(f"session: {str(path)!r} line {number} is not a session record")
        records.append(record)
    return records, end


def _is_record(record: Any) -> bool:
    """Whether ``record`` (a parsed line after the header) is a query or an answer with the
    fields a session reads from it."""
    if not isinstance(record, dict) or record.get("kind") not in ("query", "answer"):
        return False
    number = record.get("number")
    if not is_integer(number) or number < 1:
        return False
    if record["kind"] == "answer":
        return "answer" in record
    slate = record.get("slate")
    return isinstance(record.get("holdout"), bool) and isinstance(slate, list) and all(
        is_integer(i) for i in slate)


def _option_text(name: str, value: Any) -> str:
    """A config value as a message shows it: ``candidates=None`` is every K-subset."""
    if name == "candidates" and value is None:
        return "None (every K-subset)"
    return repr(value)


def _still_at(path: Path, handle: BinaryIO) -> bool:
    """Whether ``path`` still names the file that ``handle`` has open."""
    try:
        named = os.stat(path)
    except OSError:  # removed, or moved away
        return False
    return os.path.samestat(named, os.fstat(handle.fileno()))


def _open_locked(path: Path, create: bool) -> BinaryIO:
    """``path`` opened to read and append, under this process's exclusive lock.

    The lock is taken before anything is read or written, on the file itself; ``create``
    makes the file (mode 0600) when it is missing.
    """
    flags = os.O_RDWR | os.O_APPEND | (os.O_CREAT if create else 0)
    try:
        descriptor = os.open(path, flags, 0o600)
    except OSError as error:
        if isinstance(error, FileNotFoundError) and not create:
            raise ValueError(f"path: no session file at {str(path)!r}") from None
        raise ValueError(f"path: cannot {'create' if create else 'open'} {str(path)!r} "
                         f"({error.strerror})") from None
    # unbuffered: an append that fails leaves nothing behind to be written later
    handle = os.fdopen(descriptor, "r+b", buffering=0)
    if not lock_file(handle):
        handle.close()
        raise ValueError(f"session: {str(path)!r} is open in another prefgym process "
                         "(one participant per session)")
    return handle


class Session:
    """One participant's session: the journal, the environment, the policy and the belief.

    Use :meth:`create`, :meth:`resume` or :meth:`open` (or :meth:`draft`, then :meth:`begin`
    once the rest of a program is ready); then show :attr:`pending` and pass the person's
    answer to :meth:`submit` until :attr:`done`.

    Parameters
    ----------
    path : Path
    records : list of dict
        The file's records, header first.
    handle : binary file or None
        ``path`` open for appending under this process's lock (see :func:`_open_locked`);
        None: read-only (for reports), never written, need not be complete.
    from_file : bool
        Whether the records were read from a file (False: a :meth:`draft`'s header, whose
        options are the caller's own).
    """

    def __init__(self, path: Path, records: list[dict[str, Any]],
                 handle: BinaryIO | None, *, from_file: bool = True) -> None:
        self.path = path
        self._location = path.absolute()  # where it is, whatever the working folder is later
        self.header = records[0]
        self._records = records
        try:
            self.config = SessionConfig(**self.header["config"])
            self.token: str = self.header["token"]
            recorded_pool = self.header["pool"]["sha256"]
            self.policy = policies.make(self.config.policy, num_candidates=self.config.candidates)
            self.env = gym.make(self.config.env, **self.config.env_options(),
                                action_mode=self.policy.action_mode)
        except (KeyError, TypeError, ValueError) as error:
            # the file's fault, not an option's ("budget: expected ..." named --budget)
            if _first_edited(records[:1]) is not None:
                raise ValueError(f"session: {str(path)!r} line 1 (the header) was changed after "
                                 f"prefgym wrote it and is not valid ({error}); restore that "
                                 "line to resume or export the session") from None
            if isinstance(error, ValueError):
                if not from_file:  # a draft's own option: named as the option it is
                    raise
                # as prefgym wrote it: a policy's model moved, an env id not registered here
                raise ValueError(f"session: {str(path)!r} was started with options that "
                                 f"cannot be made here ({error}); make them available as "
                                 "when it was started (a relative path counts from the folder "
                                 "it was started in) to resume or export it") from None
            raise ValueError(f"session: {str(path)!r} has a malformed header ({error})") from None
        self.read_only = handle is None
        self._handle = handle
        self._chain = records[-1].get("check", "")
        base = self.env.unwrapped
        self.pool: TrajectorySet = base.trajectories
        if pool_fingerprint(self.pool) != recorded_pool:
            raise ValueError(self._refusal(
                f"it was recorded on another {self.config.env} pool than this one", 0,
                "the pool has been rebuilt or changed since"))
        self.query_type: QueryType = base.query_type
        # The env's person: the answers given, handed over once a decision's slates are
        # all answered (the env checks each against the slate it asks).
        self._person = RecordedUser()
        self._observation, _ = self.env.reset(seed=self.config.seed,
                                              options={"user": self._person})
        self.policy.reset(self.config.seed)
        self.history: list[dict[str, Any]] = []
        self._queries = {r["number"]: r for r in records if r["kind"] == "query"}
        self._answers = {r["number"]: r for r in records if r["kind"] == "answer"}
        self._action: Any = None
        self._slates: list[tuple[int, ...]] = []
        self._given: list[Any] = []
        self._asked: set[tuple[int, ...]] = set()
        self._env_done = False
        self.pending: PendingQuery | None = None
        self._shown_at = time.monotonic()
        self._on_screen = False  # showing() has been called for the waiting query
        self._advance()  # the replay: a line edited so that it replays otherwise is named there
        edited = _first_edited(records)  # an answer changed by hand can replay "fine"
        if edited is not None:
            self.env.close()
            raise ValueError(f"session: {str(path)!r} line {edited + 1} "
                             f"({_what(records[edited], edited)}) was changed after prefgym "
                             "wrote it; restore that line to resume or export the session")

    # ------------------------------------------------------------------ opening
    @classmethod
    def create(cls, path: str | Path, config: SessionConfig | None = None) -> Session:
        """Start a new session file at ``path`` (which must not exist or be empty)."""
        session = cls.draft(path, config)
        session.begin()
        return session

    @classmethod
    def draft(cls, path: str | Path, config: SessionConfig | None = None) -> Session:
        """A new session for ``path``, checked up to its first query but not yet written:
        every option is tried (env, policy, the first decision) before :meth:`begin` writes
        the file, so a refused session leaves nothing behind."""
        path = as_path(path, "path")
        config = SessionConfig() if config is None else config
        if not isinstance(config, SessionConfig):
            raise TypeError("config: expected a SessionConfig")
        if config.seed is None:
            config = SessionConfig(**{**asdict(config), "seed": secrets.randbits(31)})
        pool = gym.make(config.env, **config.env_options()).unwrapped.trajectories
        header = {
            "kind": "header", "format": FORMAT, "version": VERSION, "config": asdict(config),
            "token": secrets.token_urlsafe(16), "prefgym": __version__,
            "numpy": np.__version__, "created": _now(),
            "pool": {"size": len(pool), "dim": pool.dim, "feature_names": pool.feature_names,
                     "sha256": pool_fingerprint(pool)},
        }
        header["check"] = _check("", header)
        return cls(path, [header], None, from_file=False)

    def begin(self) -> None:
        """Write a :meth:`draft` to its file: the header and the waiting query."""
        if not self.read_only:
            raise ValueError(f"session: {str(self.path)!r} is written already")
        folder = self.path.parent
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"path: cannot create {str(self.path)!r}: {str(folder)!r} is a "
                             "file, not a folder")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ValueError(f"path: cannot create {str(self.path)!r} ({error.strerror})"
                             ) from None
        # Locked before its first byte: a second creator meets the lock, or (once this one has
        # closed it) a file that is not empty. An empty file (a creator that died before
        # writing) is claimed like a missing one.
        handle = _open_locked(self.path, create=True)
        self._location = self.path.absolute()  # the working folder may have changed since
        try:
            if os.fstat(handle.fileno()).st_size > 0:
                raise ValueError(f"path: {str(self.path)!r} already exists and is not empty; "
                                 "resume it if it is a session, or choose a new file")
            os.fchmod(handle.fileno(), 0o600)  # for an empty file that was already there
            append_json_line(handle, self.header)
            sync_directory(self.path.parent)
        except BaseException:
            handle.close()
            raise
        self._handle, self.read_only = handle, False
        for number in sorted(self._queries):  # the queries the draft has shown
            self._append(self._queries[number])
        self._shown_at = time.monotonic()

    @classmethod
    def resume(cls, path: str | Path, read_only: bool = False) -> Session:
        """Reopen the session at ``path`` exactly where it stopped."""
        path = as_path(path, "path")
        if boolean(read_only, "read_only"):
            if not path.is_file():
                raise ValueError(f"path: no session file at {str(path)!r}")
            return cls(path, parse_records(path.read_bytes(), path)[0], None)
        handle = _open_locked(path, create=False)
        try:
            data = handle.read()
            records, end = parse_records(data, path)
            if end < len(data):
                handle.truncate(end)  # a line cut off by a kill (the file is a locked session)
            elif data and not data.endswith(b"\n"):
                handle.write(b"\n")  # a whole last record without its newline: complete it
                handle.flush()
                os.fsync(handle.fileno())
            return cls(path, records, handle)
        except BaseException:
            handle.close()
            raise

    @classmethod
    def open(cls, path: str | Path, config: SessionConfig | None = None) -> Session:
        """Resume ``path`` if it holds a session — started with ``config``, when one is given
        (a ``seed`` of None agrees with any) — else create one there with ``config``."""
        path = as_path(path, "path")
        if path.exists() and path.stat().st_size > 0:
            session = cls.resume(path)
            if config is not None:
                session.check_started_with({name: value for name, value in asdict(config).items()
                                            if not (name == "seed" and value is None)})
            return session
        return cls.create(path, config)

    def check_started_with(self, given: dict[str, Any]) -> None:
        """A ValueError naming the first option of ``given`` (a :class:`SessionConfig` field
        → value) this session's file was not started with; the session is closed first."""
        recorded = asdict(self.config)
        for name, value in given.items():
            if recorded[name] != value:
                self.close()
                raise ValueError(f"{name}: {self.path} was started with "
                                 f"{_option_text(name, recorded[name])}, not "
                                 f"{_option_text(name, value)}; omit it to resume")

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
    def showing(self) -> None:
        """The waiting query is on the person's screen now: its answer's ``seconds`` count
        from the first call (for a front end that shows it later than it is chosen, such as
        a web page opened after the server started); without one, from when it was chosen."""
        if self.pending is not None and not self._on_screen:
            self._shown_at, self._on_screen = time.monotonic(), True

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
        OSError
            The file refused the answer (a full disk): nothing changes. A
            :class:`NextQueryUnsaved` when it took the answer and refused the next query; a
            :class:`SessionFileReplaced` when the path no longer names the session's file.
        """
        if self.read_only:
            raise ValueError("session: opened read-only; nothing can be answered")
        if self.pending is None:
            raise StaleAnswer("number: the session is complete; no query is waiting")
        if not is_integer(number) or number != self.pending.number:
            raise StaleAnswer(f"number: query {number!r} is not the one waiting "
                              f"(query {self.pending.number}); was it answered already?")
        if answer is not None:
            answer = canonical_answer(self.pending.query.query_type, answer)
        # a query the file refused after the last answer is written now, before its answer
        # (one already in the file is left as it is)
        self._log_query(self.pending)
        self._accept(self.pending, answer, None)
        try:
            self._advance()
        except OSError as error:
            raise NextQueryUnsaved(error.errno, error.strerror) from error

    def _accept(self, pending: PendingQuery, answer: Any, recorded: dict[str, Any] | None
                ) -> None:
        if recorded is None:
            recorded = {"kind": "answer", "number": pending.number,
                        "answer": json_answer(answer),
                        "seconds": round(time.monotonic() - self._shown_at, 2), "time": _now()}
            self._append(recorded)
        self.history.append({**self._queries[pending.number], **recorded, "answer": answer,
                             "kind": "answer"})
        if pending.holdout:
            return
        env_answer = None if answer is None else _to_env_order(answer, pending.order)
        self._given.append(env_answer)
        if len(self._given) == len(self._slates):
            for slate, given in zip(self._slates, self._given, strict=True):
                self._person.add(slate, given)
            self._observation, _, terminated, _, _ = self.env.step(self._action)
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
            self._shown_at, self._on_screen = time.monotonic(), False
            if number not in self._answers:
                return
            stored = self._answers[number]
            answer = stored["answer"]
            if answer is not None:
                try:
                    answer = canonical_answer(self.pending.query.query_type, answer)
                except ValueError as error:
                    raise ValueError(self._refusal(
                        f"the answer to query {number} is not valid ({error})",
                        self._records.index(stored),
                        "this prefgym refuses an answer that it once wrote")) from None
            self._accept(self.pending, answer, stored)

    def _log_query(self, pending: PendingQuery) -> None:
        slate = list(pending.query.slate)
        recorded = self._queries.get(pending.number)
        if recorded is not None:
            if recorded["slate"] != slate:
                raise ValueError(self._refusal(
                    f"query {pending.number} shows {recorded['slate']} but replaying the "
                    f"answers before it gives {slate}", self._records.index(recorded),
                    f"policy {self.config.policy!r} now decides differently (a changed policy "
                    "file, or another version of a library it uses)"))
            return
        record = {"kind": "query", "number": pending.number, "slate": slate,
                  "holdout": pending.holdout, "time": _now()}
        if not self.read_only:
            self._append(record)
        self._queries[pending.number] = record  # once in the file: submit retries it

    def _append(self, record: dict[str, Any]) -> None:
        if not _still_at(self._location, self._handle):
            raise SessionFileReplaced(errno.ESTALE, "another program replaced, moved or "
                                      "removed the file since this session opened it")
        record["check"] = _check(self._chain, record)
        append_json_line(self._handle, record)
        self._chain = record["check"]  # only once it is in the file

    def _refusal(self, problem: str, line: int, otherwise: str) -> str:
        """Why the file cannot be resumed: ``problem`` (found replaying record ``line``) and
        its cause — a line edited at or before it, other versions, or else ``otherwise``."""
        start = f"session: {str(self.path)!r} cannot be resumed exactly: {problem}"
        edited = _first_edited(self._records[: line + 1])
        if edited is not None:
            return (f"{start}, because line {edited + 1} "
                    f"({_what(self._records[edited], edited)}) was changed after prefgym "
                    "wrote it; restore that line")
        written = {"prefgym": self.header.get("prefgym"), "numpy": self.header.get("numpy")}
        running = {"prefgym": __version__, "numpy": np.__version__}
        changed = [f"{name} {written[name]} (this is {running[name]})" for name in written
                   if written[name] != running[name]]
        if changed:
            return (f"{start}; the file was written with {' and '.join(changed)}, which may "
                    "choose differently: resume it with the versions it was written with")
        return f"{start}; every line is as prefgym wrote it and the versions match, so {otherwise}"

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
        """Let the policy decide; a decision that asks nothing spends budget, so decide again.

        The env itself says which slates an action asks (:meth:`QuerySelectionEnv.slates_for`);
        they are shown and answered one by one, and the action is stepped once all are.
        """
        base = self.env.unwrapped
        while not self._env_done:
            action = self.policy(self._observation, self.env)
            chosen, _ = base.slates_for(action)
            if chosen:
                self._action, self._slates = action, chosen
                self._asked.update(tuple(sorted(s)) for s in chosen)
                return
            self._observation, _, terminated, _, _ = self.env.step(action)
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
