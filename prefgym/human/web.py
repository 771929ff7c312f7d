"""The browser front end: a small local web app over one :class:`~prefgym.human.session.Session`.

Built on the standard library's :class:`http.server.ThreadingHTTPServer` (no dependency; the
app has four routes and one participant). Everything lives under ``/s/<token>/``, the
session's random token, so only whoever was given the URL can answer:

==============================  ==================================================
``GET  /s/<token>/``            the page (:mod:`prefgym.human.page`)
``GET  /s/<token>/state``       the waiting query and progress, as JSON
``POST /s/<token>/answer``      ``{"number": n, "answer": a}`` → the next state
``GET  /s/<token>/clip/<i>.gif``  a clip of trajectory i of the waiting query
==============================  ==================================================

Answers are validated on the server: a wrong token is 404, a body that is not a JSON object
with an answer valid for the waiting query is 400 (415 without a JSON content type, 413 when
too large), and an answer to a query that is not the one waiting (a replay, a second tab) is
409. None of these change the session.
"""

from __future__ import annotations

import json
import re
import sys
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from prefgym._validation import positive_int
from prefgym.human.clips import ClipStore
from prefgym.human.page import PAGE
from prefgym.human.session import Session, StaleAnswer
from prefgym.human.user import answer_hint, question_text

_MAX_BODY = 4096
_SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",  # the token is in the URL
    "Content-Security-Policy": "default-src 'self' 'unsafe-inline'; img-src 'self'",
}


class SessionApp:
    """The state and answers of one session, as the web page sees them (thread-safe).

    Parameters
    ----------
    session : Session
    clips : ClipStore, optional
        Clips of the pool's trajectories; feature tables when None or unavailable.
    allow_skip : bool
        Offer "can't tell" (answered as None: no update).
    """

    def __init__(self, session: Session, clips: ClipStore | None = None,
                 allow_skip: bool = True) -> None:
        if not isinstance(session, Session):
            raise TypeError("session: expected a prefgym.human.Session")
        self.session = session
        self.clips = clips
        self.allow_skip = bool(allow_skip)
        self._lock = threading.Lock()
        self._prefetch()

    def _prefetch(self) -> None:
        """Render the waiting query's clips in the background, so the page gets them fast."""
        pending = self.session.pending
        if self.clips is None or not self.clips.available or pending is None:
            return
        slate = pending.query.slate
        threading.Thread(target=lambda: [self.clips.path(i) for i in slate], daemon=True).start()

    def state(self) -> dict[str, Any]:
        """The waiting query (options left to right) and the progress, JSON-serialisable."""
        with self._lock:
            session = self.session
            state: dict[str, Any] = {"done": session.done, "answered": len(session.history),
                                     "total": session.total}
            pending = session.pending
            if pending is None:
                return state
            query = pending.query
            names = session.pool.feature_names
            clips = self.clips is not None and self.clips.available
            state.update({
                "number": pending.number, "kind": query.query_type.name,
                "question": question_text(query.query_type),
                "hint": "Drag the options into order, best on the left, then submit."
                if query.query_type.name == "ranking"
                else f"Click the best option (or press {answer_hint(query.query_type)}).",
                "skip": self.allow_skip,
                "options": [{"clip": f"clip/{index}.gif" if clips else None,
                             "features": [[n, round(float(v), 3)]
                                          for n, v in zip(names, row, strict=True)]}
                            for index, row in zip(query.slate, query.features, strict=True)],
            })
            return state

    def answer(self, body: Any) -> dict[str, Any]:
        """Apply a posted ``{"number": n, "answer": a}``; the next state.

        Raises
        ------
        StaleAnswer
            Not the waiting query.
        ValueError
            A malformed body or an invalid answer.
        """
        if not isinstance(body, dict) or set(body) != {"number", "answer"}:
            raise ValueError("body: expected a JSON object with exactly 'number' and 'answer'")
        if body["answer"] is None and not self.allow_skip:
            raise ValueError("answer: skipping is not allowed in this session")
        with self._lock:
            self.session.submit(body["number"], body["answer"])
        self._prefetch()
        return self.state()

    def clip(self, index: int) -> bytes | None:
        """The GIF of trajectory ``index`` if it is in the waiting query, else None."""
        with self._lock:
            pending = self.session.pending
            if self.clips is None or pending is None or index not in pending.query.slate:
                return None
        path = self.clips.path(index)
        return None if path is None else path.read_bytes()


