"""The library versions a pool was built with, and what to say when a replay needs others.

A built-in domain names the distributions its rollouts depend on (``Domain.packages``);
:func:`~prefgym.sources.build_pool` records their installed versions in every record's
``pool["versions"]``. A replay that does not reproduce a record compares those with what is
installed, so the error can say which version to install.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, requires

from prefgym.stats import installed_version


def requirement(package: str) -> str | None:
    """This prefgym's requirement on ``package`` from its installed metadata (e.g.
    ``"pettingzoo[sisl]<1.29,>=1.27"``); None when prefgym is not installed or has none."""
    try:
        lines = requires("prefgym") or []
    except PackageNotFoundError:
        return None
    canonical = re.sub(r"[-_.]+", "-", package).lower()
    for line in lines:
        spec = line.split(";")[0].strip()
        name = re.split(r"[\[<>=!~ ]", spec, maxsplit=1)[0]
        if re.sub(r"[-_.]+", "-", name).lower() == canonical and spec != name:
            return spec
    return None


def version_changes(recorded: Mapping[str, str]) -> list[tuple[str, str, str | None]]:
    """``(package, recorded version, installed version or None)`` for every package whose
    installed version differs from ``recorded``, in the record's order."""
    changes = [(p, v, installed_version(p)) for p, v in recorded.items()]
    return [change for change in changes if change[1] != change[2]]


def needs(changes: Sequence[tuple[str, str, str | None]]) -> str:
    """One clause saying what was recorded, what is installed and what to install.

    ``needs([("mujoco", "4.0.1", "4.1.0")])`` → ``"it was built with mujoco 4.0.1 and
    mujoco 4.1.0 is installed; install the recorded version: pip install 'mujoco==4.0.1'"``.
    """
    built = ", ".join(f"{p} {v}" for p, v, _ in changes)
    present = ", ".join(f"{p} {v}" if v else f"no {p}" for p, _, v in changes)
    verb = "is" if len(changes) == 1 else "are"
    pins = " ".join(f"'{p}=={v}'" for p, v, _ in changes)
    return (f"it was built with {built} and {present} {verb} installed; install the recorded "
            f"version{'s' if len(changes) > 1 else ''}: pip install {pins}")
