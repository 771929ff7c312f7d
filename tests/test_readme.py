"""The README's Python examples run as written (the README is a contract): each ```python
block in a fresh interpreter, in an empty folder."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
# what a block needs beyond the core install, recognised by what it uses
EXTRAS = {"prefgym/Driver-v0": "highway_env", "batch_agents": "pettingzoo",
          "RecordVideo": "moviepy", "sb3_contrib": "sb3_contrib"}


def test_the_readme_has_its_examples():
    assert len(BLOCKS) >= 7


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_a_readme_example_runs(index, tmp_path):
    code = BLOCKS[index]
    for marker, module in EXTRAS.items():
        if marker in code and importlib.util.find_spec(module) is None:
            pytest.skip(f"needs {module}")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
