"""What a set of trajectories looks like in numbers: collisions, lanes, lane changes, lane keeping."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irldrive.data.trajectories import Trajectories
from irldrive.eval.metrics import near_lane_change

DEFAULT_CHANGE_WINDOW = 10
"""States within this many steps of a change of lane index count as part of a lane change."""


@dataclass(frozen=True)
class TrajectorySummary:
    """Totals over every episode of a `Trajectories`."""

    episodes: int
    """E."""
    steps: int
    """Actions taken in all (N - E)."""
    collisions: int
    """Episodes that ended in a collision."""
    collision_episodes: tuple[int, ...]
    """Their indices."""
    mean_length: float
    """Mean steps per episode."""
    lane_fractions: tuple[float, ...]
    """Share of all states in each lane, lane 0 (rightmost) first."""
    lane_changes: int
    """Changes of the lane index between consecutive states (a move across two lanes counts two)."""
    mean_abs_offset: float
    """Mean |lateral offset from the lane centre| over all states (m)."""
    keeping_abs_offset: float
    """The same outside lane changes: over states farther than change_window steps from any change of
    lane index within their episode (m); NaN if there is no such state."""
    keeping_fraction: float
    """Share of states outside lane changes."""
    change_window: int
    """The window used for keeping_abs_offset (steps)."""


def summarise(trajectories: Trajectories, *, change_window: int = DEFAULT_CHANGE_WINDOW) -> TrajectorySummary:
    """The numbers `irldrive demos show` prints."""
    tr = trajectories
    lane = tr.lane.astype(np.int64)
    episode = tr.episode_index
    same = episode[1:] == episode[:-1]
    changes = int(np.sum(np.abs(lane[1:] - lane[:-1])[same]))
    offset = np.abs(tr.lateral_offset.astype(np.float64))
    keeping = ~near_lane_change(tr.lane, tr.episode_index, change_window)
    collided = np.flatnonzero(tr.episode_collision)
    fractions = np.bincount(lane, minlength=tr.params.n_lanes) / tr.n_states
    return TrajectorySummary(
        episodes=tr.n_episodes,
        steps=tr.n_steps,
        collisions=len(collided),
        collision_episodes=tuple(int(e) for e in collided),
        mean_length=float(tr.episode_lengths.mean()),
        lane_fractions=tuple(float(f) for f in fractions),
        lane_changes=changes,
        mean_abs_offset=float(offset.mean()),
        keeping_abs_offset=float(offset[keeping].mean()) if keeping.any() else float("nan"),
        keeping_fraction=float(keeping.mean()),
        change_window=change_window,
    )
