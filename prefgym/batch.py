"""Batch methods: choose b diverse queries at once from scored candidates.

Every method has the signature ``method(scores, slate_features, size) -> indices``:

- ``scores`` : (B,) acquisition scores of the candidates (larger is better);
- ``slate_features`` : (B, K, d) features of each candidate's K trajectories;
- ``size`` : b ≤ B; returns b distinct indices into the B candidates.

The query optimizer passes every method the top-B candidates (100 by default, at least b;
:func:`top_indices`). Distances between queries come from :func:`query_distances`.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
from scipy.spatial import ConvexHull, QhullError

# Above 6 dimensions nearly every point is a hull vertex and Qhull's cost explodes (100
# random points in 8-D: 91 vertices, 46,000 facets, 0.5 s; 600 points in 6-D: 0.07 s).
_MAX_HULL_DIM = 6
_MAX_MEDOID_ITERATIONS = 100


def query_distances(slate_features: np.ndarray) -> np.ndarray:
    """Distances between queries that ignore slate order, shape (B, B).

    Each query is centred (its mean feature vector removed, since only differences matter
    to the answer) and matched to the other under the best permutation of its slate:
    ``D_ij = min_σ ‖X_i − X_j[σ]‖_F``. For pairs this is ``min(‖ψ_i − ψ_j‖, ‖ψ_i + ψ_j‖)/√2``
    with ``ψ = φ_a − φ_b``, so (a, b) and (b, a) are at distance 0.
    """
    centred = slate_features - slate_features.mean(axis=1, keepdims=True)
    num, size, _ = centred.shape
    flat = centred.reshape(num, -1)
    norms = np.einsum("ij,ij->i", flat, flat)
    best_inner = np.full((num, num), -np.inf)
    for order in itertools.permutations(range(size)):
        permuted = centred[:, list(order)].reshape(num, -1)
        np.maximum(best_inner, flat @ permuted.T, out=best_inner)
    # Exactly symmetric (equal in exact arithmetic; rounding must not break medoid ties).
    np.maximum(best_inner, best_inner.T, out=best_inner)
    squared = norms[:, None] + norms[None, :] - 2 * best_inner
    distances = np.sqrt(np.maximum(squared, 0.0))
    np.fill_diagonal(distances, 0.0)
    return distances


def top_indices(scores: np.ndarray, count: int) -> np.ndarray:
    """The ``count`` highest-scoring indices of ``scores`` (C,), best first (ties by index)."""
    if count >= scores.size:
        return np.argsort(-scores, kind="stable")
    top = np.argpartition(-scores, count - 1)[:count]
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
        try:
            hull_points = ConvexHull(orbits.reshape(-1, dim)).vertices
        except QhullError:
            hull_points = None
        if hull_points is not None:
            vertices = np.unique(hull_points % num)  # point o·B + i belongs to query i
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
    quality = np.maximum(scores, 1e-12) ** gamma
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


BatchMethod = Callable[[np.ndarray, np.ndarray, int], np.ndarray]

BATCH_METHODS: dict[str, BatchMethod] = {
    "greedy": greedy,
    "medoids": medoids,
    "boundary_medoids": boundary_medoids,
    "successive_elimination": successive_elimination,
    "dpp": dpp,
}
