"""The Python examples and commands of docs/*.md hold, as the README's do
(tests/test_readme.py): each ```python block runs in a fresh interpreter, in an empty
folder, and each `prefgym` command of a shell block parses."""

from __future__ import annotations

import json
import re
import shlex
import textwrap
from pathlib import Path

import pytest
from conftest import load_script, run_example

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
README = ROOT / "README.md"  # its Python examples are tests/test_readme.py's; its commands here


def _blocks(language: str, pages: list[Path] = DOCS) -> list[tuple[str, str]]:
    """(``doc:line``, code) of every fenced block of ``language`` ('' for a bare fence),
    indented ones (inside a list item) included."""
    found = []
    for doc in pages:
        opened = None  # (line number, indent, language, lines) of the open block
        for number, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
            fence = re.fullmatch(r"( *)```(\w*)", line)
            if opened is None and fence:
                opened = (number, fence.group(1), fence.group(2), [])
            elif opened is not None and line == f"{opened[1]}```":
                if opened[2] == language:
                    found.append((f"{doc.name}:{opened[0]}",
                                  textwrap.dedent("\n".join(opened[3]) + "\n")))
                opened = None
            elif opened is not None:
                opened[3].append(line)
    return found


BLOCKS = _blocks("python")
# what a block needs beyond the core install, recognised by what it uses
EXTRAS = {"prefgym/Driver-v0": "highway_env", 'load_pool("driver").metadata': "highway_env",
          "prefgym.learned": "sb3_contrib", "prefgym/Reacher-v0": "mujoco"}
# blocks that take minutes, recognised by what they do; each must match one block
LONG = {
    "steps=150_000": "trains a policy for 150,000 PPO steps (minutes)",
    "n=100_000": "builds a 100,000-trajectory Reacher pool (5 min) and reads "
                 "reacher-100k.npz, which the shell command before it builds",
}


def test_the_docs_have_their_examples():
    assert len(BLOCKS) >= 7
    for marker in LONG:
        assert sum(marker in code for _, code in BLOCKS) == 1, marker


@pytest.mark.parametrize("code", [code for _, code in BLOCKS],
                         ids=[where for where, _ in BLOCKS])
def test_a_docs_example_runs(code, tmp_path):
    for marker, reason in LONG.items():
        if marker in code:
            pytest.skip(reason)
    run_example(code, tmp_path, EXTRAS)


def _commands() -> list[tuple[str, str]]:
    """(``doc:line``, command) of every command line of a shell block of the docs and the
    README (continued lines joined, comments and a leading ``$ `` dropped; a synopsis,
    ``prefgym compare [--env ID ...]``, is tests/test_readme.py's)."""
    found = []
    pages = [*DOCS, README]
    for where, code in _blocks("bash", pages) + _blocks("", pages):
        for line in code.replace("\\\n", " ").splitlines():
            line = line.removeprefix("$ ").split(" #")[0].strip()
            if line and not line.startswith(("prefgym:", "#")) and " [--" not in line:
                found.append((where, line))
    return found


COMMANDS = _commands()
PREFGYM = [(where, line) for where, line in COMMANDS if line.startswith("prefgym ")]


def test_the_docs_have_their_commands():
    assert len(PREFGYM) >= 35


@pytest.mark.parametrize("command", [line for _, line in PREFGYM],
                         ids=[where for where, _ in PREFGYM])
def test_a_docs_command_parses(command):
    # every flag, choice and value a documented command uses is one the CLI takes; the
    # commands themselves train and compare for minutes
    from prefgym.cli import build_parser

    try:
        build_parser().parse_args(shlex.split(command)[1:])
    except SystemExit as exit:  # `prefgym --help` prints its help and exits 0
        if exit.code != 0:
            pytest.fail(f"{command!r} does not parse (exit {exit.code})")


def test_the_docs_scripts_exist():
    scripts = {word for _, line in COMMANDS for word in shlex.split(line)
               if word.startswith("scripts/")}
    assert scripts and [name for name in sorted(scripts) if not (ROOT / name).is_file()] == []


@pytest.mark.parametrize("script, option", [
    ("amortisation", "--seeds"), ("bootstrap_coverage", "--trials"),
    ("check_replays", "--count"), ("gp_approximation_error", "--samples"),
    ("headroom", "--seeds"), ("pool_build_rates", "--workers"),
    ("tune_ensemble", "--budget"), ("vector_env_floor", "--envs")])
def test_a_script_refuses_a_count_of_zero_before_any_work(monkeypatch, capsys, script, option):
    # a count of 0 was a traceback from deep inside (headroom, vector_env_floor,
    # check_replays) or a table of nan (bootstrap_coverage, gp_approximation_error)
    assert _script_refusal(monkeypatch, capsys, script, option, "0") == (
        f"{script}.py: error: argument {option}: expected a positive integer, got '0'")


