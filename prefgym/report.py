"""Summaries of compared episodes: statistics with bootstrap CIs, files and figures.

``write_report(out_dir, episodes, max_bits, header)`` writes ``results.json`` (every curve,
the header — configuration and library versions —, the summary), ``summary.csv``,
``alignment.png``, ``ranking.png`` (Kendall τ) and ``time.png``; :func:`format_table` gives
the printed table. Every statistic comes from :mod:`prefgym.stats`.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prefgym._files import replaced_atomically, write_text_atomically
from prefgym._text import aligned_table
from prefgym._validation import as_path, choice
from prefgym.stats import (
    bootstrap_mean,
    curve_areas,
    half_width,
    marks_within,
    paired_difference,
    queries_to_reach,
    versions,
)


def group_episodes(episodes: Sequence[dict[str, Any]]
                   ) -> dict[tuple[str, str, str], list[dict[str, Any]]]:
    """Episode records by (env, policy, belief), in the order they first appear."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for record in episodes:
        key = (record["env"], record["policy"], record["belief"])
        groups.setdefault(key, []).append(record)
    return groups


def curves(records: Sequence[dict[str, Any]], name: str) -> np.ndarray:
    """The ``name`` curves of episode records as one array (S, T + 1), NaN where a measure
    does not apply (stored as null)."""
    return np.array([[np.nan if v is None else v for v in r[name]] for r in records],
                    dtype=np.float64)


def record_areas(records: Sequence[dict[str, Any]], name: str) -> np.ndarray:
    """Area under each record's ``name`` curve, (S,): over its queries, or over the
    person's time for records of an env with a time budget (``person_seconds``,
    ``time_budget``: :class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`)."""
    timed = bool(records) and all("person_seconds" in r for r in records)
    return curve_areas(curves(records, name),
                       curves(records, "person_seconds") if timed else None,
                       records[0]["time_budget"] if timed else None)


def _rounded(value: float) -> float | None:
    return None if np.isnan(value) else round(float(value), 5)


def queries_asked(record: dict[str, Any]) -> int:
    """Queries an episode record asked: fewer than the budget where an env with a time
    budget ran out of time first (its ``person_seconds`` are null after)."""
    if "person_seconds" in record:
        return sum(value is not None for value in record["person_seconds"])
    return len(record["seconds"])


def mean_asked(record: dict[str, Any], name: str) -> float:
    """The mean of a per-query list over the queries asked (the others hold 0)."""
    values = record[name][:queries_asked(record)]
    return float(np.mean(values)) if len(values) else np.nan


def summarize(episodes: Sequence[dict[str, Any]], max_bits: float) -> list[dict[str, Any]]:
    """One row per (env, policy, belief): means with 95% bootstrap CIs over seeds (None for
    a measure that does not apply, such as alignment for a non-linear person). The bits
    ceiling is the most one question of the env can carry (its records' ``max_bits``:
    several kinds of question carry more than the held-out one); ``max_bits``
    (``QueryType.max_bits``) for records that do not say (written by older versions)."""
    rows = []
    for (env_id, policy, belief), records in group_episodes(episodes).items():
        align, tau = curves(records, "alignment"), curves(records, "kendall_tau")
        budget = align.shape[1] - 1
        per_seed = {
            "auc": record_areas(records, "alignment"),
            "tau_auc": record_areas(records, "kendall_tau"),
            f"regret@{budget}": curves(records, "regret")[:, budget],
            "heldout_accuracy": np.array([np.nan if r["heldout_accuracy"] is None
                                          else r["heldout_accuracy"] for r in records]),
            "bits_per_query": np.array([mean_asked(r, "expected_bits") for r in records]),
            "ms_per_query": np.array([1e3 * mean_asked(r, "seconds") for r in records]),
        }
        for mark in marks_within(budget):
            per_seed[f"alignment@{mark}"] = align[:, mark]
            per_seed[f"tau@{mark}"] = tau[:, mark]
        row: dict[str, Any] = {"env": env_id, "belief": belief, "policy": policy,
                               "seeds": len(records)}
        for name, values in per_seed.items():
            mean, low, high = bootstrap_mean(values)
            row[name], row[f"{name}_low"], row[f"{name}_high"] = (
                _rounded(mean), _rounded(low), _rounded(high))
        reach = queries_to_reach(align, 0.9)
        row["queries_to_0.9_median"] = (float(np.nanmedian(reach)) if np.isfinite(reach).any()
                                        else None)
        row["reached_0.9"] = (None if np.isnan(align).all()  # alignment does not apply
                              else int(np.isfinite(reach).sum()))
        row["bits_ceiling"] = round(max(r.get("max_bits", max_bits) for r in records), 5)
        row["invalid_actions"] = int(sum(r["invalid_actions"] for r in records))
        rows.append(row)
    return rows


