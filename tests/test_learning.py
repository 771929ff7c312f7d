"""End-to-end data efficiency on synthetic pools (the issue's acceptance figure)."""

from __future__ import annotations

import numpy as np
import pytest

import prefgym as pg
from prefgym.bench import efficiency


def test_mutual_information_learns_and_beats_random():
    # N = 200, d = 4, β = 1 softmax person, w* uniform on the sphere, 20 seeds, 30 pairs.
    curves = efficiency(("mutual_information", "random"), seeds=20, num_queries=30)
    information, random = curves["mutual_information"][:, 30].mean(), curves["random"][:, 30].mean()
    assert information >= 0.90
    assert information >= random + 0.05
    # Before any query both start from the same prior (same seeds, same particles).
    np.testing.assert_allclose(curves["mutual_information"][:, 0], curves["random"][:, 0])


def test_simulate_records_a_full_curve(rng):
    pool = pg.TrajectorySet(rng.standard_normal((50, 3)))
    user = pg.NoisyTeacher(rng.standard_normal(3), skip_below=-0.5)
    belief = pg.ParticleBelief(3, 100, rng=rng)
    curve = pg.simulate(pool, user, pg.QueryOptimizer("random", batch_size=4), belief, 10, rng)
    assert curve.alignment.shape == (11,) and curve.mean_cosine.shape == (11,)
    assert curve.seconds.shape == (10,) and len(curve.queries) == len(curve.answers) == 10
    answered = sum(a is not None for a in curve.answers)
    assert belief.num_answers == answered
    assert curve.alignment[-1] == pytest.approx(pg.alignment(belief, user.weights))
    assert curve.mean_cosine[-1] == pytest.approx(pg.mean_cosine(belief, user.weights))


def test_simulate_rejects_mismatched_pieces(rng):
    pool = pg.TrajectorySet(rng.standard_normal((20, 3)))
    belief = pg.ParticleBelief(3, 50, rng=rng)
    with pytest.raises(ValueError, match="pool: feature dimension 3"):
        pg.simulate(pool, pg.SoftmaxUser([1.0, 0.0]), pg.QueryOptimizer(), belief, 5, rng)
    with pytest.raises(TypeError, match="optimizer"):
        pg.simulate(pool, pg.SoftmaxUser([1.0, 0.0, 0.0]), "mi", belief, 5, rng)
    assert belief.num_answers == 0
