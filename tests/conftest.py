"""Shared fixtures and exact reference computations for the tests."""

from __future__ import annotations

import contextlib
import errno
import importlib.util
import io
import logging
import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import prefgym as pg


@pytest.fixture(scope="session", autouse=True)
def _sb3_logs_in_the_test_folder(tmp_path_factory):
    """stable-baselines3's ``learn`` without a logger of ours makes an empty
    ``$TMPDIR/SB3-<time>`` folder each time (four a run, left in /tmp for good): here they
    go into one folder of the tests' own temporary tree instead."""
    previous = os.environ.get("SB3_LOGDIR")
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3-logs"))
    yield
    if previous is None:
        del os.environ["SB3_LOGDIR"]
    else:
        os.environ["SB3_LOGDIR"] = previous


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def disk_room(monkeypatch) -> list:
    """A disk that fills up: ``os.fsync`` succeeds ``room[0]`` more times, then raises
    ENOSPC as a full disk does (``room[0] = None``: as often as asked). It starts full."""
    real_fsync, room = os.fsync, [0]

    def fsync(descriptor):
        if room[0] is not None:
            if room[0] == 0:
                raise OSError(errno.ENOSPC, "No space left on device")
            room[0] -= 1
        return real_fsync(descriptor)

    monkeypatch.setattr(os, "fsync", fsync)
    return room


def default_sigint() -> None:
    """A child process's ``preexec_fn``: it handles SIGINT as at a terminal (a shell that runs
    the tests in the background would have it ignored, and the child would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def prefgym_in_process(*args: str, stdin: str = "", cwd=None) -> subprocess.CompletedProcess:
    """``prefgym *args`` run by ``prefgym.cli.main`` in this process, reading ``stdin``, in
    the folder ``cwd`` (None: this one). Its exit status, stdout and stderr are those
    ``python -m prefgym`` gives (the warnings a fresh interpreter shows, and logged ones,
    are printed on its stderr), without the seconds a fresh interpreter takes to import
    prefgym (and torch). For the tests of what a command says and writes; a test of the
    process itself (its signals, its environment, its imports) must start one."""
    from prefgym.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        shown = stack.enter_context(warnings.catch_warnings(record=True))
        warnings.resetwarnings()  # a fresh interpreter's filters, not pytest's
        warnings.simplefilter("default")
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning,
                         ResourceWarning):
            warnings.simplefilter("ignore", category)
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        logged = logging.StreamHandler(err)  # where logging's last resort would print
        logged.setLevel(logging.WARNING)
        logging.getLogger().addHandler(logged)
        stack.callback(logging.getLogger().removeHandler, logged)
        previous_stdin, sys.stdin = sys.stdin, io.StringIO(stdin)
        stack.callback(setattr, sys, "stdin", previous_stdin)
        try:
            status = main(list(args))
        except SystemExit as exit_:  # argparse's errors, --help and --version
            status = exit_.code
            if status is None:
                status = 0
            elif not isinstance(status, int):  # as the interpreter exits on sys.exit("text")
                print(status, file=sys.stderr)
                status = 1
    for warning in shown:
        err.write(warnings.formatwarning(warning.message, warning.category, warning.filename,
                                         warning.lineno, warning.line))
    return subprocess.CompletedProcess(["prefgym", *args], status, out.getvalue(),
                                       err.getvalue())


def grid_posterior_mean_angle(
    answers: list[tuple[pg.Query, object]],
    beta: float = 1.0,
    delta: float = 1.0,
    demonstrations: np.ndarray | None = None,
    pool: np.ndarray | None = None,
    beta_demo: float = 1.0,
    num: int = 7200,
) -> float:
    """Exact posterior mean direction (degrees) for d = 2, w = (cos θ, sin θ), uniform prior."""
    theta = np.linspace(0.0, 2 * np.pi, num, endpoint=False)
    w = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    log_post = np.zeros(num)
    for query, answer in answers:
        log_p = query.query_type.log_likelihoods(beta * (w @ query.features.T), delta)
        log_post += log_p[:, query.query_type.response_index(answer)]
    if demonstrations is not None:
        utilities = beta_demo * (w @ pool.T)
        top = utilities.max(axis=1)
        normaliser = top + np.log(np.exp(utilities - top[:, None]).sum(axis=1))
        log_post += beta_demo * (w @ demonstrations.sum(axis=0)) - len(demonstrations) * normaliser
    post = np.exp(log_post - log_post.max())
    return float(np.degrees(np.arctan2(post @ np.sin(theta), post @ np.cos(theta))))


def angle_of(vector: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(vector[1], vector[0])))


def angle_gap(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def run_example(code: str, folder, extras: dict[str, str]) -> None:
    """Run a documented Python example in a fresh interpreter in ``folder``; skip it when it
    uses a marker of ``extras`` (marker → the module it needs) whose module is missing."""
    for marker, module in extras.items():
        if marker in code and importlib.util.find_spec(module) is None:
            pytest.skip(f"needs {module}")
    done = subprocess.run([sys.executable, "-c", code], cwd=folder, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def load_script(name: str):
    """``scripts/NAME.py`` of this checkout as a module (its ``main`` not run)."""
    spec = importlib.util.spec_from_file_location(
        name, Path(__file__).parents[1] / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
