"""The prefgym command: help, benches, and one-line errors."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys

import pytest
from conftest import prefgym_in_process


def run(*args: str) -> subprocess.CompletedProcess:
    """``prefgym *args``, in this process."""
    return prefgym_in_process(*args)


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


def test_bench_nonlinear_times_each_belief():
    result = run("bench", "nonlinear", "--repeats", "1")
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    assert [r["belief"] for r in records] == ["particles", "gp", "ensemble"]
    for record in records:
        assert record["candidates"] == 10_000 and record["pool_size"] == 1000
        assert record["total_s"] == pytest.approx(
            (record["update_ms"] + record["select_ms"]) / 1e3, abs=2e-3)
    assert [r["target_s"] for r in records] == [None, 0.5, None]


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
                 ("bench", "efficiency", "--acquisitions", "bogus"),
                 ("bench", "search", "--pool-size", "8"),  # 8 has 28 < 31 pairs
                 ("compare", "--n", "2")):  # no abbreviations: --n is not --num-candidates
        result = subprocess.run([sys.executable, "-m", "prefgym", *args], capture_output=True,
                                text=True, timeout=300)  # the process's own status
        assert result.returncode == 2
        assert len(result.stderr.strip().splitlines()) == 1
        assert result.stderr.startswith("prefgym: error:")
        assert "Traceback" not in result.stderr


@pytest.mark.parametrize("args, commands", [
    ((), ["bench", "build-pool", "render", "compare", "train", "learned", "ask", "serve",
          "export"]),
    (("bench",), ["speed", "efficiency", "search", "beliefs", "nonlinear"]),
    (("learned",), ["report", "timing"]),
])
def test_no_command_prints_the_commands_and_status_2(args, commands, capsys):
    # it was one line: "prefgym: error: the following arguments are required: command"
    from prefgym.cli import main

    with pytest.raises(SystemExit) as caught:
        main(list(args))
    assert caught.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith(f"usage: {' '.join(['prefgym', *args])} [-h]")
    assert "{" + ",".join(commands) + "}" in err
    assert "the following arguments are required" not in err


@pytest.mark.parametrize("args", [("--bogus",), ("bench", "--bogus")])
def test_an_unknown_flag_without_a_command_is_one_line_not_the_help(args, capsys):
    from prefgym.cli import main

    with pytest.raises(SystemExit) as caught:
        main(list(args))
    assert caught.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and err.splitlines() == [
        "prefgym: error: unrecognized arguments: --bogus"]


@pytest.mark.parametrize("args, start, closest", [
    (("comapre",), "argument command: invalid choice: 'comapre' (choose from 'bench', ",
     "compare"),
    (("bench", "sped"), "argument bench: invalid choice: 'sped' ", "speed"),
    (("learned", "reprot"), "argument learned: invalid choice: 'reprot' ", "report"),
    (("compare", "--belief", "partcles"), "argument --belief: invalid choice: 'partcles' ",
     "particles"),
    (("bench", "efficiency", "--policies", "mutual_informaton"),
     "argument --policies: invalid choice: 'mutual_informaton' ", "mutual_information"),
])
def test_an_invalid_choice_suggests_the_closest(args, start, closest, capsys):
    from prefgym.cli import main

    with pytest.raises(SystemExit) as caught:
        main(list(args))
    assert caught.value.code == 2
    line = capsys.readouterr().err
    assert line.startswith(f"prefgym: error: {start}")
    assert line.endswith(f"); did you mean {closest}?\n") and line.count("\n") == 1


def test_an_invalid_choice_close_to_none_suggests_nothing(capsys):
    from prefgym.cli import main

    with pytest.raises(SystemExit):
        main(["compare", "--belief", "gaussian"])
    assert capsys.readouterr().err.endswith("'gp', 'ensemble')\n")


@pytest.mark.parametrize("args, line", [
    (("compare", "--sedes", "3"), "unrecognized arguments: --sedes 3; did you mean --seeds?"),
    (("build-pool", "reacher", "--num-workers=2"),
     "unrecognized arguments: --num-workers=2; did you mean --workers?"),
    (("learned", "report", "--model", "m.zip", "--ressample-pool"),
     "unrecognized arguments: --ressample-pool; did you mean --resample-pool?"),
    (("compare", "--bogus"), "unrecognized arguments: --bogus"),  # none close
])
def test_a_misspelt_flag_suggests_the_closest_flag_of_its_command(args, line, capsys):
    from prefgym.cli import main

    with pytest.raises(SystemExit) as caught:
        main(list(args))
    assert caught.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and err.splitlines() == [f"prefgym: error: {line}"]


def _commands():
    from prefgym.cli import _leaf_parsers, build_parser

    return {parser.prog: parser for parser in _leaf_parsers(build_parser())}


def test_every_option_of_every_command_says_what_it_does_and_its_default():
    commands = _commands()
    assert {"prefgym compare", "prefgym train", "prefgym ask", "prefgym serve",
            "prefgym build-pool", "prefgym learned timing"} <= set(commands)
    for name, parser in commands.items():
        text = " ".join(parser.format_help().split())
        for action in parser._actions:
            if not action.option_strings or action.help == argparse.SUPPRESS:
                continue
            assert action.help, f"{name} {action.option_strings}: no help"
            shown = " ".join(parser._get_formatter()._expand_help(action).split())
            assert shown in text
            if not any(action.default is unset for unset in (None, False, argparse.SUPPRESS)):
                assert "default" in shown, f"{name} {action.option_strings}: no default shown"
            # one form, the formatter's: "(default 15)" by hand read apart from "(default: 15)"
            assert not re.search(r"\bdefault(?!: )", shown), (name, shown)
            if action.choices:  # listed in the usage, or in the help when named by a metavar
                listed = ("{" + ",".join(action.choices) + "}" in text
                          or ", ".join(action.choices) in shown)
                assert listed, (name, action.dest)
    train = " ".join(commands["prefgym train"].format_help().split())
    assert "--query-type {preference,weak,ranking}" in train
    assert "--reward {alignment,ranking,info_gain}" in train
    assert "--env ID env id (default: prefgym/Synthetic-v0)" in train
    serve = " ".join(commands["prefgym serve"].format_help().split())
    assert "--port PORT port (0: any free port) (default: 8000)" in serve
    assert "--budget T queries that teach the belief (default: 10)" in serve
    render = " ".join(commands["prefgym render"].format_help().split())
    assert "--fps FPS frames per second (default: 15)" in render
    for command in ("render", "build-pool", "export"):  # render's was "-o OUTPUT, --output OUTPUT"
        assert "-o FILE, --output FILE" in commands[f"prefgym {command}"].format_help()
    assert " -o FILE " in commands["prefgym render"].format_usage()
    compare = " ".join(commands["prefgym compare"].format_help().split())
    for shown in ("--seeds N how many seeds", "(default: 20)", "--budget T queries per "
                  "episode (default: 30)", "--workers W local processes (default: 2)",
                  "--out DIR results folder (default: compare-results)"):
        assert shown in compare


def test_one_flag_per_idea_across_commands():
    """The same idea has the same flag (the env option's name) in every command."""
    spellings = {"budget": "--budget", "num_candidates": "--num-candidates",
                 "pool_size": "--pool-size", "query_type": "--query-type",
                 "query_size": "--query-size", "batch_size": "--batch-size"}
    for name, parser in _commands().items():
        flags = {flag for action in parser._actions if action.help != argparse.SUPPRESS
                 for flag in action.option_strings}
        assert not flags & {"--queries", "--candidates", "--n", "--acquisitions"}, name
        for action in parser._actions:
            if action.help == argparse.SUPPRESS or not action.option_strings:
                continue
            idea = {"candidates": "num_candidates"}.get(action.dest, action.dest)
            if idea in spellings:
                assert max(action.option_strings, key=len) == spellings[idea], (name, idea)


@pytest.mark.parametrize("args, dest, value, warning", [
    (("bench", "efficiency", "--queries", "3"), "budget", 3,
     "--queries is deprecated; use --budget"),
    (("bench", "efficiency", "--acquisitions", "random"), "policies", ["random"],
     "--acquisitions is deprecated; use --policies"),
    (("build-pool", "driver", "--n", "5"), "pool_size", 5, "--n is deprecated; use --pool-size"),
    (("ask", "--candidates", "7"), "candidates", 7,
     "--candidates is deprecated; use --num-candidates"),
    (("learned", "timing", "--model", "m", "--queries", "2"), "budget", 2,
     "--queries is deprecated; use --budget"),
    (("render", "driver", "0", "-o", "x.gif", "--size", "100"), "size", 100,
     "--size is deprecated; use --frame-size"),  # build-pool's --size counts trajectories
])
def test_old_spellings_still_work_with_one_warning(args, dest, value, warning, capsys):
    from prefgym.cli import build_parser

    assert getattr(build_parser().parse_args(args), dest) == value
    assert capsys.readouterr().err == f"prefgym: warning: {warning}\n"


def test_records_print_as_valid_json_lines_with_nan_as_null(capsys):
    from prefgym._text import print_records

    print_records([{"bench": "efficiency", "alignment@3": 0.5, "ci95@3": float("nan"),
                    "speed": float("inf")}], group_by="bench")
    line = capsys.readouterr().out.splitlines()[0]
    assert json.loads(line) == {"bench": "efficiency", "alignment@3": 0.5, "ci95@3": None,
                                "speed": None}  # json.loads takes NaN; strict parsers do not
    assert "NaN" not in line and "Infinity" not in line
