"""Train a learned query policy for a minute, then compare it with mutual information.

Run: ``python examples/train_query_policy.py`` (needs ``pip install -e ".[rl]"``).
The full-size run of docs/learned.md is ``prefgym train --steps 200000 ...``.
"""

import time

import torch

import prefgym
from prefgym.learned import TrainConfig, load_policy, train
from prefgym.policies import make
from prefgym.stats import area_under_curve

torch.set_num_threads(1)
options = {"resample_pool": True, "reward": "info_gain"}  # a fresh pool every episode
out = time.strftime("runs/example-%Y%m%d-%H%M%S")  # train refuses a folder used before
path = train(TrainConfig(steps=20_000, out=out, env_options=options, eval_every=10_000))

test_seeds = range(20_000, 20_010)  # never seen in training or validation
for policy in (load_policy(path), make("mutual_information")):
    # action_mode="candidates": both choose among the same 64 candidates per step
    result = prefgym.evaluate(policy, "prefgym/Synthetic-v0", test_seeds,
                              action_mode="candidates", **options)
    print(f"{policy.name:>30}: AUC {area_under_curve(result.alignment).mean():.3f}, "
          f"{1e3 * result.seconds.mean():.2f} ms per query")
