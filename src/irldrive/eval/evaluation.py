"""`evaluate`: an agent (a policy or a mixture) on seeded held-out roads, and the one result type.

Roads. `seed` (with `batch`) fixes the initial roads and the traffic's random stream: the batch of
episodes from `start` on draws from `fold_in(key(seed), start)` (`seeded_road_batches`), so every
agent meets the same roads and the same respawn draws and comparisons are paired, and the first n of
a larger evaluation are the n of a smaller one (for the same `batch`).

Mixtures (a mixed final policy of IRL) are evaluated exactly: every component drives every road, and
each per-episode figure is the probability-weighted mean of the components' (its conditional mean
given the road); the driving metrics are the weighted means of the components' (counts summed,
maxima their maximum, medians undefined: None).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.data.feature_expectations import batch_episode_feature_sums
from irldrive.errors import UserError
from irldrive.eval.collisions import (
    CollisionKinds,
    CollisionSight,
    StruckCarViews,
    batch_collision_kinds,
    sight_of,
    struck_car_views,
)
from irldrive.eval.metrics import collision_rate, lane_keeping, lateral_jerk
from irldrive.eval.rollouts import Agent, Mixture, mixture_components, rollout_agent
from irldrive.rewards import LinearReward, StateReward
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch
from irldrive.sim.scenarios import seeded_road_batches

UNMIXED = ("struck_car_speed",)
"""Metrics of one policy's episodes that a mixture's components do not combine into (medians)."""


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """An agent on E held-out roads: per-episode arrays (a mixture's: expectations over its
    components), the driving metrics of evaluation.json, and the main component's first batch."""

    mus: np.ndarray
    """(E, n_features) float64: each episode's (1 - gamma)-normalised discounted feature sums
    (`irldrive.data.feature_expectations`; the mean over episodes is mu)."""
    collisions: np.ndarray
    """(E,) float64: 1 where the episode ended in a collision (a mixture: its probability)."""
    lengths: np.ndarray
    """(E,) float64: episode lengths (steps)."""
    gamma: float
    """The discount of `mus`."""
    metrics: dict[str, Any]
    """Collision rate with its 95% interval, what the collisions were with, the struck cars' sight and
    speeds, lane keeping, time per lane, lateral jerk, mean episode length (evaluation.json's keys)."""
    kinds: CollisionKinds
    """What the collisions were with (a mixture: summed over its components' runs)."""
    sight: CollisionSight | None
    """The struck cars' sight before each collision with a car (None for a mixture)."""
    first_batch: EpisodeBatch
    """The first batch of episodes of the most probable component, as host arrays (for figures)."""
    first_views: StruckCarViews
    """`struck_car_views` of first_batch."""
    visits: tuple[tuple[float, np.ndarray, np.ndarray], ...] = ()
    """Every state of every episode, per component: (probability, bins (E, T+1, n_sensors) as small
    unsigned ints, valid (E, T+1) bool), for the returns of a reward that is not linear in phi."""

    @property
    def episodes(self) -> int:
        return int(self.collisions.shape[0])

    @property
    def collision_rate(self) -> float:
        """Share of the episodes that ended in a collision."""
        return float(self.collisions.mean())

    @property
    def mu(self) -> np.ndarray:
        """(n_features,) float64: the mean feature expectations."""
        return self.mus.mean(axis=0)

    def values(self, reward: StateReward | np.ndarray) -> np.ndarray:
        """(E,) float64: each episode's (1 - gamma)-normalised value under a reward, as mu is
        normalised: w·mu_e for weights w or a `LinearReward`, (1 - gamma) sum_t gamma^t r(s_t) over
        `visits` for any other reward."""
        if not isinstance(reward, StateReward) or isinstance(reward, LinearReward):
            w = reward.weights if isinstance(reward, LinearReward) else reward
            return self.mus @ np.asarray(w, np.float64)
        if not self.visits:
            raise ValueError("this evaluation kept no states: values of a nonlinear reward need them")
        total = sum(
            p * np.asarray(discounted_returns(reward, bins, valid, self.gamma), np.float64)
            for p, bins, valid in self.visits
        )
        return (1.0 - self.gamma) * np.asarray(total, np.float64)

    def returns(self, reward: StateReward | np.ndarray) -> np.ndarray:
        """(E,) float64: each episode's discounted return sum_{t=0}^{T} gamma^t r(s_t), that is
        `values` / (1 - gamma)."""
        return self.values(reward) / (1.0 - self.gamma)

    def summary(self) -> str:
        """One paragraph for the command line."""
        m, k = self.metrics, self.kinds
        sight = "" if self.sight is None or not self.sight.collisions else f"; {self.sight.describe()}"
        return (
            f"{self.episodes - round(self.collisions.sum())}/{self.episodes} episodes without a collision "
            f"({100 * (1 - self.collision_rate):.1f}%), mean length {m['mean_episode_length']:.1f} steps; "
            f"collisions with a wall {k.wall}, a car ahead {k.car_ahead}, beside {k.car_beside}, "
            f"unseen behind {k.car_unseen}{sight}; {100 * m['lane_keeping']:.1f}% of the time within "
            f"{m['lane_tolerance']:g} m of a lane centre outside lane changes, "
            f"{m['lane_changes_per_episode']:.1f} lane changes per episode, RMS lateral jerk "
            f"{m['rms_lateral_jerk']:.0f} m/s^3"
        )


