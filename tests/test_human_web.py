"""The browser front end: bad requests over HTTP, and real headless Chromium end to end."""

from __future__ import annotations

import contextlib
import json
import os
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request

import pytest
from conftest import default_sigint

from prefgym.human.session import Session, SessionConfig
from prefgym.human.web import SessionApp, make_server, session_url

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def request(url, body=None, content_type="application/json", method=None):
    """(status, parsed JSON or raw bytes) of one request."""
    data = body if isinstance(body, bytes | None) else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", content_type)
    try:
        response = urllib.request.urlopen(req, timeout=30)
    except urllib.error.HTTPError as error:
        response = error
    with response:
        raw, kind = response.read(), response.headers.get_content_type()
    return response.status, json.loads(raw) if kind == "application/json" else raw


@contextlib.contextmanager
def serving(path, host="127.0.0.1", **options):
    """An in-process server over a fresh 4-query session at ``path``; yields its URL."""
    session = Session.create(path, SessionConfig(budget=4, seed=2))
    app = SessionApp(session)
    server = make_server(app, host, port=0, **options)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield session_url(server, app)
    finally:
        server.shutdown()
        server.server_close()
        session.close()


@pytest.fixture
def served(tmp_path):
    """(url, session path) of an in-process server whose connections time out after 2 s."""
    with serving(tmp_path / "s.jsonl", timeout=2.0) as url:
        yield url, tmp_path / "s.jsonl"


def exchange(url, data, close_sending=True, timeout=10):
    """(status, headers and body) of the raw bytes ``data`` sent to ``url``'s server."""
    address = urllib.parse.urlsplit(url)
    with socket.create_connection((address.hostname, address.port), timeout=timeout) as sock:
        sock.sendall(data)
        if close_sending:
            sock.shutdown(socket.SHUT_WR)
        reply = b""
        while chunk := sock.recv(65536):
            reply += chunk
    match = re.match(rb"HTTP/1\.[01] (\d{3}) ", reply)
    assert match, f"no response to {data[:80]!r}: {reply[:80]!r}"
    return int(match.group(1)), reply


def post(path, body, length=None, content_type="application/json"):
    """A raw POST of ``body`` (bytes), with ``length`` as its Content-Length header."""
    length = len(body) if length is None else length
    return (f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: {content_type}\r\n"
            f"Content-Length: {length}\r\n\r\n").encode() + body


def test_state_page_and_answers_over_http(served):
    url, _ = served
    status, page = request(url)
    assert status == 200 and b"<script>" in page and b"http" not in page.split(b"<script>")[1]
    status, state = request(url + "state")
    assert status == 200
    assert state["number"] == 1 and state["total"] == 4 and state["answered"] == 0
    assert state["kind"] == "preference" and len(state["options"]) == 2
    assert state["options"][0]["clip"] is None and state["options"][0]["features"][0][0] == "f0"
    status, after = request(url + "answer", {"number": 1, "answer": 1})
    assert status == 200 and after["number"] == 2 and after["answered"] == 1


def test_response_times_count_from_when_the_page_first_shows_the_query(tmp_path):
    # they counted from when the server started (or restarted): the first answer's
    # seconds held however long the participant took to open the URL
    path = tmp_path / "s.jsonl"
    with Session.create(path, SessionConfig(budget=3, seed=2)) as session:
        app = SessionApp(session)
        time.sleep(0.6)  # served, but nobody has opened the page yet
        app.answer({"number": app.state()["number"], "answer": 0})
        time.sleep(0.3)
        app.state()  # the page shows query 2, then is reloaded: its clock keeps running
        time.sleep(0.3)
        app.state()
        app.answer({"number": 2, "answer": 1})
    seconds = [json.loads(line)["seconds"] for line in path.read_text().splitlines()
               if json.loads(line)["kind"] == "answer"]
    assert seconds[0] < 0.3 and 0.6 <= seconds[1] < 1.5


