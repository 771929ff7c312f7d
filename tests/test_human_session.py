"""Sessions: every answer journaled, exact resumption, held-out scoring and the export report."""

from __future__ import annotations

import hashlib
import json
import re
import stat
import subprocess
import sys

import numpy as np
import pytest

from prefgym import cli
from prefgym.human.report import session_report
from prefgym.human.session import (
    NextQueryUnsaved,
    Session,
    SessionConfig,
    SessionFileReplaced,
    StaleAnswer,
)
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


def content(path):
    """The query and answer lines, less what differs between two runs (times and checks)."""
    return [{k: v for k, v in r.items() if k not in ("time", "seconds", "check")}
            for r in records(path)[1:]]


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
    assert content(split) == content(tmp_path / "whole.jsonl")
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


@pytest.mark.parametrize("drop", ["number", "slate", "holdout"])
def test_a_record_without_the_fields_a_session_reads_is_named(tmp_path, drop):
    # a query line without "holdout" was a KeyError once the budget was spent
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=1, holdout=1, seed=2)) as session:
        session.submit(1, 0)
    lines = path.read_text().splitlines(keepends=True)
    query = json.loads(lines[1])
    del query[drop]
    path.write_text("".join([lines[0], json.dumps(query) + "\n", *lines[2:]]))
    before = path.read_bytes()
    for read_only in (False, True):
        with pytest.raises(ValueError, match="line 2 is not a session record"):
            Session.resume(path, read_only=read_only)
    assert path.read_bytes() == before


def test_numpy_integers_are_taken_as_the_ints_they_are(tmp_path):
    import numpy as np

    path = tmp_path / "s.jsonl"
    config = SessionConfig(budget=np.int64(2), seed=np.int32(3), candidates=np.int64(50))
    assert type(config.budget) is int and type(config.seed) is int
    with Session.create(path, config) as session:
        session.submit(np.int64(1), 0)
        assert session.pending.number == 2
    assert records(path)[0]["config"]["budget"] == 2


def test_resume_keeps_a_whole_last_answer_whose_newline_was_not_written(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=4, seed=2)) as session:
        session.submit(1, 1)
        session.submit(2, 0)
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]).rstrip("\n"))  # the answer to query 2, no "\n"
    with Session.resume(path) as session:
        assert [entry["answer"] for entry in session.history] == [1, 0]
        assert session.pending.number == 3
    assert [r["kind"] for r in records(path)] == ["header", "query", "answer", "query",
                                                  "answer", "query"]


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
        for opening in (Session.resume, Session.create):
            with pytest.raises(ValueError, match="open in another prefgym process"):
                opening(path)
    with pytest.raises(ValueError, match="already exists and is not empty"):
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


def rechain(lines):
    """``lines`` with every check recomputed as docs/human.md defines it: sha256 of the
    previous line's check followed by the line's compact sorted-key JSON without its check."""
    previous = ""
    for line in lines:
        body = json.dumps({k: v for k, v in line.items() if k != "check"}, sort_keys=True,
                          separators=(",", ":"))
        line["check"] = previous = hashlib.sha256((previous + body).encode()).hexdigest()[:16]
    return lines


def edit_slate(lines):
    lines[1]["slate"] = [0, 1]


def edit_answer(lines):
    lines[2]["answer"] = 1 - lines[2]["answer"]


def edit_policy(lines):
    lines[0]["config"]["policy"] = "volume_removal"


def edit_pool(lines):
    lines[0]["pool"]["sha256"] = "0" * 16


