"""The replay ring buffer, and what the loop stores in it at collisions and at the time limit."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from irldrive.rewards import LinearReward
from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import init_train_state, vector_step
from irldrive.rl.replay import batch_at, replay_add, replay_init, uniform_rows
from irldrive.sim.core import observe
from irldrive.sim.params import SimParams


def _fill(replay, start, m):
    bins = (np.arange(start, start + m)[:, None] % 16) * np.ones((1, 13), np.int32)
    return replay_add(
        replay,
        bins=jnp.asarray(bins),
        actions=jnp.asarray(np.arange(start, start + m) % 3),
        next_bins=jnp.asarray((bins + 1) % 16),
        terminated=jnp.asarray(np.arange(start, start + m) % 2 == 0),
    )


def test_ring_buffer_appends_then_overwrites_the_oldest():
    r = replay_init(10, 13)
    r = _fill(r, 0, 4)
    assert int(r.size) == 4 and int(r.position) == 4
    np.testing.assert_array_equal(np.asarray(r.bins[:4, 0]), [0, 1, 2, 3])
    r = _fill(r, 4, 8)  # 12 transitions in a buffer of 10: the first two are gone
    assert int(r.size) == 10 and int(r.position) == 2
    np.testing.assert_array_equal(np.asarray(r.bins[:, 0]), [10, 11, 2, 3, 4, 5, 6, 7, 8, 9])
    np.testing.assert_array_equal(np.asarray(r.next_bins[:, 0]), (np.asarray(r.bins[:, 0]) + 1) % 16)
    assert r.bins.dtype == jnp.uint8 and r.next_bins.dtype == jnp.uint8


def test_sampling_draws_only_stored_transitions_uniformly():
    r = _fill(replay_init(100, 13), 0, 5)
    batch = batch_at(r, uniform_rows(r, jax.random.key(0), 5000))
    drawn = np.asarray(batch.bins[:, 0])
    assert set(drawn.tolist()) == {0, 1, 2, 3, 4}  # never the empty slots
    counts = np.bincount(drawn, minlength=5)
    assert counts.min() > 850 and counts.max() < 1150  # about 1000 each
    # each drawn row is one whole transition
    i = np.asarray(batch.bins[:, 0])
    np.testing.assert_array_equal(np.asarray(batch.actions), i % 3)
    np.testing.assert_array_equal(np.asarray(batch.terminated[:, 0]), i % 2 == 0)
    np.testing.assert_array_equal(np.asarray(batch.next_bins[:, 0, 0]), (i + 1) % 16)
    assert batch.next_bins.shape == (5000, 1, 13) and batch.done.shape == (5000, 1)  # n = 1: one layout


def test_n_step_sampling_returns_the_same_roads_following_rows_and_only_complete_ones():
    # 3 roads per vector step, 5 vector steps in a ring of 12: rows hold the global row number g in
    # bins[:, 0] (mod 16); road e's next transition is 3 rows on. The ring has wrapped: the oldest row
    # kept is g = 3, so a 3-step window may start only at g = 3 .. 8.
    r = replay_init(12, 13)
    for step in range(5):
        r = _fill(r, 3 * step, 3)
    batch = batch_at(r, uniform_rows(r, jax.random.key(1), 4000, span=6), n_step=3, stride=3)
    first = np.asarray(batch.bins[:, 0])
    assert set(first.tolist()) == set(range(3, 9))
    expected = (first[:, None] + 3 * np.arange(3)[None, :] + 1) % 16  # next_bins = bins + 1
    np.testing.assert_array_equal(np.asarray(batch.next_bins[:, :, 0]), expected)
    np.testing.assert_array_equal(np.asarray(batch.done), (expected - 1) % 2 == 0)
    assert batch.next_bins.shape == (4000, 3, 13) and batch.terminated.shape == (4000, 3)


CFG = DQNConfig(hidden=(8, 8), n_envs=4, buffer_size=64, learning_starts=64, batch_size=8, epsilon_start=0.0)


def _run_steps(state, w, n, params):
    step = jax.jit(lambda s: vector_step(s, LinearReward(weights=w, n_bins=16), jnp.int32(100), CFG, params))
    out = []
    for _ in range(n):
        state, m = step(state)
        out.append(m)
    return state, out


def test_a_collision_is_stored_as_terminal_with_the_true_state_reached():
    # Start lane 2 on an empty road, but put every road's car 0.95 m from the right wall heading into
    # it: the first step hits the wall. The fresh road after the reset sees the wall 10 m to its right.
    # (The time-limit test's roads: one compiled vector step for both.)
    params = SimParams(max_cars=0, start_lane=2, max_steps=3)
    state = init_train_state(CFG, params)
    env = state.env._replace(ego_y=jnp.full(4, 1.4), ego_heading=jnp.full(4, -0.3))
    state = state._replace(env=env, obs_bins=jax.vmap(lambda s: observe(s, params).bins)(env))
    w = jnp.zeros(208)
    state, (m,) = _run_steps(state, w, 1, params)
    assert int(m.collisions) == 4 and int(m.episodes) == 4
    assert np.all(np.asarray(state.replay.terminated[:4]))
    assert np.all(np.asarray(state.replay.next_bins[:4, 6]) == 0)  # the right sensor touches the wall
    assert np.all(np.asarray(state.obs_bins[:, 6]) == 4)  # next action in the fresh road, 10 m from it
    assert np.all(np.asarray(state.env.t) == 0)


def _always_straight(q):
    last = q.layers[-1]
    return eqx.tree_at(
        lambda n: (n.layers[-1].weight, n.layers[-1].bias), q, (0 * last.weight, jnp.array([1.0, 0, 0]))
    )


def test_the_time_limit_is_stored_as_non_terminal_with_the_true_state_reached():
    params = SimParams(max_cars=0, start_lane=2, max_steps=3)
    state = init_train_state(CFG, params, online=_always_straight(init_train_state(CFG, params).online))
    env = state.env._replace(ego_y=jnp.full(4, 6.0))  # lane 1: the right wall 6 m away (bin 2)
    state = state._replace(env=env, obs_bins=jax.vmap(lambda s: observe(s, params).bins)(env))
    state, ms = _run_steps(state, jnp.zeros(208), 3, params)
    assert [int(m.episodes) for m in ms] == [0, 0, 4]
    assert sum(int(m.collisions) for m in ms) == 0
    assert not np.any(np.asarray(state.replay.terminated[:12]))  # truncation bootstraps
    assert np.all(np.asarray(state.replay.next_bins[8:12, 6]) == 2)  # s' of the cut: still in lane 1
    assert np.all(np.asarray(state.obs_bins[:, 6]) == 4)  # acting goes on in a fresh road (lane 2)


def test_episode_return_sums_w_dot_phi_of_the_states_reached():
    params = SimParams(max_cars=0, max_steps=3)
    cfg = dataclasses.replace(CFG, epsilon_start=1.0, epsilon_end=1.0)
    state = init_train_state(cfg, params)
    w = jnp.asarray(np.random.default_rng(1).normal(size=208).astype(np.float32))
    step = jax.jit(lambda s: vector_step(s, LinearReward(weights=w, n_bins=16), jnp.int32(100), cfg, params))
    rewards = np.zeros(4)
    for t in range(3):
        state, m = step(state)
        start = 4 * t
        next_bins = np.asarray(state.replay.next_bins[start : start + 4]).astype(np.int64)
        rewards += np.asarray(w)[np.arange(13) * 16 + next_bins].sum(axis=1)
    assert int(m.episodes) == 4
    np.testing.assert_allclose(float(m.return_sum), rewards.sum(), rtol=1e-5)
