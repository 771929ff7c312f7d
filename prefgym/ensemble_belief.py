"""A belief over a non-linear reward: a bootstrap ensemble of small reward networks.

:class:`EnsembleBelief` keeps M reward functions of the trajectory features, each one
equally weighted "sample" of the belief; where they disagree is what the acquisitions
(mutual information, volume removal, the planners) see. It keeps the
:class:`~prefgym.beliefs.UtilityBelief` contract and has no weight vectors:
:func:`prefgym.alignment` refuses it (TypeError), and the loop and the env record alignment
as NaN / leave it out of ``info``.

**Model.** Member m's reward is ``f_m(x) = g_m(x) + s·p_m(x)`` (s = ``prior_scale``), with

- ``g_m(x) = v_m·x + w2_m·tanh(W1_m x + b1_m)``: a one-hidden-layer tanh network with a
  linear skip connection (``hidden`` units), the part that is trained. Its hidden layer
  starts at a random draw (``W1 ~ N(0, 1/d)``, ``b1 ~ N(0, 1)``) and its output weights
  ``v, w2`` at exactly 0, so every ``g_m`` starts at 0;
- ``p_m``: a network of the same shape drawn at construction (``v, W1 ~ N(0, 1/d)``,
  ``b1 ~ N(0, 1)``, ``w2 ~ N(0, 1/hidden)``) and never trained — a *randomized prior
  function* (Osband, Aslanides & Cassirer, 2018). Before any answer the members already
  disagree, by about ``1.2·s`` utility units per trajectory for standardised features
  (the belief assumes features of order 1, e.g. standardised columns).

The utility of trajectory x under member m is ``β·f_m(x)``; the answer model is the query
type's softmax likelihood of those utilities (:mod:`prefgym.queries`), with margin δ.

**Bootstrap.** When an answer arrives every member draws a Poisson(1) count ``c_{m,i}``
for it from the belief's generator and keeps it (the online bootstrap, as in bootstrapped
DQN): each member sees its own resample of the answers.

**Training.** Member m minimises
``L_m(θ_m) = −Σ_i c_{m,i} log P(r_i | β·f_m(slate_i)) + λ/2·‖θ_m‖²`` over its trainable
parameters ``θ_m = (v, W1, b1, w2)`` (λ = ``weight_decay``). After each answer all members
are retrained together — one array, no loop over members or answers — for
``train_steps`` full-batch Adam steps, warm-started from their current parameters (the
Adam moments start afresh at every update). The gradient of the log-likelihood in the
utilities comes from :meth:`QueryType.log_likelihood_derivatives
<prefgym.queries.QueryType.log_likelihood_derivatives>` and is back-propagated through the
network by hand. Everything is deterministic given the generator: the same seed and the
same answers give identical utilities.

**Defaults and why.** ``num_samples=16``, ``hidden=32``, ``prior_scale=2``,
``weight_decay=0.1``, ``train_steps=60``, ``learning_rate=0.03``.

*Mutual-information queries* (``scripts/tune_ensemble.py``; MI over 1000 random candidate
pairs, 30 queries, the ``"gp"`` person on Synthetic-v0 with pool_size 1000, d = 4, tuning
seeds 100–119, Kendall τ after 30 queries, paired with the linear ``"particles"`` belief,
whose τ is 0.200): the earlier default ``prior_scale=1`` gave τ 0.235 (+0.035, 95 %
interval [−0.051, +0.127]); ``prior_scale=2`` gave 0.276 (+0.076 [+0.017, +0.132]), the
best of the settings tried — ``prior_scale`` 0.5: +0.051; λ 0.01: +0.049, λ 1: +0.027;
M = 32: +0.064 [−0.009, +0.132]; M = 64 with 30 steps: +0.063 [+0.014, +0.112];
M = 64, 30 steps, ``prior_scale`` 2: +0.038; M = 32, 30 steps, ``prior_scale`` 2: +0.030.
Those differences between settings are within the seed-to-seed spread (intervals about
±0.07 wide), so none is clearly best; more members did not help reliably and cost
proportionally more per update, so M stays 16. The target of +0.10 over the linear belief
was not reached. Nor does MI beat random queries with this belief there: random pairs gave
τ 0.293, MI − random −0.017 [−0.070, +0.045]. With ``prior_scale=2`` and MI, against the
linear belief on the same seeds: ``driver_speed_band`` (Driver-v0) 0.507 vs 0.539 (−0.032
[−0.099, +0.023]), ``mountaincar_height`` (MountainCar-v0) 0.639 vs 0.843 (−0.205 [−0.272,
−0.136]), a linear person (Synthetic, 1000) 0.718 vs 0.840 (−0.122 [−0.200, −0.057]);
``prior_scale=1`` was not run on those people.

*Random queries* (the first tuning): 1000 standard-normal trajectories in d = 4, a softmax
person (β = 1) answering 30 random pairs, Kendall τ between the mean utility and the true
reward over the pool, 10 seeds. For the reward ``−(x0 − 0.5)² + x1·x2`` the ensemble (then
with ``prior_scale=1``) reached τ = 0.35 ± 0.11, a linear
:class:`~prefgym.beliefs.ParticleBelief` 0.19 on the same answers; for a linear person
0.69 ± 0.09 against the linear belief's 0.74. τ was flat for λ in 0.01–0.1 and fell for
larger λ (0.30 at 0.3, 0.21 at 1, which pulls the networks to their linear part); 0.1 is
the most regularised value on the plateau. 30, 60 and 150 warm-started steps gave the same
τ within its spread (0.35, 0.35, 0.33) and 60 leaves room for a new query type's first
answers; a rate of 0.1 was no better (0.32). ``prior_scale`` 0.5–2 and ``hidden`` 16–64
changed τ by under 0.02 there; ``prior_scale`` sets how far the members disagree before the
answers arrive, and so how much mutual information the first queries see.

**Cost.** An update costs ``train_steps`` forward and backward passes over the answered
slates, ``O(train_steps · M · n·K · hidden · d)``: 20–26 ms of CPU time
(``time.process_time``) at 30 pairwise answers with M = 16 and 60 steps, about 60 ms with
M = 32 and 45 ms with M = 64 and 30 steps (one core, measured on a shared machine).
``utilities`` of N rows costs ``O(N · M · hidden · d)`` (both networks of every member):
3.7 ms for N = 1000, d = 4, M = 16.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prefgym._threads import one_blas_thread
from prefgym._validation import (
    as_feature_rows,
    as_generator,
    is_integer,
    non_negative_float,
    positive_float,
    positive_int,
)
from prefgym.beliefs import AnswerGroups, EquallyWeighted, check_query, unchanged_on_error
from prefgym.queries import Query, QueryType

PRIOR_SCALE = 2.0
"""Default scale s of each member's fixed random prior network."""