@pytest.mark.parametrize("edit, rewritten, version, cause", [
    (edit_slate, False, None, r"query 1 shows \[0, 1\] but .* line 2 \(query 1\) was changed"),
    (edit_answer, False, None, r"query 2 shows .* line 3 \(the answer to query 1\) was changed"),
    (edit_policy, False, None, r"query 1 shows .* line 1 \(the header\) was changed"),
    (edit_pool, False, None, r"another prefgym/Synthetic-v0 pool .* line 1 \(the header\)"),
    (edit_slate, True, "0.0.9", r"written with prefgym 0\.0\.9 \(this is "),
    (edit_slate, True, None, r"the versions match, so policy 'mutual_information' now decides"),
    (edit_pool, True, None, r"the versions match, so the pool has been rebuilt"),
])
def test_a_file_that_replays_differently_is_refused_naming_the_cause(tmp_path, edit, rewritten,
                                                                      version, cause):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=4, seed=4)) as session:
        session.submit(1, 0)
        session.submit(2, 0)
    lines = records(path)
    edit(lines)
    if version is not None:
        lines[0]["prefgym"] = version
    if rewritten:  # as if prefgym had written it so: every check holds
        rechain(lines)
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    before = path.read_bytes()
    with pytest.raises(ValueError, match="cannot be resumed exactly: .*" + cause):
        Session.resume(path)
    assert path.read_bytes() == before


@pytest.mark.parametrize("field, value, problem", [
    ("budget", -1, "budget: expected an integer ≥ 1, got -1"),
    ("policy", "bogus", "policy: unknown value 'bogus'"),
    ("query_size", 9, "query_size: a weak comparison compares exactly 2"),
])
def test_a_header_edited_into_an_invalid_config_is_the_files_fault(tmp_path, field, value,
                                                                    problem):
    # 'budget: expected ...' was raised as is, which prefgym ask printed as '--budget: …'
    # (and export as 'budget: …'), though no such option was given
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=3, seed=4, query_type="weak")) as session:
        session.submit(1, 0)
    lines = records(path)
    lines[0]["config"][field] = value
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    before = path.read_bytes()
    message = (f"^session: {re.escape(repr(str(path)))} line 1 \\(the header\\) was changed "
               f"after prefgym wrote it and is not valid \\({re.escape(problem)}")
    with pytest.raises(ValueError, match=message):
        Session.resume(path)
    with pytest.raises(ValueError, match=message):
        session_report(path)
    assert path.read_bytes() == before


def test_an_edited_answer_that_is_not_an_answer_is_refused_naming_its_line(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=3, seed=4)) as session:
        session.submit(1, 0)
    path.write_text(path.read_text().replace('"answer": 0', '"answer": 7'))
    with pytest.raises(ValueError, match=r"the answer to query 1 is not valid \(answer: .*"
                                         r"line 3 \(the answer to query 1\) was changed"):
        Session.resume(path)


def test_the_checks_chain_every_line(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=3, seed=4)) as session:
        session.submit(1, 0)
    lines = records(path)
    assert [line["check"] for line in rechain(records(path))] == [
        line["check"] for line in lines]
    assert lines[0]["numpy"] == np.__version__ and lines[0]["version"] == 2


@pytest.mark.parametrize("text", [
    '{"participants": ["P01", "P02"]}',  # a user's JSON, no newline at the end
    '{\n  "participants": ["P01", "P02"]\n}',
    '{"kind": "header", "format": "prefgym-session", "vers',  # a header cut off
    "\xff\xfe not text",
])
def test_a_file_that_is_not_a_session_is_never_modified(tmp_path, capsys, text):
    path = tmp_path / "data.json"
    path.write_bytes(text.encode("latin-1"))
    before = path.read_bytes()
    with pytest.raises(ValueError, match="is not a prefgym session file"):
        Session.resume(path)
    with pytest.raises(ValueError, match="already exists and is not empty"):
        Session.create(path)
    assert path.read_bytes() == before
    assert cli.main(["ask", "--session", str(path)]) == 2
    error = capsys.readouterr().err
    assert error == f"prefgym: error: --session: {str(path)!r} is not a prefgym session file\n"
    assert path.read_bytes() == before


def test_session_files_are_private_and_an_empty_file_is_claimed(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=2, seed=0)):
        assert stat.S_IMODE(path.stat().st_mode) == 0o600  # it holds the web token
    empty = tmp_path / "empty.jsonl"  # e.g. left by a creator killed before it wrote
    empty.touch(mode=0o644)
    with Session.create(empty, SessionConfig(budget=2, seed=0)) as session:
        assert session.pending.number == 1
    assert stat.S_IMODE(empty.stat().st_mode) == 0o600 and records(empty)[0]["kind"] == "header"


