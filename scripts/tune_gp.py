"""Tune the defaults of the ``"gp"`` belief against the linear (particles) belief.

Every run is ``prefgym.evaluate`` with MI (greedy, 1000 random candidates; ``--policy`` for
another), 30 queries, one
episode per seed, so the GP and the particles belief meet the same person and the same
answer noise per seed (paired). A setting overrides what
:func:`prefgym.belief_factory.make_belief` passes to ``GaussianProcessBelief`` for
``belief="gp"`` (the env takes no belief options, so the script wraps the env's
``make_belief``): ``frac`` × the pool's median distance as ℓ, ``out`` × linear_spread² as
σ², ``lin`` × 1/d as the linear kernel's variance, ``fit`` for fit_hyperparameters.
``f0.5_o1_l0`` is the ``"gp"`` person's own prior (the GP it is drawn from, scaled as it is).

Seeds ≥ 100 are tuning seeds (0–19 are held out). Example::

    python scripts/tune_gp.py --settings f0.5_o1_l1 f0.5_o1_l1_fit --people gp linear
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import prefgym as pg
import prefgym.envs.query_env as query_env
from prefgym.belief_factory import make_belief
from prefgym.kernels import median_lengthscale
from prefgym.people import linear_spread
from prefgym.policies import make
from prefgym.stats import paired_difference

CASES = {  # person: (env id, env options)
    "gp": ("prefgym/Synthetic-v0", {"pool_size": 1000}),
    "linear": ("prefgym/Synthetic-v0", {"pool_size": 1000}),
    "driver_speed_band": ("prefgym/Driver-v0", {}),
    "mountaincar_height": ("prefgym/MountainCar-v0", {}),
}


def parse_setting(name: str) -> dict:
    """``f<frac>_o<out>_l<lin>[_fit]``, e.g. ``f0.5_o1_l1_fit``; ValueError for another name."""
    keys = {"f": "frac", "o": "out", "l": "lin"}
    parts = name.split("_")
    fit = parts[-1] == "fit"
    try:
        setting = {keys[part[:1]]: float(part[1:]) for part in parts[:len(parts) - fit]}
    except (KeyError, ValueError):  # was a KeyError or float()'s error after the linear runs
        setting = {}
    if len(parts) - fit != len(keys) or sorted(setting) != sorted(keys.values()):
        raise ValueError(f"--settings: expected f<frac>_o<out>_l<lin>[_fit], e.g. "
                         f"f0.5_o1_l1_fit, got {name!r}")
    return {"fit": fit, **setting}


def gp_options(setting: dict, pool) -> dict:
    return {"lengthscale": setting["frac"] * median_lengthscale(pool.features),
            "outputscale": setting["out"] * linear_spread(pool.features) ** 2,
            "linear_variance": setting["lin"] / pool.dim,
            "fit_hyperparameters": setting["fit"]}


def run(person: str, belief: str, seeds, setting: dict | None,
        policy_name: str = "mutual_information") -> np.ndarray:
    env_id, options = CASES[person]

    def patched(name, pool, *args, **kwargs):
        if name == "gp" and setting is not None:
            kwargs = {**kwargs, **gp_options(setting, pool)}
        return make_belief(name, pool, *args, **kwargs)

    query_env.make_belief = patched
    try:
        policy = make(policy_name, "greedy", num_candidates=1000)
        result = pg.evaluate(policy, env_id, seeds=seeds, person=person, belief=belief,
                             budget=30, **options)
    finally:
        query_env.make_belief = make_belief
    return result.kendall_tau[:, -1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--settings", nargs="+", default=["f0.5_o1_l1", "f0.5_o1_l1_fit"])
    parser.add_argument("--people", nargs="+", default=["gp", "linear"], choices=list(CASES))
    parser.add_argument("--seeds", type=int, nargs=2, default=(100, 120),
                        metavar=("FIRST", "STOP"), help="seeds range(FIRST, STOP); ≥ 100")
    parser.add_argument("--policy", default="mutual_information",
                        help="the query policy of every run (a prefgym.policies.make name)")
    parser.add_argument("--json", help="append each row as a JSON line to this file")
    args = parser.parse_args()
    seeds = range(*args.seeds)
    if not seeds:  # min() of the empty range was a traceback
        parser.error(f"--seeds: expected FIRST < STOP, got {args.seeds[0]} {args.seeds[1]}")
    if min(seeds) < 20:
        parser.error("seeds 0–19 are the held-out evaluation seeds; tune on seeds ≥ 100")
    try:
        settings = {name: parse_setting(name) for name in args.settings}
    except ValueError as error:
        parser.error(str(error))
    print(f"{'setting':<22} {'person':<20} {'tau linear':>10} {'tau gp':>8} "
          f"{'gp − linear [95% CI]':>28} {'s':>6}", flush=True)
    for person in args.people:
        linear = run(person, "particles", seeds, None, args.policy)
        for name, setting in settings.items():
            start = time.time()
            gp = run(person, "gp", seeds, setting, args.policy)
            mean, low, high = paired_difference(gp, linear)
            print(f"{name:<22} {person:<20} {linear.mean():>10.3f} {gp.mean():>8.3f} "
                  f"{mean:>+10.3f} [{low:+.3f}, {high:+.3f}] {time.time() - start:>6.0f}",
                  flush=True)
            if args.json:
                with open(args.json, "a") as out:
                    out.write(json.dumps({"setting": name, "person": person,
                                          "policy": args.policy,
                                          "seeds": list(seeds), "linear": linear.tolist(),
                                          "gp": gp.tolist()}) + "\n")


if __name__ == "__main__":
    main()
