"""Deep Q-Network on the reward w·phi: the algorithm (`dqn`), its network, replay, sessions and files.

Entry points: `train(config, weights, params, ...) -> TrainResult`; `init_train_state(config, params)`
for a fresh learner. Its greedy policy drives in `irldrive.eval` (`rollouts.greedy_policy`,
`evaluation.evaluate`).
"""

from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import TrainState, init_train_state
from irldrive.rl.network import QNetwork
from irldrive.rl.session import TrainResult, train

__all__ = ["DQNConfig", "QNetwork", "TrainResult", "TrainState", "init_train_state", "train"]
