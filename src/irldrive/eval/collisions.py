"""Collision analysis of a batch of episodes: what each collision was with, and how long the car
struck had been in view of the sensors before it.

*Kinds* (from each episode's terminal state): a wall, a car ahead, a car beside, or a car no sensor
could see (its front behind the agent's centre; only with `passed_cars_leave` off).

*Sight* (per collision with a car). The 13 rays are 15 degrees apart, so from a lane centre a car in
the next lane is seen only up to about 20 m ahead, and a car between two rays flickers out of view
for a step or two. For the struck car:

- *in view*: it is the first thing some ray hits (its ray-box distance is that sensor's reading);
- *first seen*: seconds from the first step it was in view (since it appeared in its slot) to the
  collision; *last seen*: seconds of the unbroken stretch in view that ends at the collision;
- *lost from view*: between the two, out of every ray's view for at least `LOST_SECONDS` in one
  stretch (shorter gaps are flickers between rays);
- *speed*: its speed along the road (m/s), and whether it was *ahead* or beside. The agent always
  drives faster, so the struck car's speed sets the closing speed, which one frame of binned
  readings does not show (`docs/paper_run.md`).

Plain NumPy over the arrays of an `irldrive.sim.rollout.EpisodeBatch`, after a few jitted geometry
calls (compiled once per batch shape).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.sim.geometry import obb_aabb_gap, oriented_half_extent_y, ray_box_distance_dir
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch

# Compiled, with the car's sizes fixed: op by op, each call would compile a program per operation.
_half_extent_y = jax.jit(oriented_half_extent_y, static_argnums=(1, 2))
_gap = jax.jit(obb_aabb_gap, static_argnums=(3, 4, 7, 8))


class CollisionKinds(NamedTuple):
    """What each collision was with, from the terminal state of each collided episode."""

    wall: int
    """The agent's outline touched a wall."""
    car_ahead: int
    """A car whose centre was ahead of the agent's front half (x gap > car_length / 2)."""
    car_beside: int
    """A car beside the agent, its front at or ahead of the agent's centre, so a side ray could see it."""
    car_unseen: int
    """A car whose front was behind the agent's centre: outside every sensor ray (they span -90 to
    +90 degrees from the centre), typically a car just passed that the agent cut back in front of."""


def collision_kinds(
    ego: np.ndarray,
    cars: np.ndarray,
    car_active: np.ndarray,
    collision: np.ndarray,
    length: np.ndarray,
    *,
    road_width: float,
    car_length: float,
    car_width: float,
) -> CollisionKinds:
    """Classify the collisions of a batch: ego (E, T+1, 3), cars (E, T+1, n, 5), car_active
    (E, T+1, n), collision (E,), length (E,). The car hit is the one whose separating-axis gap to the
    agent's outline is smallest (`irldrive.sim.geometry.obb_aabb_gap`), not merely the nearest."""
    # The geometry runs on every episode's terminal state, so that its programs keep one shape (the
    # batch's, as `collision_sight`'s) whatever the number of collisions; then the collided are kept.
    rows = np.arange(np.asarray(length).shape[0])
    last = np.asarray(length)
    poses = np.asarray(ego)[rows, last]  # (E, 3): each episode's terminal pose
    all_boxes = np.asarray(cars)[rows, last]  # (E, n, 5)
    all_active = np.asarray(car_active, bool)[rows, last]  # (E, n)
    hl, hw = 0.5 * car_length, 0.5 * car_width
    all_extent = np.asarray(_half_extent_y(poses[:, 2], hl, hw))
    all_struck, _ = struck_car(poses, all_boxes, all_active, car_length, car_width)
    hit = np.nonzero(np.asarray(collision))[0]
    x, y, _ = poses[hit].T  # each (k,): the terminal pose of each collided episode
    boxes, active, extent, struck = all_boxes[hit], all_active[hit], all_extent[hit], all_struck[hit]
    wall = (y - extent <= 1e-3) | (y + extent >= road_width - 1e-3) | ~active.any(axis=1)
    dx = np.zeros_like(x)
    if boxes.shape[1] > 0:
        dx = np.take_along_axis(boxes[..., 0], struck[:, None], axis=1)[:, 0] - x
    ahead = ~wall & car_is_ahead(dx, car_length)
    beside = ~wall & ~ahead & (dx + hl >= 0.0)
    return CollisionKinds(
        wall=int(wall.sum()),
        car_ahead=int(ahead.sum()),
        car_beside=int(beside.sum()),
        car_unseen=int((~wall & ~ahead & ~beside).sum()),
    )


