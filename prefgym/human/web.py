"""The browser front end: a small local web app over one :class:`~prefgym.human.session.Session`.

Built on the standard library only (no dependency; the app has four routes and one
participant). Everything lives under ``/s/<token>/``, the session's random token, so only
whoever was given the URL can answer:

==============================  ==================================================
``GET  /s/<token>/``            the page (:mod:`prefgym.human.page`)
``GET  /s/<token>/state``       the waiting query and progress, as JSON
``POST /s/<token>/answer``      ``{"number": n, "answer": a}`` → the next state
``GET  /s/<token>/clip/<i>.gif``  a clip of trajectory i of the waiting query
==============================  ==================================================

Answers are validated on the server: a wrong token is 404, a body that is not a JSON object
(each name once) with an answer valid for the waiting query is 400 (415 without a JSON content
type, 411 without a plain Content-Length, 413 when too large), and an answer to a query that is
not the one waiting (a replay, a second tab) is 409. None of these change the session.

:class:`SessionServer` reads every request in one thread that never blocks: a connection
costs no thread until its whole request has arrived, gets 408 and is closed when that takes
longer than ``timeout``, and the longest-waiting one gets 503 when ``max_connections`` are
open. Whole requests are answered by a few worker threads
(:class:`http.server.BaseHTTPRequestHandler` parses them), one request per connection
(HTTP/1.0).
"""

from __future__ import annotations

import collections
import errno
import http.client
import io
import ipaddress
import json
import re
import selectors
import socket
import sys
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler
from typing import Any

from prefgym._validation import boolean, is_integer, positive_float, positive_int
from prefgym.human.clips import ClipStore, as_clip_store
from prefgym.human.page import PAGE
from prefgym.human.session import NextQueryUnsaved, Session, StaleAnswer
from prefgym.human.user import answer_hint, question_text

_MAX_BODY = 4096
_MAX_HEAD = 16 * 1024  # request line and headers
_BACKLOG = 128
_HEAD_END = re.compile(rb"\n\r?\n")  # the blank line after the headers
_LENGTH = re.compile(r"[0-9]{1,12}")
_SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",  # the token is in the URL
    "Content-Security-Policy":
        "default-src 'self' 'unsafe-inline'; img-src 'self'; frame-ancestors 'none'",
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
        self.clips = as_clip_store(clips)  # a str failed in _prefetch: no .prefetch
        self.allow_skip = boolean(allow_skip, "allow_skip")
        self._lock = threading.Lock()
        self._prefetch()

    def use_clips(self, clips: ClipStore | None) -> None:
        """Show ``clips`` from now on, the waiting query's queued at once (``prefgym serve``
        sets them once it has bound its address and written the session file, so that a
        refused command renders nothing into the session's folder)."""
        clips = as_clip_store(clips)
        with self._lock:
            self.clips = clips
        self._prefetch()

    def _prefetch(self) -> None:
        """Queue the waiting query's clips as soon as it is chosen, so they render while the
        page loads (a clip request then waits only for what is left of its own)."""
        pending = self.session.pending
        if self.clips is not None and pending is not None:
            self.clips.prefetch(pending.query.slate)

    def state(self) -> dict[str, Any]:
        """The waiting query (options left to right) and the progress, JSON-serialisable."""
        with self._lock:
            session = self.session
            state: dict[str, Any] = {"done": session.done, "answered": len(session.history),
                                     "total": session.total}
            pending = session.pending
            if pending is None:
                return state
            session.showing()  # the page shows it now: its response time starts here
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
        if not is_integer(body["number"]):
            raise ValueError(f"number: expected the waiting query's number, an integer, got "
                             f"{body['number']!r}")  # malformed (400), not stale (409)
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


def _response(status: int, body: bytes, content_type: str) -> bytes:
    """A whole HTTP/1.0 response with the security headers (the connection closes after it)."""
    headers = {"Server": "prefgym", "Content-Type": content_type,
               "Content-Length": str(len(body)), "Connection": "close", **_SECURITY_HEADERS}
    lines = [f"HTTP/1.0 {status} {HTTPStatus(status).phrase}",
             *(f"{name}: {value}" for name, value in headers.items()), "", ""]
    return "\r\n".join(lines).encode("latin-1") + body


def _error_response(status: int, message: str) -> bytes:
    return _response(status, json.dumps({"error": message}).encode(), "application/json")


def _content_length(value: str | None) -> int | None:
    """A Content-Length header's value; None when missing or not a plain decimal number."""
    text = (value or "").strip()
    return int(text) if _LENGTH.fullmatch(text) else None


class _RepeatedName(ValueError):
    """A JSON object in a request names one member twice."""


