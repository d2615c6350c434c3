"""What a collision was with, from an episode's terminal state: a wall, a car ahead, a car beside, or a
car no sensor could see (its front behind the agent's centre; only with `passed_cars_leave` off).

Plain NumPy over the arrays of an `irldrive.sim.rollout.EpisodeBatch`, so both the learner's
evaluation (`irldrive.rl.policy`) and the IRL evaluation (`irldrive.eval`) can report it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from irldrive.sim.geometry import obb_aabb_gap, oriented_half_extent_y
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
