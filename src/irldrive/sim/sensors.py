"""The 13 ray sensors, their 16 distance bins and the 208 binary features.

phi[n_bins * k + b] = 1 where sensor k's reading d lies in bin b = min(floor(d / bin_width), n_bins - 1);
a reading of the full range R (nothing seen) lands in the last bin. Every phi has exactly n_sensors ones.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.sim.fusion import materialize
from irldrive.sim.geometry import ray_box_distance_dir, ray_walls_distance_dir
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState
from irldrive.sim.traffic import car_y


def sensor_distances(state: SimState, params: SimParams) -> jax.Array:
    """(n_sensors,) float32 readings (m): distance from the agent's centre to the first wall or car
    outline along each sensor ray (of those it sees: `SimParams.sensor_targets`),
    params.sensor_range if none lies within range."""
    # Written per ray and per car, unrolled (both counts are small and static), so that every array
    # op has the shape of one road and XLA fuses each ray into one loop over the roads. Ray directions
    # come from the angle-addition formulas: one sine and cosine of the heading in all. The per-road
    # inputs are computed once, not inside each ray's loop (see irldrive.sim.fusion).
    ch, sh, car_ys, ego_x, ego_y, car_x, car_active = materialize(
        (
            jnp.cos(state.ego_heading),
            jnp.sin(state.ego_heading),
            car_y(state.car_lane, params),
            state.ego_x,
            state.ego_y,
            state.car_x,
            state.car_active,
        )
    )
    r = params.sensor_range
    half_l, half_w = params.car_length / 2, params.car_width / 2
    readings = []
    for k, angle in enumerate(params.sensor_angles):
        ca, sa = math.cos(angle), math.sin(angle)
        dx, dy = ch * ca - sh * sa, sh * ca + ch * sa
        target = params.sensor_target(k)  # static: a sensor blind to walls or cars skips them
        if target == "cars":
            nearest = jnp.full_like(ego_y, r)
        else:
            nearest = ray_walls_distance_dir(ego_y, dy, params.road_width, r)
        for i in range(params.max_cars if target != "walls" else 0):
            to_car = ray_box_distance_dir(ego_x, ego_y, dx, dy, car_x[i], car_ys[i], half_l, half_w, r)
            nearest = jnp.minimum(nearest, jnp.where(car_active[i], to_car, r))
        readings.append(nearest)
    return jnp.stack(readings).astype(jnp.float32)


def bin_edges(params: SimParams) -> jax.Array:
    """(n_bins - 1,) float32 inner bin edges b * bin_width, b = 1..n_bins-1 (m)."""
    return jnp.asarray([b * params.bin_width for b in range(1, params.n_bins)], dtype=jnp.float32)


def distance_bins(distances: jax.Array, params: SimParams) -> jax.Array:
    """Bin index of each reading, int32 of the same shape, in [0, n_bins).

    Counted against the edges rather than computed as floor(d / bin_width): in float32 the division
    puts a reading of exactly 3 * 2.4 m into bin 2, the comparison puts it into bin 3 as it should.
    """
    # The count of edges <= d, found cheaply: floor(d / bin_width) is within one of it, and the two
    # edges around that guess settle it exactly (the same comparisons as counting all 15 edges,
    # which cost three times as many operations in the batched step).
    edges = np.asarray([b * params.bin_width for b in range(1, params.n_bins)], np.float32)  # = bin_edges
    below = jnp.asarray([-np.inf, *edges], jnp.float32)  # below[b]: the lower edge of bin b
    above = jnp.asarray([*edges, np.inf], jnp.float32)  # above[b]: the upper edge of bin b
    guess = jnp.clip(jnp.floor(distances * (1.0 / params.bin_width)), 0, params.n_bins - 1).astype(jnp.int32)
    return (
        guess - (distances < below[guess]).astype(jnp.int32) + (distances >= above[guess]).astype(jnp.int32)
    )


def features_from_bins(bins: jax.Array, n_bins: int) -> jax.Array:
    """One-hot features (..., n_sensors * n_bins) float32 from bins (..., n_sensors), sensor-major."""
    one_hot = jax.nn.one_hot(bins, n_bins, dtype=jnp.float32)
    return one_hot.reshape(*bins.shape[:-1], bins.shape[-1] * n_bins)


def feature_index(bins: jax.Array, n_bins: int) -> jax.Array:
    """Index into phi of each sensor's active feature, (..., n_sensors) int32: n_bins * k + bin_k."""
    return jnp.arange(bins.shape[-1], dtype=jnp.int32) * n_bins + bins
