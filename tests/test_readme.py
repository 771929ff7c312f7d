"""The README's Python examples run as written (the README is a contract): each ```python
block in a fresh interpreter, in an empty folder."""

from __future__ import annotations

import argparse
import inspect
import re
from pathlib import Path

import pytest
from conftest import run_example

from prefgym.users import NoisyTeacher

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
# what a block needs beyond the core install, recognised by what it uses
EXTRAS = {"prefgym/Driver-v0": "highway_env", "batch_agents": "pettingzoo",
          "RecordVideo": "moviepy", "sb3_contrib": "sb3_contrib"}


def test_the_readme_has_its_examples():
    assert len(BLOCKS) >= 7


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_a_readme_example_runs(index, tmp_path):
    run_example(BLOCKS[index], tmp_path, EXTRAS)


def test_the_readme_names_every_export():
    # Asked, Belief, LearningCurve, QueryType, make_query_type, Streams, BaselinePolicy,
    # EvaluationResult and register_envs were exported by `import prefgym` and named nowhere
    import prefgym

    text = README.read_text(encoding="utf-8")
    missing = [name for name in prefgym.__all__ if not name.startswith("__")
               and not re.search(rf"\b{name}\b", text)]
    assert missing == []


def test_the_readme_names_every_teacher_option():
    entry = re.search(r"`NoisyTeacher\(\.\.\., ([^)]*)\)`", README.read_text(encoding="utf-8"))
    options = [name for name, parameter in inspect.signature(NoisyTeacher).parameters.items()
               if parameter.kind is inspect.Parameter.KEYWORD_ONLY]
    assert entry.group(1).split(", ") == options


def test_the_readme_compare_synopsis_names_every_option():
    # the synopsis under "`prefgym compare`" left out --quiet, which `--help` lists
    from prefgym.cli import build_parser

    synopsis = re.search(r"```bash\n(prefgym compare \[.*?)```",
                         README.read_text(encoding="utf-8"), re.S).group(1)
    parser = build_parser()
    commands = next(action for action in parser._actions
                    if isinstance(action, argparse._SubParsersAction))
    compare = commands.choices["compare"]
    options = {option for action in compare._actions for option in action.option_strings
               if option.startswith("--") and option != "--help"
               and action.help is not argparse.SUPPRESS}
    named = set(re.findall(r"--[a-z][a-z-]*", synopsis))
    assert sorted(options - named) == []
