"""Deep Q-learning on a reward r(s') (the paper's w·phi(s') or any `StateReward`), read top to bottom (in the manner of CleanRL's dqn.py).

One *vector step* of a session steps all n_envs roads once, inside the compiled chunk:

1. act: epsilon-greedy on Q_online(s) in every road, epsilon falling linearly over the session;
2. step every road (`step_autoreset`: s' is the true state reached; an ended road starts afresh);
3. store (s, a, s', terminated, done) of every road in the replay;
4. learn, every train_frequency vector steps once the replay holds learning_starts transitions,
   gradient_steps times: sample a minibatch (uniformly or by priority), compute its n-step targets,
   take one optax step (gradient clipping, Adam) on their Huber loss, give the drawn rows their new
   priorities, and update the target network every target_update_interval updates.

The reward of (s, a, s') is r(s') (w·phi(s') for the paper's linear reward), of the state *reached*,
computed when a minibatch is drawn. Summed along an episode s_0 .. s_T it is sum_{t>=1} gamma^(t-1) w·phi(s_t): the paper's
w·mu less the term of s_0 (which no action changes), over gamma, so the learner maximises what the
IRL's feature expectations measure (`irldrive.data.feature_expectations`).

The reward (a pytree of arrays: `irldrive.rewards.StateReward`) and the session's budget are
*arguments* of the compiled chunk (`chunk_function`), so one compilation serves every IRL iteration
and every budget (`TRACE_COUNTS`
counts the traces). Vector step i draws its randomness from fold_in(state.key, i): how a session is
cut into chunks, or killed and resumed between them, never changes what it computes.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from irldrive.rewards import StateReward
from irldrive.rl.config import DQNConfig
from irldrive.rl.network import N_ACTIONS, QNetwork, init_q_network
from irldrive.rl.replay import (
    Batch,
    Priorities,
    Replay,
    batch_at,
    importance_weights,
    priorities_after_add,
    priorities_after_update,
    priorities_init,
    replay_add,
    replay_init,
    sample_prioritized,
    uniform_rows,
)
from irldrive.sim.core import observe, reset, step_autoreset
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState

TRACE_COUNTS: collections.Counter[str] = collections.Counter()
"""How often each compiled function was traced (a retrace means a recompilation)."""


# ---- the learner's state ----


class TrainState(NamedTuple):
    """The learner, its replay and its roads: one pytree of arrays (a checkpoint is its leaves).
    `step` and `n_updates` count within the current session."""

    online: QNetwork
    """The Q-network being trained."""
    target: QNetwork
    """The target network of the TD targets."""
    opt_state: optax.OptState
    """The optimizer's state (`optimizer`: Adam's step count and moments)."""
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
    """The session's PRNG key; vector step i uses fold_in(key, i)."""
    step: jax.Array
    """() int32: vector steps done in this session."""
    n_updates: jax.Array
    """() int32: gradient updates done in this session."""


def optimizer(config: DQNConfig) -> optax.GradientTransformation:
    """Clip the gradients to a global L2 norm of max_grad_norm, then one Adam step."""
    return optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm),
        optax.adam(config.learning_rate, eps=config.adam_eps),
    )


def init_train_state(
    config: DQNConfig, params: SimParams, *, online: QNetwork | None = None, key: jax.Array | None = None
) -> TrainState:
    """A fresh session: a new network from config.seed (or `online`, warm), a fresh optimizer, an
    empty replay and fresh roads."""
    k_net, k_env, k_run = jax.random.split(jax.random.key(config.seed) if key is None else key, 3)
    if online is None:
        # Op by op, outside the program below: compiled, XLA fuses the scaling of the uniform draws
        # and the weights move by an ulp, which would change every trained network.
        online = init_q_network(
            k_net,
            n_features=params.n_features,
            n_actions=N_ACTIONS,
            hidden=config.hidden,
            n_bins=params.n_bins,
        )
    return _fresh_train_state(online, k_env, k_run, _compile_key(config), params)


# One compiled program per config and simulator structure: op by op, the roads' resets and the empty buffers
# would compile a few hundred small programs in every process.
@functools.partial(jax.jit, static_argnums=(3,))
def _fresh_train_state(
    online: QNetwork, k_env: jax.Array, k_run: jax.Array, config: DQNConfig, params: SimParams
) -> TrainState:
    env = jax.vmap(lambda k: reset(k, params))(jax.random.split(k_env, config.n_envs))
    return TrainState(
        online=online,
        target=jax.tree.map(jnp.copy, online),  # distinct buffers from the online network
        opt_state=optimizer(config).init(online),
        replay=replay_init(config.buffer_size, params.n_sensors),
        priorities=priorities_init(config.buffer_size),
        env=env,
        obs_bins=jax.vmap(lambda s: observe(s, params))(env).bins,
        episode_return=jnp.zeros(config.n_envs, jnp.float32),
        episode_length=jnp.zeros(config.n_envs, jnp.int32),
        key=k_run,
        step=jnp.int32(0),
        n_updates=jnp.int32(0),
    )


