"""``prefgym ask``, ``prefgym serve`` and ``prefgym export``: sessions with real people."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

from prefgym._argtypes import add_deprecated, all_as_none, at_least, count_or_all, path_text
from prefgym._files import unwritable, write_text_atomically
from prefgym.acquisition import ACQUISITIONS
from prefgym.human.clips import ClipStore
from prefgym.human.session import NextQueryUnsaved, Session, SessionConfig
from prefgym.queries import QUERY_TYPES

# Session options a command line may set; None (not given) keeps the default or the file's.
_CONFIG_OPTIONS = ("env", "policy", "budget", "query_type", "query_size", "holdout",
                   "candidates", "seed", "participant")


def _open_session(args: argparse.Namespace) -> Session:
    """Resume ``--session`` if it exists (options must agree with it), else draft a new one:
    every option checked through its first query, nothing written until :func:`_begin`."""
    given = {name: getattr(args, name) for name in _CONFIG_OPTIONS
             if getattr(args, name) is not None}
    if "candidates" in given:
        given["candidates"] = all_as_none(given["candidates"])
    path = Path(args.session or f"prefgym-session-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    if path.exists() and path.stat().st_size > 0:
        session = Session.resume(path)
        session.check_started_with(given)
        print(f"Resuming {path}: {len(session.history)} of {session.total} answered.",
              flush=True)
        return session
    return Session.draft(path, SessionConfig(**given))


def _begin(session: Session) -> None:
    """Write a drafted session's file, once the command has checked all it needs."""
    if session.read_only:
        try:
            session.begin()
        except OSError as error:  # a full disk: nothing of the session is in the file
            raise ValueError(f"session: cannot write {str(session.path)!r} "
                             f"({error.strerror})") from None
        print(f"Session file: {session.path}", flush=True)


def _clips(args: argparse.Namespace, session: Session) -> ClipStore | None:
    if args.no_clips:
        return None
    return ClipStore(session.pool, session.path.with_name(session.path.name + ".clips"))


def _estimate_line(session: Session) -> str:
    names = session.pool.feature_names
    terms = "  ".join(f"{n} {w:+.2f}" for n, w in zip(names, session.estimate, strict=True))
    return f"Estimate: {terms}"


def _ask(args: argparse.Namespace) -> None:
    from prefgym.human.user import HumanUser, StopAsking

    with _open_session(args) as session:
        clips = _clips(args, session)
        person = HumanUser(session.pool.feature_names, clips, allow_skip=not args.no_skip)
        _begin(session)
        try:
            while not session.done:
                pending = session.pending
                print(f"\n── Question {pending.number} of {session.total} ──")
                person.show(pending.query)  # and its clips, as each is rendered
                session.showing()  # the answer's seconds count from the prompt
                answer = person.read_answer(pending.query)
                try:
                    session.submit(pending.number, answer)
                except NextQueryUnsaved as error:  # a full disk after the answer
                    raise ValueError(
                        f"session: the answer to question {pending.number} is saved, but the "
                        f"next question cannot be written to {str(session.path)!r} "
                        f"({error.strerror}): once the file can be written, resume with: "
                        f"{_resume_command(session)}") from None
                except OSError as error:  # a full disk: this answer is not in the file
                    raise ValueError(
                        f"session: cannot save the answer to question {pending.number} in "
                        f"{str(session.path)!r} ({error.strerror}); the answers before it are "
                        "saved: once the file can be written, resume with: "
                        f"{_resume_command(session)}") from None
                if not pending.holdout:
                    print(_estimate_line(session))
                    if args.show_best:
                        best = session.best_trajectory()
                        clip = clips.path(best) if clips is not None else None
                        print(f"Best trajectory so far: #{best}" + (f" ({clip})" if clip else ""))
        except (StopAsking, KeyboardInterrupt) as stop:
            print(f"\nStopped. {_answers_saved(session)} in {session.path}; "
                  f"resume with: {_resume_command(session)}")
            if isinstance(stop, KeyboardInterrupt):
                raise  # Ctrl-C: "prefgym: interrupted", exit status 130
            return
        print(f"\nDone: all answers are saved in {session.path}; "
              f"summarise with: prefgym export {shlex.quote(str(session.path))}")


def _resume_command(session: Session) -> str:
    """The command that resumes ``session`` at the terminal, its path quoted for a shell."""
    return f"prefgym ask --session {shlex.quote(str(session.path))}"


def _count(answers: int) -> str:
    """'1 answer', 'N answers'."""
    return f"{answers} answer" + ("" if answers == 1 else "s")


def _answers_saved(session: Session) -> str:
    """'1 answer is saved', 'N answers are saved'."""
    count = len(session.history)
    return f"{_count(count)} {'is' if count == 1 else 'are'} saved"


