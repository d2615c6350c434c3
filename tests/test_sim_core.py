"""Traffic invariants, determinism, batching, autoreset and parameter validation."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irldrive.config import from_dict
from irldrive.errors import UserError
from irldrive.sim import SimParams, reset, step, step_autoreset
from irldrive.sim.rollout import random_policy, rollout_episodes, straight_policy
from irldrive.sim.scenarios import SCENARIO_NAMES, fixed_scenario, random_scenarios, stack_states

P = SimParams()
N_ENVS, N_STEPS = 64, 400


@jax.jit
def _random_drive(key: jax.Array):  # type: ignore[no-untyped-def]
    """N_STEPS steps of N_ENVS roads under random actions with autoreset; every state recorded."""
    state = jax.vmap(lambda k: reset(k, P))(jax.random.split(key, N_ENVS))

    def body(state, k):  # type: ignore[no-untyped-def]
        ka, ks = jax.random.split(k)
        actions = jax.random.randint(ka, (N_ENVS,), 0, 3)
        state, out, _ = jax.vmap(lambda kk, s, a: step_autoreset(kk, s, a, P))(
            jax.random.split(ks, N_ENVS), state, actions
        )
        return state, (state, out)

    _, (states, outs) = jax.lax.scan(body, state, jax.random.split(key, N_STEPS))
    return states, outs


def test_traffic_invariants_over_many_random_steps() -> None:
    states, outs = _random_drive(jax.random.key(0))
    active = np.asarray(states.car_active)
    lanes = np.asarray(states.car_lane)
    ahead = np.asarray(states.car_x) - np.asarray(states.ego_x)[..., None]
    assert active.sum(-1).max() <= 2
    # Active cars keep lanes of their own, so at least one lane is always free.
    both = active.all(-1)
    assert np.all(lanes[..., 0][both] != lanes[..., 1][both])
    occupied = np.zeros((*active.shape[:-1], P.n_lanes), bool)
    for i in range(P.max_cars):
        occupied |= (np.eye(P.n_lanes, dtype=bool)[lanes[..., i]]) & active[..., i, None]
    assert occupied.sum(-1).max() <= P.n_lanes - 1
    # Cars are slower than the agent and respawn within L ahead: never more than L ahead.
    assert ahead[active].max() <= P.env_length + 1e-3
    # A car whose front falls behind the agent's centre has left the road (passed_cars_leave).
    assert ahead[active].min() >= -P.car_length / 2
    speeds = np.asarray(states.car_speed)[active]
    assert speeds.min() >= P.car_speed_min and speeds.max() <= P.car_speed_max
    # Random steering crashes; the crashes restart the road.
    assert np.asarray(outs.terminated).sum() > 0


@pytest.mark.parametrize("leave", [True, False])
def test_a_passed_car_leaves_the_road_once_its_front_is_behind_the_agents_centre(leave: bool) -> None:
    # The agent in lane 0 drives straight past a car in lane 1 placed level with it; then steers into
    # lane 1. With passed_cars_leave the car is gone before the agent's centre clears its rear, and the
    # cut-in is safe; without, the same cut-in hits it.
    params = SimParams(max_cars=1, start_lane=0, passed_cars_leave=leave, respawn_behind=30.0)
    state = reset(jax.random.key(0), params)._replace(
        car_x=jnp.asarray([0.0], jnp.float32),
        car_lane=jnp.asarray([1], jnp.int32),
        car_speed=jnp.asarray([10.0], jnp.float32),
        car_active=jnp.asarray([True]),
    )
    one = jax.jit(lambda s, a: step(jax.random.key(1), s, jnp.int32(a), params))
    gone_at = None
    for t in range(40):
        state, out = one(state, 0)
        front = float(state.car_x[0]) + params.car_length / 2
        if gone_at is None and not bool(state.car_active[0]):
            gone_at = t
            assert front < float(state.ego_x)  # gone only once its front is behind the centre
        if gone_at is None:
            assert front >= float(state.ego_x) - 1e-6 or not leave
        if float(state.ego_x) - float(state.car_x[0]) > params.car_length / 2 + 0.5:
            break
    assert (gone_at is not None) == leave
    hit = False
    for _ in range(12):  # steer left into lane 1, over the car if it is still there
        state, out = one(state, 1)
        hit |= bool(out.terminated) and float(state.ego_y) < params.lane_width * 1.9
        if bool(out.terminated):
            break
    assert hit != leave


def test_autoreset_starts_a_fresh_road_and_reports_the_terminal_state() -> None:
    states, outs = _random_drive(jax.random.key(1))
    term = np.asarray(outs.terminated)
    t = np.asarray(states.t)
    ex = np.asarray(states.ego_x)
    # After a terminal step the road restarts at t = 0, x = 0; otherwise t counts up.
    assert np.all(t[term] == 0) and np.all(ex[term] == 0.0)
    # The reported terminal readings show something near (a wall or car within a few metres).
    d = np.asarray(outs.distances)[term]
    assert np.all(d.min(-1) < P.car_length)
    assert np.asarray(outs.truncated).sum() == 0 or np.all(t[np.asarray(outs.truncated)] == 0)


def test_truncation_at_max_steps() -> None:
    params = dataclasses.replace(P, max_steps=5, max_cars=0)
    s = reset(jax.random.key(0), params)
    for i in range(5):
        s, out = step(jax.random.key(i), s, jnp.int32(0), params)
        assert bool(out.truncated) == (i == 4)
        assert not bool(out.terminated)


def test_same_key_same_episode() -> None:
    init = random_scenarios(jax.random.key(5), 64, P)  # 64 roads: a rollout other tests compile too
    a = rollout_episodes(random_policy, jax.random.key(9), init, P)
    b = rollout_episodes(random_policy, jax.random.key(9), init, P)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    c = rollout_episodes(random_policy, jax.random.key(10), init, P)
    assert not np.array_equal(np.asarray(a.actions), np.asarray(c.actions))


def test_random_scenarios_are_the_resets_of_the_split_keys() -> None:
    """Drawn as the first n of a padded batch (one program for every n), each road is still the
    reset of its own key of split(key, n)."""
    key, n = jax.random.key(3), 5
    want = jax.jit(jax.vmap(lambda k: reset(k, P)))(jax.random.split(key, n))
    got = random_scenarios(key, n, P)
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        assert x.shape[0] == n
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_batched_step_equals_single_steps() -> None:
    keys = jax.random.split(jax.random.key(2), 8)
    states = jax.vmap(lambda k: reset(k, P))(keys)
    actions = jnp.asarray([0, 1, 2, 0, 1, 2, 0, 1], jnp.int32)
    step_keys = jax.random.split(jax.random.key(3), 8)
    batched, out_b = jax.vmap(lambda k, s, a: step(k, s, a, P))(step_keys, states, actions)
    single = jax.jit(step, static_argnums=3)
    for i in range(8):
        s_i = jax.tree.map(lambda x: x[i], states)  # noqa: B023
        new, out = single(step_keys[i], s_i, actions[i], P)
        for x, y in zip(jax.tree.leaves((new, out)), jax.tree.leaves((batched, out_b)), strict=True):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y)[i], atol=1e-5)


def test_rollout_bookkeeping() -> None:
    init = stack_states([fixed_scenario(n, P) for n in SCENARIO_NAMES])
    b = rollout_episodes(straight_policy, jax.random.key(0), init, P)
    length = np.asarray(b.length)
    valid = np.asarray(b.valid)
    assert valid.shape == (len(SCENARIO_NAMES), P.max_steps + 1)
    np.testing.assert_array_equal(valid.sum(1), length + 1)
    # A straight driver in the right lane hits the car 30 m ahead of it.
    assert bool(b.collision[0]) and 20 < length[0] < 60
    ego = np.asarray(b.ego)
    np.testing.assert_allclose(ego[0, : length[0] + 1, 1], P.lane_centre(0))


def test_fixed_scenarios_are_as_described() -> None:
    s = fixed_scenario("car_ahead", P)
    assert int(s.car_active.sum()) == 1 and int(s.car_lane[0]) == 0 and float(s.ego_y) == 2.0
    s = fixed_scenario("two_cars", P)
    assert int(s.car_active.sum()) == 2 and set(np.asarray(s.car_lane).tolist()) == {0, 1}
    s = fixed_scenario("car_next_lane", P)
    assert int(s.car_active.sum()) == 1 and int(s.car_lane[0]) == 1
    s = fixed_scenario("empty_road", P)
    assert int(s.car_active.sum()) == 0
    with pytest.raises(ValueError, match="unknown scenario"):
        fixed_scenario("nope", P)


def test_a_fixed_scenarios_empty_slots_stay_empty() -> None:
    """The empty road stays empty for a whole episode; in the one-car scenario only that car's slot
    ever holds a car (until the agent leaves it behind, it is the scenario's car)."""
    init = stack_states([fixed_scenario(n, P) for n in SCENARIO_NAMES])  # the bookkeeping's batch
    b = rollout_episodes(straight_policy, jax.random.key(3), init, P)
    active = np.asarray(b.car_active)
    empty, one_car = SCENARIO_NAMES.index("empty_road"), SCENARIO_NAMES.index("car_next_lane")
    assert int(b.length[empty]) == P.max_steps and not active[empty].any()
    assert not active[one_car, :, 1].any()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_lanes", 0),
        ("sensor_range_fraction", 0.0),
        ("sensor_range_fraction", -1.0),
        ("n_sensors", 12),
        ("dt", -0.1),
        ("max_cars", 3),
        ("car_speed_max", 20.0),
        ("n_bins", 0),
        ("spawn_probability", 1.5),
    ],
)
def test_impossible_params_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        SimParams(**{field: value})  # type: ignore[arg-type]


def test_params_are_hashable_and_derived_values_follow() -> None:
    assert hash(P) == hash(SimParams())
    assert P.sensor_range == pytest.approx(38.4)
    assert P.bin_width == pytest.approx(2.4)
    assert P.n_features == 208
    assert from_dict(SimParams, P.to_dict(), where="sim") == P
    with pytest.raises(UserError, match="unknown key"):
        from_dict(SimParams, {"lanes": 3}, where="sim")