@jax.jit
def discounted_returns(reward: StateReward, bins: jax.Array, valid: jax.Array, gamma: float) -> jax.Array:
    """(E,) float32 sum_t gamma^t r(s_t) over each episode's valid states: bins (E, T+1, n_sensors),
    valid (E, T+1)."""
    discount = jnp.asarray(gamma, jnp.float32) ** jnp.arange(bins.shape[1], dtype=jnp.float32)
    rewards = reward(jnp.asarray(bins, jnp.int32))
    return jnp.sum(jnp.where(valid, rewards * discount, 0.0), axis=1)


@dataclasses.dataclass
class _Component:
    """What one policy's episodes add up to, batch by batch."""

    mus: list[np.ndarray] = dataclasses.field(default_factory=list)
    collisions: list[np.ndarray] = dataclasses.field(default_factory=list)
    lengths: list[np.ndarray] = dataclasses.field(default_factory=list)
    tracks: list[tuple[np.ndarray, ...]] = dataclasses.field(default_factory=list)
    states: list[tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=list)
    kinds: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(len(CollisionKinds._fields), int))
    sights: list[CollisionSight] = dataclasses.field(default_factory=list)
    first: tuple[EpisodeBatch, StruckCarViews] | None = None

    def add(self, out: EpisodeBatch, params: SimParams, gamma: float) -> None:
        self.mus.append(np.asarray(batch_episode_feature_sums(out, gamma, n_bins=params.n_bins), np.float64))
        self.collisions.append(np.asarray(out.collision, np.float64))
        self.lengths.append(np.asarray(out.length, np.float64))
        self.tracks.append(
            tuple(np.asarray(a) for a in (out.lane, out.lateral_offset, out.ego[..., 2], out.valid))
        )
        self.states.append(
            (np.asarray(out.bins).astype(np.min_scalar_type(params.n_bins - 1)), np.asarray(out.valid))
        )
        self.kinds += np.asarray(batch_collision_kinds(out, params))
        views = struck_car_views(out, params)
        self.sights.append(sight_of(views, params.dt))
        if self.first is None:
            self.first = (out, views)

    def metrics(self, params: SimParams, *, lane_tolerance: float, lane_change_window: int) -> dict[str, Any]:
        lane, offset, heading, valid = (np.concatenate(parts) for parts in zip(*self.tracks, strict=True))
        crash = collision_rate(np.concatenate(self.collisions) > 0.5)
        lk = lane_keeping(
            lane, offset, valid, tolerance=lane_tolerance, lane_change_window=lane_change_window
        )
        jerk = lateral_jerk(heading, valid, speed=params.speed, dt=params.dt)
        sight = self.sight()
        return {
            "collision_rate": crash.value,
            "collision_rate_ci95": [crash.low, crash.high],
            "collisions_by_kind": CollisionKinds(*(int(k) for k in self.kinds))._asdict(),
            # counts only (a mixture sums them over its components' runs, as collisions_by_kind)
            "collision_sight": {"car_collisions": sight.collisions, "lost_from_view": int(sight.lost.sum())},
            # medians (m/s; None without such a collision), which do not mix: None for a mixture
            "struck_car_speed": sight.median_struck_speeds(),
            "lane_tolerance": lane_tolerance,
            "lane_keeping": lk.share_within,
            "mean_abs_lane_offset": lk.mean_abs_offset,
            "lane_changes_per_episode": lk.lane_changes_per_episode,
            "time_per_lane": (
                np.bincount(lane[valid], minlength=params.n_lanes) / max(1, int(valid.sum()))
            ).tolist(),
            "rms_lateral_jerk": jerk.rms,
            "max_lateral_jerk": jerk.maximum,
            "mean_episode_length": float(np.concatenate(self.lengths).mean()),
        }

    def sight(self) -> CollisionSight:
        return CollisionSight(*(np.concatenate(parts) for parts in zip(*self.sights, strict=True)))


