"""What a collision was with, from an episode's terminal state: a wall, a car ahead, a car beside, or a
car no sensor could see (its front behind the agent's centre; only with `passed_cars_leave` off).

Plain NumPy over the arrays of an `irldrive.sim.rollout.EpisodeBatch`, so both the learner's
evaluation (`irldrive.rl.policy`) and the IRL evaluation (`irldrive.eval`) can report it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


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


def _separation(cars: np.ndarray, x: float, y: float, heading: float, hl: float, hw: float) -> np.ndarray:
    """(n,) the largest gap along the four separating axes between the agent's box and each (axis-
    aligned, same-sized) car's: <= 0 where they overlap; the car hit is the one with the smallest."""
    c, s = math.cos(heading), math.sin(heading)
    r_x, r_y = hl * abs(c) + hw * abs(s), hl * abs(s) + hw * abs(c)  # the agent's half extents in x, y
    dx, dy = cars[:, 0] - x, cars[:, 1] - y
    return np.max(
        np.stack(
            [
                np.abs(dx) - (r_x + hl),
                np.abs(dy) - (r_y + hw),
                np.abs(dx * c + dy * s) - (hl + r_x),  # the car's extents along the agent's axes
                np.abs(-dx * s + dy * c) - (hw + r_y),
            ]
        ),
        axis=0,
    )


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
    (E, T+1, n), collision (E,), length (E,). The car hit is the one the agent's outline overlaps
    (the separating-axis test of `irldrive.sim.geometry`), not merely the nearest."""
    counts = {"wall": 0, "car_ahead": 0, "car_beside": 0, "car_unseen": 0}
    for e in np.nonzero(np.asarray(collision))[0]:
        t = int(length[e])
        x, y, heading = (float(v) for v in ego[e, t])
        extent = 0.5 * car_length * abs(math.sin(heading)) + 0.5 * car_width * abs(math.cos(heading))
        active = np.asarray(car_active[e, t], bool)
        others = np.asarray(cars[e, t])[active]
        if y - extent <= 1e-3 or y + extent >= road_width - 1e-3 or len(others) == 0:
            counts["wall"] += 1
            continue
        c = others[int(np.argmin(_separation(others, x, y, heading, 0.5 * car_length, 0.5 * car_width)))]
        dx = float(c[0] - x)
        if dx > car_length / 2:
            counts["car_ahead"] += 1
        elif dx + car_length / 2 >= 0.0:
            counts["car_beside"] += 1
        else:
            counts["car_unseen"] += 1
    return CollisionKinds(**counts)