def format_interval(row: dict[str, Any], name: str, digits: int = 3) -> str:
    """``mean ± half-width`` of a summary row's 95% interval for ``name`` ("-" if absent
    or not applicable)."""
    if row.get(name) is None:
        return "-"
    if row.get(f"{name}_low") is None:  # one seed: no interval
        return f"{row[name]:.{digits}f} ± n/a"
    half = half_width(row[f"{name}_low"], row[f"{name}_high"])
    return f"{row[name]:.{digits}f} ± {half:.{digits}f}"


def paired_differences(episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Kendall's τ after the last query, method against method, paired by seed (the same
    person and answer noise, :mod:`prefgym.streams`): in each env, each belief against the
    first belief (same policy), and each policy against the first policy (same belief) —
    the first in the episodes' order of those the env has. One row per comparison: the
    mean difference and its 95 % bootstrap interval."""
    groups = group_episodes(episodes)
    beliefs = list(dict.fromkeys(r["belief"] for r in episodes))
    policies = list(dict.fromkeys(r["policy"] for r in episodes))
    first = {}  # env → its first policy and first belief
    for env in dict.fromkeys(env for env, _, _ in groups):
        held = [key for key in groups if key[0] == env]
        first[env] = (next(p for p in policies if p in {key[1] for key in held}),
                      next(b for b in beliefs if b in {key[2] for key in held}))
    pairs = [((env, policy, belief), (env, policy, first[env][1]))
             for env, policy, belief in groups if belief != first[env][1]]
    pairs += [((env, policy, belief), (env, first[env][0], belief))
              for env, policy, belief in groups if policy != first[env][0]]
    rows = []
    for key, reference in pairs:
        if reference not in groups:
            continue
        final = {name: {r["seed"]: r["kendall_tau"][-1] for r in groups[name]}
                 for name in (key, reference)}  # None (not measured) becomes NaN below
        seeds = sorted(set(final[key]) & set(final[reference]))
        values = np.array([[final[key][s], final[reference][s]] for s in seeds], dtype=float)
        if not len(seeds) or np.isnan(values).any():
            continue
        mean, low, high = paired_difference(values[:, 0], values[:, 1])
        rows.append({"env": key[0], "policy": key[1], "belief": key[2],
                     "against": f"{reference[1]} · {reference[2]}", "seeds": len(seeds),
                     "tau_difference": round(mean, 4), "low": _rounded(low),
                     "high": _rounded(high)})
    return rows


def format_paired(rows: Sequence[dict[str, Any]]) -> str:
    """The printed table of :func:`paired_differences`."""
    header = ["env", "policy · belief", "minus", "seeds", "Δτ@T", "95 % interval"]
    lines = [[r["env"].removeprefix("prefgym/"), f"{r['policy']} · {r['belief']}", r["against"],
              str(r["seeds"]), f"{r['tau_difference']:+.3f}",
              "n/a (one seed)" if r["low"] is None else f"[{r['low']:+.3f}, {r['high']:+.3f}]"]
             for r in rows]
    return ("Kendall τ after the last query, paired by seed (same person, same answer noise):\n"
            + aligned_table(header, lines))


TABLE_NOTE = ("± is a 95 % bootstrap interval over seeds. align@T: alignment Σ π·cos(w, w*) "
              "after T queries (linear people and beliefs; - otherwise); AUC: its mean over "
              "the budget (over the person's time where questions cost time); τ@T: "
              "Kendall's τ between the belief's mean utility and the true reward over the "
              "pool; regret: normalised regret of the trajectory the belief "
              "ranks best, at the end; acc: held-out answers predicted, at the end; "
              "bits/query: the expected information of an answer / the most one answer can "
              "carry (log2 of the number of possible answers).")
"""Printed once under :func:`format_table`'s table."""


