"""The seed plan of learned-policy work: training, validation, test and imitation episodes
never share a seed (a policy is never measured on a pool or person it trained on).

Training envs are seeded ``seed … seed + n_envs − 1`` (``TrainConfig.seed``) and continue
those streams; the others start at these constants.
"""

#: Validation episodes of ``prefgym train`` (its ``eval_seeds``).
VALIDATION_SEED = 10_000
#: Test episodes of ``prefgym learned report``.
TEST_SEED = 20_000
#: Episodes a baseline plays for behaviour cloning (``imitate``).
IMITATION_SEED = 30_000
