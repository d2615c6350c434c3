"""Evaluation: padded greedy rollouts, pooled metrics over batches, exact mixtures, determinism."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from irldrive.errors import UserError
from irldrive.eval import rollouts
from irldrive.eval.evaluation import evaluate
from irldrive.eval.metrics import lane_keeping, lateral_jerk
from irldrive.rl.network import init_q_network
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import random_policy, straight_policy
from irldrive.sim.scenarios import random_scenarios

PARAMS = SimParams(max_steps=60)


def _net(seed: int):  # type: ignore[no-untyped-def]
    # the quick runs' network shape: their greedy rollout programs
    return init_q_network(jax.random.key(seed), n_features=208, n_actions=3, hidden=(32, 32), n_bins=16)


def test_a_padded_greedy_rollout_drives_each_road_as_the_exact_batch_does():
    """`rollout_greedy` pads the batch to a multiple of ROLLOUT_BATCH so that the run's rollouts share
    one program; the padding must not change any road's episode, bit for bit. (The padded program is
    the quick runs' evaluation rollout.)"""
    net = _net(2)
    k_init, k_run = jax.random.split(jax.random.key(9))
    roads = random_scenarios(k_init, 5, PARAMS)
    exact = rollouts.rollout_greedy(net, k_run, roads, PARAMS, pad=False)
    padded = rollouts.rollout_greedy(net, k_run, roads, PARAMS)
    for field, a, b in zip(exact._fields, exact, padded, strict=True):
        assert isinstance(b, np.ndarray) and b.shape == a.shape, field
        np.testing.assert_array_equal(a, b, err_msg=field)
    assert int(exact.length.min()) < PARAMS.max_steps  # some road crashed: the episodes differ in length


def test_a_padded_policy_rollout_drives_each_road_as_the_exact_batch_does():
    """`rollout_agent` pads any other policy's roads to a multiple of POLICY_ROLLOUT_BATCH (the
    scripted expert's figure roads and small evaluations share its demonstrations' program): bit
    for bit the episodes of the exact batch. (The padded program is the quick runs' random rollout.)"""
    k_init, k_run = jax.random.split(jax.random.key(4))
    roads = random_scenarios(k_init, 5, PARAMS)
    exact = jax.device_get(rollouts.rollout_episodes(random_policy, k_run, roads, PARAMS))
    padded = rollouts.rollout_agent(random_policy, k_run, roads, PARAMS)
    for field, a, b in zip(exact._fields, exact, padded, strict=True):
        assert isinstance(b, np.ndarray) and b.shape == a.shape, field
        np.testing.assert_array_equal(a, b, err_msg=field)


def test_an_evaluation_pools_its_batches_and_is_deterministic():
    net = _net(5)
    ev = evaluate(net, PARAMS, episodes=6, seed=1, batch=3)
    outs = []
    for start in (0, 3):  # the roads of `seeded_road_batches`
        k_init, k_run = jax.random.split(jax.random.fold_in(jax.random.key(1), start))
        outs.append(rollouts.rollout_greedy(net, k_run, random_scenarios(k_init, 3, PARAMS), PARAMS))
    cat = lambda f: np.concatenate([getattr(o, f) for o in outs])  # noqa: E731
    lk = lane_keeping(cat("lane"), cat("lateral_offset"), cat("valid"))
    assert ev.metrics["lane_keeping"] == lk.share_within or np.isnan(lk.share_within)
    jerk = lateral_jerk(cat("ego")[..., 2], cat("valid"), speed=PARAMS.speed, dt=PARAMS.dt)
    assert ev.metrics["rms_lateral_jerk"] == jerk.rms or np.isnan(jerk.rms)
    np.testing.assert_array_equal(ev.collisions, cat("collision").astype(float))
    np.testing.assert_array_equal(ev.lengths, cat("length").astype(float))
    assert sum(ev.kinds) == round(ev.collisions.sum()) and ev.sight is not None
    again = evaluate(net, PARAMS, episodes=6, seed=1, batch=3)
    np.testing.assert_array_equal(ev.mus, again.mus)
    assert ev.metrics == again.metrics or np.isnan(lk.share_within)


def test_a_mixture_is_the_weighted_mean_of_its_components_road_by_road():
    kw = {"episodes": 8, "seed": 4, "gamma": 0.9}
    a, b = evaluate(straight_policy, PARAMS, **kw), evaluate(random_policy, PARAMS, **kw)
    mix = evaluate([(straight_policy, 0.25), (random_policy, 0.75)], PARAMS, **kw)
    np.testing.assert_allclose(mix.mus, 0.25 * a.mus + 0.75 * b.mus)
    np.testing.assert_allclose(mix.collisions, 0.25 * a.collisions + 0.75 * b.collisions)
    assert mix.metrics["collision_rate"] == pytest.approx(
        0.25 * a.metrics["collision_rate"] + 0.75 * b.metrics["collision_rate"]
    )
    assert mix.metrics["struck_car_speed"] is None and mix.sight is None  # medians do not mix
    w = np.linspace(-1.0, 1.0, 208)
    np.testing.assert_allclose(mix.returns(w), mix.mus @ w / (1 - 0.9))
    with pytest.raises(ValueError, match="summing to 1"):
        evaluate([(straight_policy, 0.5), (random_policy, 0.6)], PARAMS, **kw)
    with pytest.raises(UserError, match="episodes"):
        evaluate(straight_policy, PARAMS, episodes=0, seed=0)