def _handler(app: SessionApp, token: str) -> type[BaseHTTPRequestHandler]:
    route = re.compile(rf"^/s/{re.escape(token)}/(state|answer|clip/(\d+)\.gif)?$")

    class Handler(BaseHTTPRequestHandler):
        server_version = "prefgym"
        sys_version = ""

        def log_message(self, format: str, *args: Any) -> None:
            message = (format % args).replace(token, "<token>")
            sys.stderr.write(f"{self.log_date_time_string()} {message}\n")

        def _send(self, status: int, body: bytes, content_type: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            for name, value in _SECURITY_HEADERS.items():
                self.send_header(name, value)
            self.end_headers()
            self.wfile.write(body)

        def _json(self, status: int, payload: dict[str, Any]) -> None:
            self._send(status, json.dumps(payload).encode(), "application/json")

        def _error(self, status: int, message: str) -> None:
            self._json(status, {"error": message})

        def do_GET(self) -> None:
            match = route.match(self.path.split("?", 1)[0])
            if match is None or match.group(1) == "answer":
                return self._error(HTTPStatus.NOT_FOUND, "not found")
            if match.group(1) is None:
                return self._send(HTTPStatus.OK, PAGE.encode(), "text/html; charset=utf-8")
            if match.group(1) == "state":
                return self._json(HTTPStatus.OK, app.state())
            clip = app.clip(int(match.group(2)))
            if clip is None:
                return self._error(HTTPStatus.NOT_FOUND, "no such clip in the waiting query")
            return self._send(HTTPStatus.OK, clip, "image/gif")

        def do_POST(self) -> None:
            match = route.match(self.path)
            if match is None or match.group(1) != "answer":
                return self._error(HTTPStatus.NOT_FOUND, "not found")
            if self.headers.get_content_type() != "application/json":
                return self._error(HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
                                   "expected Content-Type: application/json")
            try:
                length = int(self.headers.get("Content-Length", ""))
            except ValueError:
                return self._error(HTTPStatus.LENGTH_REQUIRED, "expected a Content-Length")
            if not 0 <= length <= _MAX_BODY:
                return self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, "body too large")
            try:
                body = json.loads(self.rfile.read(length))
                state = app.answer(body)
            except StaleAnswer as error:
                return self._error(HTTPStatus.CONFLICT, str(error))
            except (ValueError, TypeError) as error:  # bad JSON, body or answer
                return self._error(HTTPStatus.BAD_REQUEST, str(error))
            return self._json(HTTPStatus.OK, state)

    return Handler


def make_server(app: SessionApp, host: str = "127.0.0.1", port: int = 8000
                ) -> ThreadingHTTPServer:
    """An HTTP server for ``app`` bound to ``host:port`` (port 0: any free port).

    Its URL is ``f"http://{host}:{server.server_port}/s/{app.session.token}/"``.
    """
    if not isinstance(app, SessionApp):
        raise TypeError("app: expected a SessionApp")
    port = positive_int(port, "port", minimum=0)
    if port > 65535:
        raise ValueError(f"port: expected 0..65535, got {port}")
    server = ThreadingHTTPServer((host, port), _handler(app, app.session.token))
    server.daemon_threads = True
    return server


def session_url(server: ThreadingHTTPServer, app: SessionApp) -> str:
    """The participant's URL of ``app`` served by ``server``."""
    host, port = server.server_address[:2]
    return f"http://{host}:{port}/s/{app.session.token}/"
