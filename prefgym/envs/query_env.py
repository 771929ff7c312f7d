"""Choosing the next preference query, as a Gymnasium environment."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from prefgym._validation import choice, positive_float, positive_int
from prefgym.acquisition import mutual_information
from prefgym.beliefs import Belief, MCMCBelief, ParticleBelief, sample_unit_sphere
from prefgym.metrics import alignment, mean_cosine
from prefgym.optimizer import all_subsets, in_keys, random_subsets, slate_keys
from prefgym.queries import Query, make_query_type
from prefgym.trajectories import TrajectorySet
from prefgym.users import NoisyTeacher, SoftmaxUser

_BELIEFS = {"particles": ParticleBelief, "mcmc": MCMCBelief}
_REWARDS = ("alignment", "info_gain")
_SYNTHETIC_OPTIONS = ("pool_size", "dim", "pool_seed", "resample_pool")
_RESET_OPTIONS = ("true_weights", "user")


def synthetic_pool(pool_size: int = 200, dim: int = 4, rng: Any = 0) -> TrajectorySet:
    """A pool of random linear features Φ ~ N(0, I), shape (pool_size, dim)."""
    generator = np.random.default_rng(rng)
    return TrajectorySet(generator.standard_normal((pool_size, dim)))


def resolve_trajectories(trajectories: Any, config: dict[str, Any]) -> TrajectorySet:
    """A TrajectorySet from an instance, ``"synthetic"``, a bundled pool name or a .npz path."""
    if isinstance(trajectories, TrajectorySet):
        return trajectories
    if not isinstance(trajectories, str | Path):
        raise TypeError("trajectories: expected a TrajectorySet, a pool name or a .npz path")
    if str(trajectories) == "synthetic":
        return synthetic_pool(positive_int(config["pool_size"], "pool_size"),
                              positive_int(config["dim"], "dim", minimum=2),
                              config["pool_seed"])
    if str(trajectories).endswith(".npz"):
        return TrajectorySet.load(trajectories)
    from prefgym.sources.pools import load_pool

    return load_pool(str(trajectories))


class QuerySelectionEnv(gym.Env):
    """Pick the next question to ask a simulated person, to learn their reward quickly.

    ## Description
    A pool of N trajectories with d features each is fixed. Each episode draws a person
    with reward weights w* (uniform on the unit sphere unless given) and a fresh belief over
    w. Every step the agent sees the belief and C candidate queries (K trajectories each)
    and chooses which to ask (or b of them at once); the person answers by the softmax
    model and the belief is updated by Bayes' rule.

    ## Observation Space
    ``Dict``:
    - ``belief``: ``Box(-1, 1, (d + d(d+1)/2 + 2,), float32)`` — belief mean direction (d),
      upper triangle of its covariance, effective sample size / M, queries used / budget.
    - ``candidates``: ``Box(-B, B, (C, K, d), float32)`` — features of each candidate's
      trajectories (zeros for padded slots); B bounds the pool's |features|.
    - ``action_mask``: ``MultiBinary(C)`` — 1 for a candidate that may be asked.

    ## Action Space
    ``Discrete(C)`` (one query) or ``MultiDiscrete([C] * b)`` (a batch of b). Every action
    is legal to send: a masked or padded candidate, or a repeat within a batch, spends its
    query without asking anything and is counted in ``info["invalid_actions"]``.

    ## Rewards
    ``"alignment"``: change in alignment Σ π_m cos(w_m, w*) over the step (sums to final −
    initial). ``"info_gain"``: expected information of the asked queries in bits, under the
    belief before the answers (needs no w*). The expectation is over the belief's answer
    model, which never skips; a query the person skipped (answer ``None``, no update) earns
    0 bits, so its skip probability enters only through the skips that happen.

    ## Starting State
    ``reset(seed=..., options={"true_weights": w})``; all randomness comes from
    ``self.np_random``; any other reset option is refused. ``options={"user": person}`` puts any object with
    ``respond(query, rng)`` in the loop instead (a ``HumanUser``, a custom model); without
    true ``weights`` alignment is reported as NaN and the reward must be ``"info_gain"``.
    With ``num_demonstrations`` the belief starts from that many demonstrations.

    ## Episode End
    ``terminated`` when ``budget`` queries have been spent; never truncated by itself.

    ## Arguments
    ``trajectories`` (a TrajectorySet, ``"synthetic"``, a bundled pool name, or a .npz path;
    d ≥ 2 features) and the options of :meth:`default_config` (``pool_size``, ``dim``,
    ``pool_seed`` and ``resample_pool`` only with ``"synthetic"``). Live objects:
    ``trajectories``, ``belief``, ``user``; :meth:`ask` asks slates outside the candidate
    list.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """Every option and its default."""
        return {
            "query_type": "preference",  # "preference" | "weak" | "ranking"
            "query_size": 2,  # K
            "batch_size": 1,  # b queries per step
            "budget": 30,  # queries per episode
            "num_candidates": 64,  # C; None = every K-subset of the pool
            "belief": "particles",  # "particles" | "mcmc"
            "num_samples": 200,  # M
            "beta": 1.0,  # person's (and belief's) rationality
            "delta": 1.0,  # weak-comparison margin
            "reward": "alignment",  # "alignment" | "info_gain"
            "num_demonstrations": 0,
            "learn_beta": False,
            "teacher": None,  # dict of NoisyTeacher options (mistake_rate, ...) or None
            "pool_size": 200,  # synthetic pools only
            "dim": 4,
            "pool_seed": 0,
            "resample_pool": False,  # synthetic: a fresh pool every episode
        }

    def __init__(
        self, trajectories: Any = "synthetic", render_mode: str | None = None, **options: Any
    ) -> None:
        unknown = set(options) - set(self.default_config())
        if unknown:
            raise TypeError(f"options: unknown {sorted(unknown)}; expected any of "
                            f"{', '.join(self.default_config())}")
        ignored = [name for name in _SYNTHETIC_OPTIONS if name in options]
        if ignored and not (isinstance(trajectories, str) and trajectories == "synthetic"):
            raise ValueError(f"{ignored[0]}: only for synthetic pools; this env's pool is "
                             f"{trajectories!r}, which has its own size and features")
        config = {**self.default_config(), **options}
        self.config = config
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected None or 'ansi', got {render_mode!r}")
        self.render_mode = render_mode
        self.trajectories = resolve_trajectories(trajectories, config)
        if self.trajectories.dim < 2:
            raise ValueError(f"trajectories: the pool has d = {self.trajectories.dim} feature; "
                             "expected d ≥ 2 (reward weights live on the unit sphere)")
        self.query_type = make_query_type(config["query_type"], config["query_size"])
        self.batch_size = positive_int(config["batch_size"], "batch_size")
        self.budget = positive_int(config["budget"], "budget")
        self._belief_class = _BELIEFS[choice(config["belief"], "belief", _BELIEFS)]
        self.num_samples = positive_int(config["num_samples"], "num_samples")
        self.beta = positive_float(config["beta"], "beta")
        self.delta = positive_float(config["delta"], "delta")
        self.reward_mode = choice(config["reward"], "reward", _REWARDS)
        self.num_demonstrations = positive_int(config["num_demonstrations"],
                                               "num_demonstrations", minimum=0)
        if config["teacher"] is not None and not isinstance(config["teacher"], dict):
            raise TypeError("teacher: expected a dict of NoisyTeacher options or None")
        pool_size, size = len(self.trajectories), self.query_type.size
        if size > pool_size:
            raise ValueError(f"query_size: K = {size} is larger than the pool (N = {pool_size})")
        total = math.comb(pool_size, size)
        if config["num_candidates"] is None:
            if total > 1_000_000:
                raise ValueError(f"num_candidates: all {total:,} {size}-subsets are too many "
                                 "for an observation; pass a number such as 64")
            self.num_candidates = total
        else:
            self.num_candidates = min(positive_int(config["num_candidates"], "num_candidates"),
                                      total)
        if self.batch_size > self.num_candidates:
            raise ValueError(f"batch_size: {self.batch_size} is more than the "
                             f"{self.num_candidates} candidates")
        dim = self.trajectories.dim
        summary = dim + dim * (dim + 1) // 2 + 2
        # Feature bound: the pool's largest |φ| rounded up (resampled N(0, I) pools: 1e3).
        bound = 1e3 if config["resample_pool"] else float(
            np.ceil(np.abs(self.trajectories.features).max()) + 1.0)
        self.observation_space = spaces.Dict({
            "belief": spaces.Box(-1.0, 1.0, (summary,), np.float32),
            "candidates": spaces.Box(-bound, bound, (self.num_candidates, size, dim),
                                     np.float32),
            "action_mask": spaces.MultiBinary(self.num_candidates),
        })
        self.action_space = (spaces.Discrete(self.num_candidates) if self.batch_size == 1
                             else spaces.MultiDiscrete([self.num_candidates] * self.batch_size))
        self._triu = np.triu_indices(dim)
        self.belief: Belief | None = None
        self.user: SoftmaxUser | None = None
        if config["num_candidates"] is None:  # a fixed list: action i is always subset i
            self.candidate_slates = all_subsets(pool_size, size)
        else:
            self.candidate_slates = np.zeros((self.num_candidates, size), dtype=np.intp)
        self.candidate_mask = np.zeros(self.num_candidates, dtype=np.int8)
        self._asked: set[int] = set()
        self._last: dict[str, Any] = {}

    # ------------------------------------------------------------------ episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - set(_RESET_OPTIONS))
        if unknown:
            raise ValueError(f"options: unknown reset option(s) {unknown}; expected any of "
                             f"{', '.join(_RESET_OPTIONS)}")
        if self.config["resample_pool"]:
            self.trajectories = synthetic_pool(len(self.trajectories), self.trajectories.dim,
                                               self.np_random)
        dim = self.trajectories.dim
        if options.get("true_weights") is not None:
            truth = np.asarray(options["true_weights"], dtype=np.float64)
        else:
            truth = sample_unit_sphere(1, dim, self.np_random)[0]
        teacher = self.config["teacher"]
        if options.get("user") is not None:
            self.user = self._check_user(options["user"])
        elif teacher:
            self.user = NoisyTeacher(truth, self.beta, self.delta, **teacher)
        else:
            self.user = SoftmaxUser(truth, self.beta, self.delta)
        self.belief = self._belief_class(
            dim, self.num_samples, beta=self.beta, delta=self.delta,
            learn_beta=self.config["learn_beta"], rng=self.np_random,
        )
        if self.num_demonstrations:
            demos = self.user.demonstrate(self.trajectories, self.np_random,
                                          self.num_demonstrations)
            self.belief.add_demonstrations(demos, self.trajectories)
        self.num_queries = 0
        self.invalid_actions = 0
        self._asked = set()
        self._alignment, self._cosine = self._measure()
        self._last = {}
        self._draw_candidates()
        return self.observation(), self._info()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        if self.belief is None:
            raise RuntimeError("step: call reset() before step()")
        chosen = np.atleast_1d(np.asarray(action)).astype(np.int64).ravel()
        if chosen.size != self.batch_size:
            raise ValueError(f"action: expected {self.batch_size} candidate indices, "
                             f"got {chosen.size}")
        slates, seen, wasted = [], set(), 0
        for index in chosen.tolist():
            legal = 0 <= index < self.num_candidates and self.candidate_mask[index] == 1
            if not legal or index in seen:
                wasted += 1
                continue
            seen.add(index)
            slates.append(self.candidate_slates[index])
        return self._ask(slates, wasted)

    def ask(self, slates: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        """Ask the given slates (pool indices; one slate or up to ``batch_size`` of them).

        Works like :meth:`step` but for any queries, not only the current candidates.
        """
        if self.belief is None:
            raise RuntimeError("ask: call reset() before ask()")
        array = np.asarray(slates)
        if array.ndim == 1:
            array = array[None]
        size = self.query_type.size
        if (array.ndim != 2 or array.shape[1] != size or not 1 <= len(array) <= self.batch_size
                or not np.issubdtype(array.dtype, np.integer)):
            raise ValueError(f"slates: expected 1 to {self.batch_size} slates of {size} "
                             f"trajectory indices, got shape {array.shape}")
        for slate in array:  # validates indices and distinct members before anything changes
            Query.from_pool(self.query_type, slate, self.trajectories)
        return self._ask(list(array), 0)

    def _ask(self, slates: Sequence[np.ndarray], wasted: int):
        assert self.belief is not None and self.user is not None
        before = self._alignment
        record: dict[str, list] = {"query": [], "answer": [], "alignments": [],
                                   "mean_cosines": [], "bits": []}
        for slate in slates:
            if self.num_queries >= self.budget:
                break
            query = Query.from_pool(self.query_type, slate, self.trajectories)
            bits = self._expected_bits(query)
            answer = self.user.respond(query, self.np_random)
            if answer is not None:
                self.belief.update(query, answer)
            record["bits"].append(0.0 if answer is None else bits)  # a skip teaches nothing
            self._asked.add(int(slate_keys(np.asarray(slate)[None], len(self.trajectories))[0]))
            self.num_queries += 1
            self._alignment, self._cosine = self._measure()
            record["alignments"].append(self._alignment)
            record["mean_cosines"].append(self._cosine)
            record["answer"].append(answer)
            record["query"].append(tuple(int(i) for i in slate))
        for _ in range(wasted):
            if self.num_queries >= self.budget:
                break
            self.num_queries += 1
            self.invalid_actions += 1
            record["alignments"].append(self._alignment)
            record["mean_cosines"].append(self._cosine)
            record["bits"].append(0.0)
        self._last = record
        terminated = self.num_queries >= self.budget
        self._draw_candidates()
        gain = float(np.sum(record["bits"]))
        reward = gain if self.reward_mode == "info_gain" else self._alignment - before
        return self.observation(), float(reward), terminated, False, self._info()

    def _check_user(self, user: Any) -> Any:
        if not callable(getattr(user, "respond", None)):
            raise TypeError("options['user']: expected an object with respond(query, rng), "
                            "e.g. a SoftmaxUser or a HumanUser")
        if getattr(user, "weights", None) is None and self.reward_mode == "alignment":
            raise ValueError("options['user']: a user without true weights (a real person) "
                             "needs reward='info_gain'; alignment cannot be measured")
        if self.num_demonstrations and not callable(getattr(user, "demonstrate", None)):
            raise ValueError("options['user']: num_demonstrations needs a user who can "
                             "demonstrate")
        return user

    def _measure(self) -> tuple[float, float]:
        """Alignment and mean cosine with the user's true weights (NaN when unknown)."""
        truth = getattr(self.user, "weights", None)
        if truth is None:
            return float("nan"), float("nan")
        return alignment(self.belief, truth), mean_cosine(self.belief, truth)

    def _expected_bits(self, query: Query) -> float:
        belief = self.belief
        utilities = belief.betas[:, None] * (belief.samples @ query.features.T)
        log_probs = query.query_type.log_likelihoods(utilities, belief.delta)[None]
        return float(mutual_information(log_probs, belief.weights)[0])

    # ------------------------------------------------------------------ candidates
    def _draw_candidates(self) -> None:
        pool_size, size = len(self.trajectories), self.query_type.size
        total = math.comb(pool_size, size)
        asked = np.fromiter(self._asked, dtype=np.int64, count=len(self._asked))
        if self.config["num_candidates"] is None:
            keys = slate_keys(self.candidate_slates, pool_size)
            self.candidate_mask = (~in_keys(keys, asked)).astype(np.int8)
            return
        want = self.num_candidates
        draw = random_subsets(pool_size, size, min(total, want + len(asked)), self.np_random)
        if len(draw) == total:  # the sample is the whole set: shuffle it
            draw = draw[self.np_random.permutation(total)]
        fresh = draw[~in_keys(slate_keys(draw, pool_size), asked)][:want]
        self.candidate_slates = np.zeros((want, size), dtype=np.intp)
        self.candidate_slates[: len(fresh)] = fresh
        self.candidate_mask = np.zeros(want, dtype=np.int8)
        self.candidate_mask[: len(fresh)] = 1

    def action_masks(self) -> np.ndarray:
        """Legal actions, as sb3-contrib's MaskablePPO expects: (C,) or (b·C,) booleans."""
        return np.tile(self.candidate_mask.astype(bool), self.batch_size)

    # ------------------------------------------------------------------ views
    def observation(self) -> dict[str, np.ndarray]:
        """The current observation (what the last ``reset``/``step`` returned)."""
        belief = self.belief
        summary = np.concatenate([
            belief.mean,
            belief.covariance[self._triu],
            [belief.effective_sample_size / belief.num_samples, self.num_queries / self.budget],
        ])
        features = self.trajectories.features[self.candidate_slates]
        features[self.candidate_mask == 0] = 0.0
        return {
            "belief": np.clip(summary, -1.0, 1.0).astype(np.float32),
            "candidates": features.astype(np.float32),
            "action_mask": self.candidate_mask.copy(),
        }

    def _info(self) -> dict[str, Any]:
        return {
            "alignment": self._alignment,
            "mean_cosine": self._cosine,
            "num_queries": self.num_queries,
            "query": self._last.get("query", []),
            "answer": self._last.get("answer", []),
            "alignments": self._last.get("alignments", []),
            "mean_cosines": self._last.get("mean_cosines", []),
            "expected_bits": self._last.get("bits", []),
            "invalid_actions": self.invalid_actions,
            "action_mask": self.candidate_mask.copy(),
        }

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        if self.belief is None:
            return "QuerySelectionEnv (not reset)\n"
        names = self.trajectories.feature_names
        mean = ", ".join(f"{n}={v:+.2f}" for n, v in zip(names, self.belief.mean, strict=True))
        lines = [
            f"queries {self.num_queries}/{self.budget}   alignment {self._alignment:.3f}   "
            f"ESS {self.belief.effective_sample_size:.0f}/{self.belief.num_samples}",
            f"belief mean: {mean}",
        ]
        for slate, answer in zip(self._last.get("query", []), self._last.get("answer", []),
                                 strict=True):
            lines.append(f"asked {slate} -> answer {answer!r}")
        lines.append(f"{int(self.candidate_mask.sum())} candidates available")
        return "\n".join(lines) + "\n"
