"""Inverse reinforcement learning: the outer loop in memory (`core`), the IRL methods behind one
interface and registry (`methods`), and the experiment's loop with the DQN and its run folder
(`loop`, which this package does not import: `irldrive.experiment` reads the registry)."""

from irldrive.irl.core import IRLHistory, IRLResult, apprenticeship_learning, final_policy, unit_reward
from irldrive.irl.methods import IRLMethod, IRLProblem, Update, get_method, method_names

__all__ = [
    "IRLHistory",
    "IRLMethod",
    "IRLProblem",
    "IRLResult",
    "Update",
    "apprenticeship_learning",
    "final_policy",
    "get_method",
    "method_names",
    "unit_reward",
]
