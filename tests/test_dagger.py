"""DAgger: the states it labels are the driver's, each label is the scripted expert's action there.

References: `rollout_episodes` (the same roads and key give the same episodes) and a plain Python loop
over `sim.step` that asks `scripted_action` at every state."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irldrive.baselines.dagger import dagger, labelled_states
from irldrive.eval.rollouts import greedy_policy
from irldrive.experts.scripted import ScriptedStyle, scripted_action, scripted_policy
from irldrive.rl.network import init_q_network
from irldrive.sim.core import observe, step
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import rollout_episodes
from irldrive.sim.scenarios import random_scenarios

PARAMS = SimParams(max_steps=40)
STYLE = ScriptedStyle()


def _roads(seed: int, n: int):  # type: ignore[no-untyped-def]
    """The roads and rollout key labelled_states uses for its first batch."""
    k_init, k_run = jax.random.split(jax.random.fold_in(jax.random.key(seed), 0))
    return random_scenarios(k_init, n, PARAMS), k_run


def test_expert_driven_labels_are_the_experts_actions() -> None:
    got = labelled_states(None, STYLE, PARAMS, episodes=3, seed=4)
    initial, k_run = _roads(4, 3)
    ref = rollout_episodes(scripted_policy(STYLE, PARAMS), k_run, initial, PARAMS)
    acting = np.asarray(ref.valid[:, 1:])
    np.testing.assert_array_equal(got.bins, np.asarray(ref.bins[:, :-1])[acting])
    np.testing.assert_array_equal(got.labels, np.asarray(ref.actions)[acting])
    assert got.collisions == int(np.sum(np.asarray(ref.collision)))


def test_network_driven_states_get_the_experts_label_in_each() -> None:
    net = init_q_network(jax.random.key(3), n_features=PARAMS.n_features, n_actions=3, hidden=(8,), n_bins=16)
    got = labelled_states(net, STYLE, PARAMS, episodes=2, seed=5)
    initial, k_run = _roads(5, 2)
    ref = rollout_episodes(greedy_policy(net), k_run, initial, PARAMS)
    acting = np.asarray(ref.valid[:, 1:])
    np.testing.assert_array_equal(got.bins, np.asarray(ref.bins[:, :-1])[acting])
    # a Python loop over one road at a time: the network drives, the expert is asked at each state
    labels = []
    step_j = jax.jit(lambda k, s, a: step(k, s, a, PARAMS))
    expert_j = jax.jit(lambda s: scripted_action(s, style=STYLE, params=PARAMS))
    act_j = jax.jit(lambda s: jnp.argmax(net.q_values_from_bins(observe(s, PARAMS).bins)).astype(jnp.int32))
    for e in range(2):
        state = jax.tree.map(lambda a, e=e: a[e], initial)
        for key_t in jax.random.split(k_run, PARAMS.max_steps):
            labels.append(int(expert_j(state)))
            action = act_j(state)
            _, k_step = jax.random.split(key_t)
            state, out = step_j(jax.random.split(k_step, 2)[e], state, action)
            if bool(out.terminated | out.truncated):
                break
    np.testing.assert_array_equal(got.labels, labels)
    assert got.collisions == int(np.sum(np.asarray(ref.collision)))


def test_rounds_grow_the_dataset_and_repeat_under_a_seed() -> None:
    def run():  # type: ignore[no-untyped-def]
        return dagger(STYLE, PARAMS, rounds=2, episodes=3, seed=0, updates=64, hidden=(16,), batch_size=64)

    first, second = run(), run()
    assert [r.round for r in first] == [0, 1]
    expert = labelled_states(None, STYLE, PARAMS, episodes=3, seed=0)
    assert first[0].rows == expert.labels.shape[0] and first[0].driver_collisions == expert.collisions
    learner = labelled_states(first[0].network, STYLE, PARAMS, episodes=3, seed=1)
    assert first[1].rows == first[0].rows + learner.labels.shape[0]
    for a, b in zip(jax.tree.leaves(first[1].network), jax.tree.leaves(second[1].network), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="rounds"):
        dagger(STYLE, PARAMS, rounds=0, episodes=3, seed=0, updates=64)