FEW_SEEDS = 10
"""Below this many seeds the printed reports of compare and ``prefgym learned report`` warn
that their intervals are too narrow."""


def few_seeds_note(seed_counts: Iterable[int]) -> str | None:
    """A warning line when a table's intervals rest on 2 to :data:`FEW_SEEDS` − 1 seeds (the
    fewest of ``seed_counts``, one per row, that have an interval: one seed has none), else
    None. A percentile-bootstrap interval of a mean is too narrow on a few values: at 5
    seeds a 95 % interval holds the true mean ~84 % of the time for normal values
    (``scripts/bootstrap_coverage.py``)."""
    fewest = min((count for count in seed_counts if count >= 2), default=FEW_SEEDS)
    if fewest >= FEW_SEEDS:
        return None
    return (f"Only {fewest} seeds: these 95 % intervals are too narrow to support a claim "
            "(a bootstrap interval of a mean covers it ~84 % of the time at 5 seeds, ~50 % "
            "at 2); use --seeds 20 or more.")


def _regret_name(row: dict[str, Any]) -> str:
    """A summary row's final regret, ``regret@<budget>``."""
    return next(name for name in row if name.startswith("regret@") and "_" not in name)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """The printed summary: alignment and τ after 10 and 30 queries and at the end of the
    budget (those the budget reaches), AUC, final regret and held-out accuracy, bits/query,
    ms/query (mean ± 95% CI), with :data:`TABLE_NOTE` under it; a belief column when the
    rows have more than one belief."""
    several = len({r["belief"] for r in rows}) > 1
    budgets = {int(_regret_name(r).removeprefix("regret@")) for r in rows}
    marks = [mark for mark in sorted({10, 30} | budgets)
             if any(f"alignment@{mark}" in r for r in rows)]
    header = ["env", *(["belief"] if several else []), "policy", "seeds",
              *(f"align@{mark}" for mark in marks), "AUC", *(f"τ@{mark}" for mark in marks),
              "regret", "acc", "bits/query", "ms/query"]
    lines = []
    for r in rows:
        lines.append([
            r["env"].removeprefix("prefgym/"), *([r["belief"]] if several else []),
            r["policy"], str(r["seeds"]),
            *(format_interval(r, f"alignment@{mark}", 3) for mark in marks),
            format_interval(r, "auc", 3), *(format_interval(r, f"tau@{mark}", 3) for mark in marks),
            format_interval(r, _regret_name(r), 3), format_interval(r, "heldout_accuracy", 2),
            f"{format_interval(r, 'bits_per_query', 3)} / {r['bits_ceiling']:.2f}",
            format_interval(r, "ms_per_query", 2)])
    return f"{aligned_table(header, lines)}\n{TABLE_NOTE}"


ALIGNMENT_LABEL = "alignment = E[cos(w, w*)]\nover the belief"
"""The y axis of alignment.png: the belief's mean cosine to the true weights w*."""

RANKING_LABEL = "Kendall τ of the mean utility\nwith the true reward"
"""The y axis of ranking.png."""

_FIGURES = {"alignment": ("alignment", ALIGNMENT_LABEL, "Alignment"),
            "ranking": ("kendall_tau", RANKING_LABEL, "Kendall τ")}


def curve_label(record: dict[str, Any], several_beliefs: bool) -> str:
    """How a policy's curve is named in figures: ``policy``, or ``policy · belief`` when the
    episodes hold more than one belief."""
    return f"{record['policy']} · {record['belief']}" if several_beliefs else record["policy"]


