"""Choosing the next preference query, as a Gymnasium environment."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from prefgym import fast_scores
from prefgym._validation import (
    as_generator,
    boolean,
    choice,
    positive_float,
    positive_int,
    reset_options,
    reset_seed,
)
from prefgym.belief_factory import (
    BELIEFS,
    DEFAULT_NUM_SAMPLES,
    LINEAR_BELIEFS,
    MIN_NUM_SAMPLES,
    make_belief,
)
from prefgym.beliefs import BETA_RANGE, Belief, UtilityBelief, mean_directions
from prefgym.candidates import check_keyable
from prefgym.envs.actions import ACTION_MODES, CandidateActions, SlateActions, within_budget
from prefgym.envs.observation import ObservationEncoder, fitted_weights
from prefgym.envs.rewards import REWARD_MEASURES, REWARDS
from prefgym.loop import Asked, HeldOut, LearningLoop
from prefgym.people import check_person, check_person_teacher, make_person
from prefgym.queries import Query, make_query_type
from prefgym.search import FOCUS_ROWS, focused_slates, search_slates
from prefgym.sources.pools import is_synthetic, resolve_pool
from prefgym.streams import Streams
from prefgym.trajectories import TrajectorySet

_SYNTHETIC_OPTIONS = ("pool_size", "dim", "pool_seed", "resample_pool")
RESET_OPTIONS = ("true_weights", "user")
MAX_BUDGET = 100_000
"""The most queries an episode may ask (a budget of 2·10⁹ ran for minutes before failing)."""
MAX_DEMONSTRATIONS = 100_000
"""The most demonstrations an episode may start from (every reset draws them all: 10⁵ take
~4 s, and 10⁹ ran for hours, filling the memory, before any error)."""


def synthetic_pool(pool_size: int = 200, dim: int = 4, rng: Any = 0) -> TrajectorySet:
    """A pool of random linear features Φ ~ N(0, I), shape (pool_size, dim)."""
    pool_size = positive_int(pool_size, "pool_size")  # 2.5 or None were numpy's errors
    dim = positive_int(dim, "dim")
    # as every rng: a list of ints or a seed sequence, and True (seed 1), were taken here alone
    return TrajectorySet(as_generator(rng).standard_normal((pool_size, dim)))


def resolve_trajectories(trajectories: Any, config: dict[str, Any]) -> TrajectorySet:
    """A TrajectorySet from an instance, ``"synthetic"`` (or ``prefgym/Synthetic-v0``: a
    random pool of ``config``'s size), or what :func:`~prefgym.sources.pools.resolve_pool`
    takes: a bundled pool name, its env id or a .npz path."""
    if isinstance(trajectories, TrajectorySet):
        return trajectories
    if not isinstance(trajectories, str | Path):
        raise TypeError("trajectories: expected a TrajectorySet, a pool name or a .npz path")
    if is_synthetic(trajectories):  # the env draws it, of the synthetic-pool options' size
        return synthetic_pool(positive_int(config["pool_size"], "pool_size", minimum=2),
                              positive_int(config["dim"], "dim", minimum=2),
                              positive_int(config["pool_seed"], "pool_seed", minimum=0))
    return resolve_pool(trajectories, "trajectories")


def episode_streams(np_random: np.random.Generator) -> Streams:
    """An episode's random streams (person, answers, belief, candidates, pool), seeded by
    four draws from the env's ``np_random``."""
    return Streams.spawn(np.random.SeedSequence(np_random.integers(2**63, size=4)))


def step_lists(asked: Sequence[Asked], wasted: int, now: dict[str, float]) -> dict[str, list]:
    """A step's info lists: each asked query's slate, answer, the measures ``now`` has
    after it (``alignments``, ``mean_cosines``, ``kendall_taus``, ``regrets``) and expected
    bits; each of the ``wasted`` places repeats the measures ``now`` with 0 bits."""
    lists = {"query": [record.slate for record in asked],
             "answer": [record.answer for record in asked]}
    for name in now:
        lists[f"{name}s"] = [getattr(record, name) for record in asked] + [now[name]] * wasted
    lists["expected_bits"] = [record.expected_bits for record in asked] + [0.0] * wasted
    return lists


def read_only(array: np.ndarray) -> np.ndarray:
    """A view of ``array`` that cannot be written through (what the envs hand out)."""
    view = array.view()
    view.flags.writeable = False
    return view


class QuerySelectionEnv(gym.Env):
    """Pick the next question to ask a simulated person, to learn their reward quickly.

    ## Description
    A pool of N trajectories with d features each is fixed. Each episode draws a person
    (``person="linear"``: reward weights w* uniform on the unit sphere unless given; or a
    non-linear reward, :mod:`prefgym.people`) and a fresh belief (``belief``: linear
    particles or MCMC, a Gaussian process or a network ensemble,
    :mod:`prefgym.belief_factory`). Every step the agent sees the belief (and, in candidate
    mode, C candidate queries of K trajectories each) and chooses which query to ask (or b
    of them at once); the person answers by the softmax model and the belief is updated.

    The C candidates are drawn uniformly from the unasked K-subsets after every step
    (``num_candidates=None``: every K-subset, in a fixed order). With
    ``candidate_search=True`` they are instead the C best unasked slates by mutual
    information that the large-pool search (:func:`prefgym.search.search_slates`, drawing
    from the candidate stream) finds under the current belief, so a policy can choose well
    among pools far too large to draw good candidates from at random; it needs an integer
    ``num_candidates`` (candidate mode), and the list may hold fewer than C (the rest masked).
    ``focus_candidates=U`` (at most 10,000) is the cheap alternative: the C candidates are
    drawn uniformly among the U trajectories the belief is least sure of (utility variance
    over its samples, judged on 10,000 random pool rows, or on every row of a smaller pool,
    whose U is then at most N: :func:`prefgym.search.focused_slates`), in about 10 ms
    whatever the pool size; C(U, K) below C leaves the rest of the list masked.

    ## Observation Space
    ``Dict`` (:mod:`prefgym.envs.observation`):
    - ``belief``: ``Box(-1, 1, (d + d(d+1)/2 + 2,), float32)`` — belief mean direction (d),
      upper triangle of its covariance, effective sample size / M, queries used / budget
      (for a non-linear belief, of each sample's best linear fit over the pool).
    - candidate mode only: ``candidates`` ``Box((C, K, d))`` (each candidate's features),
      ``utilities`` ``Box((C, K, 2))`` (mean and s.d. under the belief of each member's
      utility advantage over its slate), ``action_mask`` ``MultiBinary(C)``; zeros for
      masked or padded candidates.

    ## Action Space
    ``action_mode="candidates"`` (default): ``Discrete(C)``, or ``MultiDiscrete([C] * b)``
    for a batch of b. ``action_mode="slates"``: ``MultiDiscrete([N] * (K·b))``, b slates of
    K pool indices straight from the pool. Any action in the space may be sent: a masked or
    padded candidate, a slate that repeats a trajectory or was asked before, or a repeat
    within a batch spends its query without asking anything and is counted in
    ``info["invalid_actions"]``. An action outside the space is a ValueError.

    ## Rewards
    ``"alignment"``: change in alignment Σ π_m cos(w_m, w*) over the step (sums to final −
    initial; a linear person and belief only). ``"ranking"``: change in Kendall's τ between
    the belief's mean utility and the person's true reward over the pool (any person with a
    known reward, any belief). The default (``reward=None``) is ``"alignment"`` when both
    are linear, else ``"ranking"``. ``"info_gain"``: expected information of the asked
    queries in bits, under the belief before the answers (needs no w*). The expectation is
    over the belief's answer model, which never skips; a query the person skipped (answer
    ``None``, no update) earns 0 bits, so its skip probability enters only through the
    skips that happen.

    ## Starting State
    ``reset(seed=..., options={"true_weights": w})``. The seed is split into separate
    streams (:class:`prefgym.streams.Streams`) for the person, their answers (one per
    query), the belief's moves, the candidate draws and a resampled pool, so every policy
    meets the same person and the same answer noise; any other reset option is refused.
    ``options={"user": person}`` puts any object with ``respond(query, rng)`` in the loop
    instead (a ``HumanUser``, a custom model); without true ``weights`` alignment and
    mean cosine are left out of ``info`` (not NaN), without a true ``reward(features)`` τ
    and regret are, and the reward must be one that can be measured. With
    ``num_demonstrations`` (at most 100,000) the (linear) belief starts from that many
    demonstrations.

    ## Info
    ``alignment`` and ``mean_cosine`` (a linear person and belief only), ``kendall_tau``
    and ``regret`` (a person whose reward is known; :mod:`prefgym.metrics`),
    ``num_queries``, the step's lists (``query``, ``answer``, ``alignments``,
    ``mean_cosines``, ``kendall_taus``, ``regrets`` — those that apply —,
    ``expected_bits``), ``invalid_actions``, ``action_mask`` (candidate mode), and on the
    last step ``heldout_accuracy``: the fraction of 100 held-out questions, drawn and
    answered by the simulated person at reset (from their own stream), whose answer the
    belief predicts (absent for a person given through ``options["user"]``: a real person
    is never asked held-out questions). ``measure_ranking=False`` (a linear person and
    belief, reward ``"alignment"`` or ``"info_gain"``) leaves τ, regret and the held-out
    questions out: ~40 % more steps per second (measured on Synthetic-v0), for RL training.

    ## Episode End
    ``terminated`` when ``budget`` queries have been spent; never truncated by itself (the
    registered ids have no ``TimeLimit``).

    ## Rendering
    ``render_mode="ansi"``: the belief and the last query as text. ``"rgb_array"``: a
    360×640 picture (the belief over two features, the asked query, alignment so far;
    :mod:`prefgym.envs.render`) that ``gymnasium.wrappers.RecordVideo`` records.

    ## Arguments
    ``trajectories`` (a TrajectorySet, ``"synthetic"``, a bundled pool name, or a .npz path;
    d ≥ 2 features) and the options of :meth:`default_config` (``pool_size``, ``dim``,
    ``pool_seed`` and ``resample_pool`` only with ``"synthetic"``).

    ``linear``: whether the person and the belief are linear, so that alignment applies.
    Public views, read-only: ``trajectories``, ``belief``, ``user``, ``asked_slates``,
    ``candidate_slates`` and ``candidate_mask`` (candidate mode); :meth:`slates_for` says
    what an action would ask; :meth:`ask` asks any slates (a tool for people and scripts,
    not a second action channel).
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}
    _episode_state: tuple[str, ...] = (
        "_np_random", "_np_random_seed", "trajectories", "_streams", "user", "belief", "_loop",
        "_heldout", "num_queries", "invalid_actions", "_last")
    """What :meth:`reset` replaces; put back when a reset is refused."""

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """Every option and its default."""
        return {
            "action_mode": "candidates",  # "candidates" | "slates"
            "query_type": "preference",  # "preference" | "weak" | "ranking"
            "query_size": 2,  # K
            "batch_size": 1,  # b queries per step
            "budget": 30,  # queries per episode
            "num_candidates": 64,  # C; None = every K-subset of the pool (candidate mode)
            "candidate_search": False,  # C candidates from the large-pool search, not drawn
            "focus_candidates": None,  # U ≤ 10,000: C candidates among the U least certain
            "belief": "particles",  # "particles" | "mcmc" | "gp" | "ensemble"
            "person": "linear",  # "linear" | "gp" | "gp_smooth" | a domain's own (prefgym.people)
            "num_samples": None,  # M; None: the belief's default (200; 16 networks)
            "beta": 1.0,  # person's (and belief's) rationality
            "delta": 1.0,  # weak-comparison margin
            "reward": None,  # "alignment" | "ranking" | "info_gain"; None: see Rewards
            "measure_ranking": True,  # τ, regret, held-out accuracy in info (False: faster)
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
        if ignored and not is_synthetic(trajectories):
            # a pool of the wrong type, or one that is no pool ('x', a missing .npz), is named
            # as such (resolve_trajectories' errors), not as the pool_size given with it
            resolve_trajectories(trajectories, options)
            raise ValueError(f"{ignored[0]}: only for synthetic pools; this env's pool is "
                             f"{trajectories!r}, which has its own size and features")
        config = {**self.default_config(), **options}
        for name in ("learn_beta", "resample_pool"):  # "no" learned β, resampled pools
            config[name] = boolean(config[name], name)
        self.config = config
        if render_mode is not None and (not isinstance(render_mode, str)  # an array: "ambiguous"
                                        or render_mode not in self.metadata["render_modes"]):
            raise ValueError(f"render_mode: expected None, 'ansi' or 'rgb_array', got "
                             f"{render_mode!r}")
        self.render_mode = render_mode
        self._picture: Any = None  # the rgb_array figure, made on the first render
        self.action_mode = choice(config["action_mode"], "action_mode", ACTION_MODES)
        self.query_type = make_query_type(config["query_type"], config["query_size"])
        self.batch_size = positive_int(config["batch_size"], "batch_size")
        self.budget = positive_int(config["budget"], "budget")
        if self.budget > MAX_BUDGET:  # each episode holds arrays of its budget's length
            raise ValueError(f"budget: expected at most {MAX_BUDGET:,} queries per episode, "
                             f"got {self.budget:,}")
        self.belief_name = choice(config["belief"], "belief", BELIEFS)
        self.num_samples = (DEFAULT_NUM_SAMPLES[self.belief_name] if config["num_samples"] is None
                            else positive_int(config["num_samples"], "num_samples",
                                              MIN_NUM_SAMPLES.get(self.belief_name, 1)))
        self.beta = positive_float(config["beta"], "beta")
        self.delta = positive_float(config["delta"], "delta")
        # the options above need no pool: they are checked before it is drawn or loaded (a
        # bad budget waited for a pool of 10⁷ rows, and pool_size=10¹² failed as a MemoryError)
        self.trajectories = resolve_trajectories(trajectories, config)
        if self.trajectories.dim < 2:
            raise ValueError(f"trajectories: the pool has d = {self.trajectories.dim} feature; "
                             "expected d ≥ 2 (reward weights live on the unit sphere)")
        self.person = check_person(config["person"], self.trajectories)
        self.linear = linear = self.person == "linear" and self.belief_name in LINEAR_BELIEFS
        # only None is the default: 0, "" or [] were read as it (``or``), an array "ambiguous"
        reward = config["reward"]
        self.reward_mode = choice(("alignment" if linear else "ranking") if reward is None
                                  else reward, "reward", REWARDS)
        self.measure_ranking = boolean(config["measure_ranking"], "measure_ranking")
        if not self.measure_ranking and (self.reward_mode == "ranking" or not linear):
            raise ValueError("measure_ranking: False leaves Kendall's τ unmeasured, which "
                             f"reward={self.reward_mode!r} or a non-linear person or belief "
                             "needs")
        if self.reward_mode == "alignment" and not linear:
            raise ValueError(f"reward: 'alignment' compares linear weights, but person="
                             f"{self.person!r} and belief={self.belief_name!r}; use "
                             "reward='ranking' (change in Kendall's τ) or 'info_gain'")
        self.num_demonstrations = positive_int(config["num_demonstrations"],
                                               "num_demonstrations", minimum=0)
        if self.num_demonstrations > MAX_DEMONSTRATIONS:
            raise ValueError(f"num_demonstrations: expected at most {MAX_DEMONSTRATIONS:,} per "
                             f"episode, got {self.num_demonstrations:,}")
        for name, value in (("num_demonstrations", self.num_demonstrations),
                            ("learn_beta", config["learn_beta"])):
            if value and self.belief_name not in LINEAR_BELIEFS:
                raise ValueError(f"{name}: only for the linear beliefs "
                                 f"({', '.join(LINEAR_BELIEFS)}), got belief="
                                 f"{self.belief_name!r}")
        check_person_teacher(self.person, config["teacher"])
        if config["teacher"] is not None:  # the caller's dict, changed later, changed the person
            config["teacher"] = dict(config["teacher"])
        pool_size, size = len(self.trajectories), self.query_type.size
        if size > pool_size:
            raise ValueError(f"query_size: K = {size} is larger than the pool (N = {pool_size})")
        check_keyable(pool_size, size)
        if not np.ptp(self.trajectories.features, axis=0).any():
            raise ValueError("trajectories: every trajectory of the pool has the same features; "
                             "no question can tell two apart (and their ranking is undefined)")
        if self.action_mode == "slates":
            self._actions: CandidateActions | SlateActions = SlateActions(
                pool_size, size, self.batch_size)
            self.num_candidates = None
        else:
            wanted = config["num_candidates"]
            self._actions = CandidateActions(
                pool_size, size, self.batch_size,
                None if wanted is None else positive_int(wanted, "num_candidates"))
            self.num_candidates = self._actions.num_candidates
        self.candidate_search = self._check_candidate_search(config["candidate_search"])
        self.focus_candidates = self._check_focus(config["focus_candidates"])
        self.action_space = self._actions.space
        self._encoder = ObservationEncoder(
            self.trajectories, self.budget, size, self.num_candidates,
            *self._bounds(config["resample_pool"]))
        self.observation_space = self._encoder.space
        self.belief: UtilityBelief | None = None
        self.user: Any = None
        self._loop: LearningLoop | None = None
        self._last: tuple[list[Asked], int] = ([], 0)

    def _check_candidate_search(self, wanted: Any) -> bool:
        if boolean(wanted, "candidate_search"):
            self._check_candidate_list("candidate_search")
        if wanted and not fast_scores.supports(self.query_type):
            raise ValueError(f"candidate_search: the large-pool search cannot score "
                             f"{self.query_type!r} queries")
        return bool(wanted)

    def _check_focus(self, wanted: Any) -> int | None:
        if wanted is None:
            return None
        focus = positive_int(wanted, "focus_candidates")
        if focus > FOCUS_ROWS:  # was taken as 10,000 silently: uncertainty is judged on those
            raise ValueError(f"focus_candidates: expected at most {FOCUS_ROWS:,} (the pool "
                             f"rows the belief's uncertainty is judged on), got {focus:,}")
        self._check_candidate_list("focus_candidates")
        if self.candidate_search:
            raise ValueError("focus_candidates: the candidates come from the large-pool "
                             "search already (candidate_search=True); choose one of the two")
        if focus <= self.query_type.size:
            raise ValueError(f"focus_candidates: expected more than K = "
                             f"{self.query_type.size} trajectories, got {focus}")
        return focus

    def _check_candidate_list(self, name: str) -> None:
        """``name`` (an option that chooses how candidates are drawn) needs a list of C."""
        if self.action_mode == "slates" or self.config["num_candidates"] is None:
            raise ValueError(f"{name}: needs a candidate list of num_candidates slates "
                             "(action_mode='candidates', num_candidates an int), got "
                             f"action_mode={self.action_mode!r}, num_candidates="
                             f"{self.config['num_candidates']!r}")

    def _bounds(self, resampled: bool) -> tuple[float, float]:
        """Bounds on |features| and on |utility advantages| for the observation boxes."""
        if resampled:  # fresh N(0, I) pools: far beyond any draw
            features, norm = 1e3, 1e3 * np.sqrt(self.trajectories.dim)
        else:
            features = float(np.ceil(np.abs(self.trajectories.features).max()) + 1.0)
            norm = float(np.linalg.norm(self.trajectories.features, axis=1).max())
        beta = BETA_RANGE[1] if self.config["learn_beta"] else self.beta
        return features, float(np.ceil(2 * beta * norm) + 1.0)

    # ------------------------------------------------------------------ episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        seed, options = reset_seed(seed), reset_options(options)
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"options: unknown reset option(s) {unknown}; expected any of "
                             f"{', '.join(RESET_OPTIONS)}")
        if options.get("user") is not None:
            if options.get("true_weights") is not None:
                raise ValueError("options: 'true_weights' are for the simulated person, and "
                                 "'user' puts another in the loop; give one of the two")
            self._check_user(options["user"])
        # a refused reset (a bad true_weights, a user of another d) leaves the running
        # episode as it was: what the new one replaces is put back
        kept = {name: getattr(self, name, None) for name in self._episode_state}
        generator = kept["_np_random"]  # drawn from in place: its state is kept too
        drawn_from = None if generator is None else generator.bit_generator.state
        try:
            return self._reset(seed, options)
        except BaseException:
            for name, value in kept.items():
                setattr(self, name, value)
            if generator is not None:
                generator.bit_generator.state = drawn_from
            raise

    def _reset(self, seed: int | None, options: dict[str, Any]
               ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        user = options.get("user")
        self._streams = episode_streams(self.np_random)
        if self.config["resample_pool"]:
            self.trajectories = synthetic_pool(len(self.trajectories), self.trajectories.dim,
                                               self._streams.pool)
        truth = options.get("true_weights")
        if truth is not None and self.person != "linear":
            raise ValueError(f"options['true_weights']: only for person='linear', this env's "
                             f"person is {self.person!r}")
        teacher = self.config["teacher"]
        if user is not None:
            self.user = user
        else:
            self.user = make_person(self.person, self.trajectories, self._streams.person,
                                    self.beta, self.delta, true_weights=truth,
                                    teacher=teacher)
        linear_options = ({"learn_beta": True} if self.config["learn_beta"] else {})
        self.belief = make_belief(self.belief_name, self.trajectories, self.num_samples,
                                  beta=self.beta, delta=self.delta, rng=self._streams.belief,
                                  **linear_options)
        if self.num_demonstrations:
            demos = self.user.demonstrate(self.trajectories, self._streams.person,
                                          self.num_demonstrations)
            self.belief.add_demonstrations(demos, self.trajectories)
        self._loop = LearningLoop(self.trajectories, self.user, self.belief, self.query_type,
                                  self._streams, ranking=self.measure_ranking)
        self._heldout = None if user is not None or not self.measure_ranking else (
            HeldOut.draw(self.trajectories, self.user, self.query_type, self._streams.heldout))
        self.num_queries = 0
        self.invalid_actions = 0
        self._last = ([], 0)
        self._refresh_candidates()
        return self.observation(), self._info()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        loop = self._running("step")
        slates, wasted = self._actions.decode(action, loop.asked_keys)
        return self._advance(slates, wasted)

    def __getstate__(self) -> dict[str, Any]:
        """Pickle without the rgb_array renderer's figure (matplotlib's buffers do not
        pickle); the next render draws a new one."""
        return {**self.__dict__, "_picture": None}

    def slates_for(self, action: Any) -> tuple[list[tuple[int, ...]], int]:
        """The slates ``action`` would ask now (in order, as shown) and how many of its
        places it would waste, without asking anything."""
        loop = self._running("slates_for")
        slates, wasted = self._actions.decode(action, loop.asked_keys)
        count, wasted = within_budget(len(slates), wasted, self.budget - self.num_queries)
        return [tuple(int(i) for i in slate) for slate in slates[:count]], int(wasted)

    def ask(self, slates: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        """Ask the given slates (pool indices; one slate or up to ``batch_size`` of them).

        Works like :meth:`step` but for any slates, asked or not: a tool for people and
        scripts. Everything is validated before anything is asked.
        """
        self._running("ask")
        array = np.asarray(slates)
        if array.ndim == 1:
            array = array[None]
        size = self.query_type.size
        if array.ndim != 2 or array.shape[1] != size or not 1 <= len(array) <= self.batch_size:
            count = "1 slate" if self.batch_size == 1 else f"1 to {self.batch_size} slates"
            raise ValueError(f"slates: expected {count} of {size} trajectory indices, got "
                             f"shape {array.shape}")
        if not np.issubdtype(array.dtype, np.integer):  # the shape was named as the fault
            raise ValueError(f"slates: expected integer trajectory indices, got {array.dtype} "
                             f"values ({array.tolist()})")
        for slate in array:  # validates indices and distinct members before anything changes
            Query.from_pool(self.query_type, slate, self.trajectories)
        return self._advance(list(array), 0)

    def _running(self, method: str) -> LearningLoop:
        if self._loop is None:
            raise RuntimeError(f"{method}: call reset() first")
        return self._loop

    def _advance(self, slates: Sequence[np.ndarray], wasted: int):
        """Ask ``slates`` and waste ``wasted`` places, within the budget; the step tuple."""
        loop = self._running("step")
        count, wasted = within_budget(len(slates), wasted, self.budget - self.num_queries)
        slates, wasted = list(slates)[:count], int(wasted)
        before = self._reward_measure()
        asked = loop.ask(slates)
        self.num_queries += len(asked) + wasted
        self.invalid_actions += wasted
        self._last = (asked, wasted)
        self._refresh_candidates()
        return (self.observation(), self._reward(asked, before), self._is_terminated(), False,
                self._info())

    def _refresh_candidates(self) -> None:
        """The next candidate list: C uniform unasked slates; with ``candidate_search`` the
        best unasked slates by mutual information the large-pool search finds; with
        ``focus_candidates`` uniform ones among the trajectories the belief is least sure of."""
        loop = self._running("step")
        belief = loop.belief
        if self.focus_candidates:
            self._actions.offer(focused_slates(
                belief.utilities, self.trajectories.features, belief.weights,
                self.query_type.size, self.num_candidates, self.focus_candidates,
                loop.asked_keys, self._streams.candidates))
            return
        if not self.candidate_search:
            self._actions.refresh(loop.asked_keys, self._streams.candidates)
            return
        slates, _ = search_slates("mutual_information", self.query_type, belief.utilities,
                                  self.trajectories.features, belief.weights, belief.delta,
                                  loop.asked_keys, self.num_candidates, self._streams.candidates)
        self._actions.offer(slates)

    # ------------------------------------------------------------------ hooks
    def _reward_measure(self) -> float:
        """The measure the reward is the change of (0 for ``"info_gain"``)."""
        measure = REWARD_MEASURES[self.reward_mode]
        return 0.0 if measure is None else getattr(self._running("step"), measure)

    def _reward(self, asked: Sequence[Asked], before: float) -> float:
        bits = np.array([[record.expected_bits for record in asked]])
        after = np.array([self._reward_measure()])
        return float(REWARDS[self.reward_mode](bits, np.array([before]), after)[0])

    def _is_terminated(self) -> bool:
        return self.num_queries >= self.budget

    def _info(self) -> dict[str, Any]:
        loop = self._running("reset")
        asked, wasted = self._last
        now = {name: getattr(loop, name) for name in loop.measures}
        info = {**now, "num_queries": self.num_queries, **step_lists(asked, wasted, now),
                "invalid_actions": self.invalid_actions}
        if self.action_mode == "candidates":
            info["action_mask"] = self.candidate_mask.copy()
        if self._is_terminated() and self._heldout is not None:
            info["heldout_accuracy"] = self._heldout.accuracy(loop.belief)
        return info

    def _check_user(self, user: Any) -> None:
        if not callable(getattr(user, "respond", None)):
            raise TypeError("options['user']: expected an object with respond(query, rng), "
                            "e.g. a SoftmaxUser or a HumanUser")
        if getattr(user, "weights", None) is None and self.reward_mode == "alignment":
            raise ValueError("options['user']: a user without true weights (a real person) "
                             "needs reward='info_gain'; alignment cannot be measured")
        if not callable(getattr(user, "reward", None)) and self.reward_mode == "ranking":
            raise ValueError("options['user']: a user without a true reward(features) (a "
                             "real person) needs reward='info_gain'; τ cannot be measured")
        if self.num_demonstrations and not callable(getattr(user, "demonstrate", None)):
            raise ValueError("options['user']: num_demonstrations needs a user who can "
                             "demonstrate")
        weights = getattr(user, "weights", None)
        dim = getattr(user, "dim", None) or (None if weights is None else np.size(weights))
        if dim is not None and dim != self.trajectories.dim:
            raise ValueError(f"options['user']: the user's reward takes d = {dim} features, "
                             f"the pool's trajectories have d = {self.trajectories.dim}")

    # ------------------------------------------------------------------ views
    @property
    def candidate_slates(self) -> np.ndarray | None:
        """The candidate list's pool indices, (C, K), read-only (None in slate mode)."""
        return read_only(self._actions.slates) if self.action_mode == "candidates" else None

    @property
    def candidate_mask(self) -> np.ndarray | None:
        """1 for a candidate that may be asked, (C,), read-only (None in slate mode)."""
        return read_only(self._actions.mask) if self.action_mode == "candidates" else None

    @property
    def max_bits(self) -> float:
        """The most information one question can carry, in bits: ``query_type.max_bits``."""
        return self.query_type.max_bits

    @property
    def asked_slates(self) -> list[tuple[int, ...]]:
        """Every slate asked this episode, in order (skipped ones included)."""
        return [] if self._loop is None else self._loop.asked_slates

    def action_masks(self) -> np.ndarray:
        """Legal actions, as sb3-contrib's MaskablePPO expects: (b·C,) booleans (slate mode:
        (K·b·N,), all True)."""
        return self._actions.masks()

    def observation(self) -> dict[str, np.ndarray]:
        """The current observation (what the last ``reset``/``step`` returned)."""
        loop = self._running("observation")
        if self.action_mode == "slates":
            return self._encoder.encode(loop.belief, self.trajectories, self.num_queries)
        return self._encoder.encode(loop.belief, self.trajectories, self.num_queries,
                                    self._actions.slates, self._actions.mask)

    def render(self) -> str | np.ndarray | None:
        """``"ansi"``: the belief and the last query as text. ``"rgb_array"``: a 360×640×3
        uint8 picture of the episode (:mod:`prefgym.envs.render`: the belief over the two
        features that matter most, the asked query, alignment so far)."""
        if self.render_mode == "rgb_array":
            return self._picture_of_episode()
        if self.render_mode != "ansi":
            return None
        if self._loop is None:
            return f"{type(self).__name__} (not reset)\n"
        loop = self._loop
        names = self.trajectories.feature_names
        _, _, estimate = self._belief_picture()
        mean = ", ".join(f"{n}={v:+.2f}" for n, v in zip(names, estimate, strict=True))
        lines = [
            f"{self._spent()}   alignment {loop.alignment:.3f}   "
            f"tau {loop.kendall_tau:.3f}   ESS {loop.belief.effective_sample_size:.0f}/"
            f"{loop.belief.num_samples}",
            f"belief mean: {mean}",
        ]
        lines += [f"asked {record.slate} -> answer {record.answer!r}" for record in self._last[0]]
        if self.action_mode == "candidates":
            lines.append(f"{int(self._actions.mask.sum())} candidates available")
        return "\n".join(lines) + "\n"

    def _belief_picture(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The belief as weight samples (M, d), their weights (M,) and the mean direction
        (d,): a non-linear belief's samples' best linear fits
        (:func:`~prefgym.envs.observation.fitted_weights`)."""
        belief = self._running("render").belief
        samples = (belief.samples if isinstance(belief, Belief)
                   else fitted_weights(belief, self.trajectories)[0])
        return samples, belief.weights, mean_directions(samples[None], belief.weights[None])[0]

    def _spent(self) -> str:
        """What the episode has spent of its budget, as the renders show it."""
        return f"queries {self.num_queries}/{self.budget}"

    def _largest_slate(self) -> int:
        """The most trajectories one question of this env shows (the picture's bars)."""
        return self.query_type.size

    def _picture_of_episode(self) -> np.ndarray:
        from prefgym.envs.render import SHOWN, EpisodePicture  # matplotlib: only to draw

        loop = self._running("render")
        if self._picture is None:
            self._picture = EpisodePicture(
                self.trajectories.feature_names, self._largest_slate(), self.budget,
                float(np.abs(self.trajectories.features).max()) * 1.1)
        belief, last = loop.belief, loop.asked[-1] if loop.asked else None
        if last is None:
            query = None
        elif not last.slate:  # a demonstration: the trajectory the person showed
            query = (self.trajectories.features[[last.answer]], SHOWN)
        else:
            query = (self.trajectories.features[list(last.slate)], last.answer)
        heading = (f"{self._spent()}   alignment {loop.alignment:.2f}"
                   f"   ESS {belief.effective_sample_size:.0f}/{belief.num_samples}")
        return self._picture.draw(*self._belief_picture(),
                                  getattr(self.user, "weights", None), query,
                                  [record.alignment for record in loop.asked], heading)
