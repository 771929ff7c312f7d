"""Print one markdown table of every compare run under a folder (README's paper section).

Usage: python scripts/collect_runs.py runs/
"""

import json
import sys
from pathlib import Path

from prefgym.report import format_interval


def main(folder: str) -> None:
    print("| run | env | policy | align@10 | align@20 | align@30 | AUC | queries to 0.9 "
          "(median of the seeds that reached it, reached/seeds) | bits/query | ms/query |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for path in sorted(Path(folder).glob("*/results.json")):
        for row in json.loads(path.read_text())["summary"]:
            reach = row["queries_to_0.9_median"]
            reach = "-" if reach is None else f"{reach:.0f}"
            cells = [path.parent.name, row["env"].removeprefix("prefgym/"), row["policy"],
                     *(format_interval(row, name) for name in
                       ("alignment@10", "alignment@20", "alignment@30", "auc")),
                     "-" if row["reached_0.9"] is None  # alignment does not apply
                     else f"{reach} ({row['reached_0.9']}/{row['seeds']})",
                     f"{format_interval(row, 'bits_per_query')} / {row['bits_ceiling']:.2f}",
                     format_interval(row, "ms_per_query", 2)]
            print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs")
