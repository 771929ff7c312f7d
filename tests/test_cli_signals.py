"""Stopping ``prefgym compare`` with a signal: one line, no worker tracebacks, episodes kept."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import default_sigint

from prefgym.benchmark import EPISODES_FILE


@pytest.mark.parametrize("signum, group, status, line", [
    (signal.SIGTERM, False, 143, "prefgym: terminated"),  # `kill PID`, a scheduler, a container
    (signal.SIGINT, True, 130, "prefgym: interrupted"),  # Ctrl-C: the whole process group
])
def test_a_signal_stops_compare_in_one_line_keeping_the_episodes(tmp_path, signum, group,
                                                                status, line):
    out = tmp_path / "run"
    child = subprocess.Popen(
        [sys.executable, "-m", "prefgym", "compare", "--env", "prefgym/Synthetic-v0",
         "--policies", "random", "mutual_information", "--seeds", "500", "--budget", "30",
         "--num-candidates", "200", "--workers", "2", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=default_sigint)
    journal = out / EPISODES_FILE
    deadline = time.monotonic() + 60
    while not (journal.exists() and journal.read_text().count("\n") >= 2):
        assert child.poll() is None and time.monotonic() < deadline, child.communicate()
        time.sleep(0.05)
    (os.killpg if group else os.kill)(child.pid, signum)
    _, stderr = child.communicate(timeout=60)
    assert child.returncode == status, stderr
    assert stderr.splitlines() == [line]
    with pytest.raises(ProcessLookupError):  # no worker outlives it
        os.killpg(child.pid, 0)
    records = [json.loads(x) for x in journal.read_text().splitlines()]
    assert 2 <= len(records) < 1000 and all(len(r["alignment"]) == 31 for r in records)


def test_a_worker_killed_mid_task_stops_the_run_with_one_error_instead_of_a_hang():
    # the OOM killer or a `kill -9` of one worker: the pool started another, the task it held
    # never came back, and compare or build-pool waited for it forever
    code = """if True:
        import os, signal
        from prefgym._backends import run_tasks

        def die_at_two(value):
            if value == 2:
                os.kill(os.getpid(), signal.SIGKILL)
            return value

        done = []
        try:
            for value in run_tasks(die_at_two, [(k,) for k in range(6)], workers=2):
                done.append(value)
        except ValueError as error:
            print(sorted(done), error)
    """
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout == (
        "[0, 1, 3, 4, 5] workers: a worker process died (killed by SIGKILL; out of memory?) "
        "and its task with it; what finished is kept: run the same command again to go on\n")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG)")
def test_workers_end_with_a_parent_killed_by_sigkill(tmp_path):
    # the workers of a `kill -9`-ed compare or build-pool went on with their tasks for no
    # one, then printed BrokenPipeError tracebacks into the terminal
    code = f"""if True:
        import os, time
        from prefgym._backends import run_tasks

        def slow(value):
            open(os.path.join({str(tmp_path)!r}, str(os.getpid())), "w").close()
            time.sleep(30)
            return value

        for _ in run_tasks(slow, [(k,) for k in range(4)], workers=2):
            pass
    """
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(list(tmp_path.iterdir())) < 2:
        assert child.poll() is None and time.monotonic() < deadline, child.communicate()
        time.sleep(0.05)
    child.kill()
    # the pipes close once no worker holds them: within seconds, with nothing written
    stdout, stderr = child.communicate(timeout=10)
    assert (stdout, stderr) == ("", "")
