"""Choosing the kind of question and the question, under a budget of the person's time.

Candidate draws after a demonstration (a known limit, kept: changing it would change the
episodes, and the training runs, of every policy that asks for one). Every step redraws
each slate kind's list from the candidate stream, C + A slates where A counts the slates
asked so far, of any size. A demonstration asks no slate, so it adds nothing to A: the
lists after it draw one slate fewer than after a question, and the stream shifts. Two
episodes that differ only in asking for a demonstration instead of a question therefore
meet different candidates from then on, while episodes that differ only in the kind of
slate asked draw the same slates (their lists differ only where an asked one is left out).
A masked action adds nothing to A either (as in the base env).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from prefgym._validation import boolean, choice, positive_float, positive_int
from prefgym.belief_factory import LINEAR_BELIEFS
from prefgym.beliefs import Belief, UtilityBelief
from prefgym.candidates import check_keyable
from prefgym.envs.actions import ACTION_MODES, CandidateActions, action_indices
from prefgym.envs.observation import ObservationEncoder
from prefgym.envs.query_env import MAX_BUDGET, QuerySelectionEnv, read_only
from prefgym.optimizer import QueryOptimizer
from prefgym.query_kinds import (
    QUERY_KINDS,
    QueryKind,
    check_costs,
    check_kinds,
    demonstration_information,
)

_KIND_NAMES = tuple(QUERY_KINDS)
_SLACK = 1e-9  # seconds: ratios and sums of costs miss by an ulp (0.3 / 0.1 = 2.9999999999999996)


def _padded_keys(keys: np.ndarray, count: int, span: int) -> np.ndarray:
    """A kind's asked slate keys (A_K,) and ``count − A_K`` keys no slate of its size has
    (from ``span`` = N^K up): a list draws C + ``count`` slates whatever the sizes of the
    slates asked, so its random stream depends on how many slates were asked, not on their
    kinds (policies that asked other slate kinds meet the same candidates more often; a
    demonstration asks no slate: see the module docstring)."""
    return np.concatenate([keys, span + np.arange(count - len(keys), dtype=np.int64)])


class _KindCandidates:
    """The candidate lists of every slate kind and the demonstration request, as one
    list of ``total`` actions: kind after kind in :data:`QUERY_KINDS` order (C slates per
    slate kind, one action for a demonstration)."""

    def __init__(self, kinds: tuple[QueryKind, ...], pool_size: int, count: int) -> None:
        self.lists = [None if kind.query_type is None
                      else CandidateActions(pool_size, kind.size, 1, count) for kind in kinds]
        sizes = [1 if actions is None else actions.num_candidates for actions in self.lists]
        self.starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.total = int(self.starts[-1])
        self.kind_of = np.repeat(np.arange(len(kinds)), sizes)
        """Which kind (an index into ``kinds``) each action asks, (total,)."""
        self.mask = np.zeros(self.total, dtype=np.int8)

    def refresh(self, asked: Callable[[int], np.ndarray], count: int,
                rng: np.random.Generator, affordable: np.ndarray) -> None:
        """New lists without the asked slates (``asked(K)``: the slate keys of the asked
        slates of K members; ``count``: the slates asked, of any size); kinds not
        ``affordable`` (per kind) masked."""
        for number, actions in enumerate(self.lists):
            span = slice(self.starts[number], self.starts[number + 1])
            if actions is None:  # a demonstration can always be asked for again
                self.mask[span] = 1
            else:
                actions.refresh(_padded_keys(asked(actions.size), count,
                                             actions.pool_size ** actions.size), rng)
                self.mask[span] = actions.mask
            self.mask[span] &= bool(affordable[number])

    def locate(self, action: int) -> tuple[int, int]:
        """The kind (index) and the position in its list of ``action``."""
        number = int(self.kind_of[action])
        return number, action - int(self.starts[number])

    def masks(self) -> np.ndarray:
        """Legal actions as sb3-contrib's MaskablePPO expects: (total,) booleans."""
        return self.mask.astype(bool)


