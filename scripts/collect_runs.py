"""Print one markdown table of every compare run under a folder (README's paper section).

Usage: python scripts/collect_runs.py runs/
"""

import json
import sys
from pathlib import Path


def cell(row: dict, name: str, digits: int = 3) -> str:
    if name not in row:
        return "-"
    half = (row[f"{name}_high"] - row[f"{name}_low"]) / 2
    return f"{row[name]:.{digits}f} ± {half:.{digits}f}"


def main(folder: str) -> None:
    print("| run | env | policy | align@10 | align@20 | align@30 | AUC | queries to 0.9 "
          "(median, reached/seeds) | bits/query | ms/query |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for path in sorted(Path(folder).glob("*/results.json")):
        for row in json.loads(path.read_text())["summary"]:
            reach = row["queries_to_0.9_median"]
            reach = "-" if reach is None else f"{reach:.0f}"
            print(f"| {path.parent.name} | {row['env'].removeprefix('prefgym/')} | "
                  f"{row['policy']} | {cell(row, 'alignment@10')} | {cell(row, 'alignment@20')} "
                  f"| {cell(row, 'alignment@30')} | {cell(row, 'auc')} | {reach} "
                  f"({row['reached_0.9']}/{row['seeds']}) | {cell(row, 'bits_per_query')} / "
                  f"{row['bits_ceiling']:.2f} | {cell(row, 'ms_per_query', 2)} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs")
