"""Real people in the loop: terminal and browser front ends, and resumable sessions.

- :class:`HumanUser` (:mod:`.user`) — a person at a terminal, usable wherever a simulated
  user is (``env.reset(options={"user": HumanUser(...)})``).
- :class:`Session`, :class:`SessionConfig` (:mod:`.session`) — a journaled session that
  never loses an answer and resumes exactly.
- :class:`ClipStore` (:mod:`.clips`) — clips of pool trajectories, rendered from replay records.
- :func:`session_report` (:mod:`.report`) — learned weights, history, held-out fit.
- :mod:`.web` and :mod:`.page` — the local web app (``prefgym serve``).
"""

from prefgym.human.clips import ClipStore
from prefgym.human.report import session_report
from prefgym.human.session import (
    NextQueryUnsaved,
    PendingQuery,
    Session,
    SessionConfig,
    SessionFileReplaced,
    StaleAnswer,
)
from prefgym.human.user import HumanUser, StopAsking, parse_answer

__all__ = ["ClipStore", "HumanUser", "NextQueryUnsaved", "PendingQuery", "Session",
           "SessionConfig", "SessionFileReplaced", "StaleAnswer", "StopAsking", "parse_answer",
           "session_report"]