@pytest.mark.parametrize("script, option", [
    ("bootstrap_coverage", "--seed"), ("gp_approximation_error", "--seed"),
    ("headroom", "--first-seed")])
def test_a_script_refuses_a_negative_seed_before_any_work(monkeypatch, capsys, script, option):
    # numpy's "expected non-negative integer" as a traceback
    assert _script_refusal(monkeypatch, capsys, script, option, "-1") == (
        f"{script}.py: error: argument {option}: expected an integer ≥ 0, got '-1'")


def _script_refusal(monkeypatch, capsys, script, option, value):
    """The last line ``scripts/SCRIPT.py … OPTION VALUE`` prints as it exits with status 2."""
    pool = ["driver"] if script == "check_replays" else []
    model = ["--model", "model.zip"] if script == "amortisation" else []
    return _refusal(monkeypatch, capsys, load_script(script), [*pool, *model, option, value])


def _refusal(monkeypatch, capsys, module, argv):
    """The last line ``module.main()`` prints for the command line ``argv`` (sys.argv[1:]) as
    it exits with status 2."""
    import sys

    monkeypatch.setattr(sys, "argv", [f"{module.__name__}.py", *argv])
    with pytest.raises(SystemExit) as exit:
        module.main()
    assert exit.value.code == 2
    return capsys.readouterr().err.splitlines()[-1]


def test_check_replays_refuses_a_pool_that_is_not_bundled(monkeypatch, capsys):
    # it was load_pool's ValueError, as a traceback
    assert _refusal(monkeypatch, capsys, load_script("check_replays"), ["drivr"]) == (
        "check_replays.py: error: argument pool: invalid choice: 'drivr' (choose from 'driver', "
        "'halfcheetah', 'lunarlander', 'mountaincar', 'multiwalker', 'reacher', 'swimmer')")


def test_amortisation_names_a_model_that_is_not_there(monkeypatch, capsys, tmp_path):
    # it was load_policy's ValueError, as a traceback
    model = tmp_path / "model.zip"
    assert _refusal(monkeypatch, capsys, load_script("amortisation"), ["--model", str(model)]) == (
        f"amortisation.py: error: --model: no saved model at {str(model)!r}")


@pytest.mark.parametrize("arguments, error", [
    (["--settings", "f0.5_o1_l1", "f0.5_o1"], "--settings: expected f<frac>_o<out>_l<lin>[_fit], "
     "e.g. f0.5_o1_l1_fit, got 'f0.5_o1'"),
    (["--seeds", "120", "100"], "--seeds: expected FIRST < STOP, got 120 100")])
def test_tune_gp_refuses_a_setting_or_seed_range_before_any_run(monkeypatch, capsys, arguments,
                                                               error):
    # a misspelt setting was a traceback after the linear runs; an empty range min()'s error
    module = load_script("tune_gp")
    monkeypatch.setattr(module, "run", lambda *args: pytest.fail("a run started"))
    assert _refusal(monkeypatch, capsys, module, ["--seeds", "100", "101", *arguments]) == (
        f"tune_gp.py: error: {error}")


@pytest.mark.parametrize("arguments, error", [
    (["--setting", "M=32", "--setting", "M=x"], "--setting: num_samples: expected an integer, "
     "got 'x'"),
    (["--setting", "hiden=8"], "--setting: expected KEY=VALUE items, KEY one of M, H, s, wd, "
     "steps, lr, num_samples, hidden, prior_scale, weight_decay, train_steps, learning_rate, "
     "beta, delta; got 'hiden=8'"),
    (["--seeds", "119-100"], "argument --seeds: expected FIRST-LAST (FIRST ≤ LAST) or seeds "
     "separated by commas, got '119-100'")])
def test_tune_ensemble_refuses_a_setting_or_seed_range_before_any_run(monkeypatch, capsys,
                                                                     arguments, error):
    # a bad setting was a traceback after the linear runs, an empty range an IndexError
    module = load_script("tune_ensemble")
    monkeypatch.setattr(module, "final_tau", lambda *args: pytest.fail("a run started"))
    assert _refusal(monkeypatch, capsys, module, arguments) == (
        f"tune_ensemble.py: error: {error}")


@pytest.mark.parametrize("size, error", [
    ("driver=x", "expected a positive integer, got 'x'"),
    ("drivr=24", "expected DOMAIN=N, DOMAIN one of driver, mountaincar, lunarlander, swimmer, "
     "halfcheetah, reacher, multiwalker, got 'drivr=24'")])
