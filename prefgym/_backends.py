"""Where independent tasks run: this process, local worker processes, or a Ray cluster.

``prefgym compare`` (one task per episode) and ``prefgym build-pool`` (one task per shard of
trajectories) hand their tasks to :func:`run_tasks` and store each result as it arrives. A
task's result never depends on where it ran, so every backend gives the same answers.
"""

from __future__ import annotations

import argparse
import ctypes
import multiprocessing
import os
import signal
import socket
import sys
from collections.abc import Callable, Generator, Sequence
from typing import Any

from prefgym._threads import limit_threads
from prefgym._validation import choice, positive_int

BACKENDS = ("local", "ray")
_PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal a process gets when its parent dies


def check_backend(workers: int, backend: str, ray_address: str | None) -> int:
    """Check the backend options before any work; returns ``workers``.

    A Ray address needs the ray backend, and the ray backend needs ray installed; a
    ``host:port`` address must accept connections (``ray.init`` would retry for minutes).
    """
    workers = positive_int(workers, "workers")
    choice(backend, "backend", BACKENDS)
    if ray_address is not None and backend != "ray":
        raise ValueError(f"ray_address: a Ray cluster is only used with the ray backend "
                         f"(backend is {backend!r})")
    if backend == "ray":
        _ray()
    if ray_address is not None:
        _check_reachable(ray_address)
    return workers


def _check_reachable(address: str) -> None:
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return  # "auto", "local": Ray looks for the cluster itself
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as error:
        raise ValueError(f"ray_address: nothing answers at {address!r} "
                         f"({error.strerror or error}); start the cluster with "
                         "`ray start --head`, or check the address") from None


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--ray-address``, the same for every command that has them."""
    parser.add_argument("--backend", default="local", choices=list(BACKENDS),
                        help="where the work runs: local processes (--workers) or Ray")
    parser.add_argument("--ray-address", default=None, metavar="ADDR",
                        help="an existing Ray cluster (with --backend ray; default: start a "
                        "local one with --workers CPUs)")


def run_tasks(function: Callable[..., Any], tasks: Sequence[tuple], workers: int = 1,
              backend: str = "local", ray_address: str | None = None) -> Generator[Any]:
    """``function(*task)`` for every task, yielding the results as they finish.

    Parameters
    ----------
    function : callable
        A module-level function (it is pickled by reference to reach other processes).
    tasks : sequence of tuple
        Its arguments, one tuple per task (picklable, except with one local worker, where
        every task runs in this process).
    workers : int
        Local processes; for the ray backend, the CPUs of a Ray instance started here.
    backend : str
        ``"local"`` or ``"ray"`` (see :func:`check_backend`).
    ray_address : str, optional
        An existing Ray cluster; default starts a local one and shuts it down at the end.

    Closing the generator early (an error, SIGINT, SIGTERM) stops the local workers at once;
    a local worker that dies (killed) ends the run with a ValueError the first time a result
    is awaited for a second after it.
    """
    if backend == "ray":
        return _run_ray(function, tasks, workers, ray_address)
    return _run_local(function, tasks, workers)


def _run_local(function: Callable[..., Any], tasks: Sequence[tuple],
               workers: int) -> Generator[Any]:
    if workers == 1 or len(tasks) <= 1:
        for task in tasks:
            yield function(*task)
        return
    context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    with context.Pool(min(workers, len(tasks)), initializer=_start_worker) as pool:
        # leaving the block (also when the generator is closed) terminates the workers
        started = list(pool._pool)  # they never exit on their own while the pool runs
        results = pool.imap_unordered(_call, [(function, task) for task in tasks])
        for _ in tasks:
            yield _next_result(results, started)


def _next_result(results: Any, workers: list[Any]) -> Any:
    """The next result of ``results``, or a ValueError once one of ``workers`` has died (the
    OOM killer, a ``kill -9``): the pool starts another, but the task it held never comes
    back, and the run waited for it forever."""
    while True:
        try:
            return results.next(timeout=1)
        except multiprocessing.TimeoutError:
            dead = next((w for w in workers if w.exitcode is not None), None)
            if dead is not None:
                how = (f"killed by {signal.Signals(-dead.exitcode).name}" if dead.exitcode < 0
                       else f"exit status {dead.exitcode}")
                raise ValueError(f"workers: a worker process died ({how}; out of memory?) "
                                 "and its task with it; what finished is kept: run the same "
                                 "command again to go on") from None


def _start_worker() -> None:
    """A local worker: one BLAS thread; SIGTERM (how the pool stops it) ends it at once,
    whatever handler it was forked with, and SIGINT is the parent's to handle."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _end_with_parent()
    limit_threads()


def _end_with_parent() -> None:
    """On Linux, have the kernel send this worker SIGTERM when the process that started it
    dies (a ``kill -9`` of compare or build-pool): it went on with its task for no one, then
    printed a BrokenPipeError traceback. Elsewhere nothing."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    parent = multiprocessing.parent_process()
    if parent is not None and os.getppid() != parent.pid:  # it died before the prctl
        os.kill(os.getpid(), signal.SIGTERM)


def _call(packed: tuple[Callable[..., Any], tuple]) -> Any:
    function, task = packed
    return function(*task)


def _ray_task(function: Callable[..., Any], task: tuple) -> Any:
    limit_threads()
    return function(*task)


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ValueError("backend: 'ray' needs the ray extra: pip install 'prefgym[ray]'") from None
    return ray


def _run_ray(function: Callable[..., Any], tasks: Sequence[tuple], workers: int,
             address: str | None) -> Generator[Any]:
    ray = _ray()
    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                   "configure_logging": False}
        if address:
            try:
                ray.init(address=address, **options)
            except (ConnectionError, ValueError) as error:  # "auto" with no cluster, a typo
                raise ValueError(f"ray_address: cannot join a Ray cluster at {address!r} "
                                 f"({str(error).splitlines()[0]})") from None
        else:
            ray.init(num_cpus=workers, **options)
    try:
        remote = ray.remote(max_retries=3)(_ray_task)  # a lost worker's task is re-run
        pending = [remote.remote(function, task) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()
