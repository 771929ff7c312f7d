"""How much room the learned-policy settings leave above their best baseline.

Probes that know more than a real policy can, run on the same test seeds, pools, people
and candidate lists as the baselines (paired by seed, as in ``prefgym learned report``):

- **batches** (Synthetic, b = 5 or ``--batch-size``, C = 64): a batch policy cannot use
  the answers inside its own batch, so 30 questions asked one at a time (mutual
  information, b = 1) are about the most it could reach, as far as greedy MI is close to
  the best adaptive policy (as it is for linear Bradley–Terry answers and entropy).
- **tiring** (TiringTeacher, C = 64): mutual information among the candidates the
  teacher will answer, computed from the person's true weights — the most that predicting
  skips can add to MI — and the same from the belief's mean direction, which any policy
  could compute.

    python scripts/headroom.py --seeds 100

prints each policy's AUC (area under the alignment curve over the 30 queries) and its
paired difference to the setting's best baseline, mean and 95 % bootstrap interval.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import prefgym as pg  # registers the ids
from prefgym.acquisition import CandidateBlock, mutual_information
from prefgym.beliefs import mean_directions
from prefgym.evaluation import episode_auc
from prefgym.learned_report import TEST_SEED
from prefgym.policies import make
from prefgym.stats import paired_difference

OPTIONS = {"resample_pool": True, "reward": "alignment", "num_candidates": 64,
           "action_mode": "candidates"}


def _candidate_log_probs(env) -> tuple[np.ndarray, np.ndarray]:
    """log P(answer | candidate, sample) of the env's candidates (C, M, R) and their mask."""
    belief = env.belief
    block = CandidateBlock(env.candidate_slates, belief.utilities(env.trajectories.features),
                           belief.weights, env.query_type, belief.delta, rng=None)
    return block.log_probs, env.candidate_mask.astype(bool)


class SkipFilter:
    """Mutual information among the candidates whose two best members' rewards differ by
    at least the teacher's ``skip_ties``: rewards under the person's true weights (an
    oracle), or under the belief's mean direction (a rule any policy could follow)."""

    action_mode = "candidates"

    def __init__(self, oracle: bool) -> None:
        self.oracle = oracle
        self.name = ("mutual_information(knows w*)" if oracle
                     else "mutual_information(belief's mean skips)")

    def reset(self, seed=None) -> None:
        """Nothing is random."""

    def __call__(self, observation, env) -> int:
        env = env.unwrapped
        log_probs, legal = _candidate_log_probs(env)
        belief, features = env.belief, env.trajectories.features
        rewards = (env.user.reward(features) if self.oracle
                   else features @ mean_directions(belief.samples[None], belief.weights[None])[0])
        ordered = np.sort(rewards[env.candidate_slates], axis=1)
        answered = legal & (ordered[:, -1] - ordered[:, -2] >= env.user.skip_ties)
        scores = mutual_information(log_probs, belief.weights)
        scores[~(answered if answered.any() else legal)] = -np.inf
        return int(np.argmax(scores))


def _table(title: str, areas: dict[str, np.ndarray], baselines: list[str]) -> None:
    best = max(baselines, key=lambda name: areas[name].mean())
    print(f"\n{title} (best baseline: {best})")
    for name, values in areas.items():
        mean, low, high = paired_difference(values, areas[best])
        print(f"  {name:<44} AUC {values.mean():.3f}   − best {mean:+.3f} "
              f"[{low:+.3f}, {high:+.3f}]")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100, help="test seeds from 20000")
    parser.add_argument("--batch-size", type=int, default=5, help="b of the batch setting")
    args = parser.parse_args()
    seeds = range(TEST_SEED, TEST_SEED + args.seeds)

    def areas(policy, env_id: str, **options) -> np.ndarray:
        env = gym.make(env_id, **{**OPTIONS, **options})
        return episode_auc(pg.evaluate(policy, env, seeds), env)

    baselines = ["mutual_information", "mutual_information+successive_elimination",
                 "mutual_information+dpp", "mutual_information+joint_information"]
    size = args.batch_size
    batch = {name: areas(make(name), "prefgym/Synthetic-v0", batch_size=size)
             for name in baselines}
    batch["mutual_information, one at a time (b = 1)"] = areas(
        make("mutual_information"), "prefgym/Synthetic-v0", batch_size=1)
    _table(f"batches of {size}, Synthetic", batch, baselines)

    tiring = {"mutual_information": areas(make("mutual_information"),
                                          "prefgym/TiringTeacher-v0")}
    for oracle in (True, False):
        policy = SkipFilter(oracle)
        tiring[policy.name] = areas(policy, "prefgym/TiringTeacher-v0")
    _table("tiring teacher, Synthetic", tiring, ["mutual_information"])


if __name__ == "__main__":
    main()