def car_is_ahead(dx: np.ndarray, car_length: float) -> np.ndarray:
    """Whether a struck car counts as ahead: its centre dx (m, along the road from the agent's centre)
    ahead of the agent's front half (dx > car_length / 2); otherwise beside (or unseen behind)."""
    return dx > 0.5 * car_length


def struck_car(
    ego: np.ndarray, cars: np.ndarray, active: np.ndarray, car_length: float, car_width: float
) -> tuple[np.ndarray, np.ndarray]:
    """The car slot nearest to touching each pose, by separating-axis gap: ego (k, 3) x, y, heading,
    cars (k, n, 5), active (k, n) -> (slot (k,) int, touches (k,) bool: the gap is not positive, the
    simulator's own test, `irldrive.sim.core.collided`). With no car slots: slot 0, touches False."""
    if cars.shape[1] == 0:
        return np.zeros(ego.shape[0], np.int64), np.zeros(ego.shape[0], bool)
    hl, hw = 0.5 * car_length, 0.5 * car_width
    raw = _gap(
        ego[:, 0:1], ego[:, 1:2], ego[:, 2:3], hl, hw, cars[..., 0], cars[..., 1], hl, hw,
    )  # fmt: skip
    gap = np.where(active, np.asarray(raw), np.inf)
    slot = np.argmin(gap, axis=1)
    return slot, np.take_along_axis(gap, slot[:, None], axis=1)[:, 0] <= 0.0


def batch_collision_kinds(batch: EpisodeBatch, params: SimParams) -> CollisionKinds:
    """`collision_kinds` of a batch of rollouts in the simulator `params`."""
    return collision_kinds(
        np.asarray(batch.ego),
        np.asarray(batch.cars),
        np.asarray(batch.car_active),
        np.asarray(batch.collision),
        np.asarray(batch.length),
        road_width=params.road_width,
        car_length=params.car_length,
        car_width=params.car_width,
    )


RESPAWN_JUMP = 5.0
"""A car slot whose x moves by more than this between two steps (m) holds a new car (a respawn):
cars move at most car_speed_max * dt = 1.2 m per step."""
LOST_SECONDS = 1.0
"""An unbroken stretch out of every sensor's view at least this long (s) counts as losing the car."""


