"""Sessions: every answer journaled, exact resumption, held-out scoring and the export report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from prefgym.human.report import session_report
from prefgym.human.session import Session, SessionConfig, StaleAnswer
from prefgym.queries import EQUAL
from prefgym.users import SoftmaxUser

TRUTH = np.array([0.8, -0.4, 0.2, 0.4])


def answer_all(session, person, rng, stop=None):
    """Answer pending queries as ``person`` would, until done or ``stop`` answers in all."""
    while not session.done and (stop is None or len(session.history) < stop):
        pending = session.pending
        session.submit(pending.number, person.respond(pending.query, rng))


def records(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.mark.parametrize("kind, size", [("preference", 2), ("weak", 2), ("ranking", 3)])
def test_a_resumed_session_continues_exactly_like_an_uninterrupted_one(tmp_path, kind, size):
    config = SessionConfig(budget=6, query_type=kind, query_size=size, holdout=2, seed=11,
                           candidates=300)
    person = SoftmaxUser(TRUTH, beta=3.0)
    with Session.create(tmp_path / "whole.jsonl", config) as whole:
        answer_all(whole, person, np.random.default_rng(0))
        whole_estimate, whole_samples = whole.estimate, whole.belief.samples.copy()
    rng = np.random.default_rng(0)
    split = tmp_path / "split.jsonl"
    with Session.create(split, config) as first:
        answer_all(first, person, rng, stop=3)
        waiting = first.pending.query.slate
    with Session.resume(split) as second:
        assert len(second.history) == 3 and second.pending.number == 4
        assert second.pending.query.slate == waiting
        answer_all(second, person, rng)
        np.testing.assert_array_equal(second.estimate, whole_estimate)
        np.testing.assert_array_equal(second.belief.samples, whole_samples)
    assert records(split)[1:] == [
        {**r, "time": r2["time"], **({"seconds": r2["seconds"]} if "seconds" in r else {})}
        for r, r2 in zip(records(tmp_path / "whole.jsonl")[1:], records(split)[1:],
                         strict=True)]
    slates = [tuple(sorted(r["slate"])) for r in records(split) if r["kind"] == "query"]
    assert len(slates) == len(set(slates)) == 8  # nothing asked twice, held-out included


def test_each_query_and_answer_is_on_disk_before_the_next_query(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=3, seed=1)) as session:
        kinds = [r["kind"] for r in records(path)]
        assert kinds == ["header", "query"]
        session.submit(1, 0)
        assert [r["kind"] for r in records(path)][2:] == ["answer", "query"]
        assert records(path)[2]["answer"] == 0 and records(path)[3]["number"] == 2


def test_resume_after_a_kill_between_writes(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=4, seed=2)) as session:
        session.submit(1, 1)
        second = session.pending.query.slate
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]))  # killed after the answer, before the next query
    with Session.resume(path) as session:
        assert session.pending.query.slate == second
    assert [r["kind"] for r in records(path)] == ["header", "query", "answer", "query"]
    with path.open("a") as handle:
        handle.write('{"kind": "answer", "numb')  # killed while writing a line
    with Session.resume(path) as session:
        assert session.pending.number == 2 and len(session.history) == 1
    assert path.read_text().endswith("\n") and len(records(path)) == 4


def test_bad_answers_change_nothing(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=3, query_type="weak", seed=5)) as session:
        before = path.read_bytes()
        for number, answer in ((1, 2), (1, "same"), (1, True), (1, [0, 1]), (1, 0.0)):
            with pytest.raises(ValueError, match="answer"):
                session.submit(number, answer)
        for number in (0, 2, "1", True):
            with pytest.raises(StaleAnswer, match="not the one waiting"):
                session.submit(number, 0)
        assert path.read_bytes() == before and session.history == []
        session.submit(1, EQUAL)
        with pytest.raises(StaleAnswer):
            session.submit(1, 0)  # a replayed answer
        assert len(session.history) == 1


def test_one_process_per_session_file_and_bad_files(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=2, seed=0)):
        with pytest.raises(ValueError, match="open in another prefgym process"):
            Session.resume(path)
        with pytest.raises(ValueError, match="already holds a session"):
            Session.create(path)
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"kind": "query"}\n')
    with pytest.raises(ValueError, match="not a prefgym session file"):
        Session.resume(bad)
    with pytest.raises(ValueError, match="no session file"):
        Session.resume(tmp_path / "missing.jsonl")
    with pytest.raises(TypeError, match="config"):
        Session.create(tmp_path / "t.jsonl", {"budget": 2})
    for field, value in (("env", "prefgym/Nope-v0"), ("budget", 0), ("query_type", "essay")):
        with pytest.raises(ValueError, match=field):
            SessionConfig(**{field: value})


def test_a_tampered_file_is_refused(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=3, seed=4)) as session:
        session.submit(1, 0)
    lines = records(path)
    lines[1]["slate"] = [0, 1]
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    with pytest.raises(ValueError, match="cannot be resumed exactly"):
        Session.resume(path)


def test_shown_order_is_shuffled_and_answers_map_back(tmp_path):
    config = SessionConfig(budget=8, query_type="ranking", query_size=3, seed=9, candidates=300)
    with Session.create(tmp_path / "s.jsonl", config) as session:
        orders = set()
        while not session.done:
            pending = session.pending
            orders.add(pending.order)
            session.submit(pending.number, (2, 0, 1))  # shown third, first, second
            env_query, env_answer = session.belief.history[-1]
            shown = pending.query.slate
            assert [env_query.slate[i] for i in env_answer] == [shown[2], shown[0], shown[1]]
    assert len(orders) > 1


def test_held_out_answers_score_the_estimate_and_never_teach_it(tmp_path):
    path = tmp_path / "s.jsonl"
    config = SessionConfig(budget=15, holdout=10, seed=3, participant="P07")
    with Session.create(path, config) as session:
        answer_all(session, SoftmaxUser(TRUTH, beta=20.0), np.random.default_rng(1))
        assert session.belief.num_answers == 15
        assert sum(entry["holdout"] for entry in session.history) == 10
    before = path.read_bytes()
    report = session_report(path)
    assert path.read_bytes() == before  # a report never writes
    assert report["answered"] == 25 and report["complete"]
    assert report["session"]["config"]["participant"] == "P07" and "token" not in report["session"]
    assert list(report["estimate"]) == ["f0", "f1", "f2", "f3"]
    estimate = np.array(list(report["estimate"].values()))
    assert estimate @ TRUTH > 0.8
    held = report["held_out"]
    assert held["answers"] == 10 and held["chance_accuracy"] == 0.5
    assert held["accuracy"] >= 0.8 and held["log_likelihood"] > np.log(0.5)
    history = report["history"]
    assert [h["number"] for h in history] == list(range(1, 26))
    assert all(0 < h["final_belief_probability"] <= 1 for h in history)


def test_report_of_an_unfinished_session_does_not_touch_it(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=5, seed=8)) as session:
        session.submit(1, 1)
        session.submit(2, None)  # skipped: recorded, no update
        assert session.belief.num_answers == 1
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]))  # no line yet for the next query
    before = path.read_bytes()
    report = session_report(path)
    assert path.read_bytes() == before
    assert report["answered"] == 2 and not report["complete"] and report["held_out"] is None
    assert [h["answer"] for h in report["history"]] == [1, None]
    assert report["history"][1]["final_belief_probability"] is None


def test_open_creates_then_resumes(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.open(path, SessionConfig(budget=2, seed=6)) as session:
        session.submit(1, 0)
        token = session.token
    with Session.open(path) as session:
        assert session.token == token and len(session.history) == 1
        assert session.config.budget == 2 and session.pending.number == 2
