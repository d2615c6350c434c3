"""Prioritised replay: the draw follows the priorities, the drawable rows are exactly the uniform draw's,
the importance weights and the priority update are Schaul et al.'s, and a prioritised session runs,
is deterministic and resumes exactly."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irldrive.rewards import handmade_weights
from irldrive.rl.config import DQNConfig
from irldrive.rl.replay import (
    BLOCK,
    Priorities,
    importance_weights,
    priorities_after_add,
    priorities_after_update,
    priorities_init,
    replay_init,
    sample_prioritized,
    uniform_rows,
)
from irldrive.rl.session import train
from irldrive.sim.params import SimParams
from tests.small_configs import TINY_DQN

_sample = jax.jit(sample_prioritized, static_argnums=2)


def _priorities(values: np.ndarray) -> Priorities:
    padded = np.zeros(-(-len(values) // BLOCK) * BLOCK, np.float32)
    padded[: len(values)] = values
    return Priorities(
        values=jnp.asarray(padded),
        block_sums=jnp.asarray(padded.reshape(-1, BLOCK).sum(axis=1)),
        max_value=jnp.float32(values.max()),
    )


def test_draw_frequencies_follow_the_priorities():
    """Over 600 rows in three blocks, with a zero run across a block boundary: the share of each row
    among 64 x 2,000 stratified draws matches p_i / sum p within 5 standard errors, zero rows never."""
    rng = np.random.default_rng(0)
    values = rng.uniform(0.0, 1.0, 600).astype(np.float32) ** 3
    values[250:270] = 0.0
    p = _priorities(values)
    draws = [_sample(p, jax.random.key(i), 64) for i in range(2000)]
    rows = np.concatenate([np.asarray(r) for r, _ in draws])
    counts = np.bincount(rows, minlength=600)
    expected = values / values.sum()
    share = counts / len(rows)
    assert counts[values == 0].sum() == 0
    se = np.sqrt(expected * (1 - expected) / len(rows))
    assert np.all(np.abs(share - expected) <= 5 * se + 1e-6)
    r0, prob0 = draws[0]
    np.testing.assert_allclose(prob0, values[np.asarray(r0)] / values.sum(), rtol=1e-5)


@settings(max_examples=30, deadline=None)
@given(
    positive=st.lists(st.booleans(), min_size=1, max_size=2 * BLOCK + 5).filter(any),
    seed=st.integers(0, 2**31 - 1),
)
def test_a_row_of_priority_zero_is_never_drawn(positive, seed):
    values = np.where(
        np.asarray(positive), np.random.default_rng(seed).uniform(0.01, 5.0, len(positive)), 0.0
    )
    rows, prob = _sample(_priorities(values.astype(np.float32)), jax.random.key(seed), 16)
    assert np.all(values[np.asarray(rows)] > 0) and np.all(np.asarray(prob) > 0)


def _drawable_by_uniform_rule(position: int, size: int, span: int, capacity: int) -> set[int]:
    """uniform_rows's rule: the stored rows whose span successors are stored (ages 0 .. size - span - 1)."""
    return {(position - size + age) % capacity for age in range(max(size - span, 0))}


@settings(max_examples=25, deadline=None)
@given(
    capacity=st.integers(12, 60),
    n_envs=st.integers(1, 4),
    n_step=st.integers(1, 4),
    vector_steps=st.integers(1, 40),
)
def test_drawable_rows_are_those_the_uniform_draw_allows(capacity, n_envs, n_step, vector_steps):
    """After every append (ring buffer wrapping included), the rows of positive priority are exactly the
    stored rows whose n - 1 successors of the same road are stored."""
    span = (n_step - 1) * n_envs
    if capacity < span + n_envs:
        return
    p = priorities_init(capacity)
    position = size = 0
    for _ in range(vector_steps):
        p = priorities_after_add(
            p, position=jnp.int32(position), size=jnp.int32(size), added=n_envs, span=span, capacity=capacity
        )
        position, size = (position + n_envs) % capacity, min(size + n_envs, capacity)
        drawable = set(np.flatnonzero(np.asarray(p.values) > 0).tolist())
        assert drawable == _drawable_by_uniform_rule(position, size, span, capacity)
        np.testing.assert_allclose(
            p.block_sums, np.asarray(p.values).reshape(-1, BLOCK).sum(axis=1), rtol=1e-6
        )


