"""prefgym: active preference-based reward learning, with query selection as an environment.

Importing it registers the env ids and loads no torch, no human or web module and nothing
POSIX-only; :class:`HumanUser` is imported on first use.
"""

from typing import Any

from prefgym import policies
from prefgym._threads import limit_threads
from prefgym._version import __version__
from prefgym.baselines import BaselinePolicy
from prefgym.belief_factory import make_belief
from prefgym.beliefs import Belief, MCMCBelief, ParticleBelief, UtilityBelief, sample_unit_sphere
from prefgym.envs import QuerySelectionEnv, register_envs
from prefgym.evaluation import EvaluationResult, evaluate
from prefgym.loop import Asked, LearningCurve, LearningLoop, simulate
from prefgym.metrics import (
    alignment,
    answer_accuracy,
    answer_log_likelihood,
    kendall_tau,
    mean_cosine,
    mean_utilities,
    normalized_regret,
    spearman_rho,
    utility_regret,
)
from prefgym.optimizer import QueryOptimizer, QuerySelection
from prefgym.people import make_person
from prefgym.queries import (
    EQUAL,
    Demonstration,
    FullRanking,
    Preference,
    Query,
    QueryType,
    WeakComparison,
    make_query_type,
)
from prefgym.streams import Streams
from prefgym.trajectories import Trajectory, TrajectorySet
from prefgym.users import FunctionUser, NoisyTeacher, RecordedUser, SoftmaxUser, User

register_envs()


_LAZY = {"HumanUser": "prefgym.human.user",  # the human front ends load only when used
         "GaussianProcessBelief": "prefgym.gaussian_process",  # scipy.optimize, on first use
         "EnsembleBelief": "prefgym.ensemble_belief"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'prefgym' has no attribute {name!r}")


__all__ = [
    "__version__",
    "EQUAL",
    "Asked",
    "BaselinePolicy",
    "Belief",
    "Demonstration",
    "EnsembleBelief",
    "EvaluationResult",
    "FullRanking",
    "FunctionUser",
    "GaussianProcessBelief",
    "HumanUser",
    "LearningCurve",
    "LearningLoop",
    "MCMCBelief",
    "NoisyTeacher",
    "ParticleBelief",
    "Preference",
    "Query",
    "QuerySelectionEnv",
    "QueryOptimizer",
    "QuerySelection",
    "QueryType",
    "RecordedUser",
    "SoftmaxUser",
    "Streams",
    "Trajectory",
    "TrajectorySet",
    "User",
    "UtilityBelief",
    "WeakComparison",
    "alignment",
    "answer_accuracy",
    "answer_log_likelihood",
    "evaluate",
    "kendall_tau",
    "limit_threads",
    "make_belief",
    "make_person",
    "make_query_type",
    "mean_cosine",
    "mean_utilities",
    "normalized_regret",
    "policies",
    "register_envs",
    "sample_unit_sphere",
    "simulate",
    "spearman_rho",
    "utility_regret",
]
