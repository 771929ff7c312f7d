"""HumanUser and the terminal: answers typed for every query type, re-asking, and `prefgym ask`."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from conftest import prefgym_in_process

import prefgym  # noqa: F401 (registers the envs)
from prefgym.human.user import HumanUser, StopAsking, feature_table, parse_answer
from prefgym.queries import EQUAL, FullRanking, Preference, Query, WeakComparison


def query(kind, size=None):
    size = kind.size if size is None else size
    return Query(kind, np.arange(size * 2, dtype=float).reshape(size, 2), tuple(range(size)))


def test_parse_answer_numbers_options_from_one():
    assert parse_answer("1", Preference(2)) == 0
    assert parse_answer(" 3 ", Preference(3)) == 2
    assert parse_answer("2", WeakComparison()) == 1
    assert parse_answer("=", WeakComparison()) == EQUAL
    assert parse_answer("2 1 3", FullRanking(3)) == (1, 0, 2)
    assert parse_answer("3,1,2", FullRanking(3)) == (2, 0, 1)


@pytest.mark.parametrize("kind, text", [
    (Preference(2), "0"), (Preference(2), "3"), (Preference(2), "1 2"), (Preference(2), "="),
    (Preference(2), ""), (Preference(2), "-1"), (WeakComparison(), "equal"),
    (FullRanking(3), "1 1 2"), (FullRanking(3), "1 2"), (FullRanking(3), "1 2 4"),
    (FullRanking(3), "a b c"), (Preference(2), "1.0"),
    (Preference(2), "²"), (Preference(2), "١"),  # digits to isdigit, not to int: its message
])
def test_parse_answer_rejects_what_is_not_an_answer(kind, text):
    with pytest.raises(ValueError, match="is not an answer; type"):
        parse_answer(text, kind)


def test_parse_answer_bad_arguments():
    with pytest.raises(TypeError, match="query_type"):
        parse_answer("1", "preference")
    with pytest.raises(TypeError, match="text"):
        parse_answer(1, Preference(2))


def ask(kind, typed, **options):
    out = io.StringIO()
    person = HumanUser(["speed", "comfort"], input=io.StringIO(typed), output=out, **options)
    return person.respond(query(kind)), out.getvalue()


def test_human_user_reasks_until_valid_and_explains():
    answer, shown = ask(Preference(3), "4\nbest\n\n2\n")
    assert answer == 1
    assert shown.count("Answer (1, 2 or 3") == 4
    assert "'4' is not an answer; type 1, 2 or 3" in shown
    assert "'best' is not an answer" in shown
    assert "Which of these 3 is best?" in shown and "speed" in shown and "comfort" in shown


def test_human_user_weak_comparison_ranking_and_skip():
    assert ask(WeakComparison(), "3\n=\n")[0] == EQUAL
    assert "= for about equal" in ask(WeakComparison(), "1\n")[1]
    answer, shown = ask(FullRanking(3), "2 1\n2 1 3\n")
    assert answer == (1, 0, 2) and "best first (e.g. 2 1 3)" in shown
    assert ask(Preference(2), "s\n")[0] is None
    answer, shown = ask(Preference(2), "s\n2\n", allow_skip=False)
    assert answer == 1 and "'s' is not an answer" in shown


def test_human_user_stops_cleanly_on_quit_and_end_of_input():
    with pytest.raises(StopAsking):
        ask(Preference(2), "q\n")
    with pytest.raises(StopAsking):
        ask(Preference(2), "7\n")  # re-asked, then the input ends


def test_feature_table_and_bad_names():
    table = feature_table(query(Preference(2)), ["a", "b"])
    assert table.splitlines()[1].split() == ["a", "+0.00", "+2.00"]
    with pytest.raises(ValueError, match="^feature_names: expected 2 names, got 1$"):
        feature_table(query(Preference(2)), ["a"])
    # "ab" was the names a and b; no names at all were refused only when a slate was shown
    with pytest.raises(TypeError, match="^feature_names: expected a sequence of 2 names or "
                                        "None, got str$"):
        feature_table(query(Preference(2)), "ab")
    with pytest.raises(ValueError, match="^feature_names: expected a name per feature"):
        HumanUser(feature_names=[])
    with pytest.raises(TypeError, match="query"):
        HumanUser().show("not a query")


def test_human_user_in_the_env_like_any_user():
    env = gym.make("prefgym/Synthetic-v0", budget=3, reward="info_gain", query_type="ranking",
                   query_size=3, num_candidates=8)
    person = HumanUser(input=io.StringIO("1 2 3\nx\n3 2 1\n2 3 1\n"), output=io.StringIO())
    env.reset(seed=0, options={"user": person})
    answers = []
    for action in range(3):
        _, reward, terminated, _, info = env.step(action)
        answers += info["answer"]
        assert reward > 0
    assert terminated
    assert answers == [(0, 1, 2), (2, 1, 0), (1, 2, 0)]
    assert [a for _, a in env.unwrapped.belief.history] == answers


def run_prefgym(*args, stdin=""):
    """``prefgym *args`` in this process, reading ``stdin``."""
    return prefgym_in_process(*args, stdin=stdin)


def test_ask_takes_num_candidates_all_as_compare_and_train_do(tmp_path):
    session = tmp_path / "all.jsonl"
    result = run_prefgym("ask", "--session", str(session), "--budget", "1", "--holdout", "0",
                         "--seed", "0", "--num-candidates", "all", "--no-clips", stdin="1\n")
    assert result.returncode == 0, result.stderr
    header = json.loads(session.read_text().splitlines()[0])
    assert header["config"]["candidates"] is None  # every K-subset


def test_one_answer_is_one_answer(tmp_path):
    # it printed "Stopped. 1 answers are saved" and "P.json: 1 answers, ... on 1 answers"
    session = tmp_path / "one.jsonl"
    stopped = run_prefgym("ask", "--session", str(session), "--budget", "1", "--holdout", "1",
                          "--seed", "0", "--no-clips", stdin="1\nq\n")
    assert stopped.returncode == 0, stopped.stderr
    assert "Stopped. 1 answer is saved in" in stopped.stdout
    run_prefgym("ask", "--session", str(session), stdin="2\n")
    exported = run_prefgym("export", str(session), "-o", str(tmp_path / "one.json"))
    assert exported.stdout.startswith(f"{tmp_path / 'one.json'}: 2 answers, held-out accuracy ")
    assert " on 1 answer (chance 0.50)" in exported.stdout


def test_export_into_a_pipe_whose_reader_left_ends_quietly(tmp_path):
    # `prefgym export f | head -1`: head exits after its line; the rest has nowhere to go.
    session = tmp_path / "p.jsonl"
    run_prefgym("ask", "--session", str(session), "--budget", "1", "--holdout", "1",
                "--seed", "0", "--no-clips", stdin="1\n")
    reader, writer = os.pipe()
    os.close(reader)  # gone before the command writes its first byte
    try:
        done = subprocess.run([sys.executable, "-m", "prefgym", "export", str(session)],
                              stdout=writer, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(writer)
    assert (done.returncode, done.stderr) == (128 + signal.SIGPIPE, "")  # was a traceback


def test_prefgym_ask_from_scripted_stdin_then_resume_and_export(tmp_path):
    session = tmp_path / "p01.jsonl"
    first = run_prefgym("ask", "--session", str(session), "--budget", "4", "--seed", "3",
                    "--query-type", "weak", "--participant", "P01", "--show-best",
                    stdin="1\nmaybe\n3\n=\n")
    assert first.returncode == 0, first.stderr
    assert "'maybe' is not an answer; type 1 or 2, = for about equal" in first.stdout
    assert "'3' is not an answer" in first.stdout
    assert first.stdout.count("Estimate: f0") == 2 and "Best trajectory so far: #" in first.stdout
    assert "Stopped. 2 answers are saved" in first.stdout
    records = [json.loads(line) for line in session.read_text().splitlines()]
    assert [r["answer"] for r in records if r["kind"] == "answer"] == [0, "equal"]
    assert records[0]["config"]["participant"] == "P01"

    clash = run_prefgym("ask", "--session", str(session), "--budget", "9")
    assert clash.returncode == 2
    assert clash.stderr.startswith("prefgym: error: --budget:") and "Traceback" not in clash.stderr

    second = run_prefgym("ask", "--session", str(session), stdin="2\ns\n")
    assert second.returncode == 0, second.stderr
    assert "Resuming" in second.stdout and "2 of 4 answered" in second.stdout
    assert "Question 3 of 4" in second.stdout and "Question 1 of" not in second.stdout
    assert "Done: all answers are saved" in second.stdout

    report = json.loads(run_prefgym("export", str(session)).stdout)
    assert report["answered"] == 4 and report["complete"]
    assert [h["answer"] for h in report["history"]] == [0, "equal", 1, None]
    assert "token" not in report["session"]


@pytest.mark.parametrize("args, message", [
    (("ask", "--budget", "0"), "argument --budget: expected a positive integer"),
    (("ask", "--env", "prefgym/Nope-v0"), "--env: unknown value 'prefgym/Nope-v0'"),
    (("ask", "--policy", "bogus"), "--policy: unknown value 'bogus'"),
    (("ask", "--query-type", "weak", "--query-size", "3"), "--query-size: a weak comparison"),
    # refused by the policy's first decision: still before the file is written
    (("ask", "--policy", "disagreement", "--query-size", "3"),
     "--policy: 'disagreement' plans pairs of trajectories"),
    (("serve", "--port", "-1"), "argument --port: expected an integer from 0 to 65535"),
    (("serve", "--port", "99999"), "argument --port: expected an integer from 0 to 65535"),
    (("serve", "--host", "999.1.1.1", "--port", "0"), "--host: cannot resolve '999.1.1.1'"),
    (("export", "missing.jsonl"), "file: no session file at 'missing.jsonl'"),
    (("ask", "--policy", "ppo:bad.zip"), "--policy: no saved model at 'bad.zip'"),
    (("ask", "--policy", "mi_per_second"), "--policy: mi_per_second chooses among kinds"),
])
def test_prefgym_commands_reject_bad_options_before_writing(tmp_path, args, message):
    session = ("--session", "s.jsonl") if args[0] != "export" else ()
    result = prefgym_in_process(*args, *session, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"prefgym: error: {message}"), lines
    assert not list(tmp_path.iterdir())  # a refused session leaves no file behind


def test_the_commands_ask_prints_work_when_pasted_for_a_path_with_spaces(tmp_path):
    # "resume with: prefgym ask --session my study/p 1.jsonl" split into three words
    import shlex

    session = tmp_path / "my study" / "p 1.jsonl"
    first = run_prefgym("ask", "--session", str(session), "--budget", "2", "--seed", "1",
                        "--no-clips", stdin="1\nq\n")
    assert first.returncode == 0, first.stderr
    resume = shlex.split(first.stdout.rsplit("resume with: ", 1)[1])
    assert resume == ["prefgym", "ask", "--session", str(session)]
    second = run_prefgym(*resume[1:], "--no-clips", stdin="2\n")
    assert second.returncode == 0, second.stderr
    assert f"Resuming {session}: 1 of 2 answered." in second.stdout
    export = shlex.split(second.stdout.rsplit("summarise with: ", 1)[1])
    assert export == ["prefgym", "export", str(session)]
    assert json.loads(run_prefgym(*export[1:]).stdout)["answered"] == 2


def test_ctrl_c_at_a_question_says_what_is_saved_and_how_to_resume(tmp_path, monkeypatch):
    # it printed only "prefgym: interrupted", unlike q at the same prompt
    session = tmp_path / "s.jsonl"
    typed = iter(["1"])

    def read_answer(self, query):
        answer = next(typed, None)
        if answer is None:
            raise KeyboardInterrupt
        return parse_answer(answer, query.query_type)

    monkeypatch.setattr(HumanUser, "read_answer", read_answer)
    result = run_prefgym("ask", "--session", str(session), "--budget", "3", "--seed", "1",
                         "--no-clips")
    assert result.returncode == 130 and result.stderr == "prefgym: interrupted\n"
    assert result.stdout.endswith(f"\nStopped. 1 answer is saved in {session}; resume with: "
                                  f"prefgym ask --session {session}\n")
    assert [r["kind"] for r in map(json.loads, session.read_text().splitlines())] == [
        "header", "query", "answer", "query"]


def test_a_session_or_export_that_cannot_be_written_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    result = run_prefgym("ask", "--session", str(blocker / "s.jsonl"))
    assert result.returncode == 2 and result.stderr.splitlines() == [
        f"prefgym: error: --session: cannot create '{blocker / 's.jsonl'}': '{blocker}' is a "
        "file, not a folder"]
    session = tmp_path / "s.jsonl"
    assert run_prefgym("ask", "--session", str(session), "--budget", "2", "--candidates",
                       "50", stdin="1\nq\n").returncode == 0
    for target, why in ((tmp_path / "nowhere" / "x.json", "No such file or directory"),
                        (tmp_path, "Is a directory")):
        result = run_prefgym("export", str(session), "-o", str(target))
        assert result.returncode == 2 and result.stderr.splitlines() == [
            f"prefgym: error: --output: cannot write '{target}' ({why})"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "s.jsonl"]
    kept = session.read_text()
    (tmp_path / "link.jsonl").symlink_to(session)
    for target in (session, tmp_path / "link.jsonl"):
        result = run_prefgym("export", str(session), "-o", str(target))
        assert result.returncode == 2 and result.stderr.splitlines() == [
            f"prefgym: error: --output: '{target}' is the session file itself; export never "
            "writes over a session"]
    assert session.read_text() == kept


def test_ask_times_each_answer_from_its_prompt_not_from_before_its_clips(
        tmp_path, monkeypatch):
    # the time the terminal spent rendering a query's clips (0.6 s here) was counted
    # as the person's response time
    import time

    from prefgym import cli

    real_show = HumanUser.show

    def slow_show(self, query):
        time.sleep(0.6)  # its clips rendering
        real_show(self, query)

    monkeypatch.setattr(HumanUser, "show", slow_show)
    monkeypatch.setattr("sys.stdin", io.StringIO("1\n2\n"))
    session = tmp_path / "s.jsonl"
    assert cli.main(["ask", "--session", str(session), "--budget", "2", "--seed", "1"]) == 0
    seconds = [r["seconds"] for r in map(json.loads, session.read_text().splitlines())
               if r["kind"] == "answer"]
    assert len(seconds) == 2 and max(seconds) < 0.3


def test_a_full_disk_during_ask_is_one_line_and_keeps_the_answers_before(
        tmp_path, monkeypatch, disk_room, capsys):
    # it was an OSError traceback, at the first answer and at the session file's creation
    from prefgym import cli
    from prefgym.human.session import Session

    full = tmp_path / "full.jsonl"
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    assert cli.main(["ask", "--session", str(full), "--budget", "3", "--seed", "1"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"prefgym: error: --session: cannot write '{full}' (No space left on device)"]
    session = tmp_path / "s.jsonl"
    disk_room[0] = 5  # the header, its folder, query 1, answer 1, query 2
    monkeypatch.setattr("sys.stdin", io.StringIO("1\n2\n"))
    assert cli.main(["ask", "--session", str(session), "--budget", "3", "--seed", "1"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"prefgym: error: --session: cannot save the answer to question 2 in '{session}' (No "
        "space left on device); the answers before it are saved: once the file can be "
        f"written, resume with: prefgym ask --session {session}"]
    disk_room[0] = 1  # answer 2 is written, query 3 is not
    monkeypatch.setattr("sys.stdin", io.StringIO("2\n"))
    assert cli.main(["ask", "--session", str(session)]) == 2
    assert capsys.readouterr().err.splitlines() == [  # it said the answer was not saved
        f"prefgym: error: --session: the answer to question 2 is saved, but the next "
        f"question cannot be written to '{session}' (No space left on device): once the "
        f"file can be written, resume with: prefgym ask --session {session}"]
    disk_room[0] = None
    with Session.resume(session) as resumed:
        assert [entry["answer"] for entry in resumed.history] == [0, 1]
        assert resumed.pending.number == 3


def test_old_option_spellings_still_work_with_a_warning(tmp_path):
    session = tmp_path / "s.jsonl"
    result = run_prefgym("ask", "--session", str(session), "--budget", "2", "--candidates",
                         "50", stdin="q\n")
    assert result.returncode == 0, result.stderr
    assert result.stderr.splitlines() == [
        "prefgym: warning: --candidates is deprecated; use --num-candidates"]
    assert json.loads(session.read_text().splitlines()[0])["config"]["candidates"] == 50
    clash = run_prefgym("ask", "--session", str(session), "--num-candidates", "60")
    assert clash.returncode == 2 and clash.stderr.splitlines() == [
        f"prefgym: error: --num-candidates: {session} was started with 50, not 60; "
        "omit it to resume"]
    every = run_prefgym("ask", "--session", str(session), "--num-candidates", "all")
    assert every.returncode == 2 and every.stderr.splitlines() == [  # was "not None"
        f"prefgym: error: --num-candidates: {session} was started with 50, not None (every "
        "K-subset); omit it to resume"]


def test_export_errors_name_its_file_argument_not_a_library_name(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a session\n")
    for file, message in ((notes, f"file: {str(notes)!r} is not a prefgym session file"),
                          (tmp_path / "none.jsonl",
                           f"file: no session file at {str(tmp_path / 'none.jsonl')!r}")):
        result = run_prefgym("export", str(file))
        assert result.returncode == 2 and result.stderr.splitlines() == [
            f"prefgym: error: {message}"]


@pytest.mark.parametrize("names", ["speed", 2.5, True, object(), {"a": 1}, ["a", None]])
def test_human_user_names_feature_names_that_are_not_a_list_of_names(names):
    # a dict was its keys, None the name "None" (as rollout_pool and TrajectorySet refuse)
    with pytest.raises(TypeError, match="^feature_names: expected a list of names"):
        HumanUser(feature_names=names)
    assert HumanUser(feature_names=("a", "b")).feature_names == ["a", "b"]


@pytest.mark.parametrize("stream", ["answers.txt", 1, ["1"]])
def test_human_user_names_input_or_output_that_is_not_a_text_stream(stream):
    # a file name was kept, then "'str' object has no attribute 'readline'" at the first
    # question, once the question was shown
    with pytest.raises(TypeError, match=r"^input: expected a text stream \(with readline"):
        HumanUser(input=stream)
    with pytest.raises(TypeError, match=r"^output: expected a text stream \(with write"):
        HumanUser(output=stream)
    HumanUser(input=io.StringIO("1\n"), output=io.StringIO())


@pytest.mark.parametrize("clips", ["clips/", 1, object()])
def test_human_user_names_clips_that_are_not_a_clip_store(clips):
    # the docstring's ClipStore was not checked: a folder name was kept, then
    # "'str' object has no attribute 'available'" once the first table was shown
    with pytest.raises(TypeError, match=r"^clips: expected a prefgym.human.ClipStore or None, "
                                        rf"got {type(clips).__name__}$"):
        HumanUser(clips=clips, output=io.StringIO())
    person = HumanUser(clips=None, input=io.StringIO("2\n"), output=io.StringIO())
    assert person.respond(Query(Preference(2), np.eye(2))) == 1