def test_the_standard_librarys_own_errors_carry_the_security_headers(served):
    url, path = served
    before = path.read_bytes()
    address = urllib.parse.urlsplit(url).path
    for data, expected in ((f"PUT {address} HTTP/1.1\r\nHost: x\r\n\r\n".encode(), 501),
                           (b"GARBAGE\r\n\r\n", 400),
                           (f"GET {address} HTTP/2.0\r\nHost: x\r\n\r\n".encode(), 505)):
        status, reply = exchange(url, data)
        head, _, body = reply.partition(b"\r\n\r\n")
        assert status == expected, reply[:200]
        for header in (b"Cache-Control: no-store", b"X-Content-Type-Options: nosniff",
                       b"Referrer-Policy: no-referrer", b"Content-Security-Policy: "):
            assert header in head, (data, head)
        assert json.loads(body)["error"]
    assert path.read_bytes() == before


def test_bad_requests_get_4xx_and_change_nothing(served):
    url, path = served
    assert request(url + "answer", {"number": 1, "answer": 0})[0] == 200
    token = url.rstrip("/").rsplit("/", 1)[1]
    wrong = url.replace(token, "x" * len(token))
    before = path.read_bytes()
    cases = [
        (wrong, {"number": 2, "answer": 0}, "application/json", 404),
        (wrong + "state", None, None, 404),
        (url + "answer", b"{not json", "application/json", 400),
        (url + "answer", {"number": 2}, "application/json", 400),
        (url + "answer", {"number": 2, "answer": 2}, "application/json", 400),
        (url + "answer", {"number": 2, "answer": "equal"}, "application/json", 400),
        (url + "answer", {"number": 2, "answer": 0, "extra": 1}, "application/json", 400),
        (url + "answer", [2, 0], "application/json", 400),
        # which answer was meant? json.loads alone kept the last one, and 200 recorded it
        (url + "answer", b'{"number": 2, "answer": 1, "answer": 0}', "application/json", 400),
        (url + "answer", {"number": 2.0, "answer": 0}, "application/json", 400),  # not 409
        (url + "answer", {"number": "2", "answer": 0}, "application/json", 400),
        (url + "answer", {"number": 1, "answer": 0}, "application/json", 409),  # replayed
        (url + "answer", {"number": 3, "answer": 0}, "application/json", 409),  # not yet asked
        (url + "answer", b"number=2&answer=0", "application/x-www-form-urlencoded", 415),
        (url + "answer", b"x" * 5000, "application/json", 413),
        (url + "clip/0.gif", None, None, 404),
        (url + "state", b"{}", "application/json", 404),  # POST to a GET route
    ]
    for target, body, kind, expected in cases:
        status, reply = request(target, body, kind or "application/json")
        assert status == expected, (target, body, status, reply)
        if isinstance(reply, dict):
            assert reply["error"]
    assert path.read_bytes() == before
    assert request(url + "state")[1]["number"] == 2
    assert request(url + "answer", b'{"number": 2, "number": 2, "answer": 0}')[1] == {
        "error": "body: 'number' is given twice; expected each name once"}


