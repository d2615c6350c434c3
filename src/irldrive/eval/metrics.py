"""Driving metrics of batched episodes, the classical motion-planning yardsticks of the paper's
section 3c: collisions, lane keeping and jerk (what each collision was with:
`irldrive.eval.collisions`). Inputs are NumPy views of an `EpisodeBatch`.

Definitions (the paper names these metrics without defining them; these are ours):
- collision rate: the share of episodes that end in a collision, with a 95% Wilson interval;
- lane keeping, measured only outside lane changes. A step is inside a lane change when the agent's
  lane index changes within `lane_change_window` steps of it (before or after). Reported: the share
  of those steps whose centre lies within `tolerance` (0.5 m) of its lane's centre, and the mean
  |lateral offset|;
- lateral jerk: the derivative of the lateral acceleration a_lat = v * yaw rate in the car's frame,
  by finite differences of the heading over consecutive steps (m/s^3), RMS and maximum over all
  valid steps. Bang-bang steering makes single-step jumps, so the figures compare policies that
  use the same three actions, not smooth drivers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Interval(NamedTuple):
    """A rate or mean with its 95% confidence interval."""

    value: float
    low: float
    high: float


def wilson_interval(successes: int, n: int, z: float = 1.96) -> Interval:
    """95% Wilson score interval of a proportion (sound at 0 and 1, unlike the normal interval)."""
    if n == 0:
        return Interval(math.nan, math.nan, math.nan)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return Interval(p, max(0.0, centre - half), min(1.0, centre + half))


def mean_interval(values: np.ndarray, z: float = 1.96) -> Interval:
    """Mean with a normal-approximation 95% interval over independent samples."""
    v = np.asarray(values, np.float64)
    if v.size == 0:
        return Interval(math.nan, math.nan, math.nan)
    m = float(v.mean())
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
    return Interval(m, m - z * se, m + z * se)


def collision_rate(collision: np.ndarray) -> Interval:
    """Share of episodes ending in a collision; collision (E,) bool."""
    c = np.asarray(collision, bool)
    return wilson_interval(int(c.sum()), int(c.size))


def near_lane_change(lane: np.ndarray, episode: np.ndarray, window: int) -> np.ndarray:
    """(N,) bool: states within a lane change, of N states in episode order (lane, episode (N,) int).

    A change of lane index between states i - 1 and i of one episode marks its states
    i - window .. i + window - 1."""
    lane, episode = np.asarray(lane), np.asarray(episode)
    n = lane.shape[0]
    near = np.zeros(n, bool)
    for i in (np.flatnonzero((lane[1:] != lane[:-1]) & (episode[1:] == episode[:-1])) + 1).tolist():
        rows = np.arange(max(i - window, 0), min(i + window, n))
        near[rows[episode[rows] == episode[i]]] = True
    return near


def lane_change_mask(lane: np.ndarray, valid: np.ndarray, window: int) -> np.ndarray:
    """(E, T+1) bool: valid steps within a lane change (`near_lane_change`; lane (E, T+1) int).
    Steps past an episode's end repeat its last state, so they hold no change."""
    lane = np.asarray(lane)
    episode = np.repeat(np.arange(lane.shape[0]), lane.shape[1])
    return near_lane_change(lane.ravel(), episode, window).reshape(lane.shape) & np.asarray(valid, bool)


class LaneKeeping(NamedTuple):
    """Lane keeping outside lane changes."""

    share_within: float
    """Share of such steps within `tolerance` of the lane centre."""
    mean_abs_offset: float
    """Mean |offset from the lane centre| over such steps (m)."""
    lane_changes_per_episode: float
    """Mean number of lane-index changes per episode."""


def lane_keeping(
    lane: np.ndarray,
    lateral_offset: np.ndarray,
    valid: np.ndarray,
    *,
    tolerance: float = 0.5,
    lane_change_window: int = 10,
) -> LaneKeeping:
    """Lane keeping of (E, T+1) lane / offset arrays, see the module docstring."""
    valid = np.asarray(valid, bool)
    inside = lane_change_mask(lane, valid, lane_change_window)
    keep = valid & ~inside
    off = np.abs(np.asarray(lateral_offset, np.float64))[keep]
    lane = np.asarray(lane)
    changes = ((lane[:, 1:] != lane[:, :-1]) & valid[:, 1:]).sum()
    return LaneKeeping(
        share_within=float((off <= tolerance).mean()) if off.size else math.nan,
        mean_abs_offset=float(off.mean()) if off.size else math.nan,
        lane_changes_per_episode=float(changes / max(1, lane.shape[0])),
    )


class Jerk(NamedTuple):
    """Lateral jerk in the car's frame (m/s^3)."""

    rms: float
    maximum: float


def lateral_jerk(heading: np.ndarray, valid: np.ndarray, *, speed: float, dt: float) -> Jerk:
    """Jerk of a_lat = speed * yaw rate from (E, T+1) headings (rad); third-order terms need four
    consecutive valid states, so episodes shorter than three steps add nothing."""
    h = np.asarray(heading, np.float64)
    v = np.asarray(valid, bool)
    yaw_rate = np.diff(h, axis=1) / dt  # (E, T): between s_t and s_t+1
    a_lat = speed * yaw_rate
    jerk = np.diff(a_lat, axis=1) / dt  # (E, T-1)
    ok = v[:, 2:] & v[:, 1:-1] & v[:, :-2]
    j = jerk[ok]
    if j.size == 0:
        return Jerk(math.nan, math.nan)
    return Jerk(rms=float(np.sqrt(np.mean(j * j))), maximum=float(np.max(np.abs(j))))
