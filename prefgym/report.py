"""Summaries of compared episodes: statistics with bootstrap CIs, files and figures.

``write_report(out_dir, episodes, max_bits, header)`` writes ``results.json`` (every curve,
the header — configuration and library versions —, the summary), ``summary.csv``,
``alignment.png`` and ``time.png``; :func:`format_table` gives the printed table. Every
statistic comes from :mod:`prefgym.stats`.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prefgym._files import replaced_atomically, write_text_atomically
from prefgym._text import aligned_table
from prefgym.stats import MARKS, area_under_curve, bootstrap_mean, queries_to_reach, versions


def group_episodes(episodes: Sequence[dict[str, Any]]
                   ) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Episode records by (env, policy), in the order they first appear."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for record in episodes:
        groups.setdefault((record["env"], record["policy"]), []).append(record)
    return groups


def summarize(episodes: Sequence[dict[str, Any]], max_bits: float) -> list[dict[str, Any]]:
    """One row per (env, policy): means with 95% bootstrap CIs over seeds; ``max_bits`` is
    the most one answer can carry (``QueryType.max_bits``)."""
    rows = []
    for (env_id, policy), records in group_episodes(episodes).items():
        align = np.array([r["alignment"] for r in records])
        budget = align.shape[1] - 1
        per_seed = {
            "auc": area_under_curve(align),
            "bits_per_query": np.array([np.mean(r["expected_bits"]) for r in records]),
            "ms_per_query": np.array([1e3 * np.mean(r["seconds"]) for r in records]),
        }
        for mark in MARKS:
            if mark <= budget:
                per_seed[f"alignment@{mark}"] = align[:, mark]
        row: dict[str, Any] = {"env": env_id, "policy": policy, "seeds": len(records)}
        for name, values in per_seed.items():
            mean, low, high = bootstrap_mean(values)
            row[name], row[f"{name}_low"], row[f"{name}_high"] = (
                round(float(mean), 5), round(float(low), 5), round(float(high), 5))
        reach = queries_to_reach(align, 0.9)
        row["queries_to_0.9_median"] = (float(np.nanmedian(reach)) if np.isfinite(reach).any()
                                        else None)
        row["reached_0.9"] = int(np.isfinite(reach).sum())
        row["bits_ceiling"] = round(max_bits, 5)
        row["invalid_actions"] = int(sum(r["invalid_actions"] for r in records))
        rows.append(row)
    return rows


def format_interval(row: dict[str, Any], name: str, digits: int = 3) -> str:
    """``mean ± half-width`` of a summary row's 95% interval for ``name`` ("-" if absent)."""
    if name not in row:
        return "-"
    half = (row[f"{name}_high"] - row[f"{name}_low"]) / 2
    return f"{row[name]:.{digits}f} ± {half:.{digits}f}"


TABLE_NOTE = ("± is a 95 % bootstrap interval over seeds. align@T: alignment Σ π·cos(w, w*) "
              "after T queries; AUC: its mean over the budget; bits/query: the expected "
              "information of an answer / the most one answer can carry (log2 of the number "
              "of possible answers).")
"""Printed once under :func:`format_table`'s table."""


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """The printed summary: alignment at 10/20/30, AUC, bits/query, ms/query (mean ± 95% CI),
    with :data:`TABLE_NOTE` under it."""
    header = ["env", "policy", "seeds", "align@10", "align@20", "align@30", "AUC",
              "bits/query", "ms/query"]
    lines = [[r["env"].removeprefix("prefgym/"), r["policy"], str(r["seeds"]),
              format_interval(r, "alignment@10", 3), format_interval(r, "alignment@20", 3),
              format_interval(r, "alignment@30", 3), format_interval(r, "auc", 3),
              f"{format_interval(r, 'bits_per_query', 3)} / {r['bits_ceiling']:.2f}",
              format_interval(r, "ms_per_query", 2)] for r in rows]
    return f"{aligned_table(header, lines)}\n{TABLE_NOTE}"


ALIGNMENT_LABEL = "alignment = E[cos(w, w*)]\nover the belief"
"""The y axis of alignment.png: the belief's mean cosine to the true weights w*."""


