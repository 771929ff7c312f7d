"""prefgym compare: end to end, resumption, backends agree, and bad arguments."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import load_script, prefgym_in_process

from prefgym.benchmark import EPISODES_FILE, LOCK_FILE, CompareConfig, compare
from prefgym.report import (
    TABLE_NOTE,
    bootstrap_mean,
    learning_figure,
    load_results,
    paired_differences,
    summarize,
)

TINY = CompareConfig(envs=("prefgym/Synthetic-v0", "prefgym/Driver-v0"),
                     policies=("mutual_information", "random"), seeds=2, budget=5,
                     num_candidates=200)
SMALL = CompareConfig(envs=("prefgym/Synthetic-v0",), policies=("random",), seeds=2, budget=2,
                      num_candidates=50)


@pytest.fixture(scope="module")
def tiny() -> list[dict]:
    """The episodes of TINY, run in this process (for the tests that only read them)."""
    return compare(TINY, progress=False)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """``prefgym compare *args``, in this process."""
    return prefgym_in_process("compare", *args)


def run_process(*args: str) -> subprocess.CompletedProcess:
    """``prefgym compare *args`` in a process of its own."""
    return subprocess.run([sys.executable, "-m", "prefgym", "compare", *args],
                          capture_output=True, text=True, timeout=600)


def test_tiny_compare_end_to_end(tmp_path, tiny):
    out = tmp_path / "run"
    result = run_cli("--env", "prefgym/Synthetic-v0", "prefgym/Driver-v0",
                     "--policies", "mutual_information", "random", "--seeds", "2",
                     "--budget", "5", "--num-candidates", "200", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    assert "Synthetic-v0" in result.stdout and "ms/query" in result.stdout
    for name in ("results.json", "summary.csv", "alignment.png", "time.png", EPISODES_FILE):
        assert (out / name).stat().st_size > 0
    assert (out / "alignment.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    results = load_results(out / "results.json")
    assert len(results["episodes"]) == 2 * 2 * 2
    assert results["config"]["budget"] == 5 and "numpy" in results["versions"]
    for record in results["episodes"]:
        assert len(record["alignment"]) == 6 and len(record["seconds"]) == 5
        assert len(record["expected_bits"]) == 5 and len(record["mean_cosine"]) == 6
    # results.json round-trips: the summary recomputed from its episodes is the stored one.
    assert summarize(results["episodes"], 1.0) == results["summary"]  # pairs: 1 bit at most
    # The same numbers as an in-process run of the same config.
    stored = {(r["env"], r["policy"], r["seed"]): r["alignment"] for r in results["episodes"]}
    for record in tiny:
        np.testing.assert_allclose(record["alignment"],
                                   stored[record["env"], record["policy"], record["seed"]])
    csv_lines = (out / "summary.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + 4 and csv_lines[0].startswith("env,belief,policy,seeds")


class _Interrupt(Exception):
    pass


def test_interrupted_run_resumes_without_redoing_or_losing(tmp_path, tiny):
    out = tmp_path / "run"
    seen = []

    def stop_after_three(record):
        seen.append(record)
        if len(seen) == 3:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        compare(TINY, out, progress=False, on_episode=stop_after_three)
    lines = (out / EPISODES_FILE).read_text().splitlines()
    assert len(lines) == 3
    # A crash in the middle of writing leaves half a line: it is dropped and re-run.
    with (out / EPISODES_FILE).open("a") as handle:
        handle.write('{"env": "prefgym/Synth')
    resumed = []
    episodes = compare(TINY, out, progress=False, on_episode=resumed.append)
    assert len(resumed) == 8 - 3
    done_first = {(r["env"], r["policy"], r["seed"]) for r in seen}
    assert not done_first & {(r["env"], r["policy"], r["seed"]) for r in resumed}
    assert len(episodes) == 8
    for a, b in zip(episodes, tiny, strict=True):  # as a fresh run
        assert (a["env"], a["policy"], a["seed"]) == (b["env"], b["policy"], b["seed"])
        np.testing.assert_allclose(a["alignment"], b["alignment"])
    assert len((out / EPISODES_FILE).read_text().splitlines()) == 8
    # A different configuration may not reuse the directory.
    with pytest.raises(ValueError, match="out: .*different configuration"):
        compare(CompareConfig(envs=TINY.envs, policies=TINY.policies, seeds=2, budget=6), out,
                progress=False)


def test_a_run_stopped_before_its_first_episode_does_not_claim_the_folder(tmp_path):
    # config.json is written when the folder is opened: a run stopped (Ctrl-C, a crash)
    # before any episode locked --out to settings that had produced nothing
    def stop_at_once(record):
        raise _Interrupt

    with pytest.raises(_Interrupt):
        compare(TINY, tmp_path, progress=False, on_episode=stop_at_once)
    (tmp_path / EPISODES_FILE).write_text("")  # as if stopped before the first was stored
    other = CompareConfig(envs=TINY.envs, policies=TINY.policies, seeds=2, budget=6)
    episodes = compare(other, tmp_path, progress=False)
    assert len(episodes) == 8  # 2 envs × 2 policies × 2 seeds
    assert json.loads((tmp_path / "config.json").read_text())["settings"]["budget"] == 6


def test_local_processes_match_in_process(tmp_path, tiny):
    two = compare(TINY, tmp_path / "two", workers=2, progress=False)
    for a, b in zip(tiny, two, strict=True):
        np.testing.assert_allclose(a["alignment"], b["alignment"])
        np.testing.assert_allclose(a["expected_bits"], b["expected_bits"])


def test_ray_backend_matches_local(tmp_path, tiny):
    pytest.importorskip("ray")
    remote = compare(TINY, tmp_path / "ray", backend="ray", workers=2, progress=False)
    for a, b in zip(tiny, remote, strict=True):
        assert (a["env"], a["policy"], a["seed"]) == (b["env"], b["policy"], b["seed"])
        np.testing.assert_allclose(a["alignment"], b["alignment"])
        np.testing.assert_allclose(a["mean_cosine"], b["mean_cosine"])


def _one_error_line(result: subprocess.CompletedProcess) -> str:
    """The single ``prefgym: error:`` line of a refused run (status 2, no traceback)."""
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("prefgym: error: "), result.stderr
    return lines[0]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "prefgym/Nope-v0"], "--env: unknown id 'prefgym/Nope-v0'"),
        (["--policies", "oracle"], "--policies: unknown value 'oracle'"),
        (["--env", "Synthetic-v0"], "; did you mean prefgym/Synthetic-v0?"),
        (["--policies", "mutual_informaton"], "; did you mean mutual_information?"),
        (["--budget", "0"], "--budget"),
        (["--batch-size", "20000", "--num-candidates", "all"], "--batch-size: "),
        (["--batch-size", "5", "--num-candidates", "3"], "--batch-size: 5 is more than"),
        (["--workers", "-1"], "--workers"),
        (["--query-size", "1"], "--query-size: expected an integer ≥ 2"),
        (["--query-type", "weak", "--query-size", "3"], "--query-size: a weak comparison"),
        (["--query-size", "201"], "--query-size: K = 201 is larger than the pool (N = 200)"),
        # K = N is a legal query, but no planner can propose one: refused before any episode
        (["--policies", "random", "disagreement", "--pool-size", "6", "--query-size", "6"],
         "--policies: 'disagreement' cannot act in prefgym/Synthetic-v0"),
        # the baselines' own slate mode, not an --action-mode typed, is what this env refuses
        (["--env", "prefgym/QueryKinds-v0", "--policies", "mutual_information"],
         "--policies: 'mutual_information' cannot act in prefgym/QueryKinds-v0 (action_mode: "),
        # K = N of N = 200: more slates than int64 keys tell apart
        (["--query-size", "200"], "--query-size: slates of K = 200 of a pool of N = 200"),
        (["--policies", "random", "random"], "--policies: 'random' given twice"),
        (["--policies", "mutual_information+greedy", "mutual_information"],
         "--policies: 'mutual_information+greedy' and 'mutual_information' are the same"),
        (["--policies", "ppo:"], "--policies: ppo: needs the path"),  # loaded ./model.zip
        (["--policies", "thompson(skips<0.5)"], "--policies: only mutual information knows"),
        (["--policies", "mutual_information[foo]"], "--policies: unknown value 'foo'"),

        (["--env", "prefgym/Synthetic-v0", "prefgym/Synthetic-v0"],
         "--env: 'prefgym/Synthetic-v0' given twice"),
        (["--ray-address", "127.0.0.1:6379"], "--ray-address: a Ray cluster is only used "
                                              "with the ray backend"),
        # ran for minutes (answer noise for 2·10⁹ queries), then a MemoryError traceback
        (["--budget", "2000000000"], "--budget: expected at most 100,000 queries per episode"),
    ],
)
def test_bad_arguments_give_one_line_and_status_2(args, message, tmp_path):
    result = run_cli("--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds", "1",
                     "--budget", "2", "--out", str(tmp_path / "x"), "--quiet", *args)
    assert message in _one_error_line(result)
    assert not (tmp_path / "x").exists()  # refused before anything is written


def test_out_that_is_a_file_or_cannot_be_made_is_one_line(tmp_path):
    file = tmp_path / "passwd"
    file.write_text("root:x:0:0\n")
    for out, message in ((file, f"--out: '{file}' is a file, not a folder"),
                         (file / "x", f"--out: cannot create '{file / 'x'}'")):
        result = run_cli("--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds",
                         "1", "--budget", "2", "--out", str(out), "--quiet")
        assert message in _one_error_line(result)
    assert file.read_text() == "root:x:0:0\n"


def test_a_folder_where_the_report_writes_a_file_is_one_line_before_any_episode(tmp_path):
    (tmp_path / "out" / "results.json").mkdir(parents=True)
    result = run_cli("--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds",
                     "1", "--budget", "2", "--out", str(tmp_path / "out"), "--quiet")
    assert (f"--out: '{tmp_path / 'out' / 'results.json'}' is a folder"
            in _one_error_line(result))
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["results.json"]


def test_a_zip_that_is_not_a_model_is_one_line(tmp_path):
    pytest.importorskip("sb3_contrib")
    from prefgym import TrajectorySet

    archive = TrajectorySet(np.eye(3)).save(tmp_path / "mc.npz")  # a zip, but no model
    result = run_cli("--env", "prefgym/Synthetic-v0", "--policies", f"ppo:{archive}",
                     "--seeds", "1", "--budget", "2", "--out", str(tmp_path / "x"), "--quiet")
    assert (f"--policies: '{archive}' is not a model saved by prefgym train"
            in _one_error_line(result))
    assert not (tmp_path / "x").exists()


def test_another_configuration_is_refused_naming_what_differs(tmp_path):
    compare(SMALL, tmp_path, progress=False)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    result = run_cli("--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds", "2",
                     "--budget", "3", "--num-candidates", "all", "--out", str(tmp_path),
                     "--quiet")
    line = _one_error_line(result)
    assert f"--out: '{tmp_path}' holds results of a different configuration" in line
    assert "budget 2 → 3, num_candidates 50 → None" in line and "query_type" not in line
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_smaller_rerun_reports_everything_in_the_folder(tmp_path):
    compare(dataclasses.replace(SMALL, policies=("random", "mutual_information")), tmp_path,
            progress=False)
    result = run_cli("--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds", "1",
                     "--budget", "2", "--num-candidates", "50", "--out", str(tmp_path),
                     "--quiet")
    assert result.returncode == 0, result.stderr
    assert "covers all 4 episodes" in result.stdout and "this run asked for 1" in result.stdout
    results = load_results(tmp_path / "results.json")
    assert len(results["episodes"]) == 4
    assert results["config"]["policies"] == ["random", "mutual_information"]
    assert [(r["policy"], r["seeds"]) for r in results["summary"]] == [
        ("random", 2), ("mutual_information", 2)]
    assert len((tmp_path / "summary.csv").read_text().splitlines()) == 1 + 2


def test_the_table_says_once_what_its_numbers_are(tmp_path):
    result = run_cli("--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds", "2",
                     "--budget", "2", "--num-candidates", "50", "--out", str(tmp_path),
                     "--quiet")
    assert result.returncode == 0, result.stderr
    assert result.stdout.count(TABLE_NOTE) == 1
    assert "95 % bootstrap interval over seeds" in TABLE_NOTE
    assert "the most one answer can carry" in TABLE_NOTE
    assert result.stdout.count("Only 2 seeds: these 95 % intervals are too narrow") == 1


def test_few_seeds_are_warned_about_from_two_to_nine():
    from prefgym.report import few_seeds_note

    assert few_seeds_note([20, 10]) is None
    assert few_seeds_note([1]) is None  # one seed prints no interval to distrust
    assert few_seeds_note([20, 5]).startswith("Only 5 seeds:")
    assert few_seeds_note([]) is None
    # a row of one seed (no interval) beside one of 5: the 5-seed intervals are still narrow
    assert few_seeds_note([1, 5]).startswith("Only 5 seeds:")


def test_a_bootstrap_interval_of_two_values_covers_the_mean_half_the_time():
    # with two values the 95 % percentile interval is [min, max], which holds the mean of a
    # symmetric distribution with probability 1/2: the coverage script's first figure
    script = load_script("bootstrap_coverage")
    values = np.random.default_rng(0).standard_normal((2, 4000))
    assert script.coverage(values, 0.0) == pytest.approx(0.5, abs=0.025)
    assert script.coverage(values, 10.0) == 0.0


def test_collect_runs_prints_a_row_per_policy_and_refuses_a_folder_without_runs(tmp_path, tiny):
    # README: `python scripts/collect_runs.py runs`; a missing or empty folder printed an
    # empty table and exited 0
    from prefgym.report import write_report

    (tmp_path / "pairwise").mkdir()
    write_report(tmp_path / "pairwise", tiny, 1.0, {})
    script = str(Path(__file__).parents[1] / "scripts" / "collect_runs.py")
    table = subprocess.run([sys.executable, script, str(tmp_path)], capture_output=True,
                           text=True, check=True).stdout.splitlines()
    assert [line.split(" | ")[:3] for line in table[2:]] == [
        ["| pairwise", env, policy] for env in ("Synthetic-v0", "Driver-v0")
        for policy in ("mutual_information", "random")]
    for folder, error in ((tmp_path / "missing", f"{str(tmp_path / 'missing')!r} is not a"),
                          (tmp_path / "pairwise", "no compare run in")):
        done = subprocess.run([sys.executable, script, str(folder)], capture_output=True,
                              text=True)
        assert (done.returncode, done.stdout) == (2, "")
        assert done.stderr.splitlines()[-1].startswith(f"collect_runs.py: error: folder: {error}")


def test_alignment_figure_defines_alignment_and_has_one_legend_for_every_panel(tiny):
    import matplotlib.pyplot as plt

    figure = learning_figure(tiny)
    panels = [axis for axis in figure.axes if axis.get_visible()]
    assert len(panels) == 2 and all(axis.get_legend() is None for axis in panels)
    assert "E[cos(w, w*)]" in panels[0].get_ylabel()
    (legend,) = figure.legends
    assert [t.get_text() for t in legend.get_texts()] == ["mutual_information", "random"]
    plt.close(figure)


def test_learning_figure_legend_names_only_the_curves_it_draws():
    # the GP belief's alignment (which does not apply) drew no curve but kept its legend
    # entries, read as curves hidden under the others; a gp person's was an empty panel
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_hex

    particles = compare(SMALL, progress=False)
    gp = [{**e, "belief": "gp", "alignment": [None] * len(e["alignment"])} for e in particles]
    figure = learning_figure(particles + gp, "alignment")
    (legend,) = figure.legends
    assert [t.get_text() for t in legend.get_texts()] == ["random · particles"]
    assert [to_hex(line.get_color()) for line in figure.axes[0].lines] == ["#1f77b4"]
    plt.close(figure)
    figure = learning_figure(particles + gp, "ranking")  # both drawn, in the same colours
    (legend,) = figure.legends
    assert [t.get_text() for t in legend.get_texts()] == ["random · particles", "random · gp"]
    assert [to_hex(line.get_color()) for line in figure.axes[0].lines] == ["#1f77b4",
                                                                          "#ff7f0e"]
    plt.close(figure)
    figure = learning_figure(gp, "alignment")
    assert figure.legends == [] and len(figure.axes[0].lines) == 0
    assert [t.get_text() for t in figure.axes[0].texts] == [
        "Alignment does not apply\nto these episodes"]
    plt.close(figure)


def test_compare_results_are_ignored_by_git():
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    result = subprocess.run(["git", "check-ignore", "-q", "compare-results/results.json"],
                            cwd=root)
    assert result.returncode == 0


def test_bootstrap_interval():
    values = np.array([0.0, 1.0, 2.0, 3.0])
    mean, low, high = bootstrap_mean(values)
    assert mean == 1.5 and 0.0 <= low < 1.5 < high <= 3.0
    same, lo, hi = bootstrap_mean(np.full((5, 3), 0.7))
    np.testing.assert_allclose([same, lo, hi], 0.7)


@pytest.mark.parametrize("values", [None, 0.5, [], np.empty((0, 3))])
def test_bootstrap_names_values_without_seeds(values):
    # a scalar was numpy's AxisError, an empty array the RuntimeWarning "Mean of empty slice"
    with pytest.raises(ValueError, match=r"^values: expected shape \(S, ...\) with S ≥ 1"):
        bootstrap_mean(values)


@pytest.mark.parametrize("seed, error", [(-1, ValueError), (1.5, TypeError), ("x", TypeError),
                                         (True, TypeError), (None, TypeError), ([], TypeError)])
def test_bootstrap_names_a_bad_seed(seed, error):
    # -1 was numpy's "expected non-negative integer", 1.5 "SeedSequence expects int";
    # True, None and [] drew with another seed, silently
    with pytest.raises(error, match="^seed: "):
        bootstrap_mean(np.arange(5.0), seed=seed)
    assert bootstrap_mean(np.arange(5.0), seed=np.int64(3))[1] == bootstrap_mean(
        np.arange(5.0), seed=3)[1]


@pytest.mark.parametrize("budget, error", [(None, TypeError), (2.5, TypeError),
                                           (True, TypeError), (0, ValueError),
                                           (-3, ValueError)])
def test_marks_within_names_a_bad_budget(budget, error):
    from prefgym.stats import marks_within

    with pytest.raises(error, match="^budget: expected an integer"):  # 2.5 was [2.5]
        marks_within(budget)
    assert marks_within(np.int64(25)) == [10, 20, 25]


def test_against_best_pairs_every_entry_with_the_best_baseline():
    from prefgym.stats import against_best

    areas = {"a": np.array([0.5, 0.6, 0.7]), "b": np.array([0.6, 0.6, 0.9]),
             "learned": np.array([0.7, 0.8, 0.9])}
    best, differences = against_best(areas, ["a", "b"])  # "learned" is no baseline
    assert best == "b" and differences["b"] == (0.0, 0.0, 0.0)
    mean, low, high = differences["learned"]  # differences 0.1, 0.2, 0.0
    assert mean == pytest.approx(0.1) and 0.0 <= low <= mean <= high <= 0.2 + 1e-12
    # a NaN baseline listed first was "the best" (max compares NaN as it meets it)
    best, _ = against_best({"a": np.array([np.nan, np.nan]), "b": np.array([1.0, 2.0])},
                           ["a", "b"])
    assert best == "b"
    for baselines in ([], ["c"]):  # max() of nothing; a KeyError
        with pytest.raises(ValueError, match="^baselines: expected names of values"):
            against_best(areas, baselines)


def test_paired_differences_refuse_unpaired_shapes():
    from prefgym.stats import curve_areas, paired_difference

    with pytest.raises(ValueError, match="^reference: expected the shape of values"):
        paired_difference(np.array([1.0, 2.0, 3.0]), np.array([0.0]))  # (2.0, 1.0, 3.0)
    with pytest.raises(ValueError, match="^reference: "):
        paired_difference(np.array([1.0, 2.0, 3.0]), np.array([[0.0], [1.0], [2.0]]))
    with pytest.raises(ValueError, match="^values: expected one value per seed"):
        paired_difference(np.array([]), np.array([]))
    for bad in ("x", [{"policy": "random"}], [1j, 2j]):  # numpy's messages, naming neither
        with pytest.raises(TypeError, match="^values: expected "):
            paired_difference(bad, np.zeros(1))
        with pytest.raises(TypeError, match="^reference: expected "):
            paired_difference(np.zeros(1), bad)
    with pytest.raises(ValueError, match="^seconds: a time budget"):  # an AxisError
        curve_areas(np.zeros((2, 4)), None, 180.0)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda s: s.area_under_curve(None), "^alignment: expected curves of shape"),  # IndexError
        (lambda s: s.area_under_curve([0.1, 0.2]), "^alignment: expected curves of shape"),
        (lambda s: s.area_under_curve(np.ones((3, 1))), "^alignment: expected curves"),  # 0 / 0
        (lambda s: s.area_under_curve(np.ones((2, 3, 4))), "^alignment: expected curves"),
        (lambda s: s.curve_areas(np.ones(4)), "^values: expected curves"),
        (lambda s: s.queries_to_reach([0.1, 0.9], 0.5), "^alignment: expected curves"),
        (lambda s: s.queries_to_reach(np.ones((2, 3)), None), "^level: expected a number"),
        (lambda s: s.queries_to_reach(np.ones((2, 3)), np.nan), "^level: expected a number"),
        (lambda s: s.area_under_time_curve(np.ones((2, 4)), np.ones((2, 4)), 9.0),
         r"^seconds: expected shape \(2, 3\)"),  # an IndexError
        (lambda s: s.area_under_time_curve(np.ones((2, 4)), np.ones((2, 3)), 0.0),
         "^horizon: expected a finite number > 0"),  # 0 / 0
        (lambda s: s.curve_areas(np.ones((2, 4)), np.ones((2, 3)), "9"), "^horizon: expected"),
    ],
)
def test_curve_statistics_name_a_bad_argument(call, message):
    from prefgym import stats

    with pytest.raises((TypeError, ValueError), match=message):
        call(stats)
    assert stats.area_under_curve([[0.0, 1.0]]).tolist() == [0.5]  # a list: as before
    assert stats.queries_to_reach([[0.1, 0.9, np.nan]], np.float32(0.5)).tolist() == [1.0]


def test_the_summary_table_has_the_columns_of_every_budget(tmp_path):
    import csv

    from prefgym.report import write_report

    def episode(env, budget):
        return {"env": env, "policy": "p", "belief": "particles", "seed": 0,
                "alignment": [0.5] * (budget + 1), "mean_cosine": [0.5] * (budget + 1),
                "kendall_tau": [0.5] * (budget + 1), "regret": [0.5] * (budget + 1),
                "heldout_accuracy": 0.5, "expected_bits": [0.2] * budget,
                "seconds": [1e-3] * budget, "invalid_actions": 0}

    paths = write_report(tmp_path, [episode("E", 2), episode("F", 11)], 1.0, {})
    rows = list(csv.DictReader(paths["summary.csv"].open()))
    assert [row["env"] for row in rows] == ["E", "F"]
    assert rows[0]["regret@2"] and not rows[0]["regret@11"] and rows[1]["regret@11"]
    assert all(path.exists() for path in paths.values())


def test_the_printed_table_shows_alignment_and_tau_at_the_end_of_any_budget():
    # a budget under 10 printed "-" in every alignment and τ column; 100 stopped at 30
    from prefgym.report import format_table

    def ramp(env, budget):
        curve = [i / budget for i in range(budget + 1)]
        return {**_episode(env, budget), "alignment": curve, "kendall_tau": curve[::-1]}

    def header_and_row(*episodes):
        lines = format_table(summarize(list(episodes), 1.0)).splitlines()
        return (lines[0].split(), [cell.strip() for cell in re.split(r"\s{2,}", lines[1])])

    header, row = header_and_row(ramp("E", 4))
    assert header[:7] == ["env", "policy", "seeds", "align@4", "AUC", "τ@4", "regret"]
    assert row[3] == "1.000 ± n/a" and row[5] == "0.000 ± n/a"  # align@4, τ@4 (one seed)
    header, _ = header_and_row(ramp("E", 30))
    assert header[3:8] == ["align@10", "align@30", "AUC", "τ@10", "τ@30"]  # as before
    header, row = header_and_row(ramp("E", 100))
    assert header[3:6] == ["align@10", "align@30", "align@100"] and row[5] == "1.000 ± n/a"
    header, _ = header_and_row(ramp("E", 2), ramp("F", 11))
    assert header[3:7] == ["align@2", "align@10", "align@11", "AUC"]


def _episode(env, budget, policy="p", asked=None):
    """A record as compare writes it; ``asked``: the queries a timed env got through."""
    record = {"env": env, "policy": policy, "belief": "particles", "seed": 0,
              "alignment": [0.5] * (budget + 1), "mean_cosine": [0.5] * (budget + 1),
              "kendall_tau": [0.5] * (budget + 1), "regret": [0.5] * (budget + 1),
              "heldout_accuracy": 0.5, "expected_bits": [0.2] * budget,
              "seconds": [1e-3] * budget, "invalid_actions": 0}
    if asked is not None:
        record["expected_bits"] = [0.3] * asked + [0.0] * (budget - asked)
        record["seconds"] = [2e-3] * asked + [0.0] * (budget - asked)
        record["person_seconds"] = [6.0 * (i + 1) for i in range(asked)] + [None] * (
            budget - asked)
        record["time_budget"] = 6.0 * asked
    return record


def test_each_env_pairs_its_policies_with_its_own_first_policy():
    # a folder of two runs, E with a and b, then F with c and b: the report lists c, b,
    # then a, and E — which has no c — was left out
    def final(env, policy, seed, tau):
        record = {**_episode(env, 2, policy), "seed": seed}
        return {**record, "kendall_tau": [0.0, 0.0, tau]}

    episodes = [final("F", "c", s, 0.1) for s in (0, 1)] + [
        final("F", "b", s, 0.4) for s in (0, 1)] + [
        final("E", "a", s, 0.5) for s in (0, 1)] + [final("E", "b", 0, 0.2),
                                                     final("E", "b", 1, 0.4)]
    rows = {(r["env"], r["policy"]): r for r in paired_differences(episodes)}
    assert set(rows) == {("F", "b"), ("E", "a")}
    assert rows["F", "b"]["against"] == "c · particles"
    assert rows["F", "b"]["tau_difference"] == pytest.approx(0.3)
    assert rows["E", "a"]["against"] == "b · particles"
    assert rows["E", "a"]["tau_difference"] == pytest.approx(0.2)


def test_bits_and_time_per_query_count_only_the_queries_asked():
    # a time budget ended the episode after 25 of 60: the other 35 places hold 0
    row = summarize([_episode("E", 60, asked=25)], 1.0)[0]
    assert row["bits_per_query"] == pytest.approx(0.3) and row["ms_per_query"] == pytest.approx(2)


def test_one_seed_has_no_interval(tmp_path):
    # a zero-width "95 % interval" around one person's difference read as significant
    from prefgym.report import format_interval, format_paired, paired_differences, write_report

    one, other = _episode("E", 3, policy="a"), _episode("E", 3, policy="b")
    other["kendall_tau"] = [0.1] * 4
    mean, low, high = bootstrap_mean(np.array([0.4]))
    assert mean == 0.4 and np.isnan(low) and np.isnan(high)
    row = summarize([one], 1.0)[0]
    assert row["auc_low"] is None and format_interval(row, "auc") == "0.500 ± n/a"
    paired = paired_differences([one, other])
    assert paired[0]["low"] is None and "n/a (one seed)" in format_paired(paired)
    paths = write_report(tmp_path, [one, other], 1.0, {})
    assert all(path.exists() for path in paths.values())


def test_a_report_of_many_curves_and_of_none(tmp_path):
    from prefgym.report import write_report

    many = [_episode("E", 2, policy=f"mutual_information_{i}") for i in range(105)]  # > 100 colours
    with warnings.catch_warnings():  # the legends squeezed the panels out (and ran wide)
        warnings.simplefilter("error", UserWarning)  # ("constrained_layout not applied")
        paths = write_report(tmp_path, many, 1.0, {})
    assert all(path.exists() for path in paths.values())
    with pytest.raises(ValueError, match="episodes: no episode"):
        write_report(tmp_path / "empty", [], 1.0, {})


def test_results_json_is_plain_json(tmp_path, tiny):
    from prefgym.report import write_report

    paths = write_report(tmp_path, tiny, 1.0, {"config": TINY.as_dict(),
                                                   "config_key": TINY.key()})
    data = json.loads(paths["results.json"].read_text())
    assert data["config_key"] == TINY.key() and data["config"]["seeds"] == 2
    assert "numpy" in data["versions"] and len(data["episodes"]) == 8
    assert {row["policy"] for row in data["summary"]} == {"mutual_information", "random"}



@pytest.mark.parametrize("line", ["[1, 2]", '{"env": "prefgym/Synthetic-v0"}', "not json"])
def test_a_line_that_is_not_an_episode_is_refused_naming_the_file(tmp_path, line):
    compare(SMALL, tmp_path, progress=False)
    journal = tmp_path / EPISODES_FILE
    text = journal.read_text()
    journal.write_text(text.splitlines(keepends=True)[0] + line + "\n" + "".join(
        text.splitlines(keepends=True)[1:]))
    before = journal.read_bytes()
    with pytest.raises(ValueError, match=f"out: '{journal}' line 2 is not an episode record"):
        compare(SMALL, tmp_path, progress=False)
    assert journal.read_bytes() == before  # nothing was repaired away


def test_episodes_of_another_configuration_are_not_dropped(tmp_path):
    compare(SMALL, tmp_path, progress=False)
    (tmp_path / "config.json").unlink()  # say a user deleted it, then ran something else
    before = (tmp_path / EPISODES_FILE).read_bytes()
    other = CompareConfig(envs=SMALL.envs, policies=SMALL.policies, seeds=2, budget=3,
                          num_candidates=50)
    with pytest.raises(ValueError, match="line 1 holds an episode of a different configuration"):
        compare(other, tmp_path, progress=False)
    assert (tmp_path / EPISODES_FILE).read_bytes() == before


@pytest.mark.parametrize("content", ["", '{"key": "abc', "[]"])
def test_an_unreadable_config_file_is_one_clear_error(tmp_path, content):
    (tmp_path / "config.json").write_text(content)
    with pytest.raises(ValueError, match=f"out: '{tmp_path / 'config.json'}' cannot be read"):
        compare(SMALL, tmp_path, progress=False)
    result = run_cli("--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds", "1",
                     "--budget", "2", "--out", str(tmp_path), "--quiet")
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and "config.json" in lines[0]


def test_a_torn_last_line_is_repaired_atomically(tmp_path):
    compare(SMALL, tmp_path, progress=False)
    journal = tmp_path / EPISODES_FILE
    complete = journal.read_text()
    journal.write_text(complete + '{"env": "prefgym/Synth')
    compare(SMALL, tmp_path, progress=False)
    assert journal.read_text() == complete
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_FILE, "config.json",
                                                          EPISODES_FILE]


def test_one_process_at_a_time_writes_a_results_folder(tmp_path):
    # two runs of other settings into one folder both appended episodes: no resume could
    # read the journal after that
    from prefgym.benchmark import EpisodeStore

    out = tmp_path / "run"
    other = dataclasses.replace(SMALL, budget=3)
    with EpisodeStore(out, SMALL):
        with pytest.raises(ValueError, match="^out: another prefgym compare is writing into"):
            EpisodeStore(out, other)
        result = run_process("--env", "prefgym/Synthetic-v0", "--policies", "random",
                             "--seeds", "1", "--budget", "2", "--out", str(out), "--quiet")
        assert result.returncode == 2 and result.stderr.splitlines() == [
            f"prefgym: error: --out: another prefgym compare is writing into '{out}'; wait "
            "for it to finish (then run this again to add to its episodes), or use another "
            "--out"]
        assert not (out / EPISODES_FILE).exists()
    assert len(compare(SMALL, out)) == 2  # the folder is free again
    with pytest.raises(ValueError, match=r"^out: .* holds results of a different configuration"):
        EpisodeStore(out, other)
    EpisodeStore(out, SMALL).close()  # a refused store let the lock go


def test_the_folder_stays_locked_while_the_report_is_written(tmp_path, monkeypatch):
    # compare() let the lock go when it returned, before the command wrote the report: a
    # second compare could add episodes to the folder in between
    from prefgym import cli, report

    out = tmp_path / "run"
    second = []

    def write_report(*args, **kwargs):  # the real report, after a second compare's attempt
        try:
            second.append(len(compare(SMALL, out, progress=False)))
        except ValueError as error:
            second.append(str(error))
        return real(*args, **kwargs)

    real = report.write_report
    monkeypatch.setattr(report, "write_report", write_report)
    assert cli.main(["compare", "--env", *SMALL.envs, "--policies", *SMALL.policies,
                     "--seeds", "2", "--budget", "2", "--num-candidates", "50", "--out",
                     str(out), "--quiet"]) == 0
    assert second == [f"out: another prefgym compare is writing into '{out}'; wait for it "
                      "to finish (then run this again to add to its episodes), or use "
                      "another --out"]
    assert len(load_results(out / "results.json")["episodes"]) == 2
    assert len(compare(SMALL, out, progress=False)) == 2  # free once the report is written


def test_on_finish_sees_the_whole_folder_under_its_lock(tmp_path):
    # what prefgym compare's report is written from: every episode of the folder (also those
    # of seeds this run did not ask for), in config's order, while a second compare into
    # it is still refused
    out = tmp_path / "run"
    more = CompareConfig(envs=SMALL.envs, policies=SMALL.policies, seeds=3, budget=SMALL.budget,
                         num_candidates=SMALL.num_candidates)
    compare(more, out, progress=False)
    seen = []

    def finish(episodes):
        seen.append([(e["policy"], e["seed"]) for e in episodes])
        with pytest.raises(ValueError, match="^out: another prefgym compare is writing into"):
            compare(SMALL, out, progress=False)

    ran = compare(SMALL, out, progress=False, on_finish=finish)
    assert seen == [[("random", 0), ("random", 1), ("random", 2)]]
    assert [e["seed"] for e in ran] == [0, 1]
    with pytest.raises(TypeError, match="^on_finish: expected a callable or None"):
        compare(SMALL, out, progress=False, on_finish=1)


def test_an_episode_the_disk_refuses_leaves_no_fragment_for_the_resume(tmp_path):
    # A full disk in the middle of a line (here a file-size limit): the journal was cut back,
    # but the rest of the line, still in the handle's buffer, was written at the close, as a
    # line of its own that every resume refused ("line N is not an episode record").
    import resource

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (3000, resource.RLIM_INFINITY))

    config = dataclasses.replace(SMALL, seeds=10)
    code = ("import json, sys; from prefgym.benchmark import CompareConfig, compare; "
            "compare(CompareConfig.from_dict(json.loads(sys.argv[1])), sys.argv[2], "
            "progress=False)")
    stopped = subprocess.run([sys.executable, "-c", code, json.dumps(config.as_dict()),
                              str(tmp_path)], preexec_fn=small_files, capture_output=True,
                             text=True, timeout=600)
    assert stopped.returncode != 0 and "File too large" in stopped.stderr, stopped.stderr
    journal = tmp_path / EPISODES_FILE
    kept = journal.read_text()
    assert kept.endswith("\n") and 0 < len(kept.splitlines()) < 10
    assert all(json.loads(line)["seed"] == seed for seed, line in enumerate(kept.splitlines()))
    episodes = compare(config, tmp_path, progress=False)
    assert [e["seed"] for e in episodes] == list(range(10))
    assert journal.read_text().startswith(kept) and len(journal.read_text().splitlines()) == 10


def test_a_full_disk_is_one_line_and_the_rerun_resumes(tmp_path, disk_room, capsys):
    # an OSError traceback, at config.json, at an episode and at the report
    from prefgym import cli

    out = tmp_path / "run"
    args = ["compare", "--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds", "2",
            "--budget", "2", "--num-candidates", "50", "--workers", "1", "--out", str(out),
            "--quiet"]
    for budget, message in [
            (0, f"cannot write into '{out}' (No space left on device)"),
            (3, f"cannot save an episode in '{out / EPISODES_FILE}' (No space left on device); "
                "the episodes before it are saved: once it can be written, run the same "
                "command again to resume"),  # config.json, its folder and one episode
            (1, f"cannot write the report into '{out}' (No space left on device); every "
                "episode is saved: once it can be written, run the same command again to "
                "write it")]:  # the second episode
        disk_room[0] = budget
        assert cli.main(args) == 2
        assert capsys.readouterr().err.splitlines() == [f"prefgym: error: --out: {message}"]
    assert len((out / EPISODES_FILE).read_text().splitlines()) == 2
    assert not (out / "results.json").exists()
    disk_room[0] = None
    assert cli.main(args) == 0
    assert len(load_results(out / "results.json")["episodes"]) == 2


def test_numpy_integers_are_taken_as_the_ints_they_are(tmp_path):
    config = CompareConfig(envs=SMALL.envs, policies=SMALL.policies, seeds=np.int64(2),
                           budget=np.int32(2), num_candidates=np.int64(50),
                           first_seed=np.int64(0))
    assert config.key() == SMALL.key() and type(config.seeds) is int
    episodes = compare(config, tmp_path, progress=False)
    assert [e["seed"] for e in episodes] == [0, 1]
    assert json.loads((tmp_path / "config.json").read_text())["key"] == SMALL.key()


@pytest.mark.parametrize("field", ["envs", "policies", "beliefs"])
def test_one_name_as_a_str_is_refused_naming_the_field(field):
    # a str was a tuple of its letters: "envs: 'e', 't', 'y' given twice", "policy: unknown
    # value 'r'", "belief: unknown value 'g'"
    value = {"envs": "prefgym/Synthetic-v0", "policies": "random", "beliefs": "gp"}[field]
    config = dataclasses.replace(SMALL, **{field: value})
    with pytest.raises(TypeError, match=f"^{field}: expected a tuple of names, got the str "
                                        f"'{value}'"):
        config.validate()


def test_more_seeds_than_an_evaluation_holds_are_refused_before_any_decision(monkeypatch):
    # passed validate: the task list of 10³⁰ seeds (or --seeds 2147483647) then filled the
    # memory after every policy's trial decision
    import prefgym.policies

    monkeypatch.setattr(prefgym.policies, "make", lambda *a, **k: pytest.fail("work done"))
    for count in (10**30, 100_001):
        with pytest.raises(ValueError, match=rf"^seeds: expected an integer ≤ 100,000, got "
                                             rf"{count:,}$"):
            dataclasses.replace(SMALL, seeds=count).validate()


def test_env_options_the_config_sets_itself_are_refused():
    # they won over the fields: episodes labelled 'particles' with a budget of 2 were
    # played by a GP belief over 4 queries
    config = dataclasses.replace(SMALL, env_options={"pool_size": 20, "belief": "gp",
                                                     "budget": 4})
    with pytest.raises(ValueError, match=r"^env_options: belief, budget are set by the "
                                         r"config's beliefs, budget; give them there"):
        config.validate()


@pytest.mark.parametrize(("options", "message"), [
    (None, "expected a dict of env options, got NoneType"),
    ([("pool_size", 20)], "expected a dict of env options, got list"),
    ({1: 20}, "expected option names (str), got 1"),
    ({"pool_size": 20, "beta": {0.1}}, "expected JSON values"),
])
def test_env_options_that_cannot_be_written_are_refused_before_any_decision(
        monkeypatch, options, message):
    # None was "'NoneType' object is not iterable", a set "Object of type set is not JSON
    # serializable" from config.json, after every policy's trial decision
    import prefgym.policies

    monkeypatch.setattr(prefgym.policies, "make", lambda *a, **k: pytest.fail("work done"))
    config = dataclasses.replace(SMALL, env_options=options)
    with pytest.raises(TypeError, match=f"^env_options: {re.escape(message)}"):
        config.validate()


def test_numpy_env_options_are_the_numbers_they_are(tmp_path):
    # np.int64(20) passed validate, then config.json refused it ("Object of type int64 is
    # not JSON serializable")
    given = {"pool_size": np.int64(20)}
    config = dataclasses.replace(SMALL, env_options=given)
    assert config.env_options == {"pool_size": 20}
    assert type(config.env_options["pool_size"]) is int
    assert config.key() == dataclasses.replace(SMALL, env_options={"pool_size": 20}).key()
    given["pool_size"] = 30  # the config holds a copy
    episodes = compare(config, tmp_path / "out", progress=False)
    assert [(e["seed"], len(e["alignment"])) for e in episodes] == [(0, 3), (1, 3)]
    stored = json.loads((tmp_path / "out" / "config.json").read_text())
    assert stored["settings"]["env_options"] == {"pool_size": 20}


def test_out_must_be_a_folder_that_can_be_made(tmp_path):
    file = tmp_path / "file"
    file.write_text("keep me")
    with pytest.raises(ValueError, match="out: .* is a file, not a folder"):
        compare(SMALL, file, progress=False)
    assert file.read_text() == "keep me"
    with pytest.raises(ValueError, match="out: cannot create"):
        compare(SMALL, file / "below", progress=False)


def test_atomic_replacement_keeps_the_old_file_on_failure(tmp_path):
    from prefgym._files import replaced_atomically, write_text_atomically

    target = tmp_path / "results.json"
    write_text_atomically(target, "old")
    with pytest.raises(RuntimeError), replaced_atomically(target) as temporary:
        temporary.write_text("half of the new")
        raise RuntimeError("crash while writing")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]
    write_text_atomically(target, "new")
    assert target.read_text() == "new"


def test_a_ray_address_with_no_cluster_is_one_line(tmp_path):
    pytest.importorskip("ray")
    result = run_process("--env", "prefgym/Synthetic-v0", "--policies", "random", "--seeds",
                         "1", "--budget", "2", "--pool-size", "20", "--backend", "ray",
                         "--ray-address", "auto", "--quiet", "--out",
                         str(tmp_path / "x"))  # traceback
    assert "--ray-address: cannot join a Ray cluster at 'auto'" in _one_error_line(result)


def test_load_results_names_a_file_that_is_not_json(tmp_path):
    (tmp_path / "results.json").write_text("not json")
    with pytest.raises(ValueError, match="^path: .* is not a results.json"):
        load_results(tmp_path / "results.json")


def test_load_results_names_a_folder_a_figure_or_another_json(tmp_path):
    # the --out folder was IsADirectoryError, alignment.png a UnicodeDecodeError and
    # config.json came back as if it were results
    from prefgym.report import write_report

    compare(SMALL, tmp_path, progress=False, on_finish=lambda episodes: write_report(
        tmp_path, episodes, 1.0, {"config": SMALL.as_dict()}))
    with pytest.raises(ValueError, match=rf"^path: '{tmp_path}' is a folder; expected the "
                                         rf"results.json in it \('{tmp_path}/results.json'\)$"):
        load_results(tmp_path)
    with pytest.raises(ValueError, match=r"^path: .*alignment.png' is not a results.json "
                                         r"\(not text\)$"):
        load_results(tmp_path / "alignment.png")
    with pytest.raises(ValueError, match=r"^path: .*config.json' is not a results.json \(no "
                                         r"summary and episodes"):
        load_results(tmp_path / "config.json")
    assert len(load_results(tmp_path / "results.json")["episodes"]) == 2


@pytest.mark.parametrize("on_episode", ["print", 5, [print]])
def test_compare_refuses_an_on_episode_that_is_not_callable_before_any_episode(tmp_path,
                                                                                on_episode):
    # it was "'str' object is not callable", raised after the first episode was stored
    out = tmp_path / "run"
    with pytest.raises(TypeError, match=r"^on_episode: expected a callable or None"):
        compare(SMALL, out, progress=False, on_episode=on_episode)
    assert not out.exists()


@pytest.mark.parametrize("config", [None, "random", {"envs": ["prefgym/Synthetic-v0"]}])
def test_a_config_that_is_not_a_compare_config_is_refused_before_the_folder_is_made(tmp_path,
                                                                                   config):
    # it was "'NoneType' object has no attribute 'key'", after out was created
    from prefgym.benchmark import EpisodeStore

    out = tmp_path / "run"
    for call in (lambda: compare(config, out), lambda: EpisodeStore(out, config)):
        with pytest.raises(TypeError, match=r"^config: expected a CompareConfig"):
            call()
        assert not out.exists()


@pytest.mark.parametrize("figure_name", ["tau", None, 0])
def test_learning_figure_names_an_unknown_figure(figure_name):
    # it was a bare KeyError: 'tau'
    from prefgym.report import learning_figure

    with pytest.raises(ValueError, match=r"^figure_name: unknown value .*alignment, ranking"):
        learning_figure(compare(SMALL, progress=False), figure_name)


def test_learning_figure_of_no_episodes_says_so():
    # it was "ZeroDivisionError: integer division or modulo by zero"
    from prefgym.report import learning_figure

    with pytest.raises(ValueError, match=r"^episodes: no episode to draw"):
        learning_figure([])


def _write_report(out_dir):
    from prefgym.report import write_report

    write_report(out_dir, compare(SMALL, progress=False), 1.0, {})


def _episode_store(out):
    from prefgym.benchmark import EpisodeStore

    EpisodeStore(out, SMALL)


@pytest.mark.parametrize("bad", [None, 3, ["results.json"]])
@pytest.mark.parametrize("call, name", [(load_results, "path"), (_episode_store, "out"),
                                        (_write_report, "out_dir")],
                         ids=["load_results", "EpisodeStore", "write_report"])
def test_a_path_argument_that_is_not_a_path_is_named(call, name, bad):
    # it was Path()'s "expected str, bytes or os.PathLike object, not NoneType"
    with pytest.raises(TypeError, match=rf"^{name}: expected a file path"):
        call(bad)