def continue_session(state: TrainState) -> TrainState:
    """The warm start of the next session (the next IRL iteration "updates the DQN"): the networks,
    optimizer, replay and roads carry over; the session's counters restart (so epsilon decays again and
    the budget counts afresh) under a new key drawn from the old one."""
    return state._replace(key=jax.random.split(state.key)[0], step=jnp.int32(0), n_updates=jnp.int32(0))


# ---- act ----


def epsilon_at(step: jax.Array, budget: jax.Array, config: DQNConfig) -> jax.Array:
    """Linear decay from epsilon_start to epsilon_end over exploration_fraction of the session's
    `budget` vector steps, then constant."""
    decay = jnp.maximum(config.exploration_fraction * budget.astype(jnp.float32), 1.0)
    frac = jnp.clip(step.astype(jnp.float32) / decay, 0.0, 1.0)
    return config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)


def act(key: jax.Array, online: QNetwork, obs_bins: jax.Array, epsilon: jax.Array) -> jax.Array:
    """(n_envs,) int32: a uniformly random action with probability epsilon, else argmax_a Q_online(s, a)."""
    k_explore, k_random = jax.random.split(key)
    n = obs_bins.shape[0]
    greedy = jnp.argmax(online.q_values_from_bins(obs_bins), axis=-1).astype(jnp.int32)
    random = jax.random.randint(k_random, (n,), 0, N_ACTIONS, dtype=jnp.int32)
    return jnp.where(jax.random.uniform(k_explore, (n,)) < epsilon, random, greedy)


# ---- sample ----


def session_fraction(step: jax.Array, budget: jax.Array) -> jax.Array:
    """How far vector step `step` is into a `budget`-step session, in [0, 1]."""
    return jnp.clip(step.astype(jnp.float32) / jnp.maximum(budget.astype(jnp.float32), 1.0), 0.0, 1.0)


def sample(
    replay: Replay, priorities: Priorities, key: jax.Array, beta: jax.Array, config: DQNConfig
) -> tuple[jax.Array, Batch, jax.Array]:
    """A minibatch: (rows (B,) int32, the batch (B, n_step, ...), importance weights (B,) float32).
    Prioritised: rows by priority, weighted (P / min P)^-beta; uniform: weights 1."""
    if config.prioritized_replay:
        rows, probabilities = sample_prioritized(priorities, key, config.batch_size)
        importance = importance_weights(probabilities, beta)
    else:
        rows = uniform_rows(replay, key, config.batch_size, span=(config.n_step - 1) * config.n_envs)
        importance = jnp.ones(config.batch_size, jnp.float32)
    return rows, batch_at(replay, rows, n_step=config.n_step, stride=config.n_envs), importance


# ---- the n-step target, the loss and the optax update ----


def n_step_target(
    online: QNetwork, target: QNetwork, batch: Batch, reward: StateReward, config: DQNConfig
) -> jax.Array:
    """(B,) y = sum_{k<m} gamma^k r_{t+k} + gamma^m V(s_{t+m}), where the window of m <= n steps stops
    at the episode's end and V is 0 after a collision (a time limit bootstraps: its s' is the true state
    reached). V(s') = max_a Q_target(s', a), or with double_dqn Q_target(s', argmax_a Q_online(s', a)).
    n = 1 is the one-step target r + gamma (1 - terminated) V(s')."""
    rewards = reward(batch.next_bins)  # (B, n): r_{t+k} = r(s_{t+k+1})
    done = batch.done.astype(jnp.int32)
    alive = (jnp.cumsum(done, axis=1) - done == 0).astype(jnp.float32)  # step k is s_t's episode
    m = jnp.sum(alive, axis=1)  # steps taken, 1 .. n
    discounts = jnp.float32(config.gamma) ** jnp.arange(rewards.shape[1], dtype=jnp.float32)
    reward_sum = jnp.sum(alive * discounts * rewards, axis=1)
    last = (m - 1).astype(jnp.int32)[:, None]
    next_bins = jnp.take_along_axis(batch.next_bins, last[:, :, None], axis=1)[:, 0]  # s_{t+m}
    collided = jnp.take_along_axis(batch.terminated, last, axis=1)[:, 0]

    next_q = target.q_values_from_bins(next_bins)
    if config.double_dqn:  # the online network picks the action, the target network values it
        best = jnp.argmax(online.q_values_from_bins(next_bins), axis=-1)
        next_v = jnp.take_along_axis(next_q, best[:, None], axis=-1)[:, 0]
    else:
        next_v = jnp.max(next_q, axis=-1)
    return reward_sum + jnp.float32(config.gamma) ** m * jnp.where(collided, 0.0, next_v)