WEIGHT_DECAY = 0.1
"""Default L2 penalty λ on each member's trainable parameters."""

TRAIN_STEPS = 60
"""Default full-batch Adam steps after each answer."""

LEARNING_RATE = 0.03
"""Default Adam step size."""

_ADAM_BETAS = (0.9, 0.999)
_ADAM_EPSILON = 1e-8
_CHUNK_ELEMENTS = 1 << 22  # hidden units of :meth:`EnsembleBelief.utilities` at once: 32 MiB


class _Networks:
    """The parameters of M one-hidden-layer tanh networks with a linear skip, as one array.

    ``params`` is (M, P) with P = d + H·d + 2H; ``v`` (M, d), ``w1`` (M, H, d), ``b1``
    (M, H) and ``w2`` (M, H) are views into it, so an optimizer step on ``params`` moves
    them all.
    """

    def __init__(self, params: np.ndarray, dim: int, hidden: int) -> None:
        self.params = params
        self.dim, self.hidden = dim, hidden
        count = params.shape[0]
        start = dim + hidden * dim
        self.v = params[:, :dim]
        self.w1 = params[:, dim:start].reshape(count, hidden, dim)
        self.b1 = params[:, start:start + hidden]
        self.w2 = params[:, start + hidden:]

    def __reduce__(self) -> tuple:
        # rebuilt from params: a copied or pickled view would no longer be one (training
        # moved params, the utilities read the stale copies)
        return (_Networks, (self.params, self.dim, self.hidden))

    @staticmethod
    def size(dim: int, hidden: int) -> int:
        """Parameters per network, P."""
        return dim + hidden * dim + 2 * hidden

    def hidden_units(self, points: np.ndarray) -> np.ndarray:
        """``tanh(W1 x + b1)`` of every network at every point: (n, d) → (M, n, H)."""
        units = np.matmul(points, self.w1.transpose(0, 2, 1))
        units += self.b1[:, None, :]
        return np.tanh(units, out=units)

    def outputs(self, points: np.ndarray, units: np.ndarray) -> np.ndarray:
        """``v·x + w2·h`` of every network: points (n, d), units (M, n, H) → (M, n)."""
        out = np.matmul(units, self.w2[:, :, None])[..., 0]
        out += self.v @ points.T
        return out

    def gradient(self, points: np.ndarray, units: np.ndarray,
                 output_gradient: np.ndarray) -> np.ndarray:
        """Back-propagate ``∂L/∂f`` (M, n) at ``points`` (n, d) with hidden ``units``
        (M, n, H) to the parameters: (M, P), laid out as ``params``."""
        count = self.params.shape[0]
        grad = np.empty_like(self.params)
        dim, hidden = self.dim, self.hidden
        start = dim + hidden * dim
        grad[:, :dim] = output_gradient @ points
        grad[:, start + hidden:] = np.matmul(output_gradient[:, None, :], units)[:, 0]
        pre = 1.0 - units * units  # tanh' at the pre-activations
        pre *= output_gradient[:, :, None]
        pre *= self.w2[:, None, :]  # ∂L/∂(W1 x + b1), (M, n, H)
        grad[:, start:start + hidden] = pre.sum(axis=1)
        grad[:, dim:start] = np.matmul(pre.transpose(0, 2, 1), points).reshape(count, -1)
        return grad


