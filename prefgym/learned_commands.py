"""``prefgym train`` and ``prefgym learned report|timing``.

Importing this module imports neither torch nor stable-baselines3; the commands do.
"""

from __future__ import annotations

import argparse
from typing import Any

from prefgym._argtypes import positive_count
from prefgym._text import print_records


def _count_or_all(text: str) -> int | str:
    return "all" if text == "all" else positive_count(text)


#: Env options the commands accept, as (flag, option name, argparse type).
_ENV_FLAGS: tuple[tuple[str, str, Any], ...] = (
    ("--num-candidates", "num_candidates", _count_or_all),
    ("--budget", "budget", positive_count),
    ("--pool-size", "pool_size", positive_count),
    ("--dim", "dim", positive_count),
    ("--num-samples", "num_samples", positive_count),
    ("--query-type", "query_type", str),
    ("--query-size", "query_size", positive_count),
    ("--batch-size", "batch_size", positive_count),
    ("--reward", "reward", str),
    ("--beta", "beta", float),
)


def _add_env_flags(parser: argparse.ArgumentParser, *, resample: bool) -> None:
    group = parser.add_argument_group("env options (default: the env's own)")
    for flag, _, kind in _ENV_FLAGS:
        group.add_argument(flag, type=kind, default=None,
                           help="a number, or 'all' K-subsets" if kind is _count_or_all else None)
    if resample:
        group.add_argument("--resample-pool", action="store_true",
                           help="a fresh synthetic pool every episode (Synthetic-v0 only)")


def _env_options(args: argparse.Namespace) -> dict[str, Any]:
    options = {name: getattr(args, name) for _, name, _ in _ENV_FLAGS
               if getattr(args, name) is not None}
    if options.get("num_candidates") == "all":
        options["num_candidates"] = None  # every K-subset of the pool
    if getattr(args, "resample_pool", False):
        options["resample_pool"] = True
    return options


def _run_train(args: argparse.Namespace) -> None:
    from prefgym.learned.training import TrainConfig, train

    config = TrainConfig(
        env_id=args.env, steps=args.steps, out=str(args.out), seed=args.seed,
        env_options=_env_options(args), n_envs=args.n_envs, hidden=args.hidden,
        learning_rate=args.learning_rate, gamma=args.gamma, eval_every=args.eval_every,
        eval_seeds=args.eval_seeds,
    )
    path = train(config, progress=not args.quiet)
    print(f"wrote {path} and {path.parent / 'config.json'}")


def _run_report(args: argparse.Namespace) -> None:
    from prefgym.learned_report import auc_table

    print_records(auc_table(args.model, args.env, args.seeds, **_env_options(args)))


def _run_timing(args: argparse.Namespace) -> None:
    from prefgym.learned_report import decision_times

    print_records(decision_times(args.model, args.env, args.queries, args.seeds))


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``learned`` to the ``prefgym`` sub-command parser."""
    train = commands.add_parser(
        "train", help="train a learned query policy (MaskablePPO, equivariant scorer)",
        description="Train on ENV, validating against mutual information on held-out seeds; "
        "writes model.zip, config.json, evaluations.jsonl, checkpoints/ and logs to --out.")
    train.add_argument("--env", default="prefgym/Synthetic-v0", metavar="ID")
    train.add_argument("--steps", type=positive_count, required=True, help="env steps to train for")
    train.add_argument("--out", required=True, metavar="DIR")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--n-envs", type=positive_count, default=8)
    train.add_argument("--hidden", type=positive_count, default=16)
    train.add_argument("--learning-rate", type=float, default=3e-4)
    train.add_argument("--gamma", type=float, default=0.95)
    train.add_argument("--eval-every", type=int, default=20_000,
                       help="validate and checkpoint every N steps (0: only at the end)")
    train.add_argument("--eval-seeds", type=positive_count, default=10)
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_env_flags(train, resample=True)
    train.set_defaults(run=_run_train)

    learned = commands.add_parser("learned", help="results of a trained policy")
    tools = learned.add_subparsers(dest="learned", required=True, parser_class=type(learned))
    report = tools.add_parser(
        "report", help="AUC of alignment vs mutual information, volume removal, random",
        description="Test episodes (seeds 20000 …) of the learned policy and the baselines.")
    report.add_argument("--model", required=True, metavar="PATH")
    report.add_argument("--env", default="prefgym/Synthetic-v0", metavar="ID")
    report.add_argument("--seeds", type=positive_count, default=20)
    _add_env_flags(report, resample=True)
    report.set_defaults(run=_run_report)
    timing = tools.add_parser(
        "timing", help="ms per decision vs mutual information over every pair of a pool")
    timing.add_argument("--model", required=True, metavar="PATH")
    timing.add_argument("--env", default="prefgym/Driver-v0", metavar="ID")
    timing.add_argument("--queries", type=positive_count, default=5)
    timing.add_argument("--seeds", type=positive_count, default=2)
    timing.set_defaults(run=_run_timing)
