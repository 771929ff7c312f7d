"""prefgym: active preference-based reward learning, with query selection as an environment."""

from prefgym import policies
from prefgym._threads import limit_threads
from prefgym.beliefs import Belief, MCMCBelief, ParticleBelief, sample_unit_sphere
from prefgym.envs import QuerySelectionEnv, register_envs
from prefgym.evaluation import EvaluationResult, evaluate
from prefgym.human.user import HumanUser
from prefgym.loop import LearningCurve, simulate
from prefgym.metrics import (
    alignment,
    answer_accuracy,
    answer_log_likelihood,
    mean_cosine,
    normalized_regret,
)
from prefgym.optimizer import QueryOptimizer, QuerySelection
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
from prefgym.trajectories import Trajectory, TrajectorySet
from prefgym.users import NoisyTeacher, SoftmaxUser

__version__ = "0.1.0"

register_envs()

__all__ = [
    "EQUAL",
    "Belief",
    "Demonstration",
    "EvaluationResult",
    "FullRanking",
    "HumanUser",
    "LearningCurve",
    "MCMCBelief",
    "NoisyTeacher",
    "ParticleBelief",
    "Preference",
    "Query",
    "QuerySelectionEnv",
    "QueryOptimizer",
    "QuerySelection",
    "QueryType",
    "SoftmaxUser",
    "Trajectory",
    "TrajectorySet",
    "WeakComparison",
    "alignment",
    "answer_accuracy",
    "answer_log_likelihood",
    "evaluate",
    "limit_threads",
    "make_query_type",
    "mean_cosine",
    "normalized_regret",
    "policies",
    "register_envs",
    "sample_unit_sphere",
    "simulate",
]