def test_malformed_requests_get_4xx_never_a_dropped_connection(served):
    url, path = served
    answer = urllib.parse.urlsplit(url).path + "answer"
    clip = urllib.parse.urlsplit(url).path + "clip/" + "9" * 5000 + ".gif"
    before = path.read_bytes()
    cases = [
        (post(answer, b"[" * 2000 + b"]" * 2000), 400),  # nested too deep for json
        (post(answer, b'{"number": 1, "answer": ' + b"[" * 990 + b"]" * 990 + b"}"), 400),
        (f"GET {clip} HTTP/1.1\r\nHost: x\r\n\r\n".encode(), 404),  # past int() limits
        (post(answer, b'{"number": 1, "answer": 0}', length="-1"), 411),
        (post(answer, b'{"number": 1, "answer": 0}', length="1_0"), 411),
        (post(answer, b'{"number": 1, "answer": 0}', length="nine"), 411),
        (post(answer, b'{"number": 1, "answer": 0}', length="9" * 30), 411),
        (post(answer, b'{"number": 1}', length=40), 400),  # shorter than it says
        (post(answer, b'{"number": 1, "answer": "\xff"}'), 400),  # not UTF-8
        (post(answer, '{"number": 1, "answer": 0}'.encode("utf-16")), 400),
        (post(answer, b'{"number": 1, "answer": NaN}'), 400),
        (post(answer, b'{"number": 1, "answer": 0}', content_type=""), 415),
        (post(answer, b"x" * 5000), 413),
        (b"GET / HTTP/1.1\r\nHost: x\r\nX-Pad: " + b"a" * 20_000 + b"\r\n\r\n", 431),
        (b"\r\n\r\n", 400),  # an empty request line
        (b"HELLO\r\n\r\n", 400),
        (b"GET /s/\xff/state HTTP/1.1\r\nHost: \xfe\r\n\r\n", 404),
    ]
    for data, expected in cases:
        status, reply = exchange(url, data)
        assert status == expected, (data[:80], reply[:300])
    assert path.read_bytes() == before
    assert request(url + "state")[1]["number"] == 1
    assert request(url + "answer", {"number": 1, "answer": 0})[0] == 200


