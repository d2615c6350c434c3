"""The jitted training loop: `lax.scan` over vector steps of n_envs vmapped roads, one chunk per call.

One *vector step* i of a session, all inside the compiled chunk:

1. act epsilon-greedily on Q_online(bins of s) in every road (epsilon linear in i);
2. step every road (`step_autoreset`), store (s, a, s', terminated, done) for each in the replay
   (with `prioritized_replay`, the rows whose n-step successors are now stored become drawable);
3. every `train_frequency` vector steps, once the replay holds `learning_starts` transitions, make
   `gradient_steps` updates on minibatches with r = w·phi(s') (n-step targets with `n_step` > 1;
   see `learner`; at a step size that falls over the session with `learning_rate_end_fraction` < 1),
   drawn by priority with importance weights (`irldrive.rl.priority`) or uniformly, give the drawn
   rows their new priorities, and update the target network every `target_update_interval` updates.

The reward weights `w` and the session's budget are *array arguments* of the compiled chunk: one
compilation serves every IRL iteration and every budget (`TRACE_COUNTS` counts the traces, for tests).
Vector step i draws its randomness from `fold_in(state.key, i)`, so how the session is cut into chunks
(or killed and resumed between them) never changes what it computes.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from irldrive.rl.config import DQNConfig
from irldrive.rl.learner import linear_reward, update_step, update_target
from irldrive.rl.priority import (
    importance_weights,
    priorities_after_add,
    priorities_after_update,
    sample_prioritized,
)
from irldrive.rl.replay import batch_at, replay_add, replay_sample
from irldrive.rl.state import N_ACTIONS, TrainState
from irldrive.sim.core import step_autoreset
from irldrive.sim.params import SimParams

TRACE_COUNTS: collections.Counter[str] = collections.Counter()
"""How often each compiled function was traced (a retrace means a recompilation)."""


class ChunkMetrics(NamedTuple):
    """Sums over one chunk (scalars); episodes are those that ended within the chunk."""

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
    """Exploration rate of the chunk's last vector step."""


def epsilon_at(step: jax.Array, budget: jax.Array, config: DQNConfig) -> jax.Array:
    """Linear decay from epsilon_start to epsilon_end over exploration_fraction of the session's
    `budget` vector steps, then constant."""
    decay = jnp.maximum(config.exploration_fraction * budget.astype(jnp.float32), 1.0)
    frac = jnp.clip(step.astype(jnp.float32) / decay, 0.0, 1.0)
    return config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)


def session_fraction(step: jax.Array, budget: jax.Array) -> jax.Array:
    """How far vector step `step` is into a `budget`-step session, in [0, 1] (the ramps of the
    importance exponent and the step size)."""
    return jnp.clip(step.astype(jnp.float32) / jnp.maximum(budget.astype(jnp.float32), 1.0), 0.0, 1.0)


def learning_rate_at(step: jax.Array, budget: jax.Array, config: DQNConfig) -> jax.Array | None:
    """Adam's step size at vector step `step` of a `budget`-step session: linear from learning_rate
    to learning_rate * learning_rate_end_fraction over the session; None when it is constant (the
    update then bakes config.learning_rate into the program, as before the decay existed)."""
    if config.learning_rate_end_fraction == 1.0:
        return None
    fall = session_fraction(step, budget) * (1.0 - config.learning_rate_end_fraction)
    return jnp.float32(config.learning_rate) * (1.0 - fall)