class CollisionSight(NamedTuple):
    """Sight of the struck car before each collision with a car; arrays of one entry per collision."""

    first_seen: np.ndarray
    """(k,) float: seconds from the first step the car was in view to the collision."""
    last_seen: np.ndarray
    """(k,) float: seconds of the unbroken stretch in view that ends at the collision."""
    longest_gap: np.ndarray
    """(k,) float: seconds of the longest unbroken stretch out of every sensor's view between the
    two (0 if none)."""
    speed: np.ndarray
    """(k,) float: the struck car's speed along the road (m/s; NaN if it arrived at the impact)."""
    ahead: np.ndarray
    """(k,) bool: the struck car was ahead (its centre ahead of the agent's front half), else beside."""

    @property
    def lost(self) -> np.ndarray:
        """(k,) bool: the car was out of view for at least LOST_SECONDS in one stretch after first seen."""
        return self.longest_gap >= LOST_SECONDS - 1e-9

    @property
    def collisions(self) -> int:
        """Collisions with a car."""
        return int(self.longest_gap.shape[0])

    def summary(self) -> dict[str, float | int | None]:
        """Counts and medians, for evaluation.json (None where there is no collision with a car)."""
        n = self.collisions
        return {
            "car_collisions": n,
            "lost_from_view": int(self.lost.sum()),
            "median_first_seen_s": round(float(np.median(self.first_seen)), 3) if n else None,
            "median_last_seen_s": round(float(np.median(self.last_seen)), 3) if n else None,
            **{f"median_speed_struck_{where}": v for where, v in self.median_struck_speeds().items()},
        }

    def median_struck_speeds(self) -> dict[str, float | None]:
        """{"ahead": m/s, "beside": m/s}: the median speed of the cars struck there (None if none)."""
        return {where: _median(self.speed[pick]) for where, pick in self._struck_where()}

    def _struck_where(self) -> tuple[tuple[str, np.ndarray], ...]:
        return (("ahead", self.ahead), ("beside", ~self.ahead))

    def describe(self) -> str:
        """One sentence for the command line ("" without a collision with a car)."""
        n = self.collisions
        if n == 0:
            return ""
        speeds = self.median_struck_speeds()
        return (
            f"the car struck was first seen a median {np.median(self.first_seen):.1f} s before the impact and "
            f"was in view without a break for the last {np.median(self.last_seen):.1f} s (median); "
            f"{int(self.lost.sum())} of {n} had been out of every sensor's view for {LOST_SECONDS:g} s or "
            "more in between"
            + "".join(
                f"; the {int(pick.sum())} struck {where} drove at a median {speeds[where]:.1f} m/s"
                for where, pick in self._struck_where()
                if speeds[where] is not None
            )
        )


def _median(values: np.ndarray) -> float | None:
    """The median of the finite values, rounded to 3 decimals (None if there is none)."""
    finite = values[np.isfinite(values)]
    return round(float(np.median(finite)), 3) if finite.size else None


@partial(jax.jit, static_argnames="params")
def car_in_view(
    ego: jax.Array, car_x: jax.Array, car_y: jax.Array, distances: jax.Array, params: SimParams
) -> jax.Array:
    """Whether one car is the first hit of some ray: ego (..., 3), car_x and car_y (...), distances
    (..., n_sensors) the recorded readings (m) -> (...) bool. The ray-box test is the sensors' own
    (`geometry.ray_box_distance_dir`), with directions from heading + angle (float32 differences from
    the sensors' own directions lie far inside the 1 cm slack)."""
    heading = ego[..., 2:3] + jnp.asarray(params.sensor_angles, jnp.float32)  # (..., n_sensors)
    hl, hw, r = 0.5 * params.car_length, 0.5 * params.car_width, params.sensor_range
    d = ray_box_distance_dir(
        ego[..., 0:1],
        ego[..., 1:2],
        jnp.cos(heading),
        jnp.sin(heading),
        car_x[..., None],
        car_y[..., None],
        hl,
        hw,
        r,
    )
    # the reading is this car's distance: nothing nearer on that ray (float32 readings: 1 cm slack)
    return jnp.any((d < r - 1e-3) & (jnp.abs(d - distances) < 1e-2), axis=-1)


class StruckCarViews(NamedTuple):
    """Each collision with a car of a batch, with the struck car's slot and when it was in view."""

    episode: np.ndarray
    """(k,) int: the episode's index in the batch."""
    slot: np.ndarray
    """(k,) int: the struck car's slot."""
    length: np.ndarray
    """(k,) int: the collision step (the episode's length)."""
    start: np.ndarray
    """(k,) int: the step the struck car arrived in its slot (0 if it was there from the start)."""
    seen: np.ndarray
    """(k, T+1) bool: the struck car was in view at step t (False outside [start, length])."""
    speed: np.ndarray
    """(k,) float: the struck car's speed along the road (m/s) over the step before the impact (NaN
    if it arrived in its slot at the impact)."""
    ahead: np.ndarray
    """(k,) bool: the struck car's centre was ahead of the agent's front half at the impact."""