def _json_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A parsed JSON object's ``pairs`` as a dict, refusing a name given twice: which value
    was meant is not in the body (``json.loads`` alone keeps the last)."""
    members = dict(pairs)
    if len(members) < len(pairs):
        counts = collections.Counter(name for name, _ in pairs)
        repeated = next(name for name, _ in pairs if counts[name] > 1)
        raise _RepeatedName(f"body: {repeated!r} is given twice; expected each name once")
    return members


def _handler(app: SessionApp, token: str) -> type[BaseHTTPRequestHandler]:
    route = re.compile(rf"^/s/{re.escape(token)}/(state|answer|clip/([0-9]{{1,9}})\.gif)?$")

    class Handler(BaseHTTPRequestHandler):
        """Answers one request that :class:`SessionServer` has read in full.

        ``request`` is ``(socket, bytes received)``; the response is made in memory and sent
        at the end, so whatever happens the client gets one: 500 for a bug (which is still
        raised, and logged by the server), 400 for a request the parser ignores silently.
        """

        server_version = "prefgym"
        sys_version = ""
        default_request_version = "HTTP/1.0"

        def setup(self) -> None:
            self.connection, received = self.request
            self.rfile = io.BytesIO(received)
            self.wfile = io.BytesIO()
            self.requestline, self.request_version, self.command = "-", "HTTP/1.0", ""

        def handle(self) -> None:
            try:
                super().handle()
            except Exception:
                if not self.wfile.getvalue():
                    self._error(HTTPStatus.INTERNAL_SERVER_ERROR, "internal error; see the log")
                raise
            finally:
                if not self.wfile.getvalue():  # e.g. an empty request line
                    self._error(HTTPStatus.BAD_REQUEST, "expected an HTTP request")

        def finish(self) -> None:
            self.connection.sendall(self.wfile.getvalue())

        def log_message(self, format: str, *args: Any) -> None:
            message = (format % args).replace(token, "<token>")
            sys.stderr.write(f"{self.log_date_time_string()} {message}\n")

        def _send(self, status: int, body: bytes, content_type: str) -> None:
            self.log_request(status, len(body))
            self.wfile.write(_response(status, body, content_type))

        def _json(self, status: int, payload: dict[str, Any]) -> None:
            self._send(status, json.dumps(payload).encode(), "application/json")

        def _error(self, status: int, message: str) -> None:
            self._json(status, {"error": message})

        def send_error(self, code: int, message: str | None = None,
                       explain: str | None = None) -> None:
            """The standard library's own errors (a method not served, a malformed request
            line, another HTTP version) in this server's form: JSON, security headers."""
            self.close_connection = True
            self._error(code, message or HTTPStatus(code).phrase)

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
            length = _content_length(self.headers.get("Content-Length"))
            if length is None:
                return self._error(HTTPStatus.LENGTH_REQUIRED,
                                   "expected a Content-Length (a decimal number of bytes)")
            if length > _MAX_BODY:
                return self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                                   f"body too large (at most {_MAX_BODY} bytes)")
            raw = self.rfile.read(length)
            if len(raw) < length:
                return self._error(HTTPStatus.BAD_REQUEST, "body shorter than its Content-Length")
            try:  # JSON on the wire is UTF-8 (RFC 8259)
                body = json.loads(raw.decode("utf-8"), object_pairs_hook=_json_object)
            except _RepeatedName as error:
                return self._error(HTTPStatus.BAD_REQUEST, str(error))
            except (ValueError, RecursionError):  # not UTF-8, not JSON, or nested too deep
                return self._error(HTTPStatus.BAD_REQUEST, "body: expected a JSON object in UTF-8")
            try:
                state = app.answer(body)
            except StaleAnswer as error:
                return self._error(HTTPStatus.CONFLICT, str(error))
            except (ValueError, TypeError) as error:  # a bad body or answer
                return self._error(HTTPStatus.BAD_REQUEST, str(error))
            except NextQueryUnsaved as error:  # the answer is in the file, the next query not
                self.log_message("cannot write the next query to %r (%s)",
                                 str(app.session.path), error.strerror)
                return self._error(HTTPStatus.SERVICE_UNAVAILABLE,
                                   f"Your answer is saved, but the next question could not be "
                                   f"prepared ({error.strerror}); please tell the experimenter.")
            except OSError as error:  # a full disk: the file keeps what it had (no bug)
                self.log_message("cannot write the session file %r (%s)",
                                 str(app.session.path), error.strerror)
                return self._error(HTTPStatus.SERVICE_UNAVAILABLE,
                                   f"The answer could not be saved ({error.strerror}); "
                                   "please tell the experimenter.")
            return self._json(HTTPStatus.OK, state)

    return Handler