def vector_step(
    state: TrainState, weights: jax.Array, budget: jax.Array, config: DQNConfig, params: SimParams
) -> tuple[TrainState, ChunkMetrics]:
    """One vector step of the session (see the module docstring); returns its metrics (not summed yet)."""
    n = config.n_envs
    k_explore, k_random, k_env, k_update = jax.random.split(jax.random.fold_in(state.key, state.step), 4)

    eps = epsilon_at(state.step, budget, config)
    greedy = jnp.argmax(state.online.q_values_from_bins(state.obs_bins), axis=-1).astype(jnp.int32)
    explore = jax.random.uniform(k_explore, (n,)) < eps
    actions = jnp.where(explore, jax.random.randint(k_random, (n,), 0, N_ACTIONS, dtype=jnp.int32), greedy)
    env, out, next_obs = jax.vmap(lambda k, s, a: step_autoreset(k, s, a, params))(
        jax.random.split(k_env, n), state.env, actions
    )
    replay = replay_add(
        state.replay,
        bins=state.obs_bins,
        actions=actions,
        next_bins=out.bins,
        terminated=out.terminated,
        done=out.terminated | out.truncated,
    )

    priorities = state.priorities
    beta = jnp.float32(1.0)
    if config.prioritized_replay:
        priorities = priorities_after_add(
            priorities,
            position=state.replay.position,
            size=state.replay.size,
            added=n,
            span=(config.n_step - 1) * n,
            capacity=config.buffer_size,
        )
        # importance exponent: beta_start at the session's start, 1 at its end
        beta = config.priority_beta_start + (1.0 - config.priority_beta_start) * session_fraction(
            state.step, budget
        )

    learning_rate = learning_rate_at(state.step, budget, config)

    ret = state.episode_return + linear_reward(weights, out.bins, params.n_bins)
    length = state.episode_length + 1
    done = out.terminated | out.truncated

    def one_update(j, carry):
        online, target, opt_state, priorities, n_updates, loss_sum, q_sum = carry
        key = jax.random.fold_in(k_update, j)
        if config.prioritized_replay:
            rows, probabilities = sample_prioritized(priorities, key, config.batch_size)
            batch = batch_at(replay, rows, n_step=config.n_step, stride=n)
            importance = importance_weights(probabilities, beta)
        else:
            batch = replay_sample(replay, key, config.batch_size, n_step=config.n_step, stride=n)
            importance = None
        online, opt_state, info = update_step(
            online, target, opt_state, batch, weights, config, importance, learning_rate
        )
        if config.prioritized_replay:
            priorities = priorities_after_update(
                priorities, rows, info.td_error, alpha=config.priority_alpha, eps=config.priority_eps
            )
        n_updates = n_updates + 1
        target = jax.lax.cond(
            n_updates % config.target_update_interval == 0,
            lambda: update_target(online, target, config.tau),
            lambda: target,
        )
        return online, target, opt_state, priorities, n_updates, loss_sum + info.loss, q_sum + info.q_mean

    learn = (replay.size >= config.learning_starts) & (state.step % config.train_frequency == 0)
    zero = jnp.float32(0.0)
    carry = (state.online, state.target, state.opt_state, priorities, state.n_updates, zero, zero)
    online, target, opt_state, priorities, n_updates, loss_sum, q_sum = jax.lax.cond(
        learn,
        lambda c: jax.lax.fori_loop(0, config.gradient_steps, one_update, c),
        lambda c: c,
        carry,
    )
    new_state = TrainState(
        online=online,
        target=target,
        opt_state=opt_state,
        replay=replay,
        priorities=priorities,
        env=env,
        obs_bins=next_obs.bins,
        episode_return=jnp.where(done, 0.0, ret),
        episode_length=jnp.where(done, 0, length),
        key=state.key,
        step=state.step + 1,
        n_updates=n_updates,
        average_online=state.average_online,  # averaged between chunks, by the session
        best_online=state.best_online,  # chosen between chunks, by the session
        best_score=state.best_score,
    )
    metrics = ChunkMetrics(
        episodes=jnp.sum(done).astype(jnp.int32),
        collisions=jnp.sum(out.terminated).astype(jnp.int32),
        return_sum=jnp.sum(jnp.where(done, ret, 0.0)),
        length_sum=jnp.sum(jnp.where(done, length, 0)).astype(jnp.int32),
        updates=n_updates - state.n_updates,
        loss_sum=loss_sum,
        q_sum=q_sum,
        epsilon=eps,
    )
    return new_state, metrics


def _compile_key(config: DQNConfig) -> DQNConfig:
    """The config with the fields that do not enter the compiled code normalised, so that sessions that
    differ only in seed, budget or checkpointing share one compilation."""
    return dataclasses.replace(
        config, seed=0, total_steps=1, checkpoint_every=1, validation_episodes=0, validation_seed=0
    )


ChunkFn = Callable[[TrainState, jax.Array, jax.Array], tuple[TrainState, ChunkMetrics]]


def chunk_function(config: DQNConfig, params: SimParams) -> ChunkFn:
    """The compiled chunk `(state, weights (n_features,) float32, budget () int32) -> (state, metrics)`:
    config.chunk_iterations vector steps."""
    return _chunk_function(_compile_key(config), params)


@functools.lru_cache(maxsize=8)
def _chunk_function(config: DQNConfig, params: SimParams) -> ChunkFn:
    def chunk(state: TrainState, weights: jax.Array, budget: jax.Array) -> tuple[TrainState, ChunkMetrics]:
        TRACE_COUNTS["chunk"] += 1

        def body(carry, _):
            state, acc = carry
            state, m = vector_step(state, weights, budget, config, params)
            acc = ChunkMetrics(
                episodes=acc.episodes + m.episodes,
                collisions=acc.collisions + m.collisions,
                return_sum=acc.return_sum + m.return_sum,
                length_sum=acc.length_sum + m.length_sum,
                updates=acc.updates + m.updates,
                loss_sum=acc.loss_sum + m.loss_sum,
                q_sum=acc.q_sum + m.q_sum,
                epsilon=m.epsilon,  # the latest, not a sum
            )
            return (state, acc), None

        i0, f0 = jnp.int32(0), jnp.float32(0.0)
        zeros = ChunkMetrics(i0, i0, f0, i0, i0, f0, f0, f0)
        (state, acc), _ = jax.lax.scan(body, (state, zeros), None, length=config.chunk_iterations)
        return state, acc

    # No donation: the caller keeps the last completed state, to checkpoint it on Ctrl-C.
    return jax.jit(chunk)
