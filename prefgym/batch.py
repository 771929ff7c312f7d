"""Batch methods: choose b queries at once from the best-scored candidates.

Every method takes a :class:`BatchCandidates` — the top-B candidates (100 by default, at
least b; :func:`top_indices`): their acquisition scores (B,), their slates' features
(B, K, d), and the belief and query type they were scored under — and the batch size
b ≤ B, and returns b distinct indices into the B candidates:

- diversity heuristics over the queries' features: :func:`greedy` (no diversity),
  :func:`medoids`, :func:`boundary_medoids`, :func:`successive_elimination`, :func:`dpp`
  (distances between queries from :func:`query_distances`);
- :func:`joint_information`: the batch whose answers together tell most about the reward,
  from each sample's answer probabilities.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.special import xlogy

from prefgym._numerics import rescaled, scale_exponent
from prefgym.acquisition import CandidateBlock
from prefgym.beliefs import UtilityBelief, systematic_resample
from prefgym.candidates import top_set
from prefgym.queries import QueryType

_DISTANCE_ELEMENTS = 1 << 20  # slate differences held at once by query_distances

# Above 6 dimensions nearly every point is a hull vertex and Qhull's cost explodes (100
# random points in 8-D: 91 vertices, 46,000 facets, 0.5 s; 600 points in 6-D: 0.07 s).
_MAX_HULL_DIM = 6
_MAX_MEDOID_ITERATIONS = 100

JOINT_CONFIGURATIONS = 1024
"""The most joint answers to a batch's first slots that :func:`joint_information` keeps:
all of them while there are no more (pairs: every b ≤ 10), else this many drawn from them
by systematic resampling."""


@dataclass(frozen=True)
class BatchCandidates:
    """The candidates a batch method chooses among (the optimizer's top B).

    Attributes
    ----------
    scores : ndarray, shape (B,)
        Acquisition scores, larger is better.
    slate_features : ndarray, shape (B, K, d)
        Features of each candidate's K trajectories.
    belief : UtilityBelief
        The belief the candidates were scored under.
    query_type : QueryType
        The kind of question every candidate is.
    """

    scores: np.ndarray
    slate_features: np.ndarray
    belief: UtilityBelief
    query_type: QueryType

    @cached_property
    def log_probs(self) -> np.ndarray:
        """log P(answer r | candidate c, sample m), shape (B, M, R) (made on first use, as
        :class:`~prefgym.acquisition.CandidateBlock` makes them, over the B·K members)."""
        count, size, dim = self.slate_features.shape
        members = self.belief.utilities(self.slate_features.reshape(-1, dim))  # (B·K, M)
        return CandidateBlock(np.arange(count * size).reshape(count, size), members,
                              self.belief.weights, self.query_type, self.belief.delta,
                              rng=None).log_probs


def query_distances(slate_features: np.ndarray) -> np.ndarray:
    """Distances between queries that ignore slate order, shape (B, B).

    Each query is centred (its mean feature vector removed, since only differences matter
    to the answer) and matched to the other under the best permutation of its slate:
    ``D_ij = min_σ ‖X_i − X_j[σ]‖_F``. For pairs this is ``min(‖ψ_i − ψ_j‖, ‖ψ_i + ψ_j‖)/√2``
    with ``ψ = φ_a − φ_b``, so (a, b) and (b, a) are at distance 0. The differences are
    summed directly (``‖x‖² + ‖y‖² − 2⟨x, y⟩`` left ~10⁻⁸ between equal queries) from
    each slate's rows in one lexicographic order, so every ordering of the slates gives
    the same distances, bit for bit.
    """
    num, size, dim = slate_features.shape
    order = np.lexsort(slate_features.transpose(2, 0, 1), axis=-1)  # (B, K)
    canonical = np.take_along_axis(slate_features, order[..., None], axis=1)
    # by a power of two where far from unit scale: exact, the same distances
    centred, exponent = rescaled(canonical - canonical.mean(axis=1, keepdims=True))
    squared = np.full((num, num), np.inf)
    rows = max(1, _DISTANCE_ELEMENTS // max(1, num * size * dim))
    for permutation in itertools.permutations(range(size)):
        permuted = centred[:, list(permutation)]
        for start in range(0, num, rows):
            gaps = centred[start:start + rows, None] - permuted[None]  # (r, B, K, d)
            np.minimum(squared[start:start + rows], np.einsum("rbkd,rbkd->rb", gaps, gaps),
                       out=squared[start:start + rows])
    np.minimum(squared, squared.T, out=squared)  # exactly symmetric: medoid ties hold
    distances = np.sqrt(squared)
    if exponent:
        np.ldexp(distances, exponent, out=distances)
    np.fill_diagonal(distances, 0.0)
    return distances


def top_indices(scores: np.ndarray, count: int) -> np.ndarray:
    """The ``count`` highest-scoring indices of ``scores`` (C,), best first (ties by index)."""
    if count >= scores.size:
        return np.argsort(-scores, kind="stable")
    top = top_set(scores, count)
    return top[np.lexsort((top, -scores[top]))]


def greedy(scores: np.ndarray, slate_features: np.ndarray, size: int) -> np.ndarray:
    """The ``size`` highest-scoring candidates, best first (ties broken by index)."""
    return top_indices(scores, size)


def _k_medoids(distances: np.ndarray, size: int) -> np.ndarray:
    """Deterministic k-medoids: greedy BUILD start, then alternate assign / re-centre."""
    num = distances.shape[0]
    if size >= num:
        return np.arange(num)
    chosen = [int(np.argmin(distances.sum(axis=1)))]
    nearest = distances[chosen[0]].copy()
    for _ in range(size - 1):
        cost = np.minimum(nearest[:, None], distances).sum(axis=0)
        cost[chosen] = np.inf
        chosen.append(int(np.argmin(cost)))
        np.minimum(nearest, distances[chosen[-1]], out=nearest)
    medoids = np.array(chosen)
    for _ in range(_MAX_MEDOID_ITERATIONS):
        labels = np.argmin(distances[:, medoids], axis=1)
        labels[medoids] = np.arange(size)  # each medoid keeps its own cluster (duplicates)
        updated = medoids.copy()
        for cluster in range(size):
            members = np.flatnonzero(labels == cluster)
            within = distances[np.ix_(members, members)].sum(axis=1)
            updated[cluster] = members[np.argmin(within)]
        if np.array_equal(np.sort(updated), np.sort(medoids)):
            break
        medoids = updated
    return np.sort(medoids)


def medoids(scores: np.ndarray, slate_features: np.ndarray, size: int) -> np.ndarray:
    """The medoids of a k-medoids clustering of the candidates (query distances)."""
    return _k_medoids(query_distances(slate_features), size)


def _orbit_embeddings(slate_features: np.ndarray) -> np.ndarray:
    """Every ordering of every query as a point, shape (K!, B, (K−1)·d).

    A query's centred members X (K × d) are mapped to ``H X`` with H an orthonormal basis of
    the vectors orthogonal to (1, …, 1) (K−1 × K), so distances are the Frobenius distances
    of the centred slates; all K! orderings are kept, so the point set — and its convex
    hull — is the same however each slate is ordered. For pairs: ±(φ_a − φ_b)/√2.
    """
    size = slate_features.shape[1]
    basis = np.linalg.qr(np.eye(size) - 1.0 / size)[0][:, : size - 1].T  # (K−1, K)
    orders = np.array(list(itertools.permutations(range(size))))
    embedded = np.einsum("jk,bokd->objd", basis, slate_features[:, orders])  # (K!, B, K−1, d)
    return embedded.reshape(len(orders), len(slate_features), -1)


def boundary_medoids(scores: np.ndarray, slate_features: np.ndarray, size: int) -> np.ndarray:
    """k-medoids restricted to the queries on the convex hull of the query embeddings.

    The hull is built over every ordering of every query (:func:`_orbit_embeddings`), so the
    choice does not depend on the order of the trajectories within a slate. Falls back to
    plain :func:`medoids` over all candidates when the hull cannot be used: embedding
    dimension below 2 or above 6, a degenerate (flat) point set, or fewer hull queries than
    ``size``.
    """
    orbits = _orbit_embeddings(slate_features)
    num_orders, num, dim = orbits.shape
    vertices = None
    if 2 <= dim <= _MAX_HULL_DIM and num_orders * num > dim + 1:
        points = orbits.reshape(-1, dim)
        # Qhull gets the points in one lexicographic order: on the nearly coplanar points
        # of shared members its facet merges (and so which points it calls vertices)
        # depend on the order of its input, which the order within slates permutes
        canonical = np.lexsort(points.T)
        try:
            hull_points = canonical[ConvexHull(points[canonical]).vertices]
        except QhullError:
            hull_points = None
        if hull_points is not None:  # point o·B + i belongs to query i; Qhull keeps one of
            # coincident points (equal queries: a pool with repeated trajectories), so every
            # query with a point at a vertex is on the hull, whichever Qhull kept
            _, same = np.unique(points, axis=0, return_inverse=True)
            vertices = np.unique(np.flatnonzero(np.isin(same, same[hull_points])) % num)
    if vertices is None or vertices.size < size:
        return medoids(scores, slate_features, size)
    return vertices[_k_medoids(query_distances(slate_features[vertices]), size)]


def successive_elimination(scores: np.ndarray, slate_features: np.ndarray, size: int) -> np.ndarray:
    """Repeatedly drop the lower-scoring query of the closest remaining pair, down to ``size``."""
    distances = query_distances(slate_features)
    np.fill_diagonal(distances, np.inf)
    alive = np.ones(len(scores), dtype=bool)
    for _ in range(len(scores) - size):
        i, j = np.unravel_index(np.argmin(distances), distances.shape)
        drop = i if (scores[i], -i) < (scores[j], -j) else j
        alive[drop] = False
        distances[drop, :] = np.inf
        distances[:, drop] = np.inf
    return np.flatnonzero(alive)


def dpp(
    scores: np.ndarray, slate_features: np.ndarray, size: int, gamma: float = 1.0
) -> np.ndarray:
    """Greedy MAP of a k-DPP: ``L = diag(s)·exp(−D²/2σ²)·diag(s)``, ``s = score^γ``.

    σ is the median pairwise query distance (1 if that is 0): deterministic and scale-free.
    Scores are floored at a tiny positive value. Greedy selection with an incremental
    Cholesky factor (Chen, Zhang & Zhou, 2018); once the kernel is exhausted (duplicate
    queries) the remaining places go to the best-scoring unchosen candidates.
    """
    distances = query_distances(slate_features)
    off_diagonal = distances[~np.eye(len(scores), dtype=bool)]
    sigma = float(np.median(off_diagonal)) if off_diagonal.size else 1.0
    sigma = sigma if sigma > 0 else 1.0
    exponent = scale_exponent(np.array(sigma))  # D²/σ² of distances ~1e160 overflowed
    if exponent:
        distances, sigma = np.ldexp(distances, -exponent), float(np.ldexp(sigma, -exponent))
    quality, _ = rescaled(np.maximum(scores, 1e-12) ** gamma)  # regret's ~1e160: L overflowed
    kernel = quality[:, None] * np.exp(-np.square(distances) / (2 * sigma**2)) * quality[None, :]
    gains = np.diag(kernel).copy()
    factors = np.zeros((size, len(scores)))
    chosen: list[int] = []
    for step in range(size):
        best = int(np.argmax(gains))
        if gains[best] <= 1e-12 * quality.max() ** 2:
            break
        chosen.append(best)
        if step == size - 1:
            break
        row = (kernel[best] - factors[:step, best] @ factors[:step]) / np.sqrt(gains[best])
        factors[step] = row
        gains -= np.square(row)
        gains[chosen] = -np.inf
    if len(chosen) < size:
        rest = [i for i in np.argsort(-scores, kind="stable") if i not in set(chosen)]
        chosen.extend(rest[: size - len(chosen)])
    return np.array(chosen)


def joint_information(log_probs: np.ndarray, weights: np.ndarray, size: int) -> np.ndarray:
    """The greedy batch of the largest joint information ``I(w; y_1 … y_b)`` of its answers.

    Slot j takes the candidate that adds most to the information of the answers to slots
    1 … j together. Answers are independent given w, so ``I = H(y_1 … y_j) − Σ_i E_w
    H(y_i | w)``, and only the joint entropy couples the slots. It is computed over the
    joint answers ŷ to the slots chosen so far, each kept with its probability under every
    sample and a share q (Σ q = 1): ``H(ŷ, y_c) = −Σ_ŷ q_ŷ Σ_r p(ŷ, r)/p(ŷ) · log p(ŷ, r)``
    — exact while all R^j joint answers are kept (q = p(ŷ)), an estimate once they are
    more than :data:`JOINT_CONFIGURATIONS` and that many are drawn by systematic resampling
    (q equal; BatchBALD's estimate, made deterministic). Cost per slot: one
    (S × M) @ (M × B·R) product, S ≤ :data:`JOINT_CONFIGURATIONS`.

    Parameters
    ----------
    log_probs : ndarray, shape (B, M, R)
        Each candidate's answer log-probabilities under each sample.
    weights : ndarray, shape (M,)
        Sample weights π.
    size : int
        b (all B candidates when b > B).

    Returns
    -------
    ndarray of int, shape (min(b, B),)
        The candidates in the order chosen.
    """
    probs = np.exp(log_probs)
    expected_entropy = -(xlogy(probs, probs).sum(axis=2) @ weights)  # E_w H(y_c | w), (B,)
    by_sample = np.ascontiguousarray(probs.transpose(1, 0, 2))  # (M, B, R)
    likelihoods, shares = np.ones((1, probs.shape[1])), np.ones(1)  # no slot yet: one ŷ
    chosen: list[int] = []
    for _ in range(min(size, len(probs))):
        entropies, conditionals = _joint_entropies(likelihoods, shares, weights, by_sample)
        gains = entropies - expected_entropy  # the information, less the chosen slots' part
        gains[chosen] = -np.inf
        pick = int(np.argmax(gains))
        chosen.append(pick)
        likelihoods, shares = _extended(likelihoods, shares, probs[pick], conditionals[:, pick])
    return np.array(chosen)


def _joint_entropies(likelihoods: np.ndarray, shares: np.ndarray, weights: np.ndarray,
                     by_sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H(ŷ, y_c)`` of every candidate c, (B,), over the kept joint answers ŷ (their
    likelihoods P(ŷ | w_m), (S, M), and shares, (S,)), and each answer's probability given
    each ŷ, ``p(y_c = r | ŷ)``, (S, B, R); ``by_sample`` holds P(y_c = r | w_m), (M, B, R)."""
    samples, count, responses = by_sample.shape
    marginals = likelihoods @ weights  # p(ŷ), (S,)
    joint = ((likelihoods * weights) @ by_sample.reshape(samples, -1)).reshape(
        len(shares), count, responses)  # p(ŷ, y_c = r)
    entropies = -np.einsum("s,scr->c", shares / marginals, xlogy(joint, joint))
    return entropies, joint / marginals[:, None, None]


def _extended(likelihoods: np.ndarray, shares: np.ndarray, answers: np.ndarray,
              conditionals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kept joint answers with one more slot, whose answers have probabilities
    ``answers`` (M, R) under each sample and ``conditionals`` (S, R) given each kept ŷ:
    every possible (ŷ, r), likelihoods (S·R, M) and shares q·p(r | ŷ); resampled down to
    :data:`JOINT_CONFIGURATIONS` equal shares when there are more (systematic resampling
    over the shares sorted largest first)."""
    children = (likelihoods[:, None, :] * answers.T[None]).reshape(-1, likelihoods.shape[1])
    child_shares = (shares[:, None] * conditionals).ravel()
    possible = child_shares > 0
    children, child_shares = children[possible], child_shares[possible]
    if len(child_shares) <= JOINT_CONFIGURATIONS:
        return children, child_shares
    # largest shares first: which answers are kept then does not depend on the order of
    # the trajectories within a slate (that order only renames the answers)
    order = np.argsort(-child_shares, kind="stable")
    kept = order[systematic_resample((child_shares[order] / child_shares.sum())[None],
                                     np.array([0.5]), JOINT_CONFIGURATIONS)[0]]
    return children[kept], np.full(JOINT_CONFIGURATIONS, 1.0 / JOINT_CONFIGURATIONS)


BatchMethod = Callable[[BatchCandidates, int], np.ndarray]

BATCH_METHODS: dict[str, BatchMethod] = {
    "greedy": lambda batch, size: greedy(batch.scores, batch.slate_features, size),
    "medoids": lambda batch, size: medoids(batch.scores, batch.slate_features, size),
    "boundary_medoids": lambda batch, size: boundary_medoids(batch.scores,
                                                             batch.slate_features, size),
    "successive_elimination": lambda batch, size: successive_elimination(
        batch.scores, batch.slate_features, size),
    "dpp": lambda batch, size: dpp(batch.scores, batch.slate_features, size),
    "joint_information": lambda batch, size: joint_information(
        batch.log_probs, batch.belief.weights, size),
}
"""Batch methods by name: ``method(candidates, size) -> (b,) indices``."""
