"""Prioritised experience replay (Schaul et al. 2016, proportional variant) over the ring-buffer replay.

Row i of the replay is drawn with probability P(i) = p_i / sum_j p_j, where p_i = (|delta_i| + eps)^alpha
and delta_i is row i's TD error when it was last in a minibatch; a row gets the largest p given so far
when it becomes drawable, so every transition is replayed at least once soon. The update weighs each
row's loss by the importance weight (P(i) / min_batch P)^-beta, which undoes the bias of the skewed
draw as beta rises to 1 over the session (Schaul et al.'s normalisation by the batch's largest
weight).

A row becomes drawable when the n - 1 rows of the same road that follow it are stored (n = n_step:
`replay_sample`'s rule), and stops being drawable when it is overwritten. The draw is stratified (one
uniform in each of B equal slices of the total) and two-level: the priorities are kept as blocks of
`BLOCK` rows; a draw finds its block from the cumulative block sums, then its row from the cumulative
sum inside that block. The block sums are kept beside the priorities and recomputed (not updated by
differences, which would drift) for the blocks a change touches. (Summing all blocks afresh at every
draw measured as fast, 39-41 us either way, and would be simpler, but it sums in another order and
so changes every trained network; it waits for a session that re-measures the README's figures.)
A minibatch costs
O(N / BLOCK + B * BLOCK) instead of a cumulative sum over all N rows. Measured on one core for 100,000
rows and B = 64: a draw 38 us with blocks of 64 rows (40 us with 128, 69 us with 256), against 460 us
for a cumulative sum over all rows; a vector step of the session (16 roads, one update) 583 us against
495 us with the uniform draw (+17%).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

BLOCK = 64
"""Rows per block of the two-level draw (the fastest of 64, 128 and 256 here)."""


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
    """`values` replaced, with the block sums of the blocks holding `rows` (the rows changed) recomputed."""
    touched = rows // BLOCK
    sums = values.reshape(-1, BLOCK)[touched].sum(axis=1)
    return priorities._replace(values=values, block_sums=priorities.block_sums.at[touched].set(sums))


def priorities_after_add(
    priorities: Priorities, *, position: jax.Array, size: jax.Array, added: int, span: int, capacity: int
) -> Priorities:
    """The priorities after the replay appended `added` rows at `position` (`position` and `size` as
    they were *before* the append). With span = (n_step - 1) * stride > 0 the rows written are not
    drawable until their successors arrive, and the stored rows written `span` rows before them now are;
    with span 0 the rows written are drawable at once. A row that becomes drawable gets the largest
    priority given so far."""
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
    that does O(n^2) additions (measured: the draw took 160 us with it)."""
    return jax.lax.associative_scan(jnp.add, x, axis=axis)


def importance_weights(probabilities: jax.Array, beta: jax.Array) -> jax.Array:
    """(P(i) / min_batch P)^-beta: 1 for the least likely row of the batch, smaller for the others (B,)."""
    return (probabilities / jnp.min(probabilities)) ** (-beta)


def priorities_after_update(
    priorities: Priorities, rows: jax.Array, td_error: jax.Array, *, alpha: float, eps: float
) -> Priorities:
    """Give the rows of a minibatch their new priority (|delta| + eps)^alpha."""
    new = (jnp.abs(td_error) + eps) ** alpha
    updated = _with_values(priorities, priorities.values.at[rows].set(new), rows)
    return updated._replace(max_value=jnp.maximum(priorities.max_value, jnp.max(new)))
