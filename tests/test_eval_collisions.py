"""Sight of the struck car before a collision: the blind spot of the 13 rays, `car_in_view` against
the sensors themselves, and first-seen / lost-from-view on hand-built episodes."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irldrive.eval.collisions import batch_collision_kinds, car_in_view, collision_sight, struck_car_views
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch, rollout_episodes, straight_policy
from irldrive.sim.scenarios import SCENARIO_NAMES, fixed_scenario, stack_states
from irldrive.sim.sensors import sensor_distances
from irldrive.sim.state import SimState

PARAMS = SimParams()


def _state(ego: tuple[float, float, float], car_x: float, car_lane: int, active: bool = True) -> SimState:
    return SimState(
        ego_x=jnp.float32(ego[0]),
        ego_y=jnp.float32(ego[1]),
        ego_heading=jnp.float32(ego[2]),
        car_x=jnp.asarray([car_x, 500.0], jnp.float32),
        car_lane=jnp.asarray([car_lane, 2], jnp.int32),
        car_speed=jnp.asarray([10.0, 10.0], jnp.float32),
        car_active=jnp.asarray([active, False]),
        t=jnp.int32(0),
    )


# Compiled once per batch size: eager, the rays' dozens of small operations would each dispatch on
# their own, a second per call of the property test's examples.
_batched_readings = jax.jit(jax.vmap(lambda s: sensor_distances(s, PARAMS)))


def _readings(states: list[SimState]) -> np.ndarray:
    # Padded to a multiple of 64 states (the last repeated) so that few batch sizes compile.
    padded = states + [states[-1]] * (-len(states) % 64)
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *padded)
    return np.asarray(_batched_readings(stacked))[: len(states)]


def _in_view(states: list[SimState]) -> np.ndarray:
    ego = np.asarray([[s.ego_x, s.ego_y, s.ego_heading] for s in states], np.float32)
    x = np.asarray([s.car_x[0] for s in states], np.float32)
    y = np.asarray([(s.car_lane[0] + 0.5) * PARAMS.lane_width for s in states], np.float32)
    return np.asarray(
        car_in_view(jnp.asarray(ego), jnp.asarray(x), jnp.asarray(y), _readings(states), PARAMS)
    )


def test_a_car_in_the_next_lane_beyond_20_m_is_seen_by_no_sensor() -> None:
    # From lane 0's centre at heading 0, the 15 degree ray crosses lane 1 between 11 and 19 m ahead;
    # the ray straight ahead never leaves lane 0. So a car in lane 1 20-38 m ahead reads nowhere.
    centre = (0.0, PARAMS.lane_centre(0), 0.0)
    near = [_state(centre, dx, 1) for dx in np.arange(12.0, 19.0, 0.5)]
    far = [_state(centre, dx, 1) for dx in np.arange(21.5, PARAMS.sensor_range, 0.5)]
    empty = _readings([_state(centre, 0.0, 1, active=False)])[0]
    assert _in_view(near).all()
    assert not _in_view(far).any()
    np.testing.assert_array_equal(_readings(far), np.broadcast_to(empty, (len(far), PARAMS.n_sensors)))


@settings(max_examples=60, deadline=None)
@given(
    y=st.floats(1.2, 10.8),
    heading=st.floats(-0.4, 0.4),
    dx=st.floats(-6.0, 45.0),
    lane=st.integers(0, 2),
)
def test_car_in_view_is_exactly_when_the_car_changes_a_reading(
    y: float, heading: float, dx: float, lane: int
) -> None:
    # The independent reference: cast the rays with and without the car (`sensor_distances`).
    with_car = _state((0.0, y, heading), dx, lane)
    without = _state((0.0, y, heading), dx, lane, active=False)
    changed = bool(np.any(np.abs(_readings([with_car])[0] - _readings([without])[0]) > 1e-3))
    assert bool(_in_view([with_car])[0]) == changed


def _episode(frames: list[tuple[tuple[float, float, float], float, int, bool]], collision: bool) -> dict:
    states = [_state(ego, x, lane, active) for ego, x, lane, active in frames]
    return {
        "ego": np.asarray([[s.ego_x, s.ego_y, s.ego_heading] for s in states], np.float32),
        "cars": np.asarray(
            [
                [[s.car_x[i], (s.car_lane[i] + 0.5) * PARAMS.lane_width, 0, 4.5, 1.8] for i in range(2)]
                for s in states
            ],
            np.float32,
        ),
        "active": np.asarray([np.asarray(s.car_active) for s in states]),
        "distances": _readings(states),
        "collision": collision,
    }


def _batch(episodes: list[dict]) -> EpisodeBatch:
    t1 = len(episodes[0]["ego"])
    e = len(episodes)
    stack = lambda k: np.stack([ep[k] for ep in episodes])  # noqa: E731
    return EpisodeBatch(
        bins=np.zeros((e, t1, PARAMS.n_sensors), np.int32),
        distances=stack("distances"),
        ego=stack("ego"),
        cars=stack("cars"),
        car_active=stack("active"),
        lane=np.zeros((e, t1), np.int32),
        lateral_offset=np.zeros((e, t1), np.float32),
        actions=np.zeros((e, t1 - 1), np.int32),
        valid=np.ones((e, t1), bool),
        collision=np.asarray([ep["collision"] for ep in episodes]),
        length=np.full(e, t1 - 1, np.int32),
    )  # type: ignore[arg-type]


def _hand_built_batch() -> EpisodeBatch:
    lane0 = (0.0, PARAMS.lane_centre(0), 0.0)
    at = lambda x, dy=0.0: (x, PARAMS.lane_centre(0) + dy, 0.0)  # noqa: E731
    approach = [(at(15.0), 30.0, 1, True), (at(22.0), 30.0, 1, True), (at(30.0, 2.3), 30.0, 1, True)]
    seen_lost_struck = (
        [(lane0, 30.0, 0, True)] * 5  # ahead in the agent's lane: seen by sensor 0 (steps 0-4)
        + [(lane0, 30.0, 1, True)] * 12  # 30 m ahead in the next lane: in the blind spot (5-16, 1.2 s)
        + approach  # the agent closes in (the car stays at x = 30): seen again from step 17, struck at 19
    )
    # a flicker: out of view for 0.3 s only (steps 5-7), then in view until the impact
    flicker = seen_lost_struck[:5] + [(lane0, 30.0, 1, True)] * 3 + [(at(12.0), 30.0, 1, True)] * 9 + approach
    # the slot is empty in steps 5-16: the car struck arrives at step 17
    arrives = seen_lost_struck[:5] + [(lane0, 30.0, 1, False)] * 12 + approach
    no_crash = [(lane0, 30.0, 1, True)] * 20
    wall = [(lane0, 30.0, 1, True)] * 19 + [((0.0, 0.8, 0.0), 30.0, 1, True)]
    return _batch(
        [
            _episode(seen_lost_struck, True),
            _episode(flicker, True),
            _episode(arrives, True),
            _episode(no_crash, False),
            _episode(wall, True),
        ]
    )


def test_sight_of_a_car_seen_lost_and_struck() -> None:
    sight = collision_sight(_hand_built_batch(), PARAMS)
    assert sight.collisions == 3  # the wall and the episode without a collision are left out
    np.testing.assert_allclose(sight.first_seen, [1.9, 1.9, 0.2], atol=1e-6)
    np.testing.assert_allclose(sight.last_seen, [0.2, 1.1, 0.2], atol=1e-6)
    np.testing.assert_allclose(sight.longest_gap, [1.2, 0.3, 0.0], atol=1e-6)
    np.testing.assert_array_equal(sight.lost, [True, False, False])
    # the hand-built car stands still (x = 30 throughout), and the agent runs into its side
    np.testing.assert_array_equal(sight.speed, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(sight.ahead, [False, False, False])
    assert sight.summary() == pytest.approx(
        {
            "car_collisions": 3,
            "lost_from_view": 1,
            "median_first_seen_s": 1.9,
            "median_last_seen_s": 0.2,
            "median_speed_struck_ahead": None,
            "median_speed_struck_beside": 0.0,
        }
    )
    assert "1 of 3 had been out of every sensor's view for 1 s or more" in sight.describe()
    assert sight.describe().endswith("; the 3 struck beside drove at a median 0.0 m/s")


def test_the_struck_cars_speed_is_the_simulators_own() -> None:
    # straight drivers in the fixed scenarios: the one in the right lane runs into the car ahead
    init = stack_states([fixed_scenario(n, PARAMS) for n in SCENARIO_NAMES])
    batch = jax.device_get(rollout_episodes(straight_policy, jax.random.key(0), init, PARAMS))
    views = struck_car_views(batch, PARAMS)
    assert views.episode.size >= 1
    kinds = batch_collision_kinds(batch, PARAMS)
    assert int(views.ahead.sum()) == kinds.car_ahead and int((~views.ahead).sum()) == kinds.car_beside
    # a car there from the start drives at the speed its scenario gave it (float32 positions: 1 cm/s)
    initial = views.start == 0
    assert initial.any()
    expected = np.asarray(init.car_speed)[views.episode, views.slot]
    np.testing.assert_allclose(views.speed[initial], expected[initial], atol=1e-2)
    # ... and a car respawned on the way at a speed of the simulator's range
    assert np.all((views.speed > PARAMS.car_speed_min - 1e-2) & (views.speed < PARAMS.car_speed_max + 1e-2))
    assert collision_sight(batch, PARAMS).summary()["median_speed_struck_ahead"] == pytest.approx(
        float(np.median(views.speed[views.ahead])), abs=1e-3
    )


def test_collisions_figure_draws_the_car_collisions_and_removes_a_stale_one(tmp_path: Path) -> None:
    from irldrive.eval.figures import write_collisions_figure

    batch = _hand_built_batch()
    path = tmp_path / "figures" / "collisions.png"
    assert write_collisions_figure(batch, PARAMS, path) == path
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    no_car_collision = batch._replace(collision=np.asarray([False, False, False, False, True]))
    assert write_collisions_figure(no_car_collision, PARAMS, path) is None
    assert not path.exists()
