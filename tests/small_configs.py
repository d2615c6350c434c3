"""Settings shared by tests that train a DQN: small enough to compile and run in seconds."""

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