class LossInfo(NamedTuple):
    """Diagnostics of one update."""

    loss: jax.Array
    """() Mean importance-weighted Huber loss of the minibatch."""
    q_mean: jax.Array
    """() Mean Q(s, a) of the minibatch."""
    td_error: jax.Array
    """(B,) y - Q(s, a) of each row (the new priorities of a prioritised replay)."""


def loss_fn(
    online: QNetwork,
    target: QNetwork,
    batch: Batch,
    reward: StateReward,
    importance: jax.Array,
    config: DQNConfig,
) -> tuple[jax.Array, LossInfo]:
    """Mean over the rows of importance x Huber(Q_online(s, a) - y), the target y held constant."""
    y = jax.lax.stop_gradient(n_step_target(online, target, batch, reward, config))
    q = jnp.take_along_axis(online.q_values_from_bins(batch.bins), batch.actions[:, None], axis=-1)[:, 0]
    loss = jnp.mean(importance * optax.huber_loss(q, y, delta=config.huber_delta))
    return loss, LossInfo(loss=loss, q_mean=jnp.mean(q), td_error=y - q)


def update(
    online: QNetwork,
    target: QNetwork,
    opt_state: optax.OptState,
    batch: Batch,
    reward: StateReward,
    importance: jax.Array,
    config: DQNConfig,
) -> tuple[QNetwork, optax.OptState, LossInfo]:
    """One gradient step of the online network on one minibatch."""
    grads, info = jax.grad(loss_fn, has_aux=True)(online, target, batch, reward, importance, config)
    updates, opt_state = optimizer(config).update(grads, opt_state, online)
    return optax.apply_updates(online, updates), opt_state, info


def update_target(online: QNetwork, target: QNetwork, tau: float) -> QNetwork:
    """Polyak averaging, target <- tau * online + (1 - tau) * target; tau = 1 copies."""
    if tau >= 1.0:
        return online
    return optax.incremental_update(online, target, tau)


# ---- one vector step ----


class Learner(NamedTuple):
    """What the updates of a vector step change (the TrainState fields of the same names)."""

    online: QNetwork
    target: QNetwork
    opt_state: optax.OptState
    priorities: Priorities
    n_updates: jax.Array


def gradient_step(
    learner: Learner, key: jax.Array, replay: Replay, reward: StateReward, beta: jax.Array, config: DQNConfig
) -> tuple[Learner, LossInfo]:
    """Sample, update, re-prioritise the rows drawn, and update the target network when it is due."""
    rows, batch, importance = sample(replay, learner.priorities, key, beta, config)
    online, opt_state, info = update(
        learner.online, learner.target, learner.opt_state, batch, reward, importance, config
    )
    priorities = learner.priorities
    if config.prioritized_replay:
        priorities = priorities_after_update(
            priorities, rows, info.td_error, alpha=config.priority_alpha, eps=config.priority_eps
        )
    n_updates = learner.n_updates + 1
    target = jax.lax.cond(
        n_updates % config.target_update_interval == 0,
        lambda: update_target(online, learner.target, config.tau),
        lambda: learner.target,
    )
    return Learner(online, target, opt_state, priorities, n_updates), info


class ChunkMetrics(NamedTuple):
    """Sums over one vector step or chunk (scalars); episodes are those that ended within it."""

    episodes: jax.Array
    """Episodes ended (collision or time limit)."""
    collisions: jax.Array
    """Episodes ended by a collision."""
    return_sum: jax.Array
    """Sum of their undiscounted returns (sum of w·phi(s'))."""
    length_sum: jax.Array
    """Sum of their lengths (steps)."""
    updates: jax.Array
    """Gradient updates made."""
    loss_sum: jax.Array
    """Sum of the minibatch losses."""
    q_sum: jax.Array
    """Sum of the minibatch mean Q(s, a)."""
    epsilon: jax.Array
    """Exploration rate of the last vector step."""


