"""A real person at a terminal, answering queries like any simulated user.

:class:`HumanUser` shows a query (a feature table at once, then clip files as a
:class:`~prefgym.human.clips.ClipStore` renders them) and reads the answer. On screen the
slate members are numbered from 1: best-of-K is answered ``2``, a weak comparison ``1``,
``2`` or ``=`` ("about equal"), a ranking by the numbers best first, e.g. ``2 1 3``.
``s`` skips a query (the answer is ``None``: no update) and ``q`` or end of input stops.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Sequence
from typing import Any, TextIO

from prefgym._validation import as_feature_names, boolean
from prefgym.human.clips import as_clip_store
from prefgym.queries import EQUAL, FullRanking, Preference, Query, QueryType, WeakComparison

SKIP = ("s", "skip")
QUIT = ("q", "quit", "exit")


class StopAsking(Exception):
    """The person ended the session (typed ``q`` or closed the input)."""


def answer_hint(query_type: QueryType) -> str:
    """How to type an answer to a query of this type, e.g. ``"1 or 2, = for about equal"``."""
    size = query_type.size
    options = ", ".join(str(i) for i in range(1, size)) + f" or {size}"
    if isinstance(query_type, WeakComparison):
        return f"{options}, = for about equal"
    if isinstance(query_type, FullRanking):
        example = " ".join(str(i) for i in [2, 1, *range(3, size + 1)])
        return f"all {size} numbers, best first (e.g. {example})"
    return options


def parse_answer(text: str, query_type: QueryType) -> Any:
    """The answer typed as ``text`` (options numbered from 1), in the library's form.

    Returns a slate position (best-of-K, weak comparison), :data:`~prefgym.queries.EQUAL`, or
    a tuple of positions best first (ranking).

    Raises
    ------
    ValueError
        Naming what was typed and what is expected.
    """
    if not isinstance(query_type, QueryType):
        raise TypeError("query_type: expected a QueryType (Preference, WeakComparison, ...)")
    if not isinstance(text, str):
        raise TypeError(f"text: expected a string, got {type(text).__name__}")
    typed = text.strip()
    if isinstance(query_type, WeakComparison) and typed == "=":
        return EQUAL
    tokens = [t for t in re.split(r"[\s,]+", typed) if t]
    problem = f"{typed!r} is not an answer; type {answer_hint(query_type)}"
    if not tokens or not all(t.isdecimal() and t.isascii() for t in tokens):  # not "²"
        raise ValueError(problem)
    positions = [int(t) - 1 for t in tokens]
    if isinstance(query_type, FullRanking):
        if sorted(positions) != list(range(query_type.size)):
            raise ValueError(problem)
        return tuple(positions)
    if len(positions) != 1 or not 0 <= positions[0] < query_type.size:
        raise ValueError(problem)
    return positions[0]


def question_text(query_type: QueryType) -> str:
    """The question a person is asked, e.g. ``"Which is better?"``."""
    if isinstance(query_type, WeakComparison):
        return "Which is better, or are they about equal?"
    if isinstance(query_type, FullRanking):
        return f"Rank these {query_type.size}, best first."
    if isinstance(query_type, Preference) and query_type.size == 2:
        return "Which is better?"
    return f"Which of these {query_type.size} is best?"


def feature_table(query: Query, feature_names: Sequence[str] | None = None) -> str:
    """The slate's features as a text table, one column per member numbered from 1."""
    names = as_feature_names(feature_names, query.features.shape[1]) or [
        f"f{j}" for j in range(query.features.shape[1])]
    width = max(len(n) for n in names)
    lines = [" " * width + "".join(f"{i:>10}" for i in range(1, query.query_type.size + 1))]
    for name, column in zip(names, query.features.T, strict=True):
        lines.append(name.ljust(width) + "".join(f"{v:>+10.2f}" for v in column))
    return "\n".join(lines)