class _Answers:
    """The answers so far as training reads them, from an :class:`~prefgym.beliefs.
    AnswerGroups` of slate features and bootstrap counts.

    ``points`` stacks every answered slate's rows (all types, in type order) into one
    (Σ n_t·K_t, d) array; ``groups`` gives each type's (type, offset, n, K, responses
    (n,), counts (M, n)).
    """

    def __init__(self) -> None:
        self._store = AnswerGroups()
        self.points = np.empty((0, 0))
        self.groups: list[tuple[QueryType, int, int, int, np.ndarray, np.ndarray]] = []

    @property
    def num_answers(self) -> int:
        return self._store.num_answers

    def copy(self) -> _Answers:
        """An independent store with the same answers (the arrays themselves are shared)."""
        twin = _Answers()
        twin._store, twin.points, twin.groups = self._store.copy(), self.points, self.groups
        return twin

    def add(self, query: Query, response: int, counts: np.ndarray) -> None:
        self._store.add(query.query_type, response, query.features, counts)
        blocks, groups, offset = [], [], 0
        for kind, responses, slates, kind_counts in self._store.groups():
            num, size = slates.shape[:2]  # (n, K, d)
            blocks.append(slates.reshape(num * size, -1))
            groups.append((kind, offset, num, size, responses,
                           np.ascontiguousarray(kind_counts.T, dtype=np.float64)))
            offset += num * size
        self.points = np.concatenate(blocks)
        self.groups = groups


