"""Learned query policies: a permutation-equivariant scorer trained with MaskablePPO.

Needs the ``rl`` extra (``pip install prefgym[rl]``). ``load_policy(path)`` returns a
policy usable wherever a baseline is (``prefgym.policies.make("ppo:PATH")``,
``prefgym.evaluate``); ``train(TrainConfig(...))`` / ``prefgym train`` trains one.

The names are imported on first use, so ``import prefgym`` and the ``prefgym`` command do
not load torch.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from prefgym._validation import as_path, option_dict

_EXPORTS = {
    "LearnedPolicy": "prefgym.learned.agent",
    "load_policy": "prefgym.learned.agent",
    "TrainConfig": "prefgym.learned.training",
    "train": "prefgym.learned.training",
}
__all__ = sorted([*_EXPORTS, "learned_path", "model_file"])


def learned_path(name: Any) -> str | None:
    """The PATH of a learned policy's name ``ppo:PATH`` (what
    :func:`prefgym.policies.make` loads), or None for any other name (a baseline's)."""
    if isinstance(name, str) and name.startswith("ppo:"):
        return name[len("ppo:"):]
    return None


def model_file(path: str | Path) -> Path:
    """The file a saved policy is read from: ``model.zip`` in a folder (``prefgym train``'s
    ``--out``), else ``path`` itself."""
    file = as_path(path)  # Path(None) was "expected str, bytes or os.PathLike object"
    if not str(path):  # Path("") is the current folder: its model.zip was read silently
        raise ValueError("path: expected a model file or its folder, got ''")
    return file / "model.zip" if file.is_dir() else file


def candidate_env_options(options: Any) -> dict[str, Any]:
    """``options``, the env options a policy is trained or cloned with, if they are a dict
    whose env chooses among candidates (what a learned policy does), else an error naming
    them."""
    options = option_dict(options)
    if options.get("action_mode", "candidates") != "candidates":
        raise ValueError(f"env_options['action_mode']: a learned policy chooses among "
                         f"candidates; expected 'candidates', got {options['action_mode']!r}")
    return options


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'prefgym.learned' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