RACER = """
import json, sys
from prefgym.human.session import Session, SessionConfig

answer = int(sys.argv[1])
for path in sys.stdin:
    try:
        with Session.create(path.strip(), SessionConfig(budget=6, seed=answer, policy="random",
                                                        candidates=50)) as session:
            while not session.done:
                session.submit(session.pending.number, answer)
            given = len(session.history)
        print(json.dumps({"won": given}), flush=True)
    except ValueError as error:
        print(json.dumps({"lost": str(error)}), flush=True)
"""


def test_two_processes_creating_one_file_at_once_never_both_win(tmp_path):
    racers = [subprocess.Popen([sys.executable, "-c", RACER, str(answer)], text=True,
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE)
              for answer in (0, 1)]
    try:
        for trial in range(40):
            path = tmp_path / f"race{trial}.jsonl"
            for racer in racers:  # both start within microseconds
                racer.stdin.write(f"{path}\n")
                racer.stdin.flush()
            results = [json.loads(racer.stdout.readline()) for racer in racers]
            winners = [answer for answer, result in enumerate(results) if "won" in result]
            assert len(winners) == 1, results
            (loser,) = (result["lost"] for result in results if "lost" in result)
            assert re.search("is open in another prefgym process|already exists and is not "
                             "empty", loser), loser
            lines = records(path)
            assert [line["kind"] for line in lines].count("header") == 1
            assert lines[0]["config"]["seed"] == winners[0]
            assert [line["answer"] for line in lines if line["kind"] == "answer"] == (
                [winners[0]] * 6)
    finally:
        for racer in racers:
            racer.stdin.close()
            racer.wait(timeout=30)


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


def test_an_answer_edited_so_that_it_replays_the_same_is_refused_too(tmp_path):
    # the last answer decides no later query: an edit to it was resumed and exported silently
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=2, seed=4)) as session:
        session.submit(1, 0)
        session.submit(2, 0)
    lines = records(path)
    lines[-1]["answer"] = 1
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    with pytest.raises(ValueError, match=r"line 5 \(the answer to query 2\) was changed after "
                                         r"prefgym wrote it"):
        Session.resume(path)


def test_open_refuses_a_config_the_file_was_not_started_with(tmp_path):
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=3, seed=1)):
        pass
    with pytest.raises(ValueError, match=r"^budget: .* was started with 3, not 50; omit it"):
        Session.open(path, SessionConfig(budget=50, seed=1))  # was dropped silently
    with Session.open(path, SessionConfig(budget=3)) as session:  # seed None: any
        assert session.config.seed == 1


def test_an_answer_the_disk_refused_leaves_no_trace_in_the_journal(tmp_path, disk_room):
    # it stayed in the file's buffer and was written later: a resume found an answer the
    # participant had been told failed (and a retry left two answer lines)
    path = tmp_path / "s.jsonl"
    disk_room[0] = None
    session = Session.create(path, SessionConfig(budget=3, seed=4))
    before = path.read_bytes()
    disk_room[0] = 0
    with pytest.raises(OSError, match="No space left on device") as refused:
        session.submit(1, 0)
    assert not isinstance(refused.value, NextQueryUnsaved)  # the answer, not the next query
    disk_room[0] = None
    assert path.read_bytes() == before and not session.history
    session.submit(1, 1)  # the retry: one answer line, and the check chain intact
    session.close()
    with Session.resume(path) as resumed:
        assert [entry["answer"] for entry in resumed.history] == [1]
    assert sum(1 for line in records(path) if line["kind"] == "answer") == 1


@pytest.mark.parametrize("how", ["replaced", "removed"])
def test_no_answer_is_written_once_the_path_names_another_file(tmp_path, how):
    # an editor that saves by writing a copy and renaming it over the session file: every
    # later answer went into the old file, which no path names, and was lost at close
    path = tmp_path / "s.jsonl"
    session = Session.create(path, SessionConfig(budget=3, seed=4))
    session.submit(1, 0)
    kept = path.read_bytes()
    if how == "replaced":
        (tmp_path / "copy").write_bytes(kept)
        (tmp_path / "copy").replace(path)
    else:
        path.unlink()
    with pytest.raises(SessionFileReplaced, match="another program replaced, moved or removed"):
        session.submit(2, 1)
    assert session.pending.number == 2 and len(session.history) == 1  # nothing changed
    session.close()
    if how == "replaced":
        assert path.read_bytes() == kept
        with Session.resume(path) as resumed:  # query 2 is asked again, not lost unseen
            assert [entry["answer"] for entry in resumed.history] == [0]
            assert resumed.pending.number == 2
    else:
        assert not path.exists()


