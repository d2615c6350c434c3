"""TrainState: everything the training loop carries, one pytree of arrays (so a checkpoint is its leaves)."""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from irldrive.rl.config import DQNConfig
from irldrive.rl.learner import AdamState, adam_init
from irldrive.rl.network import QNetwork, init_q_network
from irldrive.rl.priority import Priorities, priorities_init
from irldrive.rl.replay import Replay, replay_init
from irldrive.sim.core import observe, reset
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState

N_ACTIONS = 3


class TrainState(NamedTuple):
    """The learner, its replay and its roads. `step` and `n_updates` count within the current session."""

    online: QNetwork
    """The Q-network being trained."""
    target: QNetwork
    """The target network of the TD targets."""
    opt_state: AdamState
    """Adam's moments and step count."""
    replay: Replay
    """The experience replay."""
    priorities: Priorities
    """The replay rows' priorities (kept, and used, only with `prioritized_replay`; else all zero)."""
    env: SimState
    """The n_envs roads, batched along axis 0."""
    obs_bins: jax.Array
    """(n_envs, n_sensors) int32: the bins of the state each road acts in next."""
    episode_return: jax.Array
    """(n_envs,) float32: undiscounted sum of w·phi(s') of each road's episode so far."""
    episode_length: jax.Array
    """(n_envs,) int32: steps of each road's episode so far."""
    key: jax.Array
    """The session's PRNG key; vector step i uses fold_in(key, i), so chunking never changes a draw."""
    step: jax.Array
    """() int32: vector steps done in this session."""
    n_updates: jax.Array
    """() int32: gradient updates done in this session."""
    average_online: QNetwork
    """The running average of this session's chunk networks (`DQNConfig.snapshot_average`): after
    each chunk, average <- (1 - a) average + a online; the online network at the session's start."""
    best_online: QNetwork
    """The network of this session's best validation score so far, the online or the average one (the
    session's result)."""
    best_score: jax.Array
    """(2,) float32: that network's validation score as (collision-free share, mean return), compared
    lexicographically (the share is 0 for every network under `validation_metric = "return"`);
    -inf until a chunk was validated in this session."""


def init_train_state(
    config: DQNConfig, params: SimParams, *, online: QNetwork | None = None, key: jax.Array | None = None
) -> TrainState:
    """A fresh session: a new network from config.seed (or `online`, warm), empty replay, fresh roads."""
    k_net, k_env, k_run = jax.random.split(jax.random.key(config.seed) if key is None else key, 3)
    if online is None:
        # Op by op, outside the program below: compiled, XLA fuses the scaling of the uniform draws
        # and the weights move by an ulp, which would change every training run's numbers.
        online = init_q_network(
            k_net,
            n_features=params.n_features,
            n_actions=N_ACTIONS,
            hidden=config.hidden,
            n_bins=params.n_bins,
            quantiles=config.quantiles,
        )
    return _fresh_train_state(online, k_env, k_run, config.n_envs, config.buffer_size, params)


# One compiled program per shape (configs that differ in other fields share it): op by op, the
# roads' resets and the empty buffers would compile a few hundred small programs in every process.
@partial(jax.jit, static_argnums=(3, 4, 5))
def _fresh_train_state(
    online: QNetwork, k_env: jax.Array, k_run: jax.Array, n_envs: int, buffer_size: int, params: SimParams
) -> TrainState:
    env = jax.vmap(lambda k: reset(k, params))(jax.random.split(k_env, n_envs))
    obs = jax.vmap(lambda s: observe(s, params))(env)
    return TrainState(
        online=online,
        target=jax.tree.map(jnp.copy, online),  # distinct buffers from the online network
        opt_state=adam_init(online),
        replay=replay_init(buffer_size, params.n_sensors),
        priorities=priorities_init(buffer_size),
        env=env,
        obs_bins=obs.bins,
        episode_return=jnp.zeros(n_envs, jnp.float32),
        episode_length=jnp.zeros(n_envs, jnp.int32),
        key=k_run,
        step=jnp.int32(0),
        n_updates=jnp.int32(0),
        average_online=jax.tree.map(jnp.copy, online),
        best_online=jax.tree.map(jnp.copy, online),
        best_score=jnp.full(2, -jnp.inf, jnp.float32),
    )


def continue_session(state: TrainState) -> TrainState:
    """The warm start of a new session (a new IRL iteration "updates the DQN"): keep the networks,
    optimizer, replay and roads; restart the session's counters (so epsilon decays again and the budget
    counts afresh) with a new key drawn from the old one; the average and the validation-best network
    start afresh from the online network."""
    return state._replace(
        key=jax.random.split(state.key)[0],
        step=jnp.int32(0),
        n_updates=jnp.int32(0),
        average_online=state.online,  # a new reward: the average restarts from the network it keeps
        best_online=state.online,  # ... and earlier validation scores do not compare
        best_score=jnp.full(2, -jnp.inf, jnp.float32),
    )