def test_a_bug_in_the_app_is_answered_500_and_logged(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(SessionApp, "state", lambda self: {}["no such key"])
    with serving(tmp_path / "s.jsonl") as url:
        status, reply = exchange(url, f"GET {urllib.parse.urlsplit(url).path}state HTTP/1.1"
                                      "\r\nHost: x\r\n\r\n".encode())
    assert status == 500 and reply.endswith(b'{"error": "internal error; see the log"}')
    log = capsys.readouterr().err
    assert "Traceback" in log and "KeyError: 'no such key'" in log


def test_a_full_disk_is_a_503_the_page_shows_and_one_log_line(tmp_path, monkeypatch,
                                                               disk_room, capsys):
    # a 500 "internal error; see the log", and a traceback there as for a bug
    import errno

    disk_room[0] = None
    with serving(tmp_path / "s.jsonl") as url:
        capsys.readouterr()
        disk_room[0] = 0
        status, reply = request(url + "answer", {"number": 1, "answer": 0})
        assert (status, reply) == (503, {"error": "The answer could not be saved (No space "
                                                  "left on device); please tell the "
                                                  "experimenter."})
        log = capsys.readouterr().err.splitlines()
        assert len(log) == 2 and log[0].endswith(
            f"cannot write the session file '{tmp_path / 's.jsonl'}' (No space left on "
            "device)") and '"POST /s/<token>/answer HTTP/1.1" 503' in log[1]
        disk_room[0] = None  # the answer again, once the disk has room
        status, state = request(url + "answer", {"number": 1, "answer": 0})
        assert status == 200 and state["number"] == 2 and state["answered"] == 1
        real_append = Session._append

        def refuse_queries(session, record):  # the answer is written, the next query not
            if record["kind"] == "query":
                raise OSError(errno.ENOSPC, "No space left on device")
            real_append(session, record)

        monkeypatch.setattr(Session, "_append", refuse_queries)
        capsys.readouterr()
        status, reply = request(url + "answer", {"number": 2, "answer": 1})
        assert (status, reply) == (503, {"error": "Your answer is saved, but the next question "
                                                  "could not be prepared (No space left on "
                                                  "device); please tell the experimenter."})
        assert "cannot write the next query to" in capsys.readouterr().err


def test_idle_and_half_sent_connections_hold_no_thread_nor_delay_answers(tmp_path):
    with serving(tmp_path / "s.jsonl", timeout=60.0, max_connections=400, workers=4) as url:
        address = urllib.parse.urlsplit(url)
        answer = post(address.path + "answer", b'{"number": 1, "answer": 0}')
        threads = threading.active_count()
        idle = [socket.create_connection((address.hostname, address.port)) for _ in range(300)]
        try:
            for sock in idle[::3]:
                sock.sendall(answer[:-5])  # half-sent: a body that never finishes
            for sock in idle[1::3]:
                sock.sendall(b"GET /")  # half a request line
            status, state = request(url + "state")
            assert status == 200 and state["number"] == 1
            assert exchange(url, answer)[0] == 200
            assert threading.active_count() <= threads + 4  # the workers, not one per socket
            ready, _, _ = select.select(idle, [], [], 0)
            assert ready == []  # answered while all 300 are still open, waiting, unanswered
        finally:
            for sock in idle:
                sock.close()


def test_a_connection_without_a_whole_request_in_time_gets_408_and_is_closed(tmp_path):
    with serving(tmp_path / "s.jsonl", timeout=0.5) as url:
        path = urllib.parse.urlsplit(url).path
        started = time.monotonic()
        for data in (b"", b"GET " + path.encode(), post(path + "answer", b'{"numb', 30)):
            status, reply = exchange(url, data, close_sending=False)
            assert status == 408 and reply.endswith(b'"no whole request within 0.5 s"}')
        assert time.monotonic() - started >= 1.5
        assert request(url + "state")[1]["answered"] == 0


def test_past_max_connections_the_longest_waiting_one_gets_503(tmp_path):
    with serving(tmp_path / "s.jsonl", max_connections=3) as url:
        address = urllib.parse.urlsplit(url)
        idle = [socket.create_connection((address.hostname, address.port), timeout=10)
                for _ in range(3)]
        try:
            time.sleep(0.2)  # all three accepted
            assert request(url + "state")[0] == 200  # room made for it
            assert idle[0].recv(100).startswith(b"HTTP/1.0 503 ")
            assert select.select(idle[1:], [], [], 0)[0] == []
        finally:
            for sock in idle:
                sock.close()


def test_the_page_may_not_be_framed(served):
    url, _ = served
    with urllib.request.urlopen(url, timeout=10) as response:
        policy = response.headers["Content-Security-Policy"]
    assert "frame-ancestors 'none'" in policy.split(";")[-1]


def test_an_ipv6_loopback_server(tmp_path):
    if not socket.has_ipv6:
        pytest.skip("no IPv6 on this machine")
    with serving(tmp_path / "s.jsonl", host="::1") as url:
        assert url.startswith("http://[::1]:")
        status, state = request(url + "state")
        assert status == 200 and state["number"] == 1


def test_bad_server_arguments(tmp_path):
    session = Session.create(tmp_path / "s.jsonl", SessionConfig(budget=2, seed=0))
    app = SessionApp(session)
    try:
        for options, kind, name in (({"timeout": 0}, ValueError, "timeout"),
                                    ({"workers": 0}, ValueError, "workers"),
                                    ({"max_connections": 1.5}, TypeError, "max_connections"),
                                    ({"host": 1}, TypeError, "host"),
                                    ({"host": "no-such-host.invalid"}, ValueError, "host")):
            with pytest.raises(kind, match=name):
                make_server(app, **{"port": 0, **options})
        with socket.socket() as taken:  # a port in use is the port's fault, not the host's
            taken.bind(("127.0.0.1", 0))
            taken.listen()
            with pytest.raises(ValueError, match=r"^port: .*already in use"):
                make_server(app, "127.0.0.1", taken.getsockname()[1])
    finally:
        session.close()


def free_port():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start_server(*args, stderr=subprocess.DEVNULL):
    """`prefgym serve ...` in a subprocess; returns (process, participant URL)."""
    process = subprocess.Popen([sys.executable, "-m", "prefgym", "serve", *args],
                               stdout=subprocess.PIPE, stderr=stderr, text=True,
                               preexec_fn=default_sigint)  # the tests stop it with SIGINT
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        match = re.search(r"Participant URL: (\S+)", line)
        if match:
            return process, match.group(1)
        if not line and process.poll() is not None:
            break
    process.kill()
    raise AssertionError("prefgym serve did not print its URL")


@pytest.mark.parametrize("host, reachable", [("::1", False), ("0.0.0.0", True)])
def test_prefgym_serve_on_ipv6_loopback_and_a_warning_beyond_loopback(tmp_path, host, reachable):
    if host == "::1" and not socket.has_ipv6:
        pytest.skip("no IPv6 on this machine")
    log = tmp_path / "stderr.txt"
    with log.open("w") as stderr:
        server, url = start_server("--session", str(tmp_path / "s.jsonl"), "--host", host,
                                   "--port", "0", "--budget", "2", stderr=stderr)
    try:
        local = url.replace("0.0.0.0", "127.0.0.1")
        assert url.startswith("http://[::1]:" if host == "::1" else "http://0.0.0.0:")
        assert request(local + "state")[1]["number"] == 1
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    warnings = [line for line in log.read_text().splitlines() if "warning" in line]
    if reachable:
        assert warnings == [f"prefgym: warning: --host {host} is not loopback, so the page is "
                            "reachable from the network, over plain HTTP: whoever learns the URL "
                            "can answer, and anyone on the way can read it (with its token) and "
                            "the answers; use 127.0.0.1 unless the participant is on another "
                            "machine"]
    else:
        assert warnings == []
    assert "Traceback" not in log.read_text()


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 0), (signal.SIGTERM, 143)])
def test_a_stopped_serve_says_how_many_answers_are_saved(tmp_path, signum, status):
    # a SIGTERM (a process manager stopping it) printed no count, only "prefgym: terminated"
    path = tmp_path / "s.jsonl"
    server, url = start_server("--session", str(path), "--port", "0", "--budget", "3",
                               "--no-clips")
    assert request(url + "answer", {"number": 1, "answer": 0})[0] == 200
    server.send_signal(signum)
    out, _ = server.communicate(timeout=30)
    assert server.returncode == status
    assert out.splitlines()[-1] == f"Stopped. 1 answer is saved in {path}."


