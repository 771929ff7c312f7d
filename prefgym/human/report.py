"""What a session learned: the estimate, the full history, and how well held-out answers fit.

:func:`session_report` replays a session file read-only (it never writes to it) and
returns a JSON-serialisable dict. The held-out queries were asked after the budget and never
shown to the belief, so the belief's accuracy on them measures how well the learned reward
predicts this person.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from prefgym.human.session import Session, json_answer
from prefgym.metrics import answer_accuracy, answer_log_likelihood
from prefgym.queries import Query


def _held_out(session: Session) -> dict[str, Any] | None:
    pairs = [(Query.from_pool(session.query_type, entry["slate"], session.pool), entry["answer"])
             for entry in session.history if entry["holdout"] and entry["answer"] is not None]
    if not pairs:
        return None
    queries, answers = zip(*pairs, strict=True)
    return {
        "answers": len(pairs),
        "accuracy": answer_accuracy(session.belief, queries, answers),
        "chance_accuracy": 1.0 / session.query_type.num_responses,
        "log_likelihood": answer_log_likelihood(session.belief, queries, answers),
    }


def _entry(session: Session, entry: dict[str, Any]) -> dict[str, Any]:
    query = Query.from_pool(session.query_type, entry["slate"], session.pool)
    answer = entry["answer"]
    probability = None
    if answer is not None:
        predicted = session.belief.response_probabilities(query)
        probability = float(predicted[query.query_type.response_index(answer)])
    return {
        "number": entry["number"], "holdout": entry["holdout"], "slate": entry["slate"],
        "answer": json_answer(answer),
        "seconds": entry.get("seconds"), "time": entry.get("time"),
        "final_belief_probability": probability,
    }


def session_report(path: str | Path) -> dict[str, Any]:
    """The learned weights, history and held-out fit of the session file at ``path``.

    Returns
    -------
    dict
        ``session`` (the header, without the access token), ``answered``, ``complete``,
        ``estimate`` (unit weights by feature name), ``effective_sample_size``,
        ``best_trajectory``, ``held_out`` (``answers``, ``accuracy``, ``chance_accuracy``,
        mean ``log_likelihood`` in nats, or None without held-out answers) and ``history``
        (every answered query, skipped ones included, with the final belief's probability
        of the answer given: None for a skip).
    """
    session = Session.resume(path, read_only=True)
    try:
        header = {k: v for k, v in session.header.items() if k != "token"}
        names = session.pool.feature_names
        belief = session.belief
        return {
            "session": header,
            "answered": len(session.history),
            "complete": session.done,
            "estimate": dict(zip(names, np.round(session.estimate, 6).tolist(), strict=True)),
            "effective_sample_size": round(belief.effective_sample_size, 2),
            "best_trajectory": session.best_trajectory(),
            "held_out": _held_out(session),
            "history": [_entry(session, entry) for entry in session.history],
        }
    finally:
        session.close()
