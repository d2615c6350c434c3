"""Deep Q-Network on the reward w·phi: network, replay, TD learning, the jitted loop, checkpoints.

Entry point: `train(config, weights, params, ...) -> TrainResult`; its greedy policy drives in
`irldrive.eval` (`rollouts.greedy_policy`, `evaluation.evaluate`).
"""

from irldrive.rl.config import DQNConfig
from irldrive.rl.network import QNetwork
from irldrive.rl.session import TrainResult, train
from irldrive.rl.state import TrainState

__all__ = ["DQNConfig", "QNetwork", "TrainResult", "TrainState", "train"]
