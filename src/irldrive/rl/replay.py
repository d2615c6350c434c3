"""Experience replay: a ring buffer of fixed-size arrays in the jitted loop's carry, and its
prioritised draw (Schaul et al. 2016, proportional variant).

A transition is stored as the bins of s and s' (uint8, 13 bytes each, not 208 floats), the action,
whether s' ended the episode in a collision, and whether it ended it at all (collision or time limit).
The loop appends one vector step of n_envs roads at a time, so road e's next transition lies n_envs
rows further on: that is how an n-step minibatch finds s_{t+1} .. s_{t+n} of the same road
(`batch_at(..., n_step=n, stride=n_envs)`). The reward is *not* stored: it is w·phi(s'), computed
when a minibatch is drawn, so one replay serves any reward weights (a warm start for the next IRL
iteration relabels every old transition with the new w).

A row is *drawable* when its n - 1 successors of the same road are stored. The uniform draw picks
among those; the prioritised draw picks row i with probability p_i / sum_j p_j, where
p_i = (|delta_i| + eps)^alpha and delta_i is row i's TD error when it was last in a minibatch. A row
gets the largest p given so far when it becomes drawable (so every transition is replayed soon) and
p = 0 when it is overwritten. The prioritised draw is stratified (one uniform in each of B equal
slices of the total) and two-level: the priorities are kept in blocks of `BLOCK` rows with their sums
beside them, so a draw costs O(N / BLOCK + B * BLOCK) instead of a cumulative sum over all N rows.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Replay(NamedTuple):
    """Capacity N transitions; the last `size` rows written (before `position`) are valid."""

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
    """B transitions, each with the n states that follow it on its road (n = n_step; 1: plain DQN)."""

    bins: jax.Array
    """(B, n_sensors) int32: s_t."""
    actions: jax.Array
    """(B,) int32: a_t."""
    next_bins: jax.Array
    """(B, n, n_sensors) int32: s_{t+1} .. s_{t+n}."""
    terminated: jax.Array
    """(B, n) bool: s_{t+k+1} is a collision."""
    done: jax.Array
    """(B, n) bool: s_{t+k+1} ended the episode; the entries after it belong to the next episode."""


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


def uniform_rows(replay: Replay, key: jax.Array, batch_size: int, *, span: int = 0) -> jax.Array:
    """(B,) int32 rows drawn uniformly, with replacement, among the stored rows whose successor
    `span` rows on is stored too (span = (n_step - 1) * stride; size must exceed it)."""
    capacity = replay.actions.shape[0]
    age = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size - span, 1))
    return (replay.position - replay.size + age) % capacity  # age 0: the oldest stored row


def batch_at(replay: Replay, rows: jax.Array, *, n_step: int = 1, stride: int = 1) -> Batch:
    """The transitions of `rows` (B,) int32, each with the rows t + k * stride, k < n_step, that follow
    it (the same road's next transitions when `stride` is the number of roads per vector step)."""
    capacity = replay.actions.shape[0]
    following = (rows[:, None] + stride * jnp.arange(n_step)[None, :]) % capacity  # (B, n)
    return Batch(
        bins=replay.bins[rows].astype(jnp.int32),
        actions=replay.actions[rows].astype(jnp.int32),
        next_bins=replay.next_bins[following].astype(jnp.int32),
        terminated=replay.terminated[following],
        done=replay.done[following],
    )


# ---- prioritised replay ----

BLOCK = 64
"""Rows per block of the two-level draw (64, 128 and 256 were tried; 64 drew fastest)."""


class Priorities(NamedTuple):
    """The priorities of a replay of capacity N, padded to whole blocks."""

    values: jax.Array
    """(ceil(N / BLOCK) * BLOCK,) float32: (|delta| + eps)^alpha of row i (the exponent already applied);
    0 for rows that cannot be drawn (empty, successors not stored yet, padding)."""
    block_sums: jax.Array
    """(ceil(N / BLOCK),) float32: the sum of each block of BLOCK rows of `values`."""
    max_value: jax.Array
    """() float32: the largest priority given so far; what a newly drawable row gets."""


def priorities_init(capacity: int) -> Priorities:
    """No row drawable yet; the first rows get priority 1."""
    blocks = -(-capacity // BLOCK)
    return Priorities(
        values=jnp.zeros((blocks * BLOCK,), jnp.float32),
        block_sums=jnp.zeros((blocks,), jnp.float32),
        max_value=jnp.float32(1.0),
    )


def _with_values(priorities: Priorities, values: jax.Array, rows: jax.Array) -> Priorities:
    """`values` replaced, with the sums of the blocks holding `rows` (the rows changed) recomputed
    (not updated by differences, which would drift)."""
    touched = rows // BLOCK
    sums = values.reshape(-1, BLOCK)[touched].sum(axis=1)
    return priorities._replace(values=values, block_sums=priorities.block_sums.at[touched].set(sums))


def priorities_after_add(
    priorities: Priorities, *, position: jax.Array, size: jax.Array, added: int, span: int, capacity: int
) -> Priorities:
    """The priorities after the replay appended `added` rows at `position` (`position` and `size` as
    they were *before* the append). With span = (n_step - 1) * stride > 0 the rows written are not
    drawable until their successors arrive, and the stored rows written `span` rows before them now
    are; with span 0 the rows written are drawable at once."""
    k = jnp.arange(added, dtype=jnp.int32)
    written = (position + k) % capacity
    if span == 0:
        return _with_values(priorities, priorities.values.at[written].set(priorities.max_value), written)
    values = priorities.values.at[written].set(0.0)
    ready_rows = (position + k - span) % capacity
    stored = size + k >= span  # the replay held the row `span - k` behind position
    values = values.at[ready_rows].set(jnp.where(stored, priorities.max_value, values[ready_rows]))
    return _with_values(priorities, values, jnp.concatenate([written, ready_rows]))


def sample_prioritized(
    priorities: Priorities, key: jax.Array, batch_size: int
) -> tuple[jax.Array, jax.Array]:
    """Draw `batch_size` rows with probability proportional to their priority (stratified).

    Returns (rows (B,) int32, probabilities (B,) float32 = p_row / sum p). At least one row must be
    drawable; a row of priority 0 is never drawn."""
    blocks = priorities.values.reshape(-1, BLOCK)
    block_sums = priorities.block_sums
    cum_blocks = _cumsum(block_sums, axis=0)
    total = cum_blocks[-1]
    u = (jnp.arange(batch_size, dtype=jnp.float32) + jax.random.uniform(key, (batch_size,))) / batch_size
    target = u * total
    # the first block whose cumulative sum exceeds the target has a positive sum; round-off at the top
    # end (target == total) is sent to the last block that has one
    last_block = jnp.max(jnp.where(block_sums > 0, jnp.arange(block_sums.shape[0]), 0))
    block = jnp.minimum(jnp.searchsorted(cum_blocks, target, side="right", method="compare_all"), last_block)
    within = target - (cum_blocks[block] - block_sums[block])
    in_block = blocks[block]  # (B, BLOCK)
    offset = jax.vmap(lambda c, x: jnp.searchsorted(c, x, side="right", method="compare_all"))(
        _cumsum(in_block, axis=1), within
    )
    # likewise inside the block: never past its last drawable row
    last_row = jnp.max(jnp.where(in_block > 0, jnp.arange(BLOCK)[None, :], 0), axis=1)
    offset = jnp.where(
        jnp.take_along_axis(in_block, jnp.minimum(offset, BLOCK - 1)[:, None], axis=1)[:, 0] > 0,
        jnp.minimum(offset, BLOCK - 1),
        last_row,
    )
    rows = (block * BLOCK + offset).astype(jnp.int32)
    return rows, priorities.values[rows] / total


def _cumsum(x: jax.Array, *, axis: int) -> jax.Array:
    """Cumulative sum by a parallel prefix scan: XLA's CPU backend lowers `jnp.cumsum` to a reduce-window
    of O(n^2) additions."""
    return jax.lax.associative_scan(jnp.add, x, axis=axis)


def importance_weights(probabilities: jax.Array, beta: jax.Array) -> jax.Array:
    """(P(i) / min_batch P)^-beta: 1 for the least likely row of the batch, smaller for the others (B,);
    they undo the skewed draw's bias as beta rises to 1 (Schaul et al.'s normalisation)."""
    return (probabilities / jnp.min(probabilities)) ** (-beta)


def priorities_after_update(
    priorities: Priorities, rows: jax.Array, td_error: jax.Array, *, alpha: float, eps: float
) -> Priorities:
    """Give the rows of a minibatch their new priority (|delta| + eps)^alpha."""
    new = (jnp.abs(td_error) + eps) ** alpha
    updated = _with_values(priorities, priorities.values.at[rows].set(new), rows)
    return updated._replace(max_value=jnp.maximum(priorities.max_value, jnp.max(new)))