def vector_step(
    state: TrainState, reward: StateReward, budget: jax.Array, config: DQNConfig, params: SimParams
) -> tuple[TrainState, ChunkMetrics]:
    """One vector step of the session (the module docstring); returns its metrics."""
    n = config.n_envs
    k_act, k_env, k_learn = jax.random.split(jax.random.fold_in(state.key, state.step), 3)

    epsilon = epsilon_at(state.step, budget, config)
    actions = act(k_act, state.online, state.obs_bins, epsilon)
    env, out, next_obs = jax.vmap(lambda k, s, a: step_autoreset(k, s, a, params))(
        jax.random.split(k_env, n), state.env, actions
    )
    done = out.terminated | out.truncated
    replay = replay_add(
        state.replay,
        bins=state.obs_bins,
        actions=actions,
        next_bins=out.bins,
        terminated=out.terminated,
        done=done,
    )
    priorities = state.priorities
    if config.prioritized_replay:  # the rows whose n - 1 successors are now stored become drawable
        priorities = priorities_after_add(
            priorities,
            position=state.replay.position,
            size=state.replay.size,
            added=n,
            span=(config.n_step - 1) * n,
            capacity=config.buffer_size,
        )

    # importance exponent: priority_beta_start at the session's start, 1 at its end
    beta = config.priority_beta_start + (1.0 - config.priority_beta_start) * session_fraction(
        state.step, budget
    )

    def one_update(
        j: int, carry: tuple[Learner, jax.Array, jax.Array]
    ) -> tuple[Learner, jax.Array, jax.Array]:
        learner, loss_sum, q_sum = carry
        learner, info = gradient_step(learner, jax.random.fold_in(k_learn, j), replay, reward, beta, config)
        return learner, loss_sum + info.loss, q_sum + info.q_mean

    learner = Learner(state.online, state.target, state.opt_state, priorities, state.n_updates)
    ready = (replay.size >= config.learning_starts) & (state.step % config.train_frequency == 0)
    learner, loss_sum, q_sum = jax.lax.cond(
        ready,
        lambda c: jax.lax.fori_loop(0, config.gradient_steps, one_update, c),
        lambda c: c,
        (learner, jnp.float32(0.0), jnp.float32(0.0)),
    )

    episode_return = state.episode_return + reward(out.bins)
    episode_length = state.episode_length + 1
    new_state = TrainState(
        online=learner.online,
        target=learner.target,
        opt_state=learner.opt_state,
        replay=replay,
        priorities=learner.priorities,
        env=env,
        obs_bins=next_obs.bins,
        episode_return=jnp.where(done, 0.0, episode_return),
        episode_length=jnp.where(done, 0, episode_length),
        key=state.key,
        step=state.step + 1,
        n_updates=learner.n_updates,
    )
    metrics = ChunkMetrics(
        episodes=jnp.sum(done).astype(jnp.int32),
        collisions=jnp.sum(out.terminated).astype(jnp.int32),
        return_sum=jnp.sum(jnp.where(done, episode_return, 0.0)),
        length_sum=jnp.sum(jnp.where(done, episode_length, 0)).astype(jnp.int32),
        updates=learner.n_updates - state.n_updates,
        loss_sum=loss_sum,
        q_sum=q_sum,
        epsilon=epsilon,
    )
    return new_state, metrics


# ---- the compiled chunk ----


def _compile_key(config: DQNConfig) -> DQNConfig:
    """The config with the fields that do not enter the compiled code normalised, so that sessions
    that differ only in them (seed, budget, checkpoints, validation) share one compilation."""
    return dataclasses.replace(
        config,
        seed=0,
        total_steps=1,
        checkpoint_every=1,
        validation_episodes=0,
        validation_seed=0,
        validation_metric="collisions",
        snapshot_average=0.0,
        dense_training_traffic=False,  # enters through the simulator parameters
    )


ChunkFn = Callable[[TrainState, StateReward, jax.Array], tuple[TrainState, ChunkMetrics]]


def chunk_function(config: DQNConfig, params: SimParams) -> ChunkFn:
    """The compiled chunk `(state, reward (a StateReward), budget () int32) -> (state, metrics)`:
    config.chunk_iterations vector steps in a `lax.scan`, their metrics summed. The simulator
    parameters are an argument of the program, so that worlds differing only in their data fields
    (`irldrive.sim.params.DATA_FIELDS`) share it."""
    compiled = _chunk_function(_compile_key(config))
    return lambda state, reward, budget: compiled(state, reward, budget, params)


@functools.lru_cache(maxsize=8)
def _chunk_function(config: DQNConfig) -> Callable[..., tuple[TrainState, ChunkMetrics]]:
    def chunk(
        state: TrainState, reward: StateReward, budget: jax.Array, params: SimParams
    ) -> tuple[TrainState, ChunkMetrics]:
        TRACE_COUNTS["chunk"] += 1

        def body(
            carry: tuple[TrainState, ChunkMetrics], _: None
        ) -> tuple[tuple[TrainState, ChunkMetrics], None]:
            state, total = carry
            state, m = vector_step(state, reward, budget, config, params)
            total = jax.tree.map(jnp.add, total, m)._replace(epsilon=m.epsilon)  # the latest, not a sum
            return (state, total), None

        i0, f0 = jnp.int32(0), jnp.float32(0.0)
        zeros = ChunkMetrics(i0, i0, f0, i0, i0, f0, f0, f0)
        (state, total), _ = jax.lax.scan(body, (state, zeros), None, length=config.chunk_iterations)
        return state, total

    # No donation: the caller keeps the last completed state, to checkpoint it on Ctrl-C.
    return jax.jit(chunk)