def _serve(args: argparse.Namespace) -> None:
    from prefgym.human.web import SessionApp, make_server, session_url

    with _open_session(args) as session:
        app = SessionApp(session, allow_skip=not args.no_skip)
        server = make_server(app, args.host, args.port)  # bound: the address is usable
        try:
            _begin(session)
        except BaseException:
            server.server_close()
            raise
        app.use_clips(_clips(args, session))  # rendered only for a session that runs
        if not server.loopback:
            print(f"prefgym: warning: --host {args.host} is not loopback, so the page is reachable "
                  "from the network, over plain HTTP: whoever learns the URL can answer, and "
                  "anyone on the way can read it (with its token) and the answers; use "
                  "127.0.0.1 unless the participant is on another machine", file=sys.stderr,
                  flush=True)
        print(f"Participant URL: {session_url(server, app)}", flush=True)
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            pass  # Ctrl-C: how serving ends
        finally:  # a SIGTERM too; counted once the answers being saved are in the file
            server.server_close()
            print(f"Stopped. {_answers_saved(session)} in {session.path}.")


def _export(args: argparse.Namespace) -> None:
    from prefgym.human.report import session_report

    output = None if args.output is None else Path(args.output)
    if (output is not None and output.exists() and Path(args.file).exists()
            and output.samefile(args.file)):  # the path itself, a link or a hard link
        raise ValueError(f"output: {args.output!r} is the session file itself; export never "
                         "writes over a session")
    report = session_report(args.file)
    text = json.dumps(report, indent=2)
    if output is None:
        print(text)
        return
    try:
        write_text_atomically(args.output, text + "\n")
    except OSError as error:
        raise unwritable(args.output, "output", error, folder=False) from None
    held_out = report["held_out"]
    fit = ("no held-out answers" if held_out is None else
           f"held-out accuracy {held_out['accuracy']:.2f} on {_count(held_out['answers'])} "
           f"(chance {held_out['chance_accuracy']:.2f})")
    print(f"{args.output}: {_count(report['answered'])}, {fit}")


def _session_options(parser: argparse.ArgumentParser) -> None:
    defaults = SessionConfig()
    parser.add_argument("--env", metavar="ID", help=f"env id (default: {defaults.env})")
    parser.add_argument("--policy", metavar="NAME",
                        help=f"one of {', '.join(ACQUISITIONS)}, or ppo:PATH "
                             f"(default: {defaults.policy})")
    parser.add_argument("--budget", type=at_least(1), metavar="T",
                        help=f"queries that teach the belief (default: {defaults.budget})")
    parser.add_argument("--query-type", choices=list(QUERY_TYPES),
                        help="best-of-K, A/B/about equal, or a full ranking "
                             f"(default: {defaults.query_type})")
    parser.add_argument("--query-size", type=at_least(2), metavar="K",
                        help=f"trajectories per query (default: {defaults.query_size})")
    parser.add_argument("--holdout", type=at_least(0), metavar="N",
                        help="random queries asked after the budget to test the estimate "
                             f"(default: {defaults.holdout})")
    parser.add_argument("--num-candidates", dest="candidates", type=count_or_all,
                        metavar="N|all",
                        help="random candidate queries a baseline scores per decision, or "
                             f"'all' (every K-subset; default: {defaults.candidates:,})")
    add_deprecated(parser, "--candidates", "--num-candidates")
    parser.add_argument("--seed", type=at_least(0), metavar="S",
                        help="seed of the session (default: drawn and recorded)")
    parser.add_argument("--participant", help="participant id, recorded in the file")
    parser.add_argument("--session", type=path_text, metavar="FILE",
                        help="session file (.jsonl); resumed if it exists "
                             "(default: prefgym-session-<time>.jsonl)")
    parser.add_argument("--no-clips", action="store_true", help="show feature tables only")
    parser.add_argument("--no-skip", action="store_true", help="do not offer 'skip'")
    parser.set_defaults(error_names={"path": "session", "size": "query_size",
                                     "acquisition": "policy"})


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``ask``, ``serve`` and ``export`` to the ``prefgym`` sub-command parser."""
    ask = commands.add_parser(
        "ask", help="teach prefgym your preferences at the terminal",
        description="Answer queries at the terminal (options numbered from 1, '=' for about "
                    "equal, a ranking as '2 1 3'); every answer is saved to the session file "
                    "at once, and running again with --session FILE resumes it.")
    _session_options(ask)
    ask.add_argument("--show-best", action="store_true",
                     help="after each answer, show the trajectory the estimate ranks best")
    ask.set_defaults(run=_ask)

    serve = commands.add_parser(
        "serve", help="run a local web page where a participant answers queries",
        description="Serve one participant's session on a local web page (the URL holds a "
                    "random token); every answer is saved at once and --session FILE resumes.")
    _session_options(serve)
    serve.add_argument("--host", default="127.0.0.1",
                       help="address to bind, IPv4 or IPv6 (anything but loopback is reachable "
                            "from the network over plain HTTP)")
    serve.add_argument("--port", type=at_least(0, 65535), default=8000,
                       help="port (0: any free port)")
    serve.set_defaults(run=_serve)

    export = commands.add_parser(
        "export", help="learned weights, history and held-out fit of a session file",
        description="Print (or write with -o) a JSON report of a session: the estimated reward "
                    "weights, every query and answer, and accuracy on held-out answers.")
    export.add_argument("file", help="session file (.jsonl)")
    export.add_argument("-o", "--output", type=path_text, metavar="FILE",
                        help="write the JSON here and print a summary")
    export.set_defaults(run=_export, error_names={"path": "file", "session": "file"})