class QueryKindsEnv(QuerySelectionEnv):
    """Choose the kind of question and the question, INQUIRE-style, within a budget of
    the person's time.

    ## Description
    As :class:`~prefgym.envs.query_env.QuerySelectionEnv` (a pool, a simulated person, a
    belief), but every step the policy chooses among the candidates of several kinds of
    question (:data:`prefgym.query_kinds.QUERY_KINDS`): C random unasked pairs to compare,
    C pairs with "about equal" allowed, C triples for the best of three, C triples to rank,
    and a request to demonstrate (the person shows a trajectory of the pool by the
    softmax model with β_D; linear beliefs only). Each kind costs seconds of the person's
    time (``query_costs``; defaults and where they come from: :mod:`prefgym.query_kinds`).

    ## Observation Space
    ``Dict``: ``belief`` as in the base env, its last entry being the time used / the time
    budget; for each slate kind k: ``{k}_candidates`` ``(C, K_k, d)`` and
    ``{k}_utilities`` ``(C, K_k, 2)`` as the base env's ``candidates`` and ``utilities``
    (zero for asked slates; a kind the time left cannot pay for keeps its candidates in
    view, masked in ``action_mask``);
    and over all ``A`` actions (kind after kind, in ``QUERY_KINDS`` order): ``bits`` (A,)
    the expected information of each candidate under the belief (0 when masked),
    ``costs`` (A,) its kind's seconds / the time budget, ``kinds`` (A, 5) a one-hot of its
    kind among the five, and ``action_mask`` (A,).

    ## Action Space
    ``Discrete(A)``. A masked action (an asked slate, padding, or a kind whose cost is more
    than the time left) spends its kind's seconds and asks nothing (``invalid_actions``).

    ## Rewards
    As the base env (``alignment``, ``ranking`` or ``info_gain``) per question; their sum
    over an episode is what was learned within the time budget.

    ## Episode End
    ``terminated`` when the time left is less than the cheapest kind's cost (or after
    ``budget`` questions, by default as many as the cheapest kind fits in the time budget).

    ## Info
    The base env's, with ``kind`` (the step's kind, a list of one name), ``seconds_used``
    and ``seconds_left``.

    ## Arguments
    The base env's options (``action_mode`` "candidates", ``batch_size`` 1 and
    ``query_type`` / ``query_size`` — the held-out questions' kind — only) and
    ``query_kinds`` (names, default all five), ``query_costs`` (dict name → seconds;
    the defaults otherwise), ``time_budget`` (seconds, default 180: 30 pairs at 6 s) and
    ``num_candidates`` (C per slate kind).

    Public views: those of the base env, with ``kind_candidates`` (kind name → its
    candidate slates, read-only) in place of ``candidate_slates``; ``candidate_mask`` is
    over all A actions; ``action_kinds`` names each action's kind, ``action_start`` the
    first action of each kind, :meth:`kind_of` the kind of one action, :meth:`action_bits`
    every action's expected bits under a belief.
    """

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """Every option and its default (the base env's, and the kinds')."""
        return {**super().default_config(), "num_candidates": 16, "budget": None,
                "query_kinds": _KIND_NAMES, "query_costs": None, "time_budget": 180.0}

    def __init__(self, trajectories: Any = "synthetic", render_mode: str | None = None,
                 **options: Any) -> None:
        config = {**self.default_config(), **options}
        kinds = check_kinds(config["query_kinds"])
        costs = check_costs(config["query_costs"], kinds)
        time_budget = positive_float(config["time_budget"], "time_budget")
        if costs.min() > time_budget:
            raise ValueError(f"time_budget: {time_budget:g} s is less than the cheapest "
                             f"question ({costs.min():g} s)")
        # each checked as the base env checks it first: an array was numpy's "ambiguous"
        for name, value, wanted in (
                ("action_mode", choice(config["action_mode"], "action_mode", ACTION_MODES),
                 "candidates"),
                ("batch_size", positive_int(config["batch_size"], "batch_size"), 1)):
            if value != wanted:
                raise ValueError(f"{name}: this env asks one question per step from its "
                                 f"candidates; expected {wanted!r}, got {value!r}")
        if config["num_candidates"] is None:
            raise ValueError("num_candidates: expected C random candidates per kind (an int)")
        for name, drawn in (("candidate_search", boolean(config["candidate_search"],
                                                          "candidate_search")),
                            ("focus_candidates", config["focus_candidates"] is not None)):
            if drawn:
                raise ValueError(f"{name}: this env draws its C candidates per kind "
                                 f"uniformly; got {name}={config[name]!r}")
        budget = (math.floor(time_budget / costs.min() + _SLACK) if config["budget"] is None
                  else positive_int(config["budget"], "budget"))
        if config["budget"] is None and budget > MAX_BUDGET:
            raise ValueError(f"time_budget: {time_budget:g} s holds {budget:,} questions of "
                             f"{costs.min():g} s, more than an episode may ask "
                             f"({MAX_BUDGET:,}); give a budget too, or less time")
        super().__init__(trajectories, render_mode, **{**options, "budget": budget})
        if (any(kind.query_type is None for kind in kinds)
                and self.belief_name not in LINEAR_BELIEFS):
            raise ValueError(f"query_kinds: a demonstration needs a belief over linear "
                             f"weights, not belief={self.belief_name!r}")
        for kind in kinds:
            check_keyable(len(self.trajectories), kind.size)
        too_large = [kind.name for kind in kinds if kind.size > len(self.trajectories)]
        if too_large:
            raise ValueError(f"query_kinds: {', '.join(too_large)} show more trajectories "
                             f"than the pool holds ({len(self.trajectories)})")
        self.kinds, self.costs, self.time_budget = kinds, costs, time_budget
        # C per slate kind (the base env's num_candidates is cut to the slates of its own K)
        self._actions = _KindCandidates(kinds, len(self.trajectories),
                                        positive_int(config["num_candidates"], "num_candidates"))
        self.action_space = spaces.Discrete(self._actions.total)
        self._kind_names = np.array([kind.name for kind in kinds])[self._actions.kind_of]
        bounds = self._bounds(self.config["resample_pool"])
        # The belief summary's last entry is the time used / the time budget.
        self._encoder = ObservationEncoder(self.trajectories, time_budget, 2, None, *bounds)
        self._kind_encoders = {  # C of each kind: fewer when its pool has fewer slates
            kind.name: ObservationEncoder(self.trajectories, time_budget, kind.size,
                                          actions.num_candidates, *bounds)
            for kind, actions in zip(kinds, self._actions.lists, strict=True)
            if actions is not None}
        self._scorers = {kind.name: QueryOptimizer(query_type=kind.query_type,
                                                   precision="float64")
                         for kind in kinds if kind.query_type is not None}
        # What does not change from step to step: each action's cost and kind.
        numbers = np.array([_KIND_NAMES.index(kind.name) for kind in kinds])
        self._costs = (costs[self._actions.kind_of] / time_budget).astype(np.float32)
        self._kinds = np.eye(len(QUERY_KINDS), dtype=np.float32)[numbers[self._actions.kind_of]]
        self.observation_space = self._space()
        self.seconds_used = 0.0

    def _space(self) -> spaces.Dict:
        total = self._actions.total
        parts: dict[str, spaces.Space] = {"belief": self._encoder.space["belief"]}
        for name, encoder in self._kind_encoders.items():
            parts[f"{name}_candidates"] = encoder.space["candidates"]
            parts[f"{name}_utilities"] = encoder.space["utilities"]
        parts["bits"] = spaces.Box(0.0, self.max_bits, (total,), np.float32)
        parts["costs"] = spaces.Box(0.0, float(self.costs.max() / self.time_budget), (total,),
                                    np.float32)
        parts["kinds"] = spaces.Box(0.0, 1.0, (total, len(QUERY_KINDS)), np.float32)
        parts["action_mask"] = spaces.MultiBinary(total)
        return spaces.Dict(parts)

    @property
    def max_bits(self) -> float:
        """The most information one question of any of its kinds can carry, in bits: log2
        of the most answers one has (a demonstration's are the N trajectories)."""
        most = max(len(self.trajectories) if kind.query_type is None
                   else kind.query_type.num_responses for kind in self.kinds)
        return math.log2(most)

    # ------------------------------------------------------------------ episode
    _episode_state = (*QuerySelectionEnv._episode_state, "seconds_used", "_last_kind")

    def _largest_slate(self) -> int:
        return max(1, *(kind.size for kind in self.kinds))  # a demonstration draws as one

    def _spent(self) -> str:
        return f"{super()._spent()}   seconds {self.seconds_used:g}/{self.time_budget:g}"

    def _check_user(self, user: Any) -> None:
        super()._check_user(user)
        if (any(kind.query_type is None for kind in self.kinds)
                and not callable(getattr(user, "demonstrate", None))):
            raise ValueError("options['user']: this env offers demonstrations, and the user "
                             "cannot demonstrate (no demonstrate(pool, rng, num)); leave "
                             "the demonstration out of query_kinds")

    def _reset(self, seed: int | None, options: dict[str, Any]):
        self.seconds_used = 0.0
        self._last_kind: list[str] = []
        return super()._reset(seed, options)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        loop = self._running("step")
        index = int(action_indices(action, (1,), self._actions.total)[0])
        number, position = self._actions.locate(index)
        kind = self.kinds[number]
        before = self._reward_measure()
        asked = []
        if self._actions.mask[index]:
            if kind.query_type is None:
                asked = [loop.demonstrate()]
            else:
                slate = self._actions.lists[number].slates[position]
                asked = loop.ask([slate], kind.query_type)
        wasted = 1 - len(asked)
        self.seconds_used += float(self.costs[number])
        self.num_queries += 1
        self.invalid_actions += wasted
        self._last, self._last_kind = (asked, wasted), [kind.name]
        self._refresh_candidates()
        return (self.observation(), self._reward(asked, before), self._is_terminated(), False,
                self._info())

    def slates_for(self, action: Any) -> tuple[list[tuple[int, ...]], int]:
        """The slate ``action`` would ask now (``()`` for a demonstration) and whether it
        would be wasted (masked), without asking anything."""
        self._running("slates_for")
        index = int(action_indices(action, (1,), self._actions.total)[0])
        number, position = self._actions.locate(index)
        actions = self._actions.lists[number]
        slate = () if actions is None else tuple(int(i) for i in actions.slates[position])
        return ([slate], 0) if self._actions.mask[index] else ([], 1)

    def kind_of(self, action: Any) -> str:
        """The name of the kind of question ``action`` asks."""
        return str(self._kind_names[int(action_indices(action, (1,), self._actions.total)[0])])

    def ask(self, slates: Any):
        raise TypeError("ask: this env's questions are of several kinds, each with its "
                        "cost; choose one with step(action)")

    def _refresh_candidates(self) -> None:
        loop = self._running("step")
        left = self.time_budget - self.seconds_used
        self._actions.refresh(loop.asked_keys_of_size, len(loop.asked_keys),
                              self._streams.candidates, self.costs <= left + _SLACK)

    def _is_terminated(self) -> bool:
        left = self.time_budget - self.seconds_used
        return bool(left < self.costs.min() - _SLACK or self.num_queries >= self.budget)

    def _info(self) -> dict[str, Any]:
        info = super()._info()
        info["kind"] = list(self._last_kind)
        info["seconds_used"] = self.seconds_used
        info["seconds_left"] = self.time_budget - self.seconds_used
        return info

    # ------------------------------------------------------------------ views
    @property
    def candidate_slates(self) -> None:
        """None: the candidates are of several sizes (see :attr:`kind_candidates`)."""
        return None

    @property
    def candidate_mask(self) -> np.ndarray:
        """1 for an action that may be taken, (A,), read-only."""
        return read_only(self._actions.mask)

    @property
    def kind_candidates(self) -> dict[str, np.ndarray]:
        """Each slate kind's candidate slates (C, K_k), read-only; their actions are
        ``action_start[kind] + position``."""
        return {kind.name: read_only(actions.slates)
                for kind, actions in zip(self.kinds, self._actions.lists, strict=True)
                if actions is not None}

    @property
    def action_kinds(self) -> np.ndarray:
        """The name of the kind each action asks, (A,), read-only."""
        return read_only(self._kind_names)

    @property
    def action_start(self) -> dict[str, int]:
        """The first action of each kind's candidates."""
        return {kind.name: int(start)
                for kind, start in zip(self.kinds, self._actions.starts, strict=False)}

    def action_masks(self) -> np.ndarray:
        """Legal actions, as sb3-contrib's MaskablePPO expects: (A,) booleans."""
        return self._actions.masks()

    def action_bits(self, belief: Any = None) -> np.ndarray:
        """The expected information (bits) of every legal action's answer, (A,), 0 for a
        masked one: under ``belief``, by default the env's own (the observation's
        ``bits``, unclipped and in float64) — any other belief over the same pool, such as
        a copy updated on a hypothetical answer, is scored on the same candidates."""
        loop = self._running("action_bits")
        belief = loop.belief if belief is None else self._checked_belief(belief)
        bits = np.zeros(self._actions.total)
        for number, (kind, actions) in enumerate(zip(self.kinds, self._actions.lists,
                                                      strict=True)):
            start = int(self._actions.starts[number])
            if actions is None:
                if self._actions.mask[start]:
                    bits[start] = demonstration_information(belief, self.trajectories)
                continue
            legal = np.flatnonzero(self._actions.mask[start:start + actions.num_candidates])
            if len(legal):
                bits[start + legal] = self._scorers[kind.name].scores(
                    belief, self.trajectories, actions.slates[legal])
        return bits

    def _checked_belief(self, belief: Any) -> UtilityBelief:
        """``belief`` if :meth:`action_bits` can score every kind on offer under it."""
        if not isinstance(belief, UtilityBelief):
            raise TypeError(f"belief: expected a prefgym belief (see "
                            f"prefgym.beliefs.UtilityBelief), got {type(belief).__name__}")
        if belief.dim != self.trajectories.dim:
            raise ValueError(f"belief: d = {belief.dim}, the pool's features d = "
                             f"{self.trajectories.dim}")
        if None in self._actions.lists and not isinstance(belief, Belief):
            raise ValueError(f"belief: a demonstration's information needs a belief over "
                             f"linear weights, and this env offers demonstrations; got a "
                             f"{type(belief).__name__}")
        return belief

    def observation(self) -> dict[str, np.ndarray]:
        """The current observation (what the last ``reset``/``step`` returned)."""
        loop = self._running("observation")
        belief, pool = loop.belief, self.trajectories
        out = {"belief": self._encoder.encode(belief, pool, self.seconds_used)["belief"]}
        for kind, actions in zip(self.kinds, self._actions.lists, strict=True):
            if actions is not None:
                encoded = self._kind_encoders[kind.name].encode(
                    belief, pool, self.seconds_used, actions.slates, actions.mask)
                out[f"{kind.name}_candidates"] = encoded["candidates"]
                out[f"{kind.name}_utilities"] = encoded["utilities"]
        space = self.observation_space
        out["bits"] = np.clip(self.action_bits(), 0.0, space["bits"].high).astype(np.float32)
        out["costs"], out["kinds"] = self._costs.copy(), self._kinds.copy()
        out["action_mask"] = self._actions.mask.copy()
        return {name: out[name] for name in space}
