"""``prefgym train`` and ``prefgym learned report|timing``.

Importing this module imports neither torch nor stable-baselines3; the commands do.
"""

from __future__ import annotations

import argparse
from typing import Any

from prefgym._argtypes import (
    add_deprecated,
    all_as_none,
    at_least,
    count_or_all,
    path_text,
    positive_count,
)
from prefgym._text import print_records
from prefgym.envs.rewards import REWARDS
from prefgym.queries import QUERY_TYPES

#: Env options the commands accept: flag → argparse keywords (the dest is the option name).
_ENV_FLAGS: dict[str, dict[str, Any]] = {
    "--num-candidates": {"type": count_or_all, "metavar": "N|all",
                         "help": "candidates per step ('all': every K-subset)"},
    "--budget": {"type": positive_count, "metavar": "T", "help": "queries per episode"},
    "--pool-size": {"type": positive_count, "metavar": "N",
                    "help": "trajectories in a synthetic pool"},
    "--dim": {"type": positive_count, "metavar": "d", "help": "features of a synthetic pool"},
    "--num-samples": {"type": positive_count, "metavar": "M", "help": "belief samples"},
    "--query-type": {"choices": list(QUERY_TYPES),
                     "help": "best-of-K, A/B/about equal, or a full ranking"},
    "--query-size": {"type": positive_count, "metavar": "K", "help": "trajectories per query"},
    "--batch-size": {"type": positive_count, "metavar": "B", "help": "queries per step"},
    "--reward": {"choices": list(REWARDS),
                 "help": "change in alignment, in Kendall's tau (ranking), or expected bits "
                         "of the answer"},
    "--beta": {"type": float, "help": "rationality of the simulated person"},
}

#: Library names in errors → the dest of the flag that sets them.
_ERROR_NAMES = {"env_id": "env", "size": "query_size", "name": "trajectories",
                "path": "trajectories"}


def _add_env_flags(parser: argparse.ArgumentParser, *, resample: bool) -> None:
    from prefgym.belief_factory import DEFAULT_NUM_SAMPLES
    from prefgym.envs.query_env import QuerySelectionEnv

    defaults = {**QuerySelectionEnv.default_config(),  # these two follow belief and person
                "num_samples": f"{DEFAULT_NUM_SAMPLES['particles']}, "
                               f"{DEFAULT_NUM_SAMPLES['ensemble']} for an ensemble",
                "reward": "alignment for a linear person and belief, else ranking"}
    group = parser.add_argument_group("env options (default: the env's own)")
    for flag, keywords in _ENV_FLAGS.items():
        default = defaults[flag.removeprefix("--").replace("-", "_")]
        group.add_argument(flag, default=None, **{
            **keywords, "help": f"{keywords['help']} (env default: {default})"})
    if resample:
        group.add_argument("--resample-pool", action="store_true",
                           help="a fresh synthetic pool every episode (Synthetic-v0 only)")
    group.add_argument("--pool", dest="trajectories", metavar="NAME",
                       help="the env's trajectories instead of its own: a bundled pool name "
                       "(driver, ...) or a .npz path, e.g. prefgym/QueryKinds-v0 on Driver")


def _env_options(args: argparse.Namespace) -> dict[str, Any]:
    names = (flag.removeprefix("--").replace("-", "_") for flag in _ENV_FLAGS)
    options = {name: getattr(args, name) for name in names if getattr(args, name) is not None}
    if "num_candidates" in options:
        options["num_candidates"] = all_as_none(options["num_candidates"])
    if getattr(args, "resample_pool", False):
        options["resample_pool"] = True
    if getattr(args, "trajectories", None) is not None:
        options["trajectories"] = args.trajectories
    return options


def _run_train(args: argparse.Namespace) -> None:
    from prefgym.learned.training import TrainConfig, planned_steps, train

    config = TrainConfig(
        env_id=args.env, steps=args.steps, out=str(args.out), seed=args.seed,
        env_options=_env_options(args), n_envs=args.n_envs, hidden=args.hidden,
        learning_rate=args.learning_rate, gamma=args.gamma, eval_every=args.eval_every,
        eval_seeds=args.eval_seeds, agents=args.agents, imitate=args.imitate,
        imitate_decisions=args.imitate_decisions,
    )
    path = train(config, progress=not args.quiet)
    print(f"wrote {path} and {path.parent / 'config.json'} ({planned_steps(config):,} steps)")


