"""Learn a simulated person's reward from 20 pairwise questions chosen by mutual information."""

import numpy as np

import prefgym as pg

rng = np.random.default_rng(0)
pool = pg.TrajectorySet(rng.standard_normal((300, 4)), feature_names=["a", "b", "c", "d"])
person = pg.SoftmaxUser(pg.sample_unit_sphere(1, 4, rng)[0], beta=1.0)
belief = pg.ParticleBelief(dim=4, num_samples=500, rng=rng)
optimizer = pg.QueryOptimizer("mutual_information", query_type="preference", query_size=2)

for step in range(1, 21):
    selection = optimizer.select(belief, pool, rng)
    query = selection.queries[0]
    answer = person.respond(query, rng)
    belief.update(query, answer)
    print(f"query {step:2d}: {query.slate} -> {answer}   "
          f"{selection.scores[0]:.3f} bits expected   "
          f"alignment {pg.alignment(belief, person.weights):.3f}")

print("true weights     ", np.round(person.weights, 3))
print("estimated weights", np.round(belief.mean, 3))