def mix_metrics(records: list[dict[str, Any]], weights: list[float]) -> dict[str, Any]:
    """The probability-weighted mean of metric records (counts summed, maxima the maximum, UNMIXED None)."""
    if len(records) == 1:
        return records[0]
    out: dict[str, Any] = {}
    for key in records[0]:
        values = [r[key] for r in records]
        if key in UNMIXED:
            out[key] = None
        elif isinstance(values[0], dict):  # counts: summed over the components' runs
            out[key] = {k: sum(v[k] for v in values) for k in values[0]}
        elif key.startswith("max_") or key == "lane_tolerance":
            out[key] = max(values)
        else:
            out[key] = np.tensordot(np.asarray(weights), np.asarray(values, np.float64), axes=1).tolist()
    return out


def evaluate(
    agent: Agent | Mixture,
    params: SimParams,
    *,
    episodes: int,
    seed: int,
    gamma: float = 0.99,
    batch: int = 256,
    lane_tolerance: float = 0.5,
    lane_change_window: int = 10,
) -> Evaluation:
    """Drive `agent` on `episodes` held-out roads of `seed`, `batch` at a time (module docstring).

    agent: a Q-network (greedy), a `Policy`, or a mixture [(agent, probability), ...].
    gamma: the discount of the episodes' feature expectations (`Evaluation.mus`).
    lane_tolerance (m), lane_change_window (steps): the lane-keeping metric's (`eval.metrics`).
    """
    if episodes < 1 or batch < 1:
        raise UserError(f"evaluation episodes and batch must be >= 1, got {episodes} and {batch}")
    if not 0.0 <= gamma < 1.0:
        raise UserError(f"gamma must lie in [0, 1), got {gamma}")
    parts = mixture_components(agent)
    runs = [_Component() for _ in parts]
    for k_run, initial in seeded_road_batches(seed, episodes, params, batch=batch):
        for (component, _), run in zip(parts, runs, strict=True):
            run.add(rollout_agent(component, k_run, initial, params), params, gamma)
    probs = [p for _, p in parts]
    main = runs[int(np.argmax(probs))]
    assert main.first is not None  # episodes >= 1: at least one batch ran

    def expected(field: str) -> np.ndarray:
        return sum(p * np.concatenate(getattr(r, field)) for p, r in zip(probs, runs, strict=True))  # type: ignore[return-value]

    records = [
        r.metrics(params, lane_tolerance=lane_tolerance, lane_change_window=lane_change_window) for r in runs
    ]
    kinds = np.sum([r.kinds for r in runs], axis=0)
    return Evaluation(
        mus=expected("mus"),
        collisions=expected("collisions"),
        lengths=expected("lengths"),
        gamma=gamma,
        metrics=mix_metrics(records, probs),
        kinds=CollisionKinds(*(int(k) for k in kinds)),
        sight=main.sight() if len(runs) == 1 else None,
        first_batch=main.first[0],
        first_views=main.first[1],
        visits=tuple(
            (p, np.concatenate([b for b, _ in r.states]), np.concatenate([v for _, v in r.states]))
            for p, r in zip(probs, runs, strict=True)
        ),
    )
