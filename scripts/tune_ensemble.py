"""Tune :class:`prefgym.ensemble_belief.EnsembleBelief` under mutual-information queries.

For every setting (ensemble options) and person it runs the env loop (``pg.evaluate``)
with the ensemble and with the linear particle belief on the same seeds — paired: the
env's per-episode streams give both the same person, pool and answer noise — and prints
mean Kendall τ after ``--budget`` queries of each, their paired difference with its 95 %
bootstrap interval (:func:`prefgym.stats.paired_difference`), and, with ``--random``, the
ensemble's MI − random-queries difference. ``--timing`` adds the CPU time
(``time.process_time``) of one update at 30 answers for each setting.

Settings that are not env options (hidden, prior_scale, ...) reach the belief through a
script-local override of the ``"ensemble"`` entry of the belief factory; nothing in the
library changes. Use seeds ≥ 100 for tuning: 0–19 are the held-out evaluation seeds.

Example::

    python scripts/tune_ensemble.py --people gp --seeds 100-119 \\
        --setting default --setting "M=32" --setting "M=32,prior_scale=2" --random --timing
"""

from __future__ import annotations

import argparse
import inspect
import time
from typing import Any

import numpy as np

import prefgym as pg
import prefgym.belief_factory as factory
from prefgym._argtypes import at_least
from prefgym.ensemble_belief import EnsembleBelief
from prefgym.policies import make
from prefgym.queries import Query, make_query_type
from prefgym.stats import paired_difference

ENVS = {  # person -> (env id, env options)
    "gp": ("prefgym/Synthetic-v0", {"pool_size": 1000}),
    "linear": ("prefgym/Synthetic-v0", {"pool_size": 1000}),
    "driver_speed_band": ("prefgym/Driver-v0", {}),
    "mountaincar_height": ("prefgym/MountainCar-v0", {}),
}
_KEYS = {"M": "num_samples", "H": "hidden", "s": "prior_scale", "wd": "weight_decay",
         "steps": "train_steps", "lr": "learning_rate"}
_TYPES = {"num_samples": int, "hidden": int, "train_steps": int}


_OPTIONS = [name for name in inspect.signature(EnsembleBelief).parameters
            if name not in ("dim", "rng")]


def parse_setting(text: str) -> dict[str, Any]:
    """``"M=32,prior_scale=2"`` → ``{"num_samples": 32, "prior_scale": 2.0}``; "default" → {};
    ValueError for an unknown key or a value of the wrong kind."""
    options: dict[str, Any] = {}
    if text.strip() in ("", "default"):
        return options
    for item in text.split(","):
        key, equals, value = (part.strip() for part in item.partition("="))
        key = _KEYS.get(key, key)
        if not equals or key not in _OPTIONS:
            raise ValueError(f"expected KEY=VALUE items, KEY one of "
                             f"{', '.join([*_KEYS, *_OPTIONS])}; got {item.strip()!r}")
        try:
            options[key] = _TYPES.get(key, float)(value)
        except ValueError:
            kind = "an integer" if key in _TYPES else "a number"
            raise ValueError(f"{key}: expected {kind}, got {value!r}") from None
    return options


def seed_list(text: str) -> list[int]:
    """``"100-119"`` or ``"100,105,107"``."""
    try:
        if "-" in text:
            first, last = text.split("-")
            seeds = list(range(int(first), int(last) + 1))
        else:
            seeds = [int(part) for part in text.split(",")]
    except ValueError:
        seeds = []
    if not seeds:  # FIRST > LAST was an IndexError after the linear runs
        raise argparse.ArgumentTypeError(
            f"expected FIRST-LAST (FIRST ≤ LAST) or seeds separated by commas, got {text!r}")
    return seeds


def _use_options(options: dict[str, Any]) -> None:
    """Make the belief factory's ``"ensemble"`` build ``EnsembleBelief`` with ``options``
    (``num_samples`` among them overrides the env's M)."""
    options = dict(options)
    count = options.pop("num_samples", None)

    def build(pool, num_samples, **kwargs):
        return EnsembleBelief(pool.dim, count or num_samples, **{**kwargs, **options})

    factory._FACTORIES["ensemble"] = build


