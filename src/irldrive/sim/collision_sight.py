"""How long the car an agent struck had been in view of its sensors before the collision: a surprise,
a car seen and then lost from view, or a car in view all along that the policy did not get away from?

The 13 rays are 15 degrees apart, so from a lane centre at heading 0 a car in the *next* lane is seen
only up to about 20 m ahead (by the 15 degree ray; the ray straight ahead stays in the agent's own
lane out to the full 38.4 m): a car there 20-38 m ahead reads on no sensor, and a car between two
rays flickers out of view for a step or two. This module measures what the struck car looked like to
the sensors before each collision.

Per collision with a car (wall collisions are left out), from an `EpisodeBatch`:

- *in view*: the car is the first thing some ray hits (its ray-box distance is that sensor's
  recorded reading, under the range);
- *first seen*: seconds from the first step the car was in view (since it appeared in its slot) to
  the collision;
- *last seen*: seconds of the unbroken stretch in view that ends at the collision;
- *lost from view*: between the two, the car was out of every ray's view for at least
  `LOST_SECONDS` without a break (shorter gaps are flickers between rays);
- *speed*: the struck car's speed along the road (m/s), and whether it was *ahead* (as
  `irldrive.sim.collision_kinds`: its centre ahead of the agent's front half) or beside. The agent
  always drives faster, so the struck car's speed sets the closing speed, which one frame of binned
  readings does not show (the paper run's final agents mostly struck slow cars ahead, where the gap
  closes fastest, and fast cars beside, which stay beside longest: `docs/paper_run.md`).

Plain NumPy over the episodes' arrays after one jitted ray cast (it runs once per evaluation).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.sim.collision_kinds import car_is_ahead, struck_car
from irldrive.sim.geometry import ray_box_distance_dir
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch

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
    (`geometry.ray_box_distance_dir`); the directions come from heading + angle rather than the
    sensors' angle-addition formulas, a float32 difference far inside the 1 cm slack."""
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