class EnsembleBelief(EquallyWeighted):
    """Bootstrap ensemble of M reward networks with randomized priors (see the module
    docstring): a belief over a non-linear reward of the trajectory features.

    Parameters
    ----------
    dim : int
        Feature dimension d ≥ 1.
    num_samples : int
        Ensemble members M ≥ 2, each an equally weighted sample of the belief.
    hidden : int
        Hidden tanh units per network (trained and prior alike), ≥ 1.
    prior_scale : float
        Scale s ≥ 0 of each member's fixed random prior network (0: no prior function,
        the members then differ only by their bootstrap counts and initial hidden layers).
    weight_decay : float
        L2 penalty λ ≥ 0 on each member's trainable parameters.
    train_steps : int
        Full-batch Adam steps after each answer, ≥ 1.
    learning_rate : float
        Adam step size > 0.
    beta, delta : float
        The assumed answer model: rationality β (utilities are ``β·f_m``) and
        weak-comparison margin δ (both > 0).
    rng : numpy.random.Generator or int, optional
        Draws the networks at construction and the bootstrap counts of each answer.

    Attributes
    ----------
    history : list of (Query, answer)
        Every answer incorporated so far, in order.
    """

    def __init__(
        self,
        dim: int,
        num_samples: int = 16,
        *,
        hidden: int = 32,
        prior_scale: float = PRIOR_SCALE,
        weight_decay: float = WEIGHT_DECAY,
        train_steps: int = TRAIN_STEPS,
        learning_rate: float = LEARNING_RATE,
        beta: float = 1.0,
        delta: float = 1.0,
        rng: Any = None,
    ) -> None:
        self.dim = positive_int(dim, "dim")
        if is_integer(num_samples) and num_samples == 1:
            raise ValueError("num_samples: an ensemble of 1 member has no disagreement; "
                             "expected an integer ≥ 2")
        self.num_samples = positive_int(num_samples, "num_samples", minimum=2)
        self.hidden = positive_int(hidden, "hidden")
        self.prior_scale = non_negative_float(prior_scale, "prior_scale")
        self.weight_decay = non_negative_float(weight_decay, "weight_decay")
        self.train_steps = positive_int(train_steps, "train_steps")
        self.learning_rate = positive_float(learning_rate, "learning_rate")
        self.beta = positive_float(beta, "beta")
        self.delta = positive_float(delta, "delta")
        self.rng = as_generator(rng)
        self.history: list[tuple[Query, Any]] = []
        self._answers = _Answers()

        count, dim, hidden = self.num_samples, self.dim, self.hidden
        size = _Networks.size(dim, hidden)
        trained = np.zeros((count, size))
        self._net = _Networks(trained, dim, hidden)
        self._net.w1[...] = self.rng.standard_normal((count, hidden, dim)) / np.sqrt(dim)
        self._net.b1[...] = self.rng.standard_normal((count, hidden))
        prior = np.empty((count, size))
        self._prior = _Networks(prior, dim, hidden)
        self._prior.v[...] = self.rng.standard_normal((count, dim)) / np.sqrt(dim)
        self._prior.w1[...] = self.rng.standard_normal((count, hidden, dim)) / np.sqrt(dim)
        self._prior.b1[...] = self.rng.standard_normal((count, hidden))
        self._prior.w2[...] = self.rng.standard_normal((count, hidden)) / np.sqrt(hidden)
        self._prior_at_points = np.empty((count, 0))  # s·p_m at the answered slates' rows
        self._log_density = np.zeros(count)
        self._combine()

    # ----------------------------------------------------------------- read-only views
    @property
    def num_answers(self) -> int:
        """Number of answers incorporated so far."""
        return self._answers.num_answers

    def utilities(self, features: np.ndarray) -> np.ndarray:
        """Utility ``β·f_m(x)`` of each feature row under each member: (..., d) → (..., M).

        Deterministic between updates; float64.
        """
        array = as_feature_rows(features, self.dim)
        rows = array.reshape(-1, self.dim)
        net = self._combined
        values = np.empty((self.num_samples, len(rows)))  # (M, n)
        step = max(1, _CHUNK_ELEMENTS // (self.num_samples * net.hidden))
        for start in range(0, len(rows), step):  # hidden units (M, chunk, H) at a time
            chunk = rows[start:start + step]
            values[:, start:start + len(chunk)] = net.outputs(chunk, net.hidden_units(chunk))
        values *= self.beta
        return values.T.reshape(*array.shape[:-1], self.num_samples)

    def log_density(self) -> np.ndarray:
        """Each member's fit to the answers, shape (M,).

        ``Σ_i log P(r_i | β·f_m(slate_i)) − λ/2·‖θ_m‖²``: the log-likelihood of *all* the
        answers so far (every answer once, not weighted by the member's bootstrap counts)
        minus the member's weight-decay penalty — the unnormalised log posterior density
        of its trainable parameters under a Gaussian prior of precision λ. Zero-data value:
        ``−λ/2·‖θ_m‖²`` of the initial hidden layer.
        """
        return self._log_density.copy()

    # ------------------------------------------------------------------ updates
    @one_blas_thread
    def update(self, query: Query, answer: Any) -> None:
        """Condition on the person's ``answer`` to ``query``: draw each member's bootstrap
        count for it and retrain every member (with one BLAS thread). If that fails (an
        interrupt mid-training) the belief is put back as it was."""
        check_query(query, self.dim)
        response = query.query_type.response_index(answer)
        params = self._net.params.copy()

        def restore_params() -> None:
            self._net.params[...] = params  # trained in place (v, w1, b1, w2 view it)

        with unchanged_on_error(self, {"_answers": self._answers.copy(),
                                       "history": list(self.history)}, restore_params):
            counts = self.rng.poisson(1.0, size=self.num_samples)
            self._answers.add(query, response, counts)
            self.history.append((query, answer))
            points = self._answers.points
            if self.prior_scale > 0:
                self._prior_at_points = self.prior_scale * self._prior.outputs(
                    points, self._prior.hidden_units(points))
            else:
                self._prior_at_points = np.zeros((self.num_samples, points.shape[0]))
            self._train()

    # ------------------------------------------------------------------ training
    def _loss_and_gradient(self, params: np.ndarray, bootstrap: bool = True,
                           with_loss: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
        """Each member's loss and its gradient at trainable parameters ``params`` (M, P).

        ``−Σ_i c_{m,i} log P(r_i | β·f_m(slate_i)) + λ/2·‖θ_m‖²``, with the bootstrap
        counts ``c`` (or every count 1 when ``bootstrap`` is False) → loss (M,) (None
        without ``with_loss``: a training step needs only the gradient), gradient (M, P).
        """
        net = _Networks(params, self.dim, self.hidden)
        points = self._answers.points
        units = net.hidden_units(points)
        rewards = net.outputs(points, units)
        rewards += self._prior_at_points
        rewards *= self.beta  # utilities β·f, (M, Σ n·K)
        count = self.num_samples
        loss = (0.5 * self.weight_decay * np.einsum("mp,mp->m", params, params)
                if with_loss else None)
        output_gradient = np.empty_like(rewards)
        for kind, offset, num, size, responses, counts in self._answers.groups:
            block = rewards[:, offset:offset + num * size].reshape(count, num, size)
            grad, _ = kind.log_likelihood_derivatives(
                block, np.broadcast_to(responses, (count, num)), self.delta)
            weights = counts if bootstrap else np.ones_like(counts)
            if with_loss:
                chosen = kind.chosen_log_likelihoods(block, responses, self.delta)  # (M, n)
                loss -= np.einsum("mn,mn->m", weights, chosen)
            grad *= (-self.beta * weights)[:, :, None]
            output_gradient[:, offset:offset + num * size] = grad.reshape(count, num * size)
        gradient = net.gradient(points, units, output_gradient)
        gradient += self.weight_decay * params
        return loss, gradient

    def _train(self) -> None:
        """``train_steps`` full-batch Adam steps on every member at once, from the current
        parameters; then refresh :meth:`log_density` and the utilities."""
        params = self._net.params
        first = np.zeros_like(params)
        second = np.zeros_like(params)
        (decay1, decay2), rate = _ADAM_BETAS, self.learning_rate
        for step in range(1, self.train_steps + 1):
            _, gradient = self._loss_and_gradient(params, with_loss=False)
            first *= decay1
            first += (1 - decay1) * gradient
            gradient *= gradient
            second *= decay2
            second += (1 - decay2) * gradient
            scale = rate * np.sqrt(1 - decay2**step) / (1 - decay1**step)
            step_size = np.sqrt(second)
            step_size += _ADAM_EPSILON
            np.divide(first, step_size, out=step_size)
            step_size *= scale
            params -= step_size
        loss, _ = self._loss_and_gradient(params, bootstrap=False)
        self._log_density = -loss
        self._combine()

    def _combine(self) -> None:
        """Concatenate each member's trained and prior networks into one network of 2H
        hidden units (``f_m = g_m + s·p_m``) for :meth:`utilities`; refreshes the
        zero-data :meth:`log_density` too when there are no answers."""
        dim, hidden, count = self.dim, self.hidden, self.num_samples
        combined = _Networks(np.empty((count, _Networks.size(dim, 2 * hidden))), dim, 2 * hidden)
        combined.v[...] = self._net.v + self.prior_scale * self._prior.v
        combined.w1[:, :hidden] = self._net.w1
        combined.w1[:, hidden:] = self._prior.w1
        combined.b1[:, :hidden] = self._net.b1
        combined.b1[:, hidden:] = self._prior.b1
        combined.w2[:, :hidden] = self._net.w2
        combined.w2[:, hidden:] = self.prior_scale * self._prior.w2
        self._combined = combined
        if self.num_answers == 0:
            params = self._net.params
            self._log_density = -0.5 * self.weight_decay * np.einsum("mp,mp->m", params, params)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(dim={self.dim}, num_samples={self.num_samples}, "
                f"hidden={self.hidden}, answers={self.num_answers})")
