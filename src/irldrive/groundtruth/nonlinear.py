"""Ground-truth rewards that no linear w·phi expresses, and the best linear fit of a reward.

Each is a function of the bins of the state reached, built from the simulator's sensor layout (the
sensor straight ahead and those at 90 degrees right and left). Both keep the shipped rewards' safety
terms (`catalog`): +0.3 a step while nothing is within 4.8 m straight ahead, -1 when something is,
-1 for each sensor at 15 or 30 degrees that reads under 2.4 m; what is added depends on two sensors
at once:

    right_unless_blocked   the right lane's +1 (right-side sensor under 2.4 m) holds only while the
                           road straight ahead is free beyond 19.2 m (sensor 0 in bin 8 or farther);
                           with a car nearer ahead, the centre lane earns it instead (+0.5 for each
                           side sensor reading 4.8-7.2 m): keep right, take the middle lane to pass
    centre_unboxed         keep_centre's +0.5 + 0.5 for the centre lane, and -1 while the car is
                           boxed in: something within 4.8 m on the right (a sensor at 60, 75 or 90
                           degrees right in bin 0 or 1) and on the left at once (in the centre lane:
                           a car on each side; in an outer lane: the wall and a car)

`linear_fit` is the linear methods' ceiling on such a reward: the w that best fits it by least
squares over given states (those the expert visits).
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from irldrive.rewards import LinearReward, StateReward, linear_reward, state_rewards
from irldrive.sim.params import SimParams

NEAR = 2
"""Bins nearer than 4.8 m (2 bins of 2.4 m) ahead: about to run into something."""
FREE_AHEAD_BIN = 8
"""The first bin of "free road ahead" for right_unless_blocked (19.2 m and farther)."""


def _sensor(params: SimParams, angle: float) -> int:
    angles = np.asarray(params.sensor_angles_deg)
    k = int(np.argmin(np.abs(angles - angle)))
    if abs(angles[k] - angle) > 1e-6:
        raise ValueError(f"this reward needs a sensor at {angle:g} degrees; the layout has {angles.tolist()}")
    return k


def safety_weights(params: SimParams) -> np.ndarray:
    """(n_features,) float32: the safety terms every shipped ground truth shares (module docstring)."""
    w = np.zeros((params.n_sensors, params.n_bins), np.float32)
    ahead = _sensor(params, 0.0)
    w[ahead, :NEAR], w[ahead, NEAR:] = -1.0, 0.3
    for angle in (-15.0, -30.0, 15.0, 30.0):
        w[_sensor(params, angle), 0] = -1.0
    return w.reshape(-1)


class RightUnlessBlocked(StateReward):
    """`right_unless_blocked` (module docstring)."""

    safety: jax.Array
    """(n_features,) float32: the shared safety terms."""
    ahead: int = eqx.field(static=True)
    right: int = eqx.field(static=True)
    left: int = eqx.field(static=True)
    centre_bin: int = eqx.field(static=True)
    """The side sensors' bin at the centre lane's centre (4.8-7.2 m on the default road)."""
    n_bins: int = eqx.field(static=True)

    def __call__(self, bins: jax.Array) -> jax.Array:
        b = bins.astype(jnp.int32)
        free = b[..., self.ahead] >= FREE_AHEAD_BIN
        right_lane = (b[..., self.right] == 0).astype(jnp.float32)
        centre = 0.5 * (b[..., self.right] == self.centre_bin) + 0.5 * (b[..., self.left] == self.centre_bin)
        return linear_reward(self.safety, b, self.n_bins) + jnp.where(free, right_lane, centre)


class CentreUnboxed(StateReward):
    """`centre_unboxed` (module docstring)."""

    base: jax.Array
    """(n_features,) float32: the safety terms and the centre lane's bonus (keep_centre)."""
    right_side: tuple[int, ...] = eqx.field(static=True)
    left_side: tuple[int, ...] = eqx.field(static=True)
    n_bins: int = eqx.field(static=True)

    def __call__(self, bins: jax.Array) -> jax.Array:
        b = bins.astype(jnp.int32)
        near_right = jnp.any(b[..., list(self.right_side)] < NEAR, axis=-1)
        near_left = jnp.any(b[..., list(self.left_side)] < NEAR, axis=-1)
        return linear_reward(self.base, b, self.n_bins) - (near_right & near_left).astype(jnp.float32)


def _centre_bin(params: SimParams) -> int:
    return int((params.road_width / 2.0) // params.bin_width)


def right_unless_blocked(params: SimParams) -> RightUnlessBlocked:
    return RightUnlessBlocked(
        safety=jnp.asarray(safety_weights(params)),
        ahead=_sensor(params, 0.0),
        right=_sensor(params, -90.0),
        left=_sensor(params, 90.0),
        centre_bin=_centre_bin(params),
        n_bins=params.n_bins,
    )


def centre_unboxed(params: SimParams) -> CentreUnboxed:
    w = safety_weights(params).reshape(params.n_sensors, params.n_bins)
    for angle in (-90.0, 90.0):
        w[_sensor(params, angle), _centre_bin(params)] += 0.5
    return CentreUnboxed(
        base=jnp.asarray(w.reshape(-1)),
        right_side=tuple(_sensor(params, a) for a in (-60.0, -75.0, -90.0)),
        left_side=tuple(_sensor(params, a) for a in (60.0, 75.0, 90.0)),
        n_bins=params.n_bins,
    )


NONLINEAR: dict[str, Callable[[SimParams], StateReward]] = {
    "centre_unboxed": centre_unboxed,
    "right_unless_blocked": right_unless_blocked,
}
"""The shipped nonlinear ground truths by name."""


def linear_fit(reward: StateReward, bins: np.ndarray, n_bins: int) -> LinearReward:
    """The linear reward w·phi nearest `reward` in least squares over N states, (N, n_sensors) bins:
    the minimum-norm solution of min_w sum_s (w·phi(s) - r(s))^2 (phi is rank-deficient: every
    sensor's one-hot block sums to 1)."""
    b = np.asarray(bins, np.int64)
    n, n_sensors = b.shape
    phi = np.zeros((n, n_sensors * n_bins), np.float64)
    phi[np.repeat(np.arange(n), n_sensors), (np.arange(n_sensors) * n_bins + b).ravel()] = 1.0
    w, *_ = np.linalg.lstsq(phi, state_rewards(reward, b), rcond=None)
    return LinearReward(weights=jnp.asarray(w, jnp.float32), n_bins=n_bins)
