"""Sensor readings and features against the independent reference geometry."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from irldrive.config import from_dict
from irldrive.sim import SimParams, SimState
from irldrive.sim.sensors import distance_bins, features_from_bins, sensor_distances
from tests.reference_geometry import point_line_distance, ray_distance, rectangle_corners

P = SimParams()
_distances = jax.jit(sensor_distances, static_argnums=1)
_bins = jax.jit(distance_bins, static_argnums=1)


@st.composite
def road_states(draw: st.DrawFn) -> SimState:
    lanes = draw(st.permutations(list(range(P.n_lanes))))[: P.max_cars]
    car_x = [draw(st.floats(-12.0, 62.0)) for _ in range(P.max_cars)]
    active = [draw(st.booleans()) for _ in range(P.max_cars)]
    return SimState(
        ego_x=jnp.float32(draw(st.floats(-5.0, 5.0))),
        ego_y=jnp.float32(draw(st.floats(0.3, P.road_width - 0.3))),
        ego_heading=jnp.float32(draw(st.floats(-1.2, 1.2))),
        car_x=jnp.asarray(car_x, jnp.float32),
        car_lane=jnp.asarray(lanes, jnp.int32),
        car_speed=jnp.full(P.max_cars, 10.0, jnp.float32),
        car_active=jnp.asarray(active),
        t=jnp.int32(0),
    )


def reference_readings(state: SimState) -> tuple[list[float], float]:
    """Reference distances, and how close any ray passes to a box corner (grazing is ill-posed)."""
    ox, oy, heading = float(state.ego_x), float(state.ego_y), float(state.ego_heading)
    boxes = [
        rectangle_corners(float(x), P.lane_centre(int(lane)), 0.0, P.car_length, P.car_width)
        for x, lane, on in zip(state.car_x, state.car_lane, state.car_active, strict=True)
        if bool(on)
    ]
    readings, graze = [], math.inf
    for a in P.sensor_angles:
        angle = heading + a
        readings.append(ray_distance(ox, oy, angle, P.road_width, boxes, P.sensor_range))
        for corners in boxes:
            for px, py in corners:
                ahead = math.cos(angle) * (px - ox) + math.sin(angle) * (py - oy) > 0
                if ahead:
                    graze = min(graze, point_line_distance(px, py, ox, oy, angle))
    return readings, graze


def wall_tolerance(state: SimState) -> np.ndarray:
    """(n_sensors,) tolerance of each reading: 1e-4 m, more for a ray that meets a wall within range at
    a shallow angle theta. Its reading d = (distance to the wall) / sin(theta) moves by d cot(theta)
    per radian of theta, and the simulator forms theta = heading + sensor angle in float32 (rounded
    by up to about 2e-7 rad), so a ray 0.5 degrees off a wall can read 1e-4 m or more off the
    float64 reference (seen at 37.8 m); allow 5e-7 d cot(theta) beside the 1e-4."""
    oy, heading = float(state.ego_y), float(state.ego_heading)
    tol = []
    for a in P.sensor_angles:
        sin, cos = math.sin(heading + a), math.cos(heading + a)
        to_wall = (P.road_width - oy) if sin > 0 else oy
        d = to_wall / abs(sin) if sin != 0 else math.inf
        tol.append(1e-4 + (5e-7 * d * abs(cos / sin) if d <= P.sensor_range else 0.0))
    return np.asarray(tol)


@given(road_states())
def test_readings_match_reference_geometry(state: SimState) -> None:
    expected, graze = reference_readings(state)
    assume(graze > 1e-3)  # a ray through a corner is hit or miss by rounding
    got = np.asarray(_distances(state, P), np.float64)
    assert np.all(np.abs(got - np.asarray(expected)) <= wall_tolerance(state)), (got, expected)


TYPED = SimParams(
    n_sensors=26,
    sensor_angles_deg=P.sensor_angles_deg * 2,
    sensor_targets=("cars",) * 13 + ("walls",) * 13,
)


@given(road_states())
def test_sensors_blind_to_walls_or_cars_match_reference_geometry(state: SimState) -> None:
    """A "cars" sensor reads the reference distance with the walls taken away, a "walls" sensor the
    one with the cars taken away, and the paper's sensor at the same angle the smaller of the two."""
    ox, oy, heading = float(state.ego_x), float(state.ego_y), float(state.ego_heading)
    boxes = [
        rectangle_corners(float(x), P.lane_centre(int(lane)), 0.0, P.car_length, P.car_width)
        for x, lane, on in zip(state.car_x, state.car_lane, state.car_active, strict=True)
        if bool(on)
    ]
    _, graze = reference_readings(state)
    assume(graze > 1e-3)
    cars = [
        ray_distance(ox, oy, heading + a, P.road_width, boxes, P.sensor_range, walls=False)
        for a in P.sensor_angles
    ]
    walls = [ray_distance(ox, oy, heading + a, P.road_width, [], P.sensor_range) for a in P.sensor_angles]
    got = np.asarray(_distances(state, TYPED), np.float64)
    tol = wall_tolerance(state)
    assert np.all(np.abs(got - np.asarray(cars + walls)) <= np.concatenate([tol, tol])), (got, cars + walls)
    both = np.asarray(_distances(state, P), np.float64)
    np.testing.assert_allclose(both, np.minimum(got[:13], got[13:]), atol=1e-4, rtol=0)


