"""E query-selection envs stepped as one array computation: a native Gymnasium VectorEnv."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from prefgym._validation import (
    as_unit_vector,
    is_integer,
    positive_int,
    reset_options,
    reset_seed,
)
from prefgym.acquisition import mutual_information
from prefgym.belief_stack import ParticleStack
from prefgym.candidates import slate_keys
from prefgym.envs.actions import action_indices, within_budget
from prefgym.envs.philox import first_uniforms
from prefgym.envs.query_env import QuerySelectionEnv, episode_streams, step_lists
from prefgym.envs.rewards import REWARD_MEASURES, REWARDS
from prefgym.loop import MEASURES, WEIGHT_MEASURES, Asked, HeldOut
from prefgym.metrics import (
    TrueRankings,
    alignments,
    linear_mean_utilities,
    mean_cosines,
)
from prefgym.people import make_person
from prefgym.streams import Streams
from prefgym.users import answer_probabilities, draw_answers

# Options the single env has and this one refuses: (name, the value it supports).
_UNSUPPORTED = (("belief", "particles"), ("person", "linear"), ("learn_beta", False),
                ("num_demonstrations", 0), ("teacher", None), ("resample_pool", False),
                ("candidate_search", False), ("focus_candidates", None))


class QuerySelectionVectorEnv(VectorEnv):
    """E :class:`~prefgym.envs.query_env.QuerySelectionEnv` s as one batched computation.

    ## Description
    Env e of the batch plays exactly the episodes the single env plays with the same seed
    (same observations, rewards, terminations and infos, to the last bit of the float64
    arithmetic in all that was checked), but every step is done for all E envs at once:
    the E particle beliefs are one :class:`~prefgym.belief_stack.ParticleStack`, the
    candidate lists are drawn in one call
    (:func:`~prefgym.envs.candidate_draws.draw_candidate_stack`), the observations encoded
    in one call (:meth:`ObservationEncoder.encode_stack`), answers, updates, measures and
    rewards are arrays over envs. Each env keeps its own random streams
    (:class:`~prefgym.streams.Streams`); the answer noise is computed for the whole
    episode at reset (:func:`~prefgym.envs.philox.first_uniforms`).

    ## Spaces
    ``single_observation_space`` / ``single_action_space`` are the single env's;
    ``observation_space`` / ``action_space`` are them batched over E.

    ## Options
    The single env's options, except that the belief is always ``"particles"`` and the
    person ``"linear"``, and these are refused with a ValueError naming them: any other
    ``belief`` or ``person``, ``learn_beta``,
    ``num_demonstrations``, ``teacher``, ``resample_pool``, ``candidate_search``,
    ``focus_candidates`` (use
    ``vectorization_mode="sync"`` for them), and ``render_mode``. ``autoreset_mode``:
    ``AutoresetMode.NEXT_STEP`` (default, as ``SyncVectorEnv``), ``SAME_STEP`` (terminal
    observation and info in ``info["final_obs"]`` / ``info["final_info"]``) or
    ``DISABLED``. ``max_episode_steps`` (which ``gym.make_vec`` passes on): an episode is
    truncated after that many steps, as a ``TimeLimit`` on each env of a sync vector env
    truncates it (None, the registered ids' value: the budget alone ends it).

    ## Reset
    ``reset(seed=s)`` seeds env e with s + e, ``reset(seed=[s_0, …])`` each env with its
    own; ``options={"reset_mask": mask}`` resets only the envs in the boolean mask (E,).
    The person (w*) is always drawn from the prior: no other reset option is taken.

    Attributes: ``trajectories`` and ``query_type`` (shared by all envs), ``belief`` (the
    ParticleStack), ``true_weights`` (E, d); :meth:`action_masks` gives MaskablePPO's
    masks, (E, b·C).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, trajectories: Any = "synthetic",
                 render_mode: str | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 max_episode_steps: int | None = None, **options: Any) -> None:
        self.num_envs = positive_int(num_envs, "num_envs")
        self.max_episode_steps = (None if max_episode_steps is None
                                  else positive_int(max_episode_steps, "max_episode_steps"))
        if render_mode is not None:
            raise ValueError(f"render_mode: the vector env does not render, got "
                             f"{render_mode!r}; use vectorization_mode='sync' to render")
        template = QuerySelectionEnv(trajectories, **options)  # checks every option
        for name, supported in _UNSUPPORTED:
            if (template.config[name] or supported) != supported:  # teacher={} is no teacher
                raise ValueError(f"{name}: the vector env supports only {name}={supported!r}, "
                                 f"got {template.config[name]!r}; use "
                                 "gym.make_vec(..., vectorization_mode='sync') for it")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode: expected one of "
                             f"{[mode.value for mode in AutoresetMode]}, got "
                             f"{autoreset_mode!r}") from None
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.config = template.config
        self.trajectories, self.query_type = template.trajectories, template.query_type
        self.budget, self.batch_size = template.budget, template.batch_size
        self.beta, self.delta = template.beta, template.delta
        self.action_mode, self.num_candidates = template.action_mode, template.num_candidates
        self._reward = REWARDS[template.reward_mode]
        self._reward_measure = REWARD_MEASURES[template.reward_mode]
        self._ranking = template.measure_ranking  # τ, regret and held-out questions
        self._actions, self._encoder = template._actions, template._encoder
        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        count, dim = self.num_envs, self.trajectories.dim
        self.belief = ParticleStack(count, dim, template.num_samples, self.query_type,
                                    self.budget, beta=self.beta, delta=self.delta)
        self._np_randoms: list[np.random.Generator | None] = [None] * count
        self._streams: list[Streams | None] = [None] * count
        self.true_weights = np.zeros((count, dim))
        self._truths = np.zeros((count, dim))  # as metrics.alignment normalises them
        self._uniforms = np.zeros((count, self.budget))  # each query's answer noise
        self._asked_keys = np.full((count, self.budget), -1, dtype=np.int64)  # −1: none
        self._num_asked = np.zeros(count, dtype=np.intp)
        self.num_queries = np.zeros(count, dtype=np.int64)
        self.invalid_actions = np.zeros(count, dtype=np.int64)
        self._elapsed = np.zeros(count, dtype=np.int64)  # steps this episode (TimeLimit's)
        self._measures = {name: np.zeros(count) for name in MEASURES}  # LearningLoop's
        self._rankings = TrueRankings(np.zeros((count, len(self.trajectories))))
        self._heldout: list[HeldOut | None] = [None] * count
        self._records: list[list[Asked]] = [[] for _ in range(count)]
        self._wasted = np.zeros(count, dtype=np.int64)
        self._slates = np.zeros((count, self.num_candidates or 0, self.query_type.size),
                                dtype=np.intp)
        self._mask = np.zeros((count, self.num_candidates or 0), dtype=np.int8)
        self._autoreset = np.zeros(count, dtype=bool)
        self._started = False

    # ------------------------------------------------------------------ episodes
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """Reset every env (or those in ``options["reset_mask"]``); see the class docstring."""
        count = self.num_envs
        first = None  # the one int seed (seeding the vector env's own np_random), if given
        # every seed is checked before any env is touched (a bad one resets none), each as
        # the single env checks its seed (the same errors; a numpy integer made an int)
        if seed is None or is_integer(seed):
            first = reset_seed(seed)
            seeds = [None if first is None else first + i for i in range(count)]
        elif isinstance(seed, list | tuple):
            if len(seed) != count:
                raise ValueError(f"seed: a list of seeds needs one per env ({count}), got "
                                 f"{len(seed)}")
            seeds = [reset_seed(s) for s in seed]
        else:
            raise TypeError(f"seed: expected an int, None or a list of {count} of them, got "
                            f"{type(seed).__name__}")
        options = reset_options(options)
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"options: unknown reset option(s) {sorted(options)}; the vector "
                             "env takes only 'reset_mask'")
        if mask is None:
            mask = np.ones(count, dtype=bool)
        elif (not isinstance(mask, np.ndarray) or mask.dtype != bool or mask.shape != (count,)
              or not mask.any()):
            raise ValueError(f"options['reset_mask']: expected a boolean array of shape "
                             f"({count},) with at least one True, got {mask!r}")
        elif not self._started and not mask.all():
            raise ValueError("options['reset_mask']: the first reset must reset every env")
        rows = np.flatnonzero(mask)
        if first is not None:
            super().reset(seed=first)
        self._reset_rows(rows, [seeds[row] for row in rows.tolist()])
        self._draw_candidates(rows)
        return self._observe(), self._infos(mask)

    def _reset_rows(self, rows: np.ndarray, seeds: list[int | None]) -> None:
        """A new person and a fresh belief in each of ``rows`` (QuerySelectionEnv.reset)."""
        streams, rewards = [], []
        for row, seed in zip(rows.tolist(), seeds, strict=True):
            if seed is not None or self._np_randoms[row] is None:
                self._np_randoms[row], _ = seeding.np_random(seed)
            stream = episode_streams(self._np_randoms[row])
            person = make_person("linear", self.trajectories, stream.person, self.beta,
                                 self.delta)
            self.true_weights[row] = person.weights
            self._truths[row] = as_unit_vector(person.weights, "true_weights")
            rewards.append(person.reward(self.trajectories.features))
            if self._ranking:
                self._heldout[row] = HeldOut.draw(self.trajectories, person, self.query_type,
                                                  stream.heldout)
            self._streams[row] = stream
            self._records[row] = []
            streams.append(stream)
        self._rankings.reset(rows, np.reshape(rewards, (len(rows), -1)))
        self.belief.reset(rows, [stream.belief for stream in streams])
        keys = np.stack([stream.answer_key for stream in streams])
        steps = np.arange(self.budget, dtype=np.uint64)
        self._uniforms[rows] = first_uniforms(np.repeat(keys, self.budget, axis=0),
                                              np.tile(steps, len(rows))).reshape(-1, self.budget)
        self._num_asked[rows] = 0
        self._asked_keys[rows] = -1
        self.num_queries[rows] = 0
        self.invalid_actions[rows] = 0
        self._elapsed[rows] = 0
        self._wasted[rows] = 0
        self._autoreset[rows] = False
        self._measure(rows)
        self._started = True

    def step(self, actions: Any) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray,
                                          np.ndarray, dict]:
        """Step every env; with ``NEXT_STEP`` an env that ended last step resets instead
        (its action ignored, reward 0)."""
        if not self._started:
            raise RuntimeError("step: call reset() first")
        count = self.num_envs
        places = self.batch_size * (self.query_type.size if self.action_mode == "slates" else 1)
        high = len(self.trajectories) if self.action_mode == "slates" else self.num_candidates
        indices = action_indices(actions, (count, places), high)
        restart = self._autoreset.copy()
        going = np.flatnonzero(~restart)
        rewards = np.zeros(count)
        if going.size:
            rewards[going] = self._advance(going, indices[going])
        if restart.any():
            rows = np.flatnonzero(restart)
            self._reset_rows(rows, [None] * len(rows))
        self._draw_candidates(np.arange(count))
        terminated = np.zeros(count, dtype=bool)
        terminated[going] = self.num_queries[going] >= self.budget
        truncated = np.zeros(count, dtype=bool)
        self._elapsed[going] += 1
        if self.max_episode_steps is not None:
            truncated[going] = self._elapsed[going] >= self.max_episode_steps
        ended = terminated | truncated
        observation, infos = self._observe(), self._infos(np.ones(count, dtype=bool))
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            observation, infos = self._restart_same_step(ended, observation)
        return observation, rewards, terminated, truncated, infos

    def _advance(self, rows: np.ndarray, indices: np.ndarray) -> np.ndarray:
        """Ask what ``rows``' actions (r, places) ask, within each budget; their rewards."""
        ok = self._actions.places(indices, self._mask[rows] if self.num_candidates else None,
                                  self._asked_keys[rows])  # (r, b)
        asking = ok.sum(axis=1)
        counts, wasted = within_budget(asking, self.batch_size - asking,
                                       self.budget - self.num_queries[rows])
        asks = ok & (np.cumsum(ok, axis=1) <= counts[:, None])
        if self.action_mode == "slates":
            slates = indices.reshape(len(rows), self.batch_size, self.query_type.size)
        else:
            slates = self._slates[rows[:, None], indices]  # (r, b, K)
        before = self._reward_measures(rows)
        bits = np.zeros(asks.shape)
        for row in rows.tolist():
            self._records[row] = []
        for place in range(self.batch_size):
            chosen = np.flatnonzero(asks[:, place])
            if chosen.size:
                bits[chosen, place] = self._ask(rows[chosen], slates[chosen, place])
        self.num_queries[rows] += asks.sum(axis=1) + wasted
        self.invalid_actions[rows] += wasted
        self._wasted[rows] = wasted
        return self._reward(bits, before, self._reward_measures(rows))

    def _reward_measures(self, rows: np.ndarray) -> np.ndarray:
        """The measure the reward is the change of, for ``rows`` (0 for ``info_gain``)."""
        if self._reward_measure is None:
            return np.zeros(len(rows))
        return self._measures[self._reward_measure][rows].copy()

    def _ask(self, rows: np.ndarray, slates: np.ndarray) -> np.ndarray:
        """Ask one slate (K,) per row: answer, update, measure; the expected bits (r,)."""
        features = self.trajectories.features[slates]  # (r, K, d)
        log_probs = self.belief.log_likelihoods(features, rows)
        bits = mutual_information(log_probs, self.belief.weights[rows])
        responses = self._answers(rows, features)
        self.belief.update(rows, features, responses, log_probs)
        self._asked_keys[rows, self._num_asked[rows]] = slate_keys(slates, len(self.trajectories))
        self._num_asked[rows] += 1
        self._measure(rows)
        answer = self.query_type.answer
        for row, slate, response, gained in zip(rows.tolist(), slates.tolist(),
                                                responses.tolist(), bits.tolist(), strict=True):
            self._records[row].append(Asked(
                tuple(slate), answer(response), gained,
                *(float(self._measures[name][row]) for name in MEASURES)))
        return bits

    def _answers(self, rows: np.ndarray, features: np.ndarray) -> np.ndarray:
        """Each row's person's answer (response index, (r,)) as ``SoftmaxUser.respond``
        draws it from the query's answer stream (its first uniform)."""
        rewards = np.matmul(features, self.true_weights[rows][..., None])[..., 0]  # (r, K)
        probabilities = answer_probabilities(self.query_type, rewards, self.beta, self.delta)
        return draw_answers(probabilities, self._uniforms[rows, self._num_asked[rows]])

    def _measure(self, rows: np.ndarray) -> None:
        """What LearningLoop measures, for ``rows``."""
        samples, weights = self.belief.samples[rows], self.belief.weights[rows]
        measures = self._measures
        measures["alignment"][rows] = alignments(samples, weights, self._truths[rows])
        measures["mean_cosine"][rows] = mean_cosines(samples, weights, self._truths[rows])
        if not self._ranking:
            return
        estimates = linear_mean_utilities(samples, self.belief.betas[rows], weights,
                                          self.trajectories.features)
        measures["kendall_tau"][rows] = self._rankings.kendall_taus(estimates, rows)
        measures["regret"][rows] = self._rankings.regrets(estimates, rows)

    def _draw_candidates(self, rows: np.ndarray) -> None:
        if self.num_candidates is None:
            return
        slates, mask = self._actions.draw(self._asked_keys[rows],
                                          [self._streams[row].candidates for row in rows.tolist()])
        self._slates[rows], self._mask[rows] = slates, mask

    def _restart_same_step(self, ended: np.ndarray, observation: dict
                           ) -> tuple[dict[str, np.ndarray], dict]:
        """SAME_STEP autoreset: reset the ``ended`` envs now, their last observation and
        info in ``final_obs`` / ``final_info``."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        for row in np.flatnonzero(ended).tolist():
            final_obs[row] = {name: part[row] for name, part in observation.items()}
        final_info = self._infos(ended)
        rows = np.flatnonzero(ended)
        self._reset_rows(rows, [None] * len(rows))
        self._draw_candidates(rows)
        infos = self._infos(np.ones(self.num_envs, dtype=bool))
        infos.update({"final_obs": final_obs, "_final_obs": ended.copy(),
                      "final_info": final_info, "_final_info": ended.copy()})
        return self._observe(), infos

    # ------------------------------------------------------------------ views
    def _observe(self) -> dict[str, np.ndarray]:
        stack = self.belief
        if self.num_candidates is None:
            return self._encoder.encode_stack(stack.samples, stack.betas, stack.weights,
                                              self.num_queries, self.trajectories)
        return self._encoder.encode_stack(stack.samples, stack.betas, stack.weights,
                                          self.num_queries, self.trajectories,
                                          self._slates, self._mask)

    def _infos(self, rows: np.ndarray) -> dict[str, Any]:
        """The envs' infos as SyncVectorEnv gathers them: one array per key (object arrays
        for lists) and a ``_key`` mask; ``rows`` (E,) says which envs report."""
        count = self.num_envs
        reported = MEASURES if self._ranking else WEIGHT_MEASURES
        measures = {name: self._measures[name] for name in reported}
        lists = {name: np.full(count, None, dtype=object) for name in
                 ("query", "answer", *(f"{m}s" for m in measures), "expected_bits")}
        for row in np.flatnonzero(rows).tolist():
            now = {name: float(values[row]) for name, values in measures.items()}
            for name, values in step_lists(self._records[row], int(self._wasted[row]),
                                           now).items():
                lists[name][row] = values
        infos: dict[str, Any] = {
            **{name: np.where(rows, values, 0.0) for name, values in measures.items()},
            "num_queries": np.where(rows, self.num_queries, 0), **lists,
            "invalid_actions": np.where(rows, self.invalid_actions, 0)}
        if self.num_candidates is not None:
            infos["action_mask"] = np.where(rows[:, None], self._mask, 0).astype(np.int8)
        ended = rows & (self.num_queries >= self.budget)
        if ended.any() and self._ranking:
            accuracy = np.zeros(count)
            for row in np.flatnonzero(ended).tolist():
                accuracy[row] = self._heldout[row].accuracy(self.belief.row(row))
            infos["heldout_accuracy"] = accuracy
            infos["_heldout_accuracy"] = ended.copy()
        for name in list(infos):
            if not name.startswith("_"):
                infos.setdefault(f"_{name}", rows.copy())
        return infos

    def action_masks(self) -> np.ndarray:
        """Legal actions of every env, as MaskablePPO expects: (E, b·C) booleans (slate
        mode: (E, K·b·N), all True)."""
        if self.num_candidates is None:
            return np.ones((self.num_envs, self._actions.masks().size), dtype=bool)
        return np.tile(self._mask.astype(bool), self.batch_size)
