"""The prefgym command: help, benches, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "prefgym", *args], capture_output=True,
                          text=True, timeout=300)


def test_help_lists_the_commands():
    result = run("--help")
    assert result.returncode == 0
    assert "bench" in result.stdout
    assert "speed" in run("bench", "--help").stdout


def test_bench_speed_prints_json_lines_and_a_table():
    result = run("bench", "speed", "--quick")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    records = [json.loads(line) for line in lines if line.startswith("{")]
    kinds = {r["bench"] for r in records}
    assert kinds == {"select", "update", "memory", "env"}
    select = next(r for r in records if r["bench"] == "select")
    assert select["pairs"] == 100 * 99 // 2 and select["seconds"] > 0
    assert any(line.startswith("bench") and "us_per_pair" in line for line in lines)


def test_bench_efficiency_runs_small():
    result = run("bench", "efficiency", "--seeds", "2", "--queries", "3", "--pool-size", "20",
                 "--acquisitions", "random", "thompson")
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    assert [r["acquisition"] for r in records] == ["random", "thompson"]
    assert all("alignment@3" in r for r in records)


def test_bench_beliefs_measures_every_belief_against_the_exact_posterior():
    result = run("bench", "beliefs", "--problems", "1")
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    assert [r["belief"] for r in records] == ["particles", "mcmc", "mcmc_aprel"]
    assert all(r["problems"] == 4 and r["answers"] == 15 for r in records)
    assert all(0 <= r["mean_deg"] <= r["max_deg"] < 180 and r["ms_per_answer"] > 0
               for r in records)
    assert records[0]["max_deg"] < 3 and records[1]["max_deg"] < 3  # the accurate ones


def test_bad_arguments_give_one_line_and_status_2():
    for args in (("bench", "fast"), ("bench", "efficiency", "--seeds", "0"),
                 ("bench", "efficiency", "--acquisitions", "bogus"), ()):
        result = run(*args)
        assert result.returncode == 2
        assert len(result.stderr.strip().splitlines()) == 1
        assert result.stderr.startswith("prefgym: error:")
        assert "Traceback" not in result.stderr