class HumanUser:
    """A person answering queries at a terminal; usable wherever a simulated user is.

    Parameters
    ----------
    feature_names : sequence of str, optional
        Names of the d features, for the table (``f0``, ``f1``, ... by default).
    clips : ClipStore, optional
        Renders the slate members of a pool with replay records; their clip files are listed
        under the table as each is ready.
    input, output : text streams, optional
        Where answers are read from and queries written to (stdin and stdout by default).
    allow_skip : bool
        Accept ``s`` ("can't tell"), answered as ``None``.

    Examples
    --------
    >>> env.reset(options={"user": HumanUser(env.unwrapped.trajectories.feature_names)})
    ... # doctest: +SKIP
    """

    def __init__(
        self,
        feature_names: Sequence[str] | None = None,
        clips: Any = None,
        input: TextIO | None = None,
        output: TextIO | None = None,
        allow_skip: bool = True,
    ) -> None:
        # a str was split into one-letter names; 2.5 "'float' object is not iterable"
        self.feature_names = as_feature_names(feature_names)
        self.clips = as_clip_store(clips)  # a str was kept, then an AttributeError after the
        # first question's table was shown
        # a file name ("answers.txt") was kept, then "'str' object has no attribute
        # 'readline'" at the first question, after the question was shown
        for stream, name, method in ((input, "input", "readline"), (output, "output", "write")):
            if stream is not None and not callable(getattr(stream, method, None)):
                raise TypeError(f"{name}: expected a text stream (with {method}()) or None, "
                                f"got {type(stream).__name__}; open a file name first")
        self._input = input
        self._output = output
        self.allow_skip = boolean(allow_skip, "allow_skip")

    def _write(self, text: str) -> None:
        stream = self._output or sys.stdout
        stream.write(text)
        stream.flush()

    def _read(self) -> str:
        stream = self._input or sys.stdin
        line = stream.readline()
        if not line:
            raise StopAsking("end of input")
        if not stream.isatty():  # a scripted answer: echo it so the transcript reads well
            self._write(line if line.endswith("\n") else line + "\n")
        return line

    def show(self, query: Query) -> None:
        """Write the question and the feature table at once, then each clip file as soon as
        it is rendered (clips render in the background, in the order shown)."""
        if not isinstance(query, Query):
            raise TypeError("query: expected a prefgym.Query")
        self._write(question_text(query.query_type) + "\n"
                    + feature_table(query, self.feature_names) + "\n")
        clips = self.clips
        if clips is None or query.slate is None or not clips.available:
            return
        clips.prefetch(query.slate)
        waiting = sum(not clips.ready(index) for index in query.slate)
        if waiting:
            self._write(f"Rendering {waiting} clip{'s' if waiting > 1 else ''}…\n")
        for number, index in enumerate(query.slate, start=1):
            path = clips.path(index)
            if path is not None:
                self._write(f"clip {number}: {path}\n")

    def respond(self, query: Query, rng: Any = None) -> Any:
        """Show ``query`` and read the answer, asking again until it is valid.

        Returns the answer in the library's form (0-based positions, ``EQUAL``, a tuple for a
        ranking), or ``None`` for a skip.

        Raises
        ------
        StopAsking
            On ``q`` or end of input.
        """
        self.show(query)
        return self.read_answer(query)

    def read_answer(self, query: Query) -> Any:
        """Prompt for the answer to ``query`` (shown already, :meth:`show`) and read it,
        asking again until it is valid; the answer as :meth:`respond` returns it."""
        if not isinstance(query, Query):
            raise TypeError("query: expected a prefgym.Query")
        extra = ", s to skip" if self.allow_skip else ""
        prompt = f"Answer ({answer_hint(query.query_type)}{extra}, q to stop): "
        while True:
            self._write(prompt)
            typed = self._read().strip()
            if typed.lower() in QUIT:
                raise StopAsking("the person stopped")
            if self.allow_skip and typed.lower() in SKIP:
                return None
            try:
                return parse_answer(typed, query.query_type)
            except ValueError as error:
                self._write(f"  {error}\n")

    def __repr__(self) -> str:
        return f"HumanUser(features={self.feature_names}, clips={self.clips is not None})"
