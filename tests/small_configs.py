"""Settings shared by tests that train a DQN: small enough to compile and run in seconds."""

import json

from irldrive.config import differing_fields, to_dict
from irldrive.rl.config import DQNConfig

TINY_DQN = DQNConfig(
    hidden=(32, 32),
    n_envs=8,
    total_steps=800,
    learning_starts=200,
    buffer_size=4096,
    batch_size=32,
    chunk_steps=400,
    target_update_interval=50,
    tau=1.0,
    learning_rate=1e-3,
    checkpoint_every=1,
)
"""A DQN of two hidden layers of 32 trained for 800 env steps (100 vector steps of 8 roads)."""

TINY_DQN_SETTINGS = [
    f"dqn.{k}={json.dumps(to_dict(TINY_DQN)[k])}"
    for k in differing_fields(TINY_DQN, DQNConfig())
    if k != "total_steps"
]
"""TINY_DQN but its budget (the command's --steps), as `--set` arguments over `irldrive train`'s DQN
(configs/dqn/train.toml, `DQNConfig()`): a command run with them compiles the same training chunk
as a `train(TINY_DQN, ...)` call."""
