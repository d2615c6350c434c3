"""Deep Q-Network on the reward w·phi: the algorithm (`dqn`), its network, replay, sessions and files.

Entry points: `train(config, weights, params, ...) -> TrainResult`; `init_train_state(config, params)`
for a fresh learner; `greedy_policy(q)`, `evaluate_greedy(q, params)`, `greedy_policy_from_run(run_dir)`.
"""

from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import TrainState, init_train_state
from irldrive.rl.network import QNetwork
from irldrive.rl.policy import evaluate_greedy, greedy_policy, greedy_policy_from_run, rollout_greedy
from irldrive.rl.session import TrainResult, train

__all__ = [
    "DQNConfig",
    "QNetwork",
    "TrainResult",
    "TrainState",
    "evaluate_greedy",
    "greedy_policy",
    "greedy_policy_from_run",
    "init_train_state",
    "rollout_greedy",
    "train",
]
