"""Settings shared by tests that train a DQN: small enough to compile and run in seconds."""

import json

from irldrive.config import differing_fields, to_dict
from irldrive.groundtruth.settings import load_config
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


def every_dqn_field(config: DQNConfig) -> list[str]:
    """Every field of `config` but its budget as `--set dqn.field=value` arguments: the same DQN
    whichever entry point's preset they are laid over."""
    return [f"dqn.{k}={json.dumps(v)}" for k, v in to_dict(config).items() if k != "total_steps"]


_BENCHMARK_QUICK = load_config(None, [], quick=True)[0]
QUICK_DISCRIMINATOR = _BENCHMARK_QUICK.irl.adversarial
"""The adversarial method's discriminator of the quick runs (`[irl.adversarial]` of both quick configs)."""
BENCHMARK_QUICK_SETTINGS = [
    *every_dqn_field(_BENCHMARK_QUICK.dqn),
    f"sim.max_steps={_BENCHMARK_QUICK.sim.max_steps}",
]
"""The IRL step's DQN and the road length of `benchmark-irl --quick`, as `--set` arguments: a test
that trains with them compiles no training chunk or rollout of its own beside the quick benchmark's."""

QUICK_DISCRIMINATOR_SETTINGS = [
    f"irl.adversarial.{k}={json.dumps(v)}" for k, v in to_dict(_BENCHMARK_QUICK.irl.adversarial).items()
]
"""QUICK_DISCRIMINATOR as `--set` arguments of an experiment (`irldrive train` reads no [irl])."""