def _request_state(data: bytearray) -> bool | tuple[int, str]:
    """Whether ``data`` holds a whole request (headers, and a body the handler will read),
    or the refusal it has earned already."""
    end = _HEAD_END.search(data, 0, _MAX_HEAD)
    if end is None:
        too_large = (HTTPStatus.REQUEST_HEADER_FIELDS_TOO_LARGE, "request header too large")
        return too_large if len(data) >= _MAX_HEAD else False
    try:
        headers = http.client.parse_headers(io.BytesIO(data[data.find(b"\n") + 1:end.end()]))
    except http.client.HTTPException:  # too many headers, or one too long
        return HTTPStatus.REQUEST_HEADER_FIELDS_TOO_LARGE, "request header too large"
    length = _content_length(headers.get("Content-Length"))
    return length is None or length > _MAX_BODY or len(data) - end.end() >= length


@dataclass(eq=False)
class _Incoming:
    """A connection whose request has not all arrived."""

    socket: socket.socket
    address: Any
    deadline: float
    data: bytearray = field(default_factory=bytearray)


class SessionServer:
    """The HTTP server of one :class:`SessionApp`; make it with :func:`make_server`.

    Attributes
    ----------
    server_address : tuple
        The bound address (host, port[, flowinfo, scope]).
    server_port : int
    loopback : bool
        Bound to a loopback address only (else the page is reachable from the network).
    """

    def __init__(self, app: SessionApp, host: str, port: int, timeout: float, workers: int,
                 max_connections: int) -> None:
        try:
            family, _, _, _, address = socket.getaddrinfo(
                host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
        except socket.gaierror as error:
            raise ValueError(f"host: cannot resolve {host!r} ({error.strerror})") from None
        try:
            self.socket = socket.create_server(address, family=family, backlog=_BACKLOG)
        except OSError as error:  # a port in use or reserved is the port's fault
            culprit = "port" if error.errno in (errno.EADDRINUSE, errno.EACCES) else "host"
            raise ValueError(f"{culprit}: cannot listen on {host!r} port {port} "
                             f"({error.strerror})") from None
        self.socket.setblocking(False)
        self.server_address = self.socket.getsockname()
        self.server_port: int = self.server_address[1]
        self.loopback = ipaddress.ip_address(self.server_address[0].split("%")[0]).is_loopback
        self.timeout, self.max_connections = timeout, max_connections
        self._handler = _handler(app, app.session.token)
        self._workers = ThreadPoolExecutor(workers, thread_name_prefix="prefgym-web")
        self._waiting: dict[socket.socket, _Incoming] = {}  # oldest first
        self._answering = 0  # connections handed to the workers and not yet closed
        self._count_lock = threading.Lock()
        self._wake, self._waker = socket.socketpair()
        self._selector = selectors.DefaultSelector()
        self._selector.register(self.socket, selectors.EVENT_READ)
        self._selector.register(self._wake, selectors.EVENT_READ)
        self._stop = threading.Event()
        self._stopped = threading.Event()
        self._stopped.set()

    # ------------------------------------------------------------------ the reading thread
    def serve_forever(self) -> None:
        """Serve until :meth:`shutdown` is called from another thread."""
        self._stopped.clear()
        try:
            while not self._stop.is_set():
                oldest = next(iter(self._waiting.values()), None)
                wait = None if oldest is None else max(0.0, oldest.deadline - time.monotonic())
                for key, _ in self._selector.select(wait):
                    if key.fileobj is self.socket:
                        self._accept()
                    elif key.fileobj is self._wake:
                        self._wake.recv(64)
                    elif key.fileobj in self._waiting:  # not closed earlier in this round
                        self._receive(self._waiting[key.fileobj])
                self._expire()
        finally:
            self._stop.clear()
            self._stopped.set()

    def _accept(self) -> None:
        while True:
            try:
                connection, address = self.socket.accept()
            except BlockingIOError:
                return
            except OSError as error:  # aborted by the client, or out of file descriptors
                self._log("-", f"cannot accept a connection: {error.strerror}")
                return
            connection.setblocking(False)
            incoming = _Incoming(connection, address, time.monotonic() + self.timeout)
            with self._count_lock:
                full = len(self._waiting) + self._answering >= self.max_connections
            if full:  # make room: the one that has waited longest goes
                victim = next(iter(self._waiting.values()), incoming)
                self._refuse(victim, HTTPStatus.SERVICE_UNAVAILABLE,
                             f"too many connections (at most {self.max_connections})")
                if victim is incoming:
                    continue
            self._waiting[connection] = incoming
            self._selector.register(connection, selectors.EVENT_READ)

    def _receive(self, incoming: _Incoming) -> None:
        try:
            chunk = incoming.socket.recv(65536)
        except BlockingIOError:
            return
        except OSError:  # reset by the client
            chunk = b""
        if not chunk:  # the client has stopped sending: answer what came, if anything
            if incoming.data:
                self._answer(incoming)
            else:
                self._forget(incoming)
                incoming.socket.close()
            return
        incoming.data += chunk
        state = _request_state(incoming.data)
        if isinstance(state, tuple):
            self._refuse(incoming, *state)
        elif state:
            self._answer(incoming)

    def _expire(self) -> None:
        now = time.monotonic()
        while self._waiting:
            oldest = next(iter(self._waiting.values()))
            if oldest.deadline > now:
                return
            self._refuse(oldest, HTTPStatus.REQUEST_TIMEOUT,
                         f"no whole request within {self.timeout:g} s")

    def _forget(self, incoming: _Incoming) -> None:
        if self._waiting.pop(incoming.socket, None) is not None:
            self._selector.unregister(incoming.socket)

    def _refuse(self, incoming: _Incoming, status: int, message: str) -> None:
        """Answer ``status`` without a worker and close (the reply fits the socket buffer)."""
        self._forget(incoming)
        try:
            incoming.socket.send(_error_response(status, message))
        except OSError:
            pass  # the client is gone; nothing is left to tell it
        incoming.socket.close()
        self._log(incoming.address[0], f"{int(status)} {message}")

    @staticmethod
    def _log(client: str, message: str) -> None:
        sys.stderr.write(f"{time.strftime('%d/%b/%Y %H:%M:%S')} {client} {message}\n")

    def _answer(self, incoming: _Incoming) -> None:
        self._forget(incoming)
        with self._count_lock:
            self._answering += 1
        self._workers.submit(self._work, incoming)

    # ------------------------------------------------------------------ the workers
    def _work(self, incoming: _Incoming) -> None:
        connection = incoming.socket
        try:
            connection.setblocking(True)
            connection.settimeout(self.timeout)  # a client that stops reading is let go
            self._handler((connection, bytes(incoming.data)), incoming.address, self)
        except Exception:  # a worker's last word: log it, as socketserver does
            sys.stderr.write(f"error answering {incoming.address[0]}:\n{traceback.format_exc()}")
        finally:
            connection.close()
            with self._count_lock:
                self._answering -= 1

    # ------------------------------------------------------------------ stopping
    def shutdown(self) -> None:
        """Make :meth:`serve_forever` return, and wait until it has."""
        self._stop.set()
        self._waker.send(b"\0")
        self._stopped.wait()

    def server_close(self) -> None:
        """Finish the requests being answered, then close every socket."""
        self._workers.shutdown(wait=True)
        for incoming in list(self._waiting.values()):
            self._forget(incoming)
            incoming.socket.close()
        self._selector.close()
        for sock in (self.socket, self._wake, self._waker):
            sock.close()


def make_server(app: SessionApp, host: str = "127.0.0.1", port: int = 8000,
                timeout: float = 15.0, workers: int = 8, max_connections: int = 128
                ) -> SessionServer:
    """An HTTP server for ``app`` bound to ``host:port`` (port 0: any free port).

    Parameters
    ----------
    app : SessionApp
    host : str
        An address or name; IPv6 works (``"::1"``). Anything but loopback makes the page
        reachable from the network over plain HTTP (see :attr:`SessionServer.loopback`).
    port : int
    timeout : float
        Seconds a connection may take to send its whole request (then 408) and to take in
        the response.
    workers : int
        Threads answering whole requests.
    max_connections : int
        Connections open at once; a new one beyond it closes the longest-waiting one (503).

    Its URL is :func:`session_url` (``http://host:port/s/<token>/``).
    """
    if not isinstance(app, SessionApp):
        raise TypeError("app: expected a SessionApp")
    if not isinstance(host, str):
        raise TypeError(f"host: expected an address such as '127.0.0.1', got {host!r}")
    port = positive_int(port, "port", minimum=0)
    if port > 65535:
        raise ValueError(f"port: expected 0..65535, got {port}")
    return SessionServer(app, host, port, positive_float(timeout, "timeout"),
                         positive_int(workers, "workers"),
                         positive_int(max_connections, "max_connections"))


def session_url(server: SessionServer, app: SessionApp) -> str:
    """The participant's URL of ``app`` served by ``server``."""
    host, port = server.server_address[:2]
    host = f"[{host}]" if ":" in host else host
    return f"http://{host}:{port}/s/{app.session.token}/"
