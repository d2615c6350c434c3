"""Rewards of a state, r(s') from its sensor bins: the interface every learner and benchmark takes
(`StateReward`), linear rewards w·phi over the 208 binary features (`LinearReward`), the hand-made
default and reward files.

Any reward is an equinox module with array leaves only (`StateReward`), so it is an *argument* of
the compiled DQN chunk: one compilation serves every reward of one kind (every linear w, every
reward network of one shape). A weight array given where a reward is expected is the linear reward
w·phi (`as_reward`). A learned reward network (`irldrive.reward_net`) and the nonlinear ground
truths (`irldrive.groundtruth.nonlinear`) are other kinds.

A reward file is either a `.npy` of n_features weights, or a TOML file naming weights per sensor and
bin (sensors and bins not named weigh 0):

    name = "keep right"
    description = "..."
    [weights]
    sensor_0 = [0.0, 0.1, ...]          # all n_bins weights of sensor 0, nearest bin first
    sensor_6 = { 0 = 1.0, 1 = -0.5 }    # or a table bin -> weight
"""

from __future__ import annotations

import abc
import hashlib
import math
from collections.abc import Callable
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from irldrive.config import read_toml
from irldrive.errors import UserError
from irldrive.sim.params import SimParams
from irldrive.sim.sensors import feature_index


def linear_reward(weights: jax.Array, bins: jax.Array, n_bins: int) -> jax.Array:
    """w·phi(s) from the bins, without the one-hot features: (n_features,) weights,
    (..., n_sensors) bins -> (...) float32."""
    return jnp.take(weights, feature_index(bins.astype(jnp.int32), n_bins)).sum(axis=-1)


class StateReward(eqx.Module):
    """A reward of the state reached, r(s'), from its bins: (..., n_sensors) int -> (...) float32.

    Subclasses hold arrays as leaves and everything else as static fields, so that a reward passes
    through `jax.jit` as an argument."""

    n_bins: eqx.AbstractVar[int]

    @abc.abstractmethod
    def __call__(self, bins: jax.Array) -> jax.Array:
        """(..., n_sensors) int bins -> (...) float32 rewards."""

    @property
    def is_linear(self) -> bool:
        """Whether the reward is w·phi (`LinearReward`)."""
        return False


class LinearReward(StateReward):
    """r(s') = w·phi(s'), the paper's reward."""

    weights: jax.Array
    """(n_features,) float32 w."""
    n_bins: int = eqx.field(static=True)

    def __call__(self, bins: jax.Array) -> jax.Array:
        return linear_reward(self.weights, bins, self.n_bins)

    @property
    def is_linear(self) -> bool:
        return True


def as_reward(reward: StateReward | np.ndarray | jax.Array, params: SimParams, *, source: str) -> StateReward:
    """A reward as a `StateReward`: a weight array becomes the linear reward (validated by
    `check_weights`, UserError naming `source`), a StateReward is returned as it is."""
    if isinstance(reward, StateReward):
        return reward
    w = check_weights(np.asarray(reward), params, source=source)
    return LinearReward(weights=jnp.asarray(w), n_bins=params.n_bins)


def reward_vector(reward: StateReward) -> np.ndarray:
    """Every array leaf of a reward, raveled and concatenated: (k,) float32 (a linear reward: w).
    What a checkpoint stores to refuse resuming on another reward."""
    leaves = [np.asarray(x, np.float32).ravel() for x in jax.tree.leaves(reward)]
    return np.concatenate(leaves) if leaves else np.zeros(0, np.float32)


def reward_fingerprint(reward: StateReward) -> str:
    """16 hex digits identifying a reward: the SHA-256 of its kind, its static fields and its leaves."""
    structure = str(jax.tree.structure(reward))
    digest = hashlib.sha256(structure.encode())
    digest.update(np.ascontiguousarray(reward_vector(reward), dtype="<f4").tobytes())
    return digest.hexdigest()[:16]


def state_rewards(reward: StateReward, bins: np.ndarray) -> np.ndarray:
    """r(s) of N states: (N, n_sensors) bins -> (N,) float64."""
    return np.asarray(_call_reward(reward, jnp.asarray(np.asarray(bins), jnp.int32)), np.float64)


