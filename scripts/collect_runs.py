"""Print one markdown table of every compare run under a folder (README's paper section).

Usage: python scripts/collect_runs.py runs/
"""

import argparse
from pathlib import Path

from prefgym.report import format_interval, load_results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", default="runs",
                        help="the folder of the compare runs, one results.json in each of its "
                             "folders (default: runs)")
    folder = Path(parser.parse_args().folder)
    if not folder.is_dir():  # a missing folder or a file printed an empty table, exit 0
        parser.error(f"folder: {str(folder)!r} is not a folder")
    paths = sorted(folder.glob("*/results.json"))
    if not paths:
        parser.error(f"folder: no compare run in {str(folder)!r} (expected "
                     f"{str(folder / '*' / 'results.json')!r})")
    try:
        runs = [(path.parent.name, load_results(path)) for path in paths]
    except ValueError as error:
        parser.error(str(error))
    print("| run | env | policy | align@10 | align@20 | align@30 | AUC | queries to 0.9 "
          "(median of the seeds that reached it, reached/seeds) | bits/query | ms/query |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for run, results in runs:
        for row in results["summary"]:
            reach = row["queries_to_0.9_median"]
            reach = "-" if reach is None else f"{reach:.0f}"
            cells = [run, row["env"].removeprefix("prefgym/"), row["policy"],
                     *(format_interval(row, name) for name in
                       ("alignment@10", "alignment@20", "alignment@30", "auc")),
                     "-" if row["reached_0.9"] is None  # alignment does not apply
                     else f"{reach} ({row['reached_0.9']}/{row['seeds']})",
                     f"{format_interval(row, 'bits_per_query')} / {row['bits_ceiling']:.2f}",
                     format_interval(row, "ms_per_query", 2)]
            print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
