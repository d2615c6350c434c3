"""The hand-made reward on hand-placed roads, read through the simulator's own sensors: every lane
centre of an empty road pays the same, and a lane boundary, a wall close by or a car close ahead
pays less."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from irldrive.rewards import handmade_weights, linear_reward
from irldrive.sim.core import observe
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState

P = SimParams()
W = jnp.asarray(handmade_weights(P))


def _reward(y: float, cars: tuple[tuple[int, float], ...] = (), heading: float = 0.0) -> float:
    """w·phi of the agent at (0, y) with the given cars (lane, centre x) ahead."""
    n = P.max_cars
    x = np.zeros(n, np.float32)
    lane = np.zeros(n, np.int32)
    active = np.zeros(n, bool)
    for i, (car_lane, car_x) in enumerate(cars):
        x[i], lane[i], active[i] = car_x, car_lane, True
    state = SimState(
        ego_x=jnp.float32(0.0),
        ego_y=jnp.float32(y),
        ego_heading=jnp.float32(heading),
        car_x=jnp.asarray(x),
        car_lane=jnp.asarray(lane),
        car_speed=jnp.full(n, 10.0, jnp.float32),
        car_active=jnp.asarray(active),
        t=jnp.int32(0),
    )
    return float(linear_reward(W, observe(state, P).bins, P.n_bins))


def test_unit_norm_and_shape() -> None:
    w = handmade_weights(P)
    assert w.shape == (P.n_features,) and w.dtype == np.float32
    assert np.linalg.norm(w) == pytest.approx(1.0, abs=1e-6)


def test_every_lane_centre_of_an_empty_road_pays_the_same() -> None:
    rewards = [_reward(P.lane_centre(lane)) for lane in range(P.n_lanes)]
    assert max(rewards) - min(rewards) < 1e-6


@pytest.mark.parametrize("lane", [0, 1, 2])
def test_boundaries_walls_and_near_cars_pay_less_than_a_free_lane_centre(lane: int) -> None:
    centre = P.lane_centre(lane)
    free = _reward(centre)
    if lane < P.n_lanes - 1:
        assert _reward((lane + 1) * P.lane_width) < free  # on the boundary to the left
    assert _reward(centre, heading=0.5) < free  # heading for the wall
    near = _reward(centre, cars=((lane, 5.0 + P.car_length),))  # a bumper-to-bumper gap of 5 m
    far = _reward(centre, cars=((lane, 30.0),))
    assert near < far < free
    # turning into the next lane (0.3 rad) towards a car 8 m ahead in it: the 15-degree sensor on
    # that side reads the car under 7.2 m
    beside, turn = (lane + 1, 0.3) if lane < P.n_lanes - 1 else (lane - 1, -0.3)
    assert _reward(centre, cars=((beside, 8.0),), heading=turn) < _reward(centre, heading=turn)


@pytest.mark.parametrize("lane", [0, 1, 2])
def test_a_lane_centre_pays_more_than_0_6_m_off_it(lane: int) -> None:
    """The 15-degree sensors' centring bonus: 0.6 m to either side of a lane centre, on an empty road
    and at heading 0, pays less than the centre itself."""
    centre = P.lane_centre(lane)
    assert _reward(centre - 0.6) < _reward(centre) and _reward(centre + 0.6) < _reward(centre)
