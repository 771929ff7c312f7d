"""What the native vector env's speed is made of: env steps per second of
``gym.make_vec("prefgym/Synthetic-v0", num_envs=E, vectorization_mode="vector_entry_point",
num_candidates=64)`` with the particle moves and the ranking measures switched off in turn.

The moves are switched off by setting ``prefgym.belief_stack.MOVE_STEPS`` to 0 in this
process (resampling still happens, the particles are not moved after it: a different,
worse belief — a measurement, not an option); the ranking measures with the env's own
``measure_ranking=False``. Random legal actions after a one-episode warm-up, as
``prefgym bench speed``'s vector record.

    python scripts/vector_env_floor.py --envs 16 --steps 6400
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import prefgym  # noqa: F401  (registers the ids)
import prefgym.belief_stack as belief_stack
from prefgym import limit_threads
from prefgym._argtypes import at_least
from prefgym.bench import vector_steps_per_second


def steps_per_second(num_envs: int, num_steps: int, moves: int, ranking: bool) -> float:
    """Steps per CPU second of this process (less disturbed by a shared machine)."""
    belief_stack.MOVE_STEPS = moves
    envs = gym.make_vec("prefgym/Synthetic-v0", num_envs=num_envs,
                        vectorization_mode="vector_entry_point", num_candidates=64,
                        measure_ranking=ranking)
    _, per_cpu_second = vector_steps_per_second(envs, num_steps)
    envs.close()
    return per_cpu_second


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=at_least(1), default=16)
    parser.add_argument("--steps", type=at_least(1), default=6400)
    args = parser.parse_args()
    limit_threads()
    default_moves = belief_stack.MOVE_STEPS
    for label, moves, ranking in (("as registered", default_moves, True),
                                  ("without the moves", 0, True),
                                  ("without τ, regret, held-out", default_moves, False),
                                  ("without both", 0, False)):
        rate = steps_per_second(args.envs, args.steps, moves, ranking)
        print(f"E = {args.envs:<3} {label:<30} {rate:>8,.0f} steps/s "
              f"({1e6 / rate:.0f} µs per env step)", flush=True)


if __name__ == "__main__":
    main()
