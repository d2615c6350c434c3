"""Experience replay: a ring buffer of fixed-size arrays that lives in the jitted loop's carry.

A transition is stored as the bins of s and s' (uint8, 13 bytes each, not 208 floats), the action,
whether s' ended the episode in a collision, and whether it ended the episode at all (collision or time
limit). The loop appends one vector step of n_envs roads at a time, so road e's next transition lies
n_envs rows further on: that is how an n-step minibatch (`replay_sample(..., n_step=n, stride=n_envs)`)
finds s_{t+1} .. s_{t+n} of the same road. The reward is *not* stored: it is `w·phi(s')`, computed
when a minibatch is drawn, so one replay serves any reward weights (an IRL iteration that warm-starts
from the previous learner can keep its replay; every old transition is relabelled with the new w).

Flashbax was considered: its flat buffer pairs consecutive time steps, which with auto-reset loses the
true s' of truncated and terminal steps (we need both), and it pulls in flax, chex and tensorstore; a
ring buffer is twenty lines.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Replay(NamedTuple):
    """Capacity N transitions; entry i is valid for i < size."""

    bins: jax.Array
    """(N, n_sensors) uint8: bins of the state the action was taken in."""
    actions: jax.Array
    """(N,) uint8: the action."""
    next_bins: jax.Array
    """(N, n_sensors) uint8: bins of the state reached (the true one, before any reset)."""
    terminated: jax.Array
    """(N,) bool: the state reached is a collision (no bootstrap); a truncation is False."""
    done: jax.Array
    """(N,) bool: the state reached ended the episode (a collision or the time limit)."""
    position: jax.Array
    """() int32: where the next transition goes."""
    size: jax.Array
    """() int32: valid entries, at most N."""


class Batch(NamedTuple):
    """A minibatch of B transitions, each with the n states that follow it (n = 1: plain DQN)."""

    bins: jax.Array
    """(B, n_sensors) int32: s_t."""
    actions: jax.Array
    """(B,) int32: a_t."""
    next_bins: jax.Array
    """(B, n_sensors) or (B, n, n_sensors) int32: s_{t+1} (.. s_{t+n}) of the same road."""
    terminated: jax.Array
    """(B,) or (B, n) bool: s_{t+k} is a collision."""
    done: jax.Array | None = None
    """None, or (B, n) bool: s_{t+k} ended the episode; later entries belong to the next episode
    and are ignored (needed only for n > 1)."""


def replay_init(capacity: int, n_sensors: int) -> Replay:
    """An empty replay of `capacity` transitions."""
    return Replay(
        bins=jnp.zeros((capacity, n_sensors), jnp.uint8),
        actions=jnp.zeros((capacity,), jnp.uint8),
        next_bins=jnp.zeros((capacity, n_sensors), jnp.uint8),
        terminated=jnp.zeros((capacity,), jnp.bool_),
        done=jnp.zeros((capacity,), jnp.bool_),
        position=jnp.int32(0),
        size=jnp.int32(0),
    )


def replay_add(
    replay: Replay,
    *,
    bins: jax.Array,
    actions: jax.Array,
    next_bins: jax.Array,
    terminated: jax.Array,
    done: jax.Array | None = None,
) -> Replay:
    """Append M transitions (leading axis M <= capacity), overwriting the oldest once full. `done`
    defaults to `terminated` (no time limit)."""
    capacity = replay.actions.shape[0]
    m = actions.shape[0]
    idx = (replay.position + jnp.arange(m, dtype=jnp.int32)) % capacity
    return Replay(
        bins=replay.bins.at[idx].set(bins.astype(jnp.uint8)),
        actions=replay.actions.at[idx].set(actions.astype(jnp.uint8)),
        next_bins=replay.next_bins.at[idx].set(next_bins.astype(jnp.uint8)),
        terminated=replay.terminated.at[idx].set(terminated),
        done=replay.done.at[idx].set(terminated if done is None else done),
        position=(replay.position + m) % capacity,
        size=jnp.minimum(replay.size + m, capacity),
    )


def replay_sample(
    replay: Replay, key: jax.Array, batch_size: int, *, n_step: int = 1, stride: int = 1
) -> Batch:
    """Draw `batch_size` valid transitions uniformly, with replacement (size must be >= 1).

    With n_step > 1 each drawn row t comes with rows t + k * stride for k < n_step (the same road's
    next transitions when `stride` is the number of roads per vector step); t is drawn among the
    stored rows whose n_step - 1 successors are stored too (size must exceed (n_step - 1) * stride).
    """
    capacity = replay.actions.shape[0]
    span = (n_step - 1) * stride
    age = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size - span, 1))
    if n_step == 1:
        return batch_at(replay, age)
    first = (replay.position - replay.size + age) % capacity  # age 0 = the oldest stored row
    return batch_at(replay, first, n_step=n_step, stride=stride)


def batch_at(replay: Replay, rows: jax.Array, *, n_step: int = 1, stride: int = 1) -> Batch:
    """The transitions of the given rows (B,) int32, each with its n_step - 1 successors (rows
    t + k * stride) when n_step > 1; the rows must be drawable (see `replay_sample`)."""
    if n_step == 1:
        return Batch(
            bins=replay.bins[rows].astype(jnp.int32),
            actions=replay.actions[rows].astype(jnp.int32),
            next_bins=replay.next_bins[rows].astype(jnp.int32),
            terminated=replay.terminated[rows],
        )
    capacity = replay.actions.shape[0]
    following = (rows[:, None] + stride * jnp.arange(n_step)[None, :]) % capacity  # (B, n)
    return Batch(
        bins=replay.bins[rows].astype(jnp.int32),
        actions=replay.actions[rows].astype(jnp.int32),
        next_bins=replay.next_bins[following].astype(jnp.int32),
        terminated=replay.terminated[following],
        done=replay.done[following],
    )
