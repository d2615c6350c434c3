"""The other cars: slower, straight in their lane centres, respawned ahead once left behind.

Each car keeps a lane of its own (no two active cars share a lane) and there are at most n_lanes - 1
cars, so the cars can never collide with each other and never block all lanes at once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from irldrive.sim.params import SimParams


def car_y(car_lane: jax.Array, params: SimParams) -> jax.Array:
    """y of the centre of each car's lane (m), shape of car_lane."""
    return (car_lane.astype(jnp.float32) + 0.5) * params.lane_width


DRAWS_PER_CAR = 4
"""Uniform numbers one car placement consumes: lane, position, speed, whether the slot holds a car."""


def _nth_free_lane(u: jax.Array, occupied: jax.Array, params: SimParams) -> jax.Array:
    """A lane drawn uniformly among those not in `occupied` ((n_lanes,) bool) from one uniform u in
    [0, 1): the floor(u * n_free)-th free lane; () int32. At least one lane is always free."""
    free = ~occupied
    n_free = jnp.sum(free, dtype=jnp.int32)
    pick = jnp.minimum(jnp.floor(u * n_free.astype(jnp.float32)).astype(jnp.int32), n_free - 1)
    lane, seen = jnp.int32(0), jnp.int32(0)
    for candidate in range(params.n_lanes):  # n_lanes is tiny and static: unrolled
        lane = jnp.where(free[candidate] & (seen == pick), candidate, lane)
        seen = seen + free[candidate].astype(jnp.int32)
    return lane


def _occupied_lanes(car_lane: jax.Array, car_active: jax.Array, params: SimParams) -> jax.Array:
    """(n_lanes,) bool: lanes that hold an active car."""
    return jnp.any((car_lane[:, None] == jnp.arange(params.n_lanes)) & car_active[:, None], axis=0)


def place_cars(
    key: jax.Array,
    car_x: jax.Array,
    car_lane: jax.Array,
    car_speed: jax.Array,
    car_active: jax.Array,
    replace: jax.Array,
    ahead_min: jax.Array | float,
    ahead_max: jax.Array | float,
    ego_x: jax.Array,
    params: SimParams,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Re-draw the cars where `replace` ((max_cars,) bool) is set, one after another.

    A re-drawn slot holds a car with probability spawn_probability, in a lane no other active car uses,
    at x uniform in [ego_x + ahead_min, ego_x + ahead_max] and speed uniform in the car speed range.
    Returns the new (car_x, car_lane, car_speed, car_active). All the randomness comes from one draw
    of (max_cars, DRAWS_PER_CAR) uniforms (random numbers are the costliest part of a step on CPU).
    """
    u = jax.random.uniform(key, (params.max_cars, DRAWS_PER_CAR))
    return place_cars_from_uniforms(
        u, car_x, car_lane, car_speed, car_active, replace, ahead_min, ahead_max, ego_x, params
    )


def place_cars_from_uniforms(
    u: jax.Array,
    car_x: jax.Array,
    car_lane: jax.Array,
    car_speed: jax.Array,
    car_active: jax.Array,
    replace: jax.Array,
    ahead_min: jax.Array | float,
    ahead_max: jax.Array | float,
    ego_x: jax.Array,
    params: SimParams,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """`place_cars` with its randomness given: u is (max_cars, DRAWS_PER_CAR) uniforms in [0, 1),
    row i = (lane, position, speed, presence) of slot i."""
    xs: list[jax.Array] = []
    lanes: list[jax.Array] = []
    speeds: list[jax.Array] = []
    actives: list[jax.Array] = []
    for i in range(params.max_cars):  # max_cars is tiny and static: unrolled
        # Slots before i are already re-drawn; the lane must differ from every other active car's.
        cur_lane = jnp.stack([*lanes, *[car_lane[j] for j in range(i, params.max_cars)]])
        cur_active = jnp.stack([*actives, *[car_active[j] for j in range(i, params.max_cars)]])
        others = cur_active & (jnp.arange(params.max_cars) != i)
        lane = _nth_free_lane(u[i, 0], _occupied_lanes(cur_lane, others, params), params)
        new_x = ego_x + ahead_min + u[i, 1] * (ahead_max - ahead_min)
        new_speed = params.car_speed_min + u[i, 2] * (params.car_speed_max - params.car_speed_min)
        new_active = u[i, 3] < params.spawn_probability
        r = replace[i]
        xs.append(jnp.where(r, new_x, car_x[i]))
        lanes.append(jnp.where(r, lane, car_lane[i]))
        speeds.append(jnp.where(r, new_speed, car_speed[i]))
        actives.append(jnp.where(r, new_active, car_active[i]))
    if params.max_cars == 0:
        return car_x, car_lane, car_speed, car_active
    return (
        jnp.stack(xs).astype(jnp.float32),
        jnp.stack(lanes).astype(jnp.int32),
        jnp.stack(speeds).astype(jnp.float32),
        jnp.stack(actives),
    )


def advance_cars(car_x: jax.Array, car_speed: jax.Array, params: SimParams) -> jax.Array:
    """Move every car straight ahead by speed * dt; (max_cars,) new x (m)."""
    return car_x + car_speed * params.dt


def passed(car_x: jax.Array, ego_x: jax.Array, params: SimParams) -> jax.Array:
    """(max_cars,) bool: cars whose front is behind the agent's centre (out of every sensor's view)."""
    return car_x + jnp.float32(0.5 * params.car_length) < ego_x


def left_behind(car_x: jax.Array, ego_x: jax.Array, params: SimParams) -> jax.Array:
    """(max_cars,) bool: cars (or empty slots) that the agent has left respawn_behind metres behind."""
    return car_x < ego_x - params.respawn_behind