@pytest.mark.parametrize(
    "capacity, n_envs, n_step, vector_steps", [(20, 2, 1, 4), (12, 3, 3, 5), (30, 4, 2, 20), (24, 4, 4, 5)]
)
def test_the_uniform_draw_picks_exactly_the_drawable_rows(capacity, n_envs, n_step, vector_steps):
    """Not full, wrapped once, wrapped often: the rule above is `uniform_rows`'s support."""
    span = (n_step - 1) * n_envs
    size = min(vector_steps * n_envs, capacity)
    position = vector_steps * n_envs % capacity
    replay = replay_init(capacity, 13)._replace(position=jnp.int32(position), size=jnp.int32(size))
    rows = uniform_rows(replay, jax.random.key(0), 4000, span=span)
    assert set(np.asarray(rows).tolist()) == _drawable_by_uniform_rule(position, size, span, capacity)


def test_importance_weights_and_the_priority_update():
    prob = jnp.array([0.1, 0.4, 0.05, 0.2])
    np.testing.assert_allclose(importance_weights(prob, jnp.float32(0.5)), (prob / 0.05) ** -0.5, rtol=1e-6)
    assert float(importance_weights(prob, jnp.float32(0.5))[2]) == 1.0
    np.testing.assert_allclose(importance_weights(prob, jnp.float32(0.0)), 1.0)
    p = priorities_init(10)
    p = priorities_after_update(p, jnp.array([2, 7]), jnp.array([-3.0, 0.5]), alpha=0.6, eps=0.01)
    np.testing.assert_allclose(np.asarray(p.values)[[2, 7]], [3.01**0.6, 0.51**0.6], rtol=1e-6)
    assert float(p.max_value) == pytest.approx(3.01**0.6)
    assert np.count_nonzero(np.asarray(p.values)) == 2
    np.testing.assert_allclose(p.block_sums, [3.01**0.6 + 0.51**0.6], rtol=1e-6)


PARAMS = SimParams()
PER = TINY_DQN  # prioritized, 5-step targets: the compiled chunk the other tiny sessions share


def test_prioritized_session_is_deterministic_and_resumes_exactly(tmp_path):
    w = handmade_weights(PARAMS)
    assert PER.prioritized_replay and PER.n_step > 1  # the n - 1 rows not yet drawable, below
    cfg = dataclasses.replace(PER, total_steps=1200)
    whole = train(cfg, w, PARAMS)
    again = train(cfg, w, PARAMS)
    for x, y in zip(
        jax.tree.leaves(whole.state.priorities), jax.tree.leaves(again.state.priorities), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    values = np.asarray(whole.state.priorities.values)
    # the block sums kept beside the priorities are those of the priorities
    np.testing.assert_allclose(
        whole.state.priorities.block_sums, values.reshape(-1, BLOCK).sum(axis=1), rtol=1e-5
    )
    # every drawable row has a priority, and rows drawn have taken their TD error's
    assert np.count_nonzero(values) == int(whole.state.replay.size) - (cfg.n_step - 1) * cfg.n_envs
    assert len(np.unique(values[values > 0])) > 100
    assert all(np.isfinite(r["loss"]) for r in whole.metrics)

    def kill_after_first_chunk(record):
        if record["env_steps"] == 400:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cfg, w, PARAMS, out_dir=tmp_path, on_chunk=kill_after_first_chunk)
    resumed = train(cfg, w, PARAMS, out_dir=tmp_path, resume=True)
    for x, y in zip(jax.tree.leaves(whole.state.online), jax.tree.leaves(resumed.state.online), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    for x, y in zip(
        jax.tree.leaves(whole.state.priorities), jax.tree.leaves(resumed.state.priorities), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_bad_priority_settings_are_refused():
    with pytest.raises(ValueError, match="priority_alpha"):
        DQNConfig(priority_alpha=1.5)
    with pytest.raises(ValueError, match="priority_eps"):
        DQNConfig(priority_eps=0.0)
    with pytest.raises(ValueError, match="prioritized_replay"):
        DQNConfig(prioritized_replay="yes")  # type: ignore[arg-type]