def alignment_figure(episodes: Sequence[dict]) -> Any:
    """The figure of alignment.png: one panel per env, a curve per policy (mean, 95 %
    bootstrap band), one legend for all panels below them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(r["env"] for r in episodes))
    policies = list(dict.fromkeys(r["policy"] for r in episodes))
    colors = dict(zip(policies, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 10,
                      strict=False))
    columns = min(len(envs), 4)
    rows = -(-len(envs) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.4 * rows + 0.8),
                                squeeze=False, sharey=True, layout="constrained")
    groups = group_episodes(episodes)
    for axis, env_id in zip(axes.flat, envs, strict=False):
        for policy in policies:
            if (env_id, policy) not in groups:
                continue
            align = np.array([r["alignment"] for r in groups[env_id, policy]])
            mean, low, high = bootstrap_mean(align)
            steps = np.arange(len(mean))
            axis.plot(steps, mean, color=colors[policy], label=policy)
            axis.fill_between(steps, low, high, color=colors[policy], alpha=0.2)
        axis.set_title(env_id.removeprefix("prefgym/"))
        axis.set_xlabel("queries")
        axis.grid(alpha=0.3)
    for axis in axes.flat[len(envs):]:
        axis.set_visible(False)
    for axis in axes[:, 0]:
        axis.set_ylabel(ALIGNMENT_LABEL)
    figure.suptitle("Alignment vs queries: mean over seeds, 95 % bootstrap band")
    handles = [matplotlib.lines.Line2D([], [], color=colors[p], lw=2) for p in policies]
    entry_inches = 0.6 + 0.075 * max(map(len, policies))  # a line and its label at 9 pt
    fitting = int(figure.get_figwidth() // entry_inches)
    figure.legend(handles, policies, loc="outside lower center", frameon=False, fontsize=9,
                  ncol=max(1, min(len(policies), fitting)))
    return figure


def _plot_alignment(path: Path, episodes: Sequence[dict]) -> None:
    import matplotlib.pyplot as plt

    figure = alignment_figure(episodes)
    with replaced_atomically(path) as temporary:
        figure.savefig(temporary, dpi=110, format="png", bbox_inches="tight")
    plt.close(figure)


def _plot_time(path: Path, rows: Sequence[dict]) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(r["env"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    width = 0.8 / len(policies)
    figure, axis = plt.subplots(figsize=(min(14.0, 3.0 + 1.4 * len(envs)), 4.6))
    for k, policy in enumerate(policies):
        chosen = [next((r for r in rows if r["env"] == e and r["policy"] == policy), None)
                  for e in envs]
        x = [i + k * width for i, r in enumerate(chosen) if r]
        means = [r["ms_per_query"] for r in chosen if r]
        errors = [[r["ms_per_query"] - r["ms_per_query_low"] for r in chosen if r],
                  [r["ms_per_query_high"] - r["ms_per_query"] for r in chosen if r]]
        axis.bar(x, means, width, yerr=errors, label=policy, capsize=2)
    axis.set_xticks([i + 0.4 - width / 2 for i in range(len(envs))],
                    [e.removeprefix("prefgym/") for e in envs], rotation=20)
    axis.set_yscale("log")
    axis.yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    axis.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    axis.set_ylabel("ms per query (decision)")
    axis.legend(fontsize=8, ncol=min(len(policies), 6), loc="lower center",
                bbox_to_anchor=(0.5, 1.0), frameon=False)
    axis.grid(alpha=0.3, axis="y")
    figure.tight_layout()
    with replaced_atomically(path) as temporary:
        figure.savefig(temporary, dpi=110, format="png")
    plt.close(figure)


def write_report(out_dir: str | Path, episodes: Sequence[dict[str, Any]], max_bits: float,
                 header: Mapping[str, Any]) -> dict[str, Path]:
    """Write results.json, summary.csv, alignment.png and time.png; return their paths.

    ``header`` (the run's configuration, JSON-ready) heads results.json, with the library
    versions, the summary and every episode.
    """
    out = Path(out_dir)
    rows = summarize(episodes, max_bits)
    paths = {name: out / name for name in ("results.json", "summary.csv", "alignment.png",
                                           "time.png")}
    results = {**header, "versions": versions(), "summary": rows, "episodes": list(episodes)}
    write_text_atomically(paths["results.json"], json.dumps(results, indent=1))
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomically(paths["summary.csv"], table.getvalue())
    _plot_alignment(paths["alignment.png"], episodes)
    _plot_time(paths["time.png"], rows)
    return paths


def load_results(path: str | Path) -> dict[str, Any]:
    """Read a results.json written by :func:`write_report`."""
    return json.loads(Path(path).read_text())