playwright = pytest.importorskip("playwright.sync_api", reason="needs playwright ([web] extra)")
needs_chromium = pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK),
                                    reason=f"needs Debian's chromium at {CHROMIUM}")


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as driver:
        chromium = driver.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


def progress(page):
    return page.locator("#progress-text").inner_text()


@needs_chromium
def test_a_participant_clicks_through_a_session_that_survives_a_kill(browser, tmp_path):
    path = tmp_path / "p01.jsonl"
    port = str(free_port())
    options = ["--session", str(path), "--port", port, "--budget", "4", "--holdout", "1",
               "--query-size", "3", "--seed", "7"]
    server, url = start_server(*options)
    page = browser.new_page(viewport={"width": 1200, "height": 700})
    try:
        page.goto(url)
        clicks = [2, 0, 1]
        for number, choice in enumerate(clicks, start=1):
            page.wait_for_selector(f"text=Question {number} of 5")
            assert page.locator(".card").count() == 3
            page.locator("button.choose").nth(choice).click()
        page.wait_for_selector("text=Question 4 of 5")
        shown = page.locator(".card table").first.inner_text()
        server.send_signal(signal.SIGKILL)  # mid-session: query 4 is on screen
        server.wait()
        server, resumed_url = start_server(*options)
        assert resumed_url == url  # same token: the participant's page keeps working
        page.reload()
        page.wait_for_selector("text=Question 4 of 5")
        assert page.locator(".card table").first.inner_text() == shown  # the same query
        page.locator("button.choose").nth(1).click()
        page.wait_for_selector("text=Question 5 of 5")
        page.keyboard.press("3")  # keys work too
        page.wait_for_selector("text=Thank you!")
        assert "5 of 5 answered" in progress(page)
    finally:
        page.close()
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    answers = [r["answer"] for r in lines if r["kind"] == "answer"]
    assert answers == [*clicks, 1, 2]
    queries = [r for r in lines if r["kind"] == "query"]
    assert [q["number"] for q in queries] == [1, 2, 3, 4, 5]  # query 4 not asked twice
    assert [q["holdout"] for q in queries] == [False] * 4 + [True]
    with Session.create(tmp_path / "whole.jsonl", SessionConfig(
            budget=4, holdout=1, query_size=3, seed=7)) as whole:
        for answer in answers:
            assert whole.pending.query.slate == tuple(queries[whole.pending.number - 1]["slate"])
            whole.submit(whole.pending.number, answer)