@jax.jit
def _call_reward(reward: StateReward, bins: jax.Array) -> jax.Array:
    return reward(bins)


NEAR_AHEAD = 7.2
"""Obstacles nearer than this (m) ahead, or on the sensors 15 degrees off ahead, cost the most."""

CENTRING = 0.2
"""What a lane centre earns through the sensors 15 degrees off ahead (split between those of them
that read a wall from it): the bins they read from a lane centre at heading 0 are about 0.6 m of
lateral offset wide, the only centring the features can see."""


def handmade_weights(params: SimParams) -> np.ndarray:
    """A hand-made reward that drives safely: stay in a lane, keep away from cars and walls.

    - ahead (sensor 0): the farther the free road, the better (0 at bin 0 rising to 1 at the last bin),
      and the bins wholly nearer than NEAR_AHEAD (7.2 m: the three nearest) cost -1;
    - the sensors 15 degrees off ahead: the bins wholly nearer than NEAR_AHEAD cost -1 too (from a
      lane centre they read an outer lane's wall at 7.7 m, so these charge drifting or heading towards
      a wall, and, turning into the next lane, a car close ahead in it);
    - the other sensors within 45 degrees of ahead: an obstacle in the nearest bin (under 2.4 m) costs -1
      (the steeper ones read the wall under 2.4 m from a lane centre, so they carry no such penalty:
      it would push the car off the outer lanes);
    - the side sensors (90 degrees): readings in the bins of a lane centre's distances to the walls
      (2, 6, 10 m with the default road) earn +0.3, the bins of lane boundaries cost -0.3;
    - centring: the bin each 15-degree sensor reads from a lane centre at heading 0, where it reads a
      wall within range, earns CENTRING divided by the number of such sensors of that lane centre
      (the outer lanes read one wall, the middle lane both), so that every lane centre earns the same.
    Every lane centre of an empty road earns the same. Returns (n_features,) float32 with unit L2 norm.

    The terms and their measured effect on the DQN: docs/dqn.md.
    """
    w = np.zeros((params.n_sensors, params.n_bins), np.float64)
    angles = np.asarray(params.sensor_angles_deg)
    ahead = int(np.argmin(np.abs(angles)))
    n_near = max(1, int(NEAR_AHEAD // params.bin_width))  # bins wholly nearer than NEAR_AHEAD

    def bin_of(d: float) -> int:
        return min(int(d // params.bin_width), params.n_bins - 1)

    w[ahead] = np.linspace(0.0, 1.0, params.n_bins)
    w[ahead, :n_near] = -1.0
    centres = [params.lane_centre(lane) for lane in range(params.n_lanes)]
    for k, a in enumerate(angles):
        if k == ahead:
            continue
        if abs(abs(a) - 90.0) < 1e-6:
            bounds = [lane * params.lane_width for lane in range(1, params.n_lanes)]
            for d in centres:
                w[k, bin_of(d)] += 0.3
            for d in bounds:
                w[k, bin_of(d)] -= 0.3
            continue
        if abs(abs(a) - 15.0) < 1e-6:
            w[k, :n_near] = -1.0
        elif abs(a) <= 45.0:
            w[k, 0] = -1.0
    _add_centring(w, angles, params, bin_of)
    flat = w.reshape(-1)
    return (flat / np.linalg.norm(flat)).astype(np.float32)


def _add_centring(
    w: np.ndarray, angles: np.ndarray, params: SimParams, bin_of: Callable[[float], int]
) -> None:
    """Add the centring bonus of `handmade_weights` to w (n_sensors, n_bins), in place."""
    range_ = params.sensor_range
    for lane in range(params.n_lanes):
        y = params.lane_centre(lane)
        reads: list[tuple[int, int]] = []  # (sensor, bin) of the 15-degree rays that meet a wall
        for k, a in enumerate(angles):
            if abs(abs(a) - 15.0) > 1e-6:
                continue
            to_wall = y if a < 0 else params.road_width - y  # negative angles look right, at y = 0
            reading = to_wall / math.sin(math.radians(abs(a)))
            if reading < range_:
                reads.append((k, bin_of(reading)))
        for k, b in reads:
            w[k, b] += CENTRING / len(reads)


def check_weights(w: np.ndarray, params: SimParams, *, source: str) -> np.ndarray:
    """Validate a weight vector: shape (n_features,), finite. Returns it as float32."""
    arr = np.asarray(w)
    if arr.ndim != 1 or arr.shape[0] != params.n_features:
        raise UserError(
            f"{source}: expected {params.n_features} weights ({params.n_sensors} sensors x "
            f"{params.n_bins} bins), got shape {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise UserError(f"{source}: expected real numbers, got dtype {arr.dtype}")
    if not np.all(np.isfinite(arr)):
        raise UserError(f"{source}: weights contain NaN or infinity")
    return arr.astype(np.float32)


def load_weights(path: Path | str, params: SimParams) -> np.ndarray:
    """Read a reward file (`.npy` or `.toml`, see the module docstring); (n_features,) float32."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such reward file")
    if path.suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise UserError(f"{path}: not a valid .npy file ({e})") from None
        return check_weights(arr, params, source=str(path))
    if path.suffix == ".toml":
        return check_weights(_weights_from_toml(path, params), params, source=str(path))
    raise UserError(f"{path}: expected a .npy or .toml reward file")


def _weights_from_toml(path: Path, params: SimParams) -> np.ndarray:
    data = read_toml(path)
    unknown = sorted(set(data) - {"name", "description", "weights"})
    if unknown:
        raise UserError(f"{path}: unknown key {unknown[0]!r} (known: name, description, weights)")
    table = data.get("weights")
    if not isinstance(table, dict):
        raise UserError(f"{path}: expected a [weights] table")
    w = np.zeros((params.n_sensors, params.n_bins), np.float64)
    for key, value in table.items():
        if not key.startswith("sensor_") or not key[7:].isdigit() or int(key[7:]) >= params.n_sensors:
            raise UserError(f"{path}: [weights].{key}: expected sensor_K with K in 0..{params.n_sensors - 1}")
        k = int(key[7:])
        if isinstance(value, list):
            if len(value) != params.n_bins or not all(_is_number(v) for v in value):
                raise UserError(f"{path}: [weights].{key}: expected a list of {params.n_bins} numbers")
            w[k] = value
        elif isinstance(value, dict):
            for b, v in value.items():
                if not b.isdigit() or int(b) >= params.n_bins or not _is_number(v):
                    raise UserError(
                        f"{path}: [weights].{key}.{b}: expected bin 0..{params.n_bins - 1} = a number"
                    )
                w[k, int(b)] = v
        else:
            raise UserError(f"{path}: [weights].{key}: expected a list of {params.n_bins} numbers or a table")
    return w.reshape(-1)


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def save_reward(folder: Path | str, reward: StateReward) -> Path:
    """Write a reward into `folder` as its one reward file (`irldrive.runfiles.reward_file`): a linear
    reward's weights.npy, a reward network's reward_net.npz; returns the path. Other kinds (the
    nonlinear ground truths) are named, not saved: TypeError."""
    from irldrive.io import atomic_save_npy
    from irldrive.reward_net import RewardNet, save_reward_net
    from irldrive.runfiles import REWARD_NET_FILE, WEIGHTS_FILE

    folder = Path(folder)
    if isinstance(reward, LinearReward):
        path = folder / WEIGHTS_FILE
        atomic_save_npy(path, np.asarray(reward.weights, np.float32))
    elif isinstance(reward, RewardNet):
        path = folder / REWARD_NET_FILE
        save_reward_net(path, reward)
    else:
        raise TypeError(f"a {type(reward).__name__} has no file format")
    return path


def load_reward(path: Path | str, params: SimParams) -> StateReward:
    """The reward in a file: weights (.npy or .toml) as a LinearReward, a reward network (.npz) as a
    RewardNet (`irldrive.reward_net`); UserError naming the file otherwise."""
    path = Path(path)
    if path.suffix == ".npz":
        from irldrive.reward_net import load_reward_net

        net = load_reward_net(path, n_features=params.n_features)
        if net.n_bins != params.n_bins:
            raise UserError(f"{path}: a reward of {net.n_bins} bins per sensor, expected {params.n_bins}")
        return net
    return LinearReward(weights=jnp.asarray(load_weights(path, params)), n_bins=params.n_bins)
