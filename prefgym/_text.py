"""Plain-text output shared by the ``prefgym`` sub-commands."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any


def aligned_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """Columns padded to their widest cell, two spaces apart, the header first."""
    lines = [[str(cell) for cell in row] for row in [header, *rows]]
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    return "\n".join("  ".join(cell.ljust(width) for cell, width in zip(line, widths, strict=True))
                     for line in lines)


def print_records(records: Sequence[dict[str, Any]], group_by: str | None = None) -> None:
    """Each record as a JSON line (a NaN or infinite value as null: JSON has neither), then
    aligned tables (one per ``group_by`` value)."""
    for record in records:
        print(json.dumps({key: None if isinstance(value, float) and not math.isfinite(value)
                          else value for key, value in record.items()}))
    groups: dict[Any, list[dict[str, Any]]] = {}
    for record in records:
        groups.setdefault(record[group_by] if group_by else None, []).append(record)
    for group in groups.values():
        keys = list(group[0])
        print()
        print(aligned_table(keys, [[record.get(key, "") for key in keys] for record in group]))