def test_a_session_opened_by_a_relative_path_writes_on_from_another_folder(
        tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    session = Session.create("s.jsonl", SessionConfig(budget=3, seed=4))
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")  # the same file, by another path
    session.submit(1, 0)
    session.close()
    assert [r["kind"] for r in records(tmp_path / "s.jsonl")] == [
        "header", "query", "answer", "query"]
    drafted = Session.draft("t.jsonl", SessionConfig(budget=3, seed=4))
    monkeypatch.chdir(tmp_path)
    drafted.begin()  # written here, where the path now leads
    drafted.submit(1, 0)
    drafted.close()
    assert len(records(tmp_path / "t.jsonl")) == 4


def test_a_query_the_disk_refused_is_written_before_its_answer(tmp_path, disk_room):
    # serve goes on after "your answer is saved, but the next question could not be
    # prepared": the answer to that question was written with no query line before it (the
    # file had query 3 only after a resume, after query 4, or not at all)
    path = tmp_path / "s.jsonl"
    disk_room[0] = None
    session = Session.create(path, SessionConfig(budget=4, seed=1))
    session.submit(1, 0)
    disk_room[0] = 1  # answer 2 is written, query 3 is not
    with pytest.raises(NextQueryUnsaved):
        session.submit(2, 1)
    disk_room[0] = 0  # still full: answer 3 is refused, and nothing changes
    with pytest.raises(OSError, match="No space left on device") as refused:
        session.submit(3, 0)
    assert not isinstance(refused.value, NextQueryUnsaved)  # the answer, not the next query
    assert len(session.history) == 2
    disk_room[0] = None
    session.submit(3, 0)
    session.close()
    assert [(r["kind"], r.get("number")) for r in records(path)][1:] == [
        ("query", 1), ("answer", 1), ("query", 2), ("answer", 2), ("query", 3), ("answer", 3),
        ("query", 4)]
    with Session.resume(path) as resumed:
        assert [entry["answer"] for entry in resumed.history] == [0, 1, 0]


@pytest.mark.parametrize("path", [None, 3, ["s.jsonl"], {"path": "s.jsonl"}])
def test_a_path_that_is_not_a_file_name_is_named(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    opening = [Session.create, Session.draft, Session.resume, Session.open, session_report]
    for call in opening:
        with pytest.raises(TypeError, match="^path: expected a file path"):
            call(path)
    assert list(tmp_path.iterdir()) == []


def test_a_session_whose_policy_model_moved_names_the_file_not_an_option(tmp_path):
    # 'policy: no saved model at …' was raised as is: prefgym ask printed '--policy: …' for an
    # option nobody gave, and export a bare 'policy: …'
    import gymnasium as gym
    from sb3_contrib import MaskablePPO

    from prefgym.learned.sb3_policy import CandidatePolicy

    model = tmp_path / "model.zip"
    config = SessionConfig(budget=2, holdout=0, candidates=20, seed=0, policy=f"ppo:{model}")
    env = gym.make(config.env, **config.env_options(), action_mode="candidates")
    MaskablePPO(CandidatePolicy, env, n_steps=16, batch_size=16, device="cpu").save(model)
    path = tmp_path / "s.jsonl"
    with Session.create(path, config) as session:
        session.submit(1, 0)
    model.rename(tmp_path / "elsewhere.zip")
    message = (f"session: {str(path)!r} was started with options that cannot be made here "
               f"(policy: no saved model at {str(model)!r}); make them available")
    for read_only in (False, True):
        with pytest.raises(ValueError, match="^" + re.escape(message)):
            Session.resume(path, read_only=read_only)
    draft = SessionConfig(policy=f"ppo:{model}")
    with pytest.raises(ValueError, match=r"^policy: no saved model at "):  # still the option's
        Session.draft(tmp_path / "new.jsonl", draft)