def struck_car_views(batch: EpisodeBatch, params: SimParams) -> StruckCarViews:
    """`StruckCarViews` of every collision with a car in a batch of rollouts."""
    length = np.asarray(batch.length)
    ego, cars = np.asarray(batch.ego), np.asarray(batch.cars)
    active = np.asarray(batch.car_active, bool)
    rows = np.arange(length.shape[0])
    slot, touches = struck_car(
        ego[rows, length], cars[rows, length], active[rows, length], params.car_length, params.car_width
    )
    pick = np.asarray(batch.collision) & touches
    if not pick.any():
        empty = np.zeros(0, np.int64)
        return StruckCarViews(
            empty, empty, empty, empty, np.zeros((0, ego.shape[1]), bool), np.zeros(0), np.zeros(0, bool)
        )
    # cast over every episode of the batch, so that one compiled shape serves every evaluation
    car = np.take_along_axis(cars, slot[:, None, None, None], axis=2)[:, :, 0]  # (E, T+1, 5)
    seen = np.asarray(
        car_in_view(batch.ego, jnp.asarray(car[..., 0]), jnp.asarray(car[..., 1]), batch.distances, params)
    )
    length, car, seen = length[pick], car[pick], seen[pick]
    alive = np.take_along_axis(active, slot[:, None, None], axis=2)[pick, :, 0]  # (m, T+1)
    steps = np.arange(seen.shape[1])
    before = steps[None, :] <= length[:, None]
    # the struck car's life in its slot starts at the last step at or before the collision that
    # follows an empty slot or a respawn (the car at the collision is alive by construction)
    starts = np.ones_like(alive)
    starts[:, 1:] = ~alive[:, :-1] | (np.abs(np.diff(car[..., 0], axis=1)) > RESPAWN_JUMP)
    start = np.max(np.where(starts & before, steps[None, :], 0), axis=1)
    in_life = (steps[None, :] >= start[:, None]) & before
    k = np.arange(length.shape[0])
    moved = car[k, length, 0] - car[k, np.maximum(length - 1, 0), 0]
    speed = np.where(length > start, moved / params.dt, np.nan)
    ahead = car_is_ahead(car[k, length, 0] - ego[rows[pick], length, 0], params.car_length)
    return StruckCarViews(
        episode=rows[pick],
        slot=slot[pick],
        length=length,
        start=start,
        seen=seen & alive & in_life,
        speed=speed,
        ahead=ahead,
    )


def collision_sight(batch: EpisodeBatch, params: SimParams) -> CollisionSight:
    """`CollisionSight` of every collision with a car in a batch of rollouts."""
    return sight_of(struck_car_views(batch, params), params.dt)


def sight_of(views: StruckCarViews, dt: float) -> CollisionSight:
    """First seen, last seen and lost from view of each collision of `views` (dt: seconds per step)."""
    length, start, seen = views.length, views.start, views.seen
    steps = np.arange(seen.shape[1])
    in_life = (steps[None, :] >= start[:, None]) & (steps[None, :] <= length[:, None])
    any_seen = seen.any(axis=1)
    first = np.where(any_seen, np.argmax(seen, axis=1), length)
    # the unbroken stretch in view ending at the collision: the last unseen step of the life before it
    unseen = in_life & ~seen & (steps[None, :] > first[:, None])  # out of view after first seen
    last_gap = np.max(np.where(unseen, steps[None, :], -1), axis=1)
    run_start = np.maximum(last_gap + 1, first)  # first >= start
    rows = np.arange(length.shape[0])
    return CollisionSight(
        first_seen=(length - first) * dt,
        last_seen=np.where(seen[rows, length], (length - run_start) * dt, 0.0),
        longest_gap=_longest_run(unseen) * dt,
        speed=views.speed,
        ahead=views.ahead,
    )


def _longest_run(mask: np.ndarray) -> np.ndarray:
    """(k, T) bool -> (k,) int: the longest run of consecutive True in each row."""
    # the length of the run ending at t is t minus the last False at or before t
    steps = np.arange(mask.shape[1])
    last_false = np.maximum.accumulate(np.where(mask, -1, steps[None, :]), axis=1)
    return np.max(np.where(mask, steps[None, :] - last_false, 0), axis=1, initial=0)
