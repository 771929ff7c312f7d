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
  could compute; ``--skip-ties`` sets the teacher's skip threshold (the env's 0.5 by
  default).
- **kinds of question** (QueryKinds, 180 s): no bound here, only the greedy rule's
  neighbours — expected bits per second^α for α ≠ 1 (α = 1 is greedy MI per second, 0 is
  MI whatever the cost), a first question of a set kind before greedy per second, and a
  two-step lookahead of greedy per second. A non-myopic schedule a learned policy could
  find would show as one of them winning.

    python scripts/headroom.py --seeds 100    # --settings kinds: only that one

prints each policy's AUC (area under the alignment curve over the 30 queries) and its
paired difference to the setting's best baseline, mean and 95 % bootstrap interval.
"""

from __future__ import annotations

import argparse
import copy

import gymnasium as gym
import numpy as np

import prefgym as pg  # registers the ids
from prefgym._argtypes import at_least
from prefgym.acquisition import CandidateBlock, mutual_information, predictive
from prefgym.beliefs import mean_directions
from prefgym.evaluation import episode_auc
from prefgym.learned_report import TEST_SEED
from prefgym.policies import make
from prefgym.queries import Query, top_two_gaps
from prefgym.stats import against_best
from prefgym.users import TIRING_TEACHER

OPTIONS = {"resample_pool": True, "reward": "alignment", "num_candidates": 64,
           "action_mode": "candidates"}
SETTINGS = ("batches", "tiring", "kinds")
KINDS_OPTIONS = {"resample_pool": True, "reward": "alignment"}  # C = 16 per kind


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
        answered = legal & (top_two_gaps(rewards[env.candidate_slates]) >= env.user.skip_ties)
        scores = mutual_information(log_probs, belief.weights)
        scores[~(answered if answered.any() else legal)] = -np.inf
        return int(np.argmax(scores))


class CostExponent:
    """The legal candidate with the most expected bits per (cost in seconds)^α, over every
    kind; α = 1 is greedy MI per second (``mi_per_second``)."""

    action_mode = "candidates"

    def __init__(self, alpha: float) -> None:
        self.alpha = alpha
        self.name = f"bits / seconds^{alpha:g}"

    def reset(self, seed=None) -> None:
        """Nothing is random."""

    def __call__(self, observation, env) -> int:
        value = observation["bits"] / np.asarray(observation["costs"], dtype=float) ** self.alpha
        return int(np.argmax(np.where(observation["action_mask"].astype(bool), value, -np.inf)))


class FirstKind(CostExponent):
    """A first question of ``kind`` (its most informative candidate), then greedy MI per
    second."""

    def __init__(self, kind: str) -> None:
        super().__init__(1.0)
        self.kind = kind
        self.name = f"first a {kind}, then greedy per second"

    def __call__(self, observation, env) -> int:
        base = env.unwrapped
        if base.num_queries == 0:
            legal = observation["action_mask"].astype(bool) & (base.action_kinds == self.kind)
            return int(np.argmax(np.where(legal, observation["bits"], -np.inf)))
        return super().__call__(observation, env)


class TwoStepPerSecond:
    """A two-step lookahead of greedy MI per second: each of the ``top`` slate actions with
    the most bits per second is valued by the expectation, over its answers under the
    belief, of the best ``(bits(a) + bits(b | answer)) / (seconds(a) + seconds(b))`` over the
    legal actions b now on offer (a stand-in for the next step's; b's bits under the belief
    updated on that answer, :meth:`QueryKindsEnv.action_bits`) — or ``bits(a) / seconds(a)``
    if no b fits the time left."""

    action_mode = "candidates"

    def __init__(self, top: int = 4) -> None:
        self.top = top
        self.name = f"two-step lookahead per second (top {top})"

    def reset(self, seed=None) -> None:
        """Nothing is random."""

    def __call__(self, observation, env) -> int:
        env = env.unwrapped
        legal = observation["action_mask"].astype(bool)
        bits = observation["bits"].astype(float)
        ratio = np.where(legal, bits / observation["costs"], -np.inf)
        seconds = dict(zip((kind.name for kind in env.kinds), env.costs.tolist(), strict=True))
        action_seconds = np.array([seconds[name] for name in env.action_kinds])
        left = env.time_budget - env.seconds_used
        belief, pool = env.belief, env.trajectories
        utilities = belief.utilities(pool.features)
        choices = [int(a) for a in np.argsort(-ratio)
                   if legal[a] and env.kind_of(a) != "demonstration"][:self.top]
        best, best_value = int(np.argmax(ratio)), -np.inf
        for action in choices:
            kind = next(kind for kind in env.kinds if kind.name == env.kind_of(action))
            slate = env.kind_candidates[kind.name][action - env.action_start[kind.name]]
            block = CandidateBlock(slate[None], utilities, belief.weights, kind.query_type,
                                   belief.delta, rng=None)
            spent = action_seconds[action] + action_seconds
            fits = legal & (spent <= left + 1e-9)
            value = 0.0
            for response, chance in enumerate(predictive(block.log_probs, belief.weights)[0]):
                if chance < 1e-6:
                    continue
                updated = copy.deepcopy(belief)
                updated.update(Query.from_pool(kind.query_type, slate, pool),
                               kind.query_type.answer(response))
                rates = (bits[action] + env.action_bits(updated)[fits]) / spent[fits]
                value += chance * max(bits[action] / action_seconds[action],
                                      rates.max(initial=-np.inf))
            if value > best_value:
                best, best_value = action, value
        return best


def _table(title: str, areas: dict[str, np.ndarray], baselines: list[str]) -> None:
    best, differences = against_best(areas, baselines)
    print(f"\n{title} (best baseline: {best})")
    for name, values in areas.items():
        mean, low, high = differences[name]
        print(f"  {name:<48} AUC {values.mean():.3f}   − best {mean:+.3f} "
              f"[{low:+.3f}, {high:+.3f}]")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=at_least(1), default=100, help="how many seeds")
    parser.add_argument("--first-seed", type=at_least(0), default=TEST_SEED,
                        help=f"the first seed (default {TEST_SEED}, the test seeds)")
    parser.add_argument("--batch-size", type=at_least(1), default=5, help="b of the batch setting")
    parser.add_argument("--skip-ties", type=float, default=TIRING_TEACHER["skip_ties"],
                        help="the tiring teacher's skip threshold (default: the env's, "
                             f"{TIRING_TEACHER['skip_ties']:g})")
    parser.add_argument("--settings", nargs="+", choices=SETTINGS, default=SETTINGS,
                        help="which settings to probe (default: all)")
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)

    def areas(policy, env_id: str, **options) -> np.ndarray:
        base = KINDS_OPTIONS if env_id == "prefgym/QueryKinds-v0" else OPTIONS
        env = gym.make(env_id, **{**base, **options})
        return episode_auc(pg.evaluate(policy, env, seeds), env)

    if "batches" in args.settings:
        baselines = ["mutual_information", "mutual_information+successive_elimination",
                     "mutual_information+dpp", "mutual_information+joint_information"]
        size = args.batch_size
        batch = {name: areas(make(name), "prefgym/Synthetic-v0", batch_size=size)
                 for name in baselines}
        batch["mutual_information, one at a time (b = 1)"] = areas(
            make("mutual_information"), "prefgym/Synthetic-v0", batch_size=1)
        _table(f"batches of {size}, Synthetic", batch, baselines)

    if "tiring" in args.settings:
        teacher = {**TIRING_TEACHER, "skip_ties": args.skip_ties}
        baselines = ["mutual_information", f"mutual_information(skips<{float(args.skip_ties)!r})"]
        tiring = {name: areas(make(name), "prefgym/TiringTeacher-v0", teacher=teacher)
                  for name in baselines}
        for oracle in (True, False):
            policy = SkipFilter(oracle)
            tiring[policy.name] = areas(policy, "prefgym/TiringTeacher-v0", teacher=teacher)
        _table(f"tiring teacher skipping gaps below {args.skip_ties:g}, Synthetic", tiring,
               baselines)

    if "kinds" in args.settings:
        kinds = {"mi_per_second": areas(make("mi_per_second"), "prefgym/QueryKinds-v0")}
        for policy in (*(CostExponent(alpha) for alpha in (0.0, 0.5, 0.75, 1.25, 1.5, 2.0)),
                       *(FirstKind(kind) for kind in ("best_of_3", "ranking_3",
                                                      "demonstration")),
                       TwoStepPerSecond()):
            kinds[policy.name] = areas(policy, "prefgym/QueryKinds-v0")
        _table("kinds of question under 180 s, Synthetic", kinds, ["mi_per_second"])


if __name__ == "__main__":
    main()