def _legend_grid(labels: Sequence[str], width: float, entry_inches: float,
                 most: int | None = None) -> tuple[int, int]:
    """Columns and rows of a legend of ``labels``, entries ``entry_inches`` wide, across
    ``width`` inches (at most ``most`` columns; at least one)."""
    columns = max(1, min(len(labels), most or len(labels), int(width // entry_inches)))
    return columns, -(-len(labels) // columns)


def learning_figure(episodes: Sequence[dict], figure_name: str = "alignment") -> Any:
    """The figure of alignment.png (``"alignment"``) or ranking.png (``"ranking"``: τ): one
    panel per env, a curve per policy (and belief; mean, 95 % bootstrap band; none where the
    measure does not apply: a note in a panel left without one), one legend below all panels
    of the curves drawn (a label keeps its colour in both figures)."""
    measure, ylabel, title = _FIGURES[choice(figure_name, "figure_name", _FIGURES)]  # KeyError
    if not episodes:  # a ZeroDivisionError laying out no panels
        raise ValueError("episodes: no episode to draw")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    several = len({r["belief"] for r in episodes}) > 1
    envs = list(dict.fromkeys(r["env"] for r in episodes))
    labels = list(dict.fromkeys(curve_label(r, several) for r in episodes))
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colors = {label: cycle[i % len(cycle)] for i, label in enumerate(labels)}
    groups = group_episodes(episodes)
    measured = {key: values for key, records in groups.items()
                if not np.isnan(values := curves(records, measure)).any()}
    shown = {curve_label(groups[key][0], several) for key in measured}
    # only the curves drawn get a legend entry: one without its curve read as hidden
    drawn = [label for label in labels if label in shown]
    columns = min(len(envs), 4)
    rows = -(-len(envs) // columns)
    legend_columns, legend_rows = _legend_grid(  # a line and its label at 9 pt; rows of
        drawn, 4.2 * columns,  # ~0.2 inch grow it
        0.6 + 0.075 * max(map(len, drawn), default=0))
    figure, axes = plt.subplots(rows, columns, squeeze=False, sharey=True,
                                figsize=(4.2 * columns, 3.4 * rows + 0.6 + 0.2 * legend_rows),
                                layout="constrained")
    for axis, env_id in zip(axes.flat, envs, strict=False):
        for key, values in measured.items():
            if key[0] != env_id:
                continue
            label = curve_label(groups[key][0], several)
            mean, low, high = bootstrap_mean(values)
            steps = np.arange(len(mean))
            axis.plot(steps, mean, color=colors[label], label=label)
            axis.fill_between(steps, low, high, color=colors[label], alpha=0.2)
        if not axis.lines:
            axis.text(0.5, 0.5, f"{title} does not apply\nto these episodes", ha="center",
                      va="center", transform=axis.transAxes, color="0.4")
        axis.set_title(env_id.removeprefix("prefgym/"))
        axis.set_xlabel("queries")
        axis.grid(alpha=0.3)
    for axis in axes.flat[len(envs):]:
        axis.set_visible(False)
    for axis in axes[:, 0]:
        axis.set_ylabel(ylabel)
    figure.suptitle(f"{title} vs queries: mean over seeds, 95 % bootstrap band")
    handles = [matplotlib.lines.Line2D([], [], color=colors[p], lw=2) for p in drawn]
    if drawn:
        figure.legend(handles, drawn, loc="outside lower center", frameon=False, fontsize=9,
                      ncol=legend_columns)
    return figure


def _plot_curves(path: Path, episodes: Sequence[dict], figure_name: str) -> None:
    import matplotlib.pyplot as plt

    figure = learning_figure(episodes, figure_name)
    with replaced_atomically(path) as temporary:
        figure.savefig(temporary, dpi=110, format="png", bbox_inches="tight")
    plt.close(figure)


def _plot_time(path: Path, rows: Sequence[dict]) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(r["env"] for r in rows))
    several = len({r["belief"] for r in rows}) > 1
    policies = list(dict.fromkeys(curve_label(r, several) for r in rows))
    width = 0.8 / len(policies)
    inches = min(14.0, 3.0 + 1.4 * len(envs))
    legend_columns, legend_rows = _legend_grid(  # a patch and its label at 8 pt; rows of
        policies, inches, 0.5 + 0.065 * max(map(len, policies)), most=6)  # ~0.17 inch grow it
    figure, axis = plt.subplots(figsize=(inches, 4.6 + 0.17 * (legend_rows - 1)))
    for k, policy in enumerate(policies):
        chosen = [next((r for r in rows if r["env"] == e and curve_label(r, several) == policy),
                       None) for e in envs]
        x = [i + k * width for i, r in enumerate(chosen) if r]
        means = [r["ms_per_query"] for r in chosen if r]
        bounds = [[r["ms_per_query"] if r[f"ms_per_query_{end}"] is None  # one seed: no bar
                   else r[f"ms_per_query_{end}"] for r in chosen if r] for end in ("low", "high")]
        errors = [np.subtract(means, bounds[0]), np.subtract(bounds[1], means)]
        axis.bar(x, means, width, yerr=errors, label=policy, capsize=2)
    axis.set_xticks([i + 0.4 - width / 2 for i in range(len(envs))],
                    [e.removeprefix("prefgym/") for e in envs], rotation=20)
    axis.set_yscale("log")
    axis.yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    axis.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    axis.set_ylabel("ms per query (decision)")
    axis.legend(fontsize=8, ncol=legend_columns, loc="lower center",
                bbox_to_anchor=(0.5, 1.0), frameon=False)
    axis.grid(alpha=0.3, axis="y")
    figure.tight_layout()
    with replaced_atomically(path) as temporary:
        figure.savefig(temporary, dpi=110, format="png")
    plt.close(figure)


REPORT_FILES = ("results.json", "summary.csv", "alignment.png", "ranking.png", "time.png")
"""What :func:`write_report` writes into its folder."""


def write_report(out_dir: str | Path, episodes: Sequence[dict[str, Any]], max_bits: float,
                 header: Mapping[str, Any]) -> dict[str, Path]:
    """Write results.json, summary.csv, alignment.png, ranking.png and time.png; return
    their paths.

    ``header`` (the run's configuration, JSON-ready) heads results.json, with the library
    versions, the summary and every episode.
    """
    out = as_path(out_dir, "out_dir")  # Path(None) was "expected str, bytes or os.PathLike"
    if not episodes:
        raise ValueError("episodes: no episode to report")
    rows = summarize(episodes, max_bits)
    paths = {name: out / name for name in REPORT_FILES}
    results = {**header, "versions": versions(), "summary": rows,
               "paired": paired_differences(episodes), "episodes": list(episodes)}
    write_text_atomically(paths["results.json"], json.dumps(results, indent=1))
    table = io.StringIO()
    columns = list(dict.fromkeys(name for row in rows for name in row))  # envs of other budgets
    writer = csv.DictWriter(table, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomically(paths["summary.csv"], table.getvalue())
    _plot_curves(paths["alignment.png"], episodes, "alignment")
    _plot_curves(paths["ranking.png"], episodes, "ranking")
    _plot_time(paths["time.png"], rows)
    return paths


def load_results(path: str | Path) -> dict[str, Any]:
    """Read a results.json written by :func:`write_report`."""
    file = as_path(path, "path")
    if file.is_dir():  # the compare --out folder was IsADirectoryError
        raise ValueError(f"path: {str(path)!r} is a folder; expected the results.json in it "
                         f"({str(file / 'results.json')!r})")
    try:
        results = json.loads(file.read_text(encoding="utf-8"))
    except UnicodeDecodeError:  # a figure was "'utf-8' codec can't decode byte 0x89"
        raise ValueError(f"path: {str(path)!r} is not a results.json (not text)") from None
    except json.JSONDecodeError as error:  # was json's "Expecting value: line 1 ...", unnamed
        raise ValueError(f"path: {str(path)!r} is not a results.json ({error})") from None
    if not isinstance(results, dict) or not {"summary", "episodes"} <= results.keys():
        raise ValueError(f"path: {str(path)!r} is not a results.json (no summary and "
                         "episodes)")
    return results