def test_sensor_targets_are_checked() -> None:
    import pytest

    with pytest.raises(ValueError, match="sensor_targets has 2 entries but n_sensors is 13"):
        SimParams(sensor_targets=("cars", "walls"))
    with pytest.raises(ValueError, match="expected each of 'all', 'cars', 'walls', got 'trees'"):
        SimParams(sensor_targets=("trees",) * 13)
    assert from_dict(SimParams, TYPED.to_dict(), where="sim") == TYPED and TYPED.n_features == 416


def test_empty_road_centre_lane_readings() -> None:
    state = SimState(
        ego_x=jnp.float32(0),
        ego_y=jnp.float32(6.0),
        ego_heading=jnp.float32(0),
        car_x=jnp.zeros(2, jnp.float32),
        car_lane=jnp.asarray([0, 1], jnp.int32),
        car_speed=jnp.zeros(2, jnp.float32),
        car_active=jnp.zeros(2, bool),
        t=jnp.int32(0),
    )
    d = np.asarray(_distances(state, P))
    assert d[0] == np.float32(P.sensor_range)  # nothing ahead
    np.testing.assert_allclose(d[6], 6.0, atol=1e-5)  # right wall, straight to the side
    np.testing.assert_allclose(d[12], 6.0, atol=1e-5)  # left wall
    np.testing.assert_allclose(d[3], 6.0 / math.sin(math.radians(45)), atol=1e-4)


@given(st.lists(st.floats(0.0, P.sensor_range), min_size=P.n_sensors, max_size=P.n_sensors))
def test_features_have_exactly_one_active_bin_per_sensor(readings: list[float]) -> None:
    bins = _bins(jnp.asarray(readings, jnp.float32), P)
    phi = np.asarray(features_from_bins(bins, P.n_bins))
    assert phi.shape == (P.n_features,)
    assert phi.sum() == P.n_sensors
    assert set(np.unique(phi)) <= {0.0, 1.0}
    edges = [np.float32(b * P.bin_width) for b in range(1, P.n_bins)]
    for k, d in enumerate(readings):
        expected = sum(np.float32(d) >= e for e in edges)  # bins are closed on the left
        assert phi[k * P.n_bins + expected] == 1.0


def test_bin_edges_and_full_range() -> None:
    bw = P.bin_width
    readings = [0.0, bw - 1e-4, bw, 3 * bw, 3 * bw - 1e-4, 15 * bw, P.sensor_range - 1e-4, P.sensor_range]
    got = np.asarray(_bins(jnp.asarray(readings, jnp.float32), P)).tolist()
    assert got == [0, 0, 1, 3, 2, 15, 15, 15]