@needs_chromium
@pytest.mark.parametrize("kind", ["weak", "ranking"])
def test_about_equal_and_drag_to_rank(browser, tmp_path, kind):
    size = 3 if kind == "ranking" else 2
    session = Session.create(tmp_path / "s.jsonl", SessionConfig(
        budget=2, query_type=kind, query_size=size, seed=1, candidates=200))
    app = SessionApp(session)
    server = make_server(app, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    page = browser.new_page()
    try:
        page.goto(session_url(server, app))
        page.wait_for_selector("text=Question 1 of 2")
        if kind == "weak":
            page.get_by_role("button", name="About equal").click()
            page.wait_for_selector("text=Question 2 of 2")
            page.get_by_role("button", name="Option 2").click()
            expected = ["equal", 1]
        else:
            cards = page.locator(".card")
            cards.nth(2).drag_to(cards.nth(0), target_position={"x": 5, "y": 5})
            assert page.locator(".rank").all_inner_texts() == ["#1 · ", "#2 · ", "#3 · "]
            page.get_by_role("button", name="Submit ranking").click()
            page.wait_for_selector("text=Question 2 of 2")
            page.locator(".card").nth(0).locator(".move-right").click()
            page.get_by_role("button", name="Submit ranking").click()
            expected = [(2, 0, 1), (1, 0, 2)]
        page.wait_for_selector("text=Thank you!")
        assert [entry["answer"] for entry in session.history] == expected
    finally:
        page.close()
        server.shutdown()
        server.server_close()
        session.close()


@needs_chromium
def test_the_page_lays_the_options_out_side_by_side(browser, served):
    url, _ = served
    page = browser.new_page(viewport={"width": 1200, "height": 640})
    page.goto(url)
    page.wait_for_selector("button.choose")
    first, second = (page.locator(".card").nth(i).bounding_box() for i in (0, 1))
    assert first["y"] == second["y"] and first["x"] + first["width"] < second["x"]
    assert page.evaluate("document.documentElement.scrollWidth") <= 1200
    page.close()


@needs_chromium
def test_chromium_will_not_show_the_page_in_a_frame(browser, served):
    url, _ = served
    page = browser.new_page()
    page.set_content(f'<iframe src="{url}"></iframe>', wait_until="load")
    frame = page.frames[1]
    assert frame.url.startswith("chrome-error://")  # blocked by frame-ancestors 'none'
    assert frame.locator("#progress-text").count() == 0
    page.close()


@needs_chromium
def test_query_page_with_clips_screenshot(browser, tmp_path):
    """Driver clips render on the page; ``PREFGYM_SCREENSHOT=docs/images/query_page.png
    pytest -k screenshot`` also regenerates the documentation screenshot."""
    pytest.importorskip("highway_env")
    from prefgym.human.clips import ClipStore

    session = Session.create(tmp_path / "s.jsonl", SessionConfig(
        env="prefgym/Driver-v0", budget=10, holdout=2, query_size=3, seed=4))
    session.submit(1, 0)
    session.submit(2, 1)
    app = SessionApp(session, ClipStore(session.pool, tmp_path / "clips", cache=False))
    server = make_server(app, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    page = browser.new_page(viewport={"width": 1200, "height": 560}, bypass_csp=True)
    page.goto(session_url(server, app))
    page.wait_for_selector("img.clip")
    page.wait_for_function("[...document.images].every(i => i.complete && i.naturalWidth > 0)",
                           timeout=60_000)
    time.sleep(1.0)  # let the clips play a little
    assert page.locator("img.clip").count() == 3
    shot = tmp_path / "query_page.png"
    page.screenshot(path=str(shot))
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
    if os.environ.get("PREFGYM_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["PREFGYM_SCREENSHOT"])
    page.close()
    server.shutdown()
    server.server_close()
    session.close()


@needs_chromium
def test_a_double_click_or_a_held_key_answers_one_question(browser, tmp_path):
    # the next question is drawn where the last was: the second click of a double-click
    # and a key's auto-repeat answered questions the person never saw
    path = tmp_path / "s.jsonl"
    with serving(path) as url:
        page = browser.new_page()
        try:
            page.goto(url)
            page.wait_for_selector("text=Question 1 of 4")
            page.locator("button.choose").nth(1).dblclick()
            page.wait_for_selector("text=Question 2 of 4")
            for _ in range(10):
                page.keyboard.down("1")  # held: auto-repeat presses
                time.sleep(0.03)
            page.keyboard.up("1")
            page.wait_for_selector("text=Question 3 of 4")
            time.sleep(0.5)  # the repeats had answered 3 and 4 by now
            assert progress(page) == "Question 3 of 4"
        finally:
            page.close()
    with Session.open(path) as session:
        assert [entry["answer"] for entry in session.history] == [1, 0]


@needs_chromium
def test_an_answer_from_a_second_window_says_so_to_the_participant(browser, tmp_path):
    # the page showed the server's "number: query 1 is not the one waiting (query 2); …"
    path = tmp_path / "s.jsonl"
    with serving(path) as url:
        first, second = browser.new_page(), browser.new_page()
        try:
            for page in (first, second):
                page.goto(url)
                page.wait_for_selector("text=Question 1 of 4")
            first.locator("button.choose").nth(0).click()
            first.wait_for_selector("text=Question 2 of 4")
            second.locator("button.choose").nth(1).click()  # still shows question 1
            second.wait_for_selector("text=Question 2 of 4")
            assert second.locator("#status").inner_text() == (
                "That question was answered already (in another window?); here is the one "
                "waiting now.")
        finally:
            first.close()
            second.close()
    with Session.open(path) as session:
        assert [entry["answer"] for entry in session.history] == [0]


@needs_chromium
def test_a_clip_that_fails_shows_the_features_instead(browser, tmp_path):
    # a machine without the simulator: the first question showed two broken images
    pytest.importorskip("highway_env")
    from prefgym.human.clips import ClipStore

    session = Session.create(tmp_path / "s.jsonl", SessionConfig(
        env="prefgym/Driver-v0", budget=2, seed=4))
    app = SessionApp(session, ClipStore(session.pool, tmp_path / "clips", cache=False))
    server = make_server(app, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    page = browser.new_page()
    page.route("**/clip/*.gif", lambda route: route.fulfill(status=500, body="no simulator"))
    try:
        page.goto(session_url(server, app))
        page.wait_for_selector("text=Question 1 of 2")
        page.wait_for_function("document.querySelectorAll('.card table').length === 2")
        assert page.locator("img.clip").count() == 0
    finally:
        page.close()
        server.shutdown()
        server.server_close()
        session.close()


@needs_chromium
def test_the_feature_gauges_share_one_scale_across_the_options(browser, served):
    # each card scaled its gauges by its own largest |value|: option 1's 3.07 and option 2's
    # -3.77 drew bars of the same length, and equal values drew different lengths
    url, _ = served
    page = browser.new_page(viewport={"width": 1200, "height": 640})
    try:
        page.goto(url)
        page.wait_for_selector(".card table")
        rows = page.evaluate("""[...document.querySelectorAll('.card tr')].map((row) => [
            row.querySelector('.gauge span').getBoundingClientRect().width,
            Math.abs(Number(row.querySelector('.value').textContent))])""")
    finally:
        page.close()
    widest = max(width for width, _ in rows)
    largest = max(value for _, value in rows)
    assert {round(width, 0) for width, value in rows if value == largest} == {round(widest, 0)}
    for width, value in rows:
        assert width == pytest.approx(widest * value / largest, abs=1.5)