def final_tau(policy_name: str, person: str, belief: str, seeds: list[int], budget: int,
              candidates: int) -> tuple[np.ndarray, float]:
    """τ after ``budget`` queries per seed and the wall seconds the run took."""
    env, env_options = ENVS[person]
    policy = make(policy_name, "greedy", num_candidates=candidates)
    start = time.perf_counter()
    result = pg.evaluate(policy, env, seeds=seeds, person=person, belief=belief,
                         budget=budget, **env_options)
    return result.kendall_tau[:, -1], time.perf_counter() - start


def update_cost(options: dict[str, Any], answers: int = 30, repeats: int = 3,
                dim: int = 4) -> float:
    """Median CPU seconds (process_time) of the ``answers``-th update, random pairs of
    standard-normal features in ``dim``."""
    options = dict(options)
    count = options.pop("num_samples", factory.DEFAULT_NUM_SAMPLES["ensemble"])
    kind = make_query_type("preference", 2)
    times = []
    for repeat in range(repeats):
        rng = np.random.default_rng(repeat)
        belief = EnsembleBelief(dim, count, rng=rng, **options)
        for step in range(answers):
            query = Query(kind, rng.standard_normal((2, dim)))
            answer = int(rng.integers(2))
            if step == answers - 1:
                start = time.process_time()
            belief.update(query, answer)
        times.append(time.process_time() - start)
    return float(np.median(times))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--people", nargs="+", default=["gp"], choices=list(ENVS))
    parser.add_argument("--seeds", type=seed_list, default=seed_list("100-119"))
    parser.add_argument("--setting", action="append", default=None,
                        help="ensemble options, e.g. 'M=32,hidden=16,prior_scale=2' "
                             "(keys: M H s wd steps lr or the constructor's names); repeat")
    parser.add_argument("--budget", type=at_least(1), default=30)
    parser.add_argument("--candidates", type=at_least(1), default=1000)
    parser.add_argument("--random", action="store_true",
                        help="also run the ensemble with random queries (MI − random)")
    parser.add_argument("--timing", action="store_true",
                        help="CPU time of an update at 30 answers per setting")
    args = parser.parse_args(argv)
    try:  # a bad one was a traceback after the linear runs
        settings = [(text, parse_setting(text)) for text in args.setting or ["default"]]
    except ValueError as error:
        parser.error(f"--setting: {error}")
    if any(seed < 100 for seed in args.seeds):
        print("warning: seeds < 100 include the held-out evaluation seeds 0–19")
    original = factory._FACTORIES["ensemble"]
    header = (f"{'setting':<34} {'person':<19} {'tau lin':>7} {'tau ens':>7} "
              f"{'ens-lin [95% CI]':>24}")
    if args.random:
        header += f" {'tau rnd':>7} {'MI-rnd [95% CI]':>24}"
    if args.timing:
        header += f" {'upd ms':>6}"
    print(f"seeds {args.seeds[0]}..{args.seeds[-1]} ({len(args.seeds)}), budget {args.budget}, "
          f"MI over {args.candidates} random candidates")
    print(header, flush=True)
    for person in args.people:
        linear, _ = final_tau("mutual_information", person, "particles", args.seeds,
                              args.budget, args.candidates)
        for setting, options in settings:
            _use_options(options)
            try:
                ensemble, seconds = final_tau("mutual_information", person, "ensemble",
                                              args.seeds, args.budget, args.candidates)
                diff = paired_difference(ensemble, linear)
                line = (f"{setting:<34} {person:<19} {linear.mean():7.3f} {ensemble.mean():7.3f} "
                        f"{diff[0]:+7.3f} [{diff[1]:+.3f}, {diff[2]:+.3f}]")
                if args.random:
                    rand, _ = final_tau("random", person, "ensemble", args.seeds,
                                        args.budget, args.candidates)
                    gain = paired_difference(ensemble, rand)
                    line += (f" {rand.mean():7.3f} {gain[0]:+7.3f} "
                             f"[{gain[1]:+.3f}, {gain[2]:+.3f}]")
                if args.timing:
                    line += f" {1000 * update_cost(options):6.1f}"
            finally:
                factory._FACTORIES["ensemble"] = original
            print(line + f"   ({seconds:.0f}s)", flush=True)


if __name__ == "__main__":
    main()
