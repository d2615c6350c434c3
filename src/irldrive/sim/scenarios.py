"""Initial situations: seeded random roads, and named fixed ones for reproducible evaluation.

The named scenarios follow the four situations of the paper's Figure 3. Only the initial state is
fixed: a car the agent leaves behind respawns at random afterwards, from the key given to `step`, but
a slot the scenario leaves empty stays empty (an empty road stays empty).
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.sim.core import reset
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState

# name -> (agent lane, ((car lane, metres ahead of the agent, speed m/s), ...))
_FIXED: dict[str, tuple[int, tuple[tuple[int, float, float], ...]]] = {
    "car_ahead": (0, ((0, 30.0, 9.0),)),
    "two_cars": (0, ((0, 30.0, 9.0), (1, 38.0, 10.0))),
    "car_next_lane": (0, ((1, 25.0, 10.0),)),
    "empty_road": (0, ()),
}

EMPTY_SLOT_X = 1e6
"""x (m) of a fixed scenario's empty car slot: ahead of every position an episode reaches."""

SCENARIO_NAMES: tuple[str, ...] = tuple(_FIXED)
"""The named fixed scenarios, in the order figures draw them."""

SCENARIO_DESCRIPTIONS: dict[str, str] = {
    "car_ahead": "one car ahead in the agent's lane",
    "two_cars": "two cars ahead in two lanes",
    "car_next_lane": "a car ahead in the next lane",
    "empty_road": "an empty road",
}


def fixed_scenario(name: str, params: SimParams) -> SimState:
    """The initial state of a named scenario; ValueError naming the known ones otherwise."""
    if name not in _FIXED:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIO_NAMES)}")
    ego_lane, cars = _FIXED[name]
    if len(cars) > params.max_cars:
        raise ValueError(f"scenario {name!r} needs max_cars >= {len(cars)}, got {params.max_cars}")
    if any(lane >= params.n_lanes for lane, _, _ in cars) or ego_lane >= params.n_lanes:
        raise ValueError(f"scenario {name!r} needs {max(c[0] for c in cars) + 1} lanes")
    n = params.max_cars
    # Empty slots wait, inactive, far ahead: a slot respawns only once the agent has left it behind
    # (`traffic.left_behind`), which no episode's few hundred metres reach.
    car_x = [EMPTY_SLOT_X] * n
    car_lane = [0] * n
    car_speed = [params.car_speed_min] * n
    car_active = [False] * n
    for i, (lane, ahead, speed) in enumerate(cars):
        car_x[i], car_lane[i], car_speed[i], car_active[i] = ahead, lane, speed, True
    # Empty slots must not claim a lane the fixed cars use; give them the first free lane.
    used = {c[0] for c in cars}
    free = [lane for lane in range(params.n_lanes) if lane not in used]
    for i in range(len(cars), n):
        car_lane[i] = free[0]
    return SimState(
        ego_x=jnp.float32(0.0),
        ego_y=jnp.float32(params.lane_centre(ego_lane)),
        ego_heading=jnp.float32(0.0),
        car_x=jnp.asarray(car_x, jnp.float32),
        car_lane=jnp.asarray(car_lane, jnp.int32),
        car_speed=jnp.asarray(car_speed, jnp.float32),
        car_active=jnp.asarray(car_active, jnp.bool_),
        t=jnp.int32(0),
    )


SCENARIO_BATCH = 64
"""`random_scenarios` draws a multiple of this many roads and keeps the first n, so that draws of 5,
16 or 64 roads share one compiled program. No road changes: road i is reset from its own key, and
`split(key, m)[:n] == split(key, n)` (tested)."""


def random_scenarios(key: jax.Array, n: int, params: SimParams) -> SimState:
    """n seeded random initial states, batched along a leading axis of every leaf (host arrays where
    n is not a multiple of SCENARIO_BATCH)."""
    drawn = -(-n // SCENARIO_BATCH) * SCENARIO_BATCH
    roads = _random_scenarios(key, drawn, params)
    if drawn == n:
        return roads
    # Cut on the host: slicing on the device would compile a program per leaf and n.
    return jax.tree.map(lambda a: np.asarray(a)[:n], roads)


# Compiled (once per multiple of SCENARIO_BATCH and simulator structure): run op by op, the reset's few hundred
# small operations would each compile a program of their own in every process.
@partial(jax.jit, static_argnums=(1,))
def _random_scenarios(key: jax.Array, n: int, params: SimParams) -> SimState:
    return jax.vmap(lambda k: reset(k, params))(jax.random.split(key, n))


def seeded_road_batches(
    seed: int, episodes: int, params: SimParams, *, batch: int
) -> Iterator[tuple[jax.Array, SimState]]:
    """The roads of `episodes` seeded episodes, `batch` at a time: per batch the rollout key and the
    initial states (n roads, n <= batch), the batch of episodes [start, start + n) drawn from
    `fold_in(key(seed), start)`. Every seeded evaluation draws its roads here, so that two of the
    same seed and batch see the same roads."""
    key = jax.random.key(seed)
    for start in range(0, episodes, batch):
        k_init, k_run = jax.random.split(jax.random.fold_in(key, start))
        yield k_run, random_scenarios(k_init, min(batch, episodes - start), params)


def stack_states(states: list[SimState]) -> SimState:
    """Stack single states into one batched state."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *states)