def _run_report(args: argparse.Namespace) -> None:
    from prefgym.learned_report import auc_table
    from prefgym.report import few_seeds_note

    print_records(auc_table(args.model, args.env, args.seeds, **_env_options(args)))
    note = few_seeds_note([args.seeds])
    if note:
        print(note)


def _run_timing(args: argparse.Namespace) -> None:
    from prefgym.learned_report import decision_times

    print_records(decision_times(args.model, args.env, args.budget, args.seeds))


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``learned`` to the ``prefgym`` sub-command parser."""
    train = commands.add_parser(
        "train", help="train a learned query policy (MaskablePPO, equivariant scorer)",
        description="Train on ENV, validating against mutual information on held-out seeds; "
        "writes model.zip, config.json, evaluations.jsonl, checkpoints/ and logs to --out.")
    train.add_argument("--env", default="prefgym/Synthetic-v0", metavar="ID", help="env id")
    train.add_argument("--steps", type=positive_count, required=True, metavar="N",
                       help="env steps to train for, rounded up to whole rollouts "
                       "(n-envs × 128 steps)")
    train.add_argument("--out", required=True, type=path_text, metavar="DIR",
                       help="a new or empty folder for the model and its logs")
    train.add_argument("--seed", type=at_least(0, 2**32 - 1), default=0, metavar="S",
                       help="training seed")
    train.add_argument("--n-envs", type=at_least(1, 1024), default=8, metavar="E",
                       help="envs stepped together")
    train.add_argument("--hidden", type=at_least(1, 4096), default=16, metavar="H",
                       help="scorer width")
    train.add_argument("--learning-rate", type=float, default=3e-4, metavar="LR",
                       help="Adam step size")
    train.add_argument("--gamma", type=float, default=0.95, help="discount")
    train.add_argument("--eval-every", type=at_least(0), default=20_000, metavar="N",
                       help="validate and checkpoint every N steps (0: only at the end)")
    train.add_argument("--eval-seeds", type=positive_count, default=10, metavar="N",
                       help="validation episodes")
    train.add_argument("--agents", action="store_true",
                       help="train the PettingZoo view of a batch (--batch-size B >= 2): one "
                       "agent per slot, one shared policy with a head per slot")
    train.add_argument("--imitate", metavar="POLICY",
                       help="first clone a baseline's decisions (e.g. mutual_information, "
                       "mi_per_second), then train with PPO from there")
    train.add_argument("--imitate-decisions", type=positive_count, default=20_000, metavar="N",
                       help="the baseline's decisions to clone from")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_env_flags(train, resample=True)
    train.set_defaults(run=_run_train, error_names=_ERROR_NAMES)

    learned = commands.add_parser("learned", help="results of a trained policy")
    tools = learned.add_subparsers(dest="learned", parser_class=type(learned))
    report = tools.add_parser(
        "report", help="AUC (of alignment, or Kendall's tau where alignment does not apply) "
                       "against the setting's baselines",
        description="Test episodes (seeds 20000 …) of the learned policy and the setting's "
                    "baselines: mutual information, volume removal and random (with MI "
                    "that knows the skip model for a teacher who skips near-ties); MI with "
                    "every batch method and random for a batch; greedy MI per second and MI "
                    "with each fixed kind in prefgym/QueryKinds-v0.")
    report.add_argument("--model", required=True, metavar="PATH", help="a model.zip or its folder")
    report.add_argument("--env", default="prefgym/Synthetic-v0", metavar="ID", help="env id")
    report.add_argument("--seeds", type=at_least(2), default=20, metavar="N",
                        help="how many test episodes per policy (≥ 2: intervals are paired "
                             "by seed)")
    _add_env_flags(report, resample=True)
    report.set_defaults(run=_run_report, error_names={**_ERROR_NAMES, "path": "model"})
    timing = tools.add_parser(
        "timing", help="ms per decision vs mutual information over every pair of a pool")
    timing.add_argument("--model", required=True, metavar="PATH", help="a model.zip or its folder")
    timing.add_argument("--env", default="prefgym/Driver-v0", metavar="ID", help="env id")
    timing.add_argument("--budget", type=positive_count, default=5, metavar="T",
                        help="decisions timed per episode")
    add_deprecated(timing, "--queries", "--budget")
    timing.add_argument("--seeds", type=positive_count, default=2, metavar="N",
                        help="how many episodes")
    timing.set_defaults(run=_run_timing, error_names={"path": "model", "queries": "budget",
                                                      "env_id": "env"})
