"""reset and step: the simulator's pure functions (jit them with params as an argument or static, vmap
them for batches).

Order inside a step: the agent moves (single-track model), the other cars move, collisions are tested
at the new positions, cars left behind respawn ahead, then the sensors read the new state.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from irldrive.sim.dynamics import bicycle_step_action
from irldrive.sim.fusion import materialize
from irldrive.sim.geometry import obb_aabb_gap, oriented_half_extent_y
from irldrive.sim.params import SimParams
from irldrive.sim.sensors import distance_bins, sensor_distances
from irldrive.sim.state import SimState
from irldrive.sim.traffic import (
    DRAWS_PER_CAR,
    advance_cars,
    car_y,
    left_behind,
    passed,
    place_cars_from_uniforms,
)


class Observation(NamedTuple):
    """What the sensors read in one state."""

    distances: jax.Array
    """(n_sensors,) float32 sensor readings (m)."""
    bins: jax.Array
    """(n_sensors,) int32 bin of each reading; the features are their one-hot concatenation."""


class StepOutput(NamedTuple):
    """What one step returns besides the new state. Observation fields describe the state reached."""

    distances: jax.Array
    """(n_sensors,) float32 readings in the state reached (m)."""
    bins: jax.Array
    """(n_sensors,) int32 bins in the state reached (phi(s') = one-hot of these)."""
    terminated: jax.Array
    """() bool: the agent hit a wall or a car; the episode ends and nothing follows."""
    truncated: jax.Array
    """() bool: the episode reached max_steps without a collision (a time limit, not a terminal)."""


def observe(state: SimState, params: SimParams) -> Observation:
    """Sensor readings and bins of a state."""
    d = sensor_distances(state, params)
    return Observation(distances=d, bins=distance_bins(d, params))


def collided(state: SimState, params: SimParams) -> jax.Array:
    """() bool: the agent's outline touches a wall or the outline of an active car."""
    half_l, half_w = params.car_length / 2, params.car_width / 2
    extent = oriented_half_extent_y(state.ego_heading, half_l, half_w)
    wall = (state.ego_y - extent <= 0.0) | (state.ego_y + extent >= params.road_width)
    if params.max_cars == 0:
        return wall
    # touching (a zero gap) counts as a collision
    gap = obb_aabb_gap(
        state.ego_x,
        state.ego_y,
        state.ego_heading,
        half_l,
        half_w,
        state.car_x,
        car_y(state.car_lane, params),
        half_l,
        half_w,
    )
    hits = gap <= 0.0
    return wall | jnp.any(hits & state.car_active)


def reset_draws(params: SimParams) -> int:
    """How many uniform numbers `reset` consumes: the agent's lane, then DRAWS_PER_CAR per car slot."""
    return 1 + DRAWS_PER_CAR * params.max_cars


def step_draws(params: SimParams) -> int:
    """How many uniform numbers `step` consumes: DRAWS_PER_CAR per car slot (respawns)."""
    return DRAWS_PER_CAR * params.max_cars


def reset(key: jax.Array, params: SimParams) -> SimState:
    """A fresh road: the agent at x = 0 in the centre of a lane, heading 0; each car slot filled with
    probability spawn_probability, between initial_min_ahead and env_length ahead, lanes distinct.

    All its randomness is one draw of `reset_draws(params)` uniforms (see `reset_from_uniforms`).
    """
    return reset_from_uniforms(jax.random.uniform(key, (reset_draws(params),)), params)


def reset_from_uniforms(u: jax.Array, params: SimParams) -> SimState:
    """`reset` with its randomness given: u is (reset_draws(params),) uniforms in [0, 1), first the
    agent's lane (drawn even where start_lane fixes it, so the cars do not depend on start_lane), then
    one row of DRAWS_PER_CAR per car slot."""
    n = params.max_cars
    if params.start_lane >= 0:
        lane = jnp.int32(params.start_lane)
    else:
        lane = jnp.minimum(jnp.floor(u[0] * params.n_lanes).astype(jnp.int32), params.n_lanes - 1)
    ego_x = jnp.float32(0.0)
    car_x, car_lane, car_speed, car_active = place_cars_from_uniforms(
        u[1:].reshape(n, DRAWS_PER_CAR),
        jnp.zeros(n, jnp.float32),
        jnp.zeros(n, jnp.int32),
        jnp.zeros(n, jnp.float32),
        jnp.zeros(n, jnp.bool_),
        jnp.ones(n, jnp.bool_),
        params.initial_min_ahead,
        params.env_length,
        ego_x,
        params,
    )
    return SimState(
        ego_x=ego_x,
        ego_y=(lane.astype(jnp.float32) + 0.5) * params.lane_width,
        ego_heading=jnp.float32(0.0),
        car_x=car_x,
        car_lane=car_lane,
        car_speed=car_speed,
        car_active=car_active,
        t=jnp.int32(0),
    )


def step(
    key: jax.Array, state: SimState, action: jax.Array, params: SimParams
) -> tuple[SimState, StepOutput]:
    """Advance one road by one step of params.dt under action in {0 straight, 1 left, 2 right}.

    All its randomness is one draw of `step_draws(params)` uniforms (see `step_from_uniforms`).
    """
    return step_from_uniforms(jax.random.uniform(key, (step_draws(params),)), state, action, params)


def step_from_uniforms(
    u: jax.Array, state: SimState, action: jax.Array, params: SimParams
) -> tuple[SimState, StepOutput]:
    """`step` with its randomness given: u is (step_draws(params),) uniforms in [0, 1), one row of
    DRAWS_PER_CAR per car slot for its respawn (used only where the slot respawns)."""
    # The pose is read by the collision test, the respawns and every sensor: computed once.
    x, y, heading = materialize(
        bicycle_step_action(state.ego_x, state.ego_y, state.ego_heading, action, params)
    )
    moved = state._replace(
        ego_x=x,
        ego_y=y,
        ego_heading=heading,
        car_x=advance_cars(state.car_x, state.car_speed, params),
        t=state.t + 1,
    )
    if params.passed_cars_leave:  # before the collision test: a car out of every ray's view is gone
        moved = moved._replace(car_active=moved.car_active & ~passed(moved.car_x, x, params))
    terminated = materialize(collided(moved, params))  # read by the autoreset of every leaf
    car_x, car_lane, car_speed, car_active = place_cars_from_uniforms(
        u.reshape(params.max_cars, DRAWS_PER_CAR),
        moved.car_x,
        moved.car_lane,
        moved.car_speed,
        moved.car_active,
        left_behind(moved.car_x, x, params),
        params.respawn_min_fraction * params.env_length,
        params.env_length,
        x,
        params,
    )
    new_state = moved._replace(car_x=car_x, car_lane=car_lane, car_speed=car_speed, car_active=car_active)
    obs = observe(new_state, params)
    truncated = (new_state.t >= params.max_steps) & ~terminated
    return new_state, StepOutput(obs.distances, obs.bins, terminated, truncated)


def step_and_reset(
    key: jax.Array, state: SimState, action: jax.Array, params: SimParams
) -> tuple[SimState, StepOutput, SimState]:
    """The two halves of `step_autoreset` before they are merged: (state reached, output, fresh road).

    Its randomness is one draw of step_draws + reset_draws uniforms: the first step_draws(params) go to
    `step_from_uniforms`, the rest to `reset_from_uniforms`. (One draw instead of a key split and two
    draws: on CPU each threefry call has a large fixed cost, and it dominated the batched step.) A
    single Gymnasium env uses the first two and drops the third, so that it steps exactly like a road
    of the vector env.
    """
    u = jax.random.uniform(key, (step_draws(params) + reset_draws(params),))
    n_step = step_draws(params)
    stepped, out = step_from_uniforms(u[:n_step], state, action, params)
    return stepped, out, reset_from_uniforms(u[n_step:], params)


def step_autoreset(
    key: jax.Array, state: SimState, action: jax.Array, params: SimParams
) -> tuple[SimState, StepOutput, Observation]:
    """`step`, then a fresh road where the episode ended (randomness: see `step_and_reset`).

    Returns (state to act in next, output of this transition, observation of the state to act in next).
    The StepOutput describes the state actually reached (the terminal one, before the reset), so a
    learner sees the true phi(s') of a collision; the Observation is of the fresh road after a reset.
    """
    stepped, out, fresh = step_and_reset(key, state, action, params)
    next_state, next_obs = merge_reset(stepped, out, fresh, params)
    return next_state, out, next_obs


def merge_reset(
    stepped: SimState, out: StepOutput, fresh: SimState, params: SimParams
) -> tuple[SimState, Observation]:
    """The state to act in next and its observation: `fresh` where the episode ended, else `stepped`."""
    done = out.terminated | out.truncated
    next_state = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, stepped)
    fresh_obs = observe(fresh, params)
    next_obs = Observation(
        distances=jnp.where(done, fresh_obs.distances, out.distances),
        bins=jnp.where(done, fresh_obs.bins, out.bins),
    )
    return next_state, next_obs


class StepInfo(NamedTuple):
    """The per-step information of the Gymnasium contract, as arrays."""

    ego: jax.Array
    """(3,) float32: x, y, heading of the agent (m, m, rad)."""
    cars: jax.Array
    """(max_cars, 5) float32: x, y, heading, length, width of each car slot (inactive slots included)."""
    car_active: jax.Array
    """(max_cars,) bool: which rows of `cars` hold a car."""
    lane: jax.Array
    """() int32: the lane the agent's centre is in (clipped to the road)."""
    lateral_offset: jax.Array
    """() float32: y minus the centre of that lane (m, positive = left of centre)."""


def step_info(state: SimState, params: SimParams) -> StepInfo:
    """Pose, cars, lane and offset of a state."""
    lane = jnp.clip(jnp.floor(state.ego_y / params.lane_width), 0, params.n_lanes - 1).astype(jnp.int32)
    offset = state.ego_y - (lane.astype(jnp.float32) + 0.5) * params.lane_width
    n = params.max_cars
    cars = jnp.stack(
        [
            state.car_x,
            car_y(state.car_lane, params),
            jnp.zeros(n, jnp.float32),
            jnp.full(n, params.car_length, jnp.float32),
            jnp.full(n, params.car_width, jnp.float32),
        ],
        axis=-1,
    )
    return StepInfo(
        ego=jnp.stack([state.ego_x, state.ego_y, state.ego_heading]),
        cars=cars.reshape(n, 5),
        car_active=state.car_active,
        lane=lane,
        lateral_offset=offset,
    )