def test_pool_build_rates_refuses_a_size_before_any_build(monkeypatch, capsys, size, error):
    # driver=x was int()'s error as a traceback; a size for no domain was ignored
    module = load_script("pool_build_rates")
    monkeypatch.setattr(module, "build_pool", lambda *args, **kwargs: pytest.fail("a build"))
    assert _refusal(monkeypatch, capsys, module, ["--domains", "driver", "--sizes", size]) == (
        f"pool_build_rates.py: error: argument --sizes: {error}")


def test_paper_comparisons_prints_its_usage_and_refuses_an_option(tmp_path):
    # --help was taken for OUT_DIR: the first compare ran with --out --help/pairwise
    import subprocess

    script = str(ROOT / "scripts" / "paper_comparisons.sh")
    usage = "Usage: bash scripts/paper_comparisons.sh [OUT_DIR] [ENV_ID ...]"
    shown = subprocess.run(["bash", script, "--help"], capture_output=True, text=True,
                           cwd=tmp_path)
    assert (shown.returncode, shown.stdout, shown.stderr) == (
        0, f"{usage}   (default: runs/, Synthetic + Driver)\n", "")
    refused = subprocess.run(["bash", script, "--seeds"], capture_output=True, text=True,
                             cwd=tmp_path)
    assert (refused.returncode, refused.stdout, refused.stderr) == (
        2, "", f"paper_comparisons.sh: error: OUT_DIR: expected a folder name, got '--seeds' "
        f"({usage})\n")
    assert list(tmp_path.iterdir()) == []


def test_the_session_format_is_as_documented(tmp_path):
    # docs/human.md's example session file has the lines, fields and config a session writes
    from prefgym.human import Session, SessionConfig

    example = next(code for where, code in _blocks("json") if where.startswith("human.md:"))
    documented = [json.loads(line) for line in example.splitlines()]
    with Session.create(tmp_path / "P07.jsonl", SessionConfig(budget=1, seed=0)) as session:
        session.submit(session.pending.number, 0)
    written = [json.loads(line) for line in (tmp_path / "P07.jsonl").read_text().splitlines()]
    assert [list(line) for line in written] == [list(line) for line in documented]
    assert list(written[0]["config"]) == list(documented[0]["config"])
    assert list(written[0]["pool"]) == list(documented[0]["pool"])


def test_the_report_is_as_documented(tmp_path):
    # docs/human.md's Export section names every field of the report and of its history
    from prefgym.human import Session, SessionConfig, session_report

    with Session.create(tmp_path / "P07.jsonl", SessionConfig(budget=1, holdout=1, seed=0)) as s:
        while not s.done:
            s.submit(s.pending.number, 0)
    report = session_report(tmp_path / "P07.jsonl")
    text = (ROOT / "docs" / "human.md").read_text(encoding="utf-8")
    export = text[text.index("## Export"):text.index("## Tests and CI")]
    named = set(re.findall(r"`(\w+)`", export))
    assert [key for key in [*report, *report["held_out"]] if key not in named] == []
    assert "token" not in report["session"]


def test_every_flag_the_docs_name_exists():
    # an option named in the prose (`--no-skip`, `--first-seed 10000`) is one of the prefgym
    # command's or of a script's; `ray start`'s own are Ray's
    from prefgym.cli import _leaf_parsers, build_parser

    known = {option for parser in _leaf_parsers(build_parser()) for action in parser._actions
             for option in action.option_strings}
    for script in (ROOT / "scripts").glob("*.py"):
        known |= set(re.findall(r'"(--[\w-]+)"', script.read_text(encoding="utf-8")))
    unknown = [(doc.name, flag) for doc in [*DOCS, README]
               for line in doc.read_text(encoding="utf-8").splitlines() if "ray start" not in line
               for flag in re.findall(r"(?<![\w-])(--[a-z][\w-]*)", line) if flag not in known]
    assert unknown == []


def _anchors(page: Path) -> set[str]:
    """GitHub's anchors of a page's headings: lower case, punctuation but - and _ dropped,
    spaces as -. A ``# comment`` line of a fenced code block is no heading."""
    text = re.sub(r"^( *)```.*?^\1```$", "", page.read_text(encoding="utf-8"),
                  flags=re.M | re.S)
    return {re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
            for heading in re.findall(r"^#+ (.*)$", text, re.M)}


def test_every_link_of_the_docs_leads_somewhere():
    broken = []
    for doc in [*DOCS, README]:
        for target, anchor in re.findall(r"\]\(([^)#\s]*)(?:#([^)\s]+))?\)",
                                          doc.read_text(encoding="utf-8")):
            if target.startswith(("http://", "https://")):
                continue
            page = doc.parent / target if target else doc
            if not page.exists() or (anchor and page.suffix == ".md"
                                     and anchor not in _anchors(page)):
                broken.append(f"{doc.name}: ({target}#{anchor})")
    assert broken == []
