"""Discounted feature expectations mu, from a `Trajectories` (numpy) or from batched rollouts (JAX).

Definition and normalisation. For an episode visiting the states s_0, s_1, ..., s_T (T = its length;
s_T is the terminal state where it ended in a collision, or the last state at the time limit)

    mu = (1 - gamma) * E[ sum_{t=0}^{T} gamma^t phi(s_t) ]

estimated by the mean over episodes, with its standard error (the standard deviation over episodes
with ddof = 1, over sqrt(E); NaN for a single episode). Multiplying by (1 - gamma) makes mu a
(truncated) distribution per sensor: each sensor has exactly one active bin per state, so its
n_bins entries sum to (1 - gamma^(T+1)) <= 1, averaged over episodes. |mu_E - mu_A| is then
comparable with the paper's Table 1 (entries up to about 0.2); without the factor it would be
1 / (1 - gamma) = 100 times larger at gamma = 0.99.

Consistency with the DQN. The learner is rewarded r_t = w·phi(s_{t+1}) for the transition from s_t,
so its discounted return is sum_{t=0}^{T-1} gamma^t w·phi(s_{t+1})
= (1 / gamma) * w·(sum_{t=0}^{T} gamma^t phi(s_t) - phi(s_0)) = w·mu / (gamma (1 - gamma)) - w·phi(s_0) / gamma.
phi(s_0) depends on the initial road only, not on the policy, so maximising the DQN's return maximises
w·mu: the two agree up to that constant and a positive factor (and the DQN bootstraps past the time
limit, where mu stops).
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.data.trajectories import Trajectories
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch
from irldrive.sim.sensors import feature_index

DEFAULT_N_BINS = SimParams().n_bins


class FeatureExpectations(NamedTuple):
    """mu and its standard error over episodes, both (n_features,)."""

    mu: np.ndarray
    """(n_features,) float64 (1 - gamma)-normalised discounted feature expectations."""
    stderr: np.ndarray
    """(n_features,) float64 standard error of mu over episodes (NaN for one episode)."""


def _check_gamma(gamma: float) -> None:
    if isinstance(gamma, bool) or not isinstance(gamma, int | float) or not (0.0 <= gamma < 1.0):
        raise ValueError(f"gamma must be a number in [0, 1), got {gamma!r}")


def episode_feature_sums(trajectories: Trajectories, *, gamma: float) -> np.ndarray:
    """(E, n_features) float64: (1 - gamma) * sum_t gamma^t phi(s_t) of each episode."""
    _check_gamma(gamma)
    p = trajectories.params
    n_feat, n_sensors = p.n_features, p.n_sensors
    steps = trajectories.step_index.astype(np.float64)
    weight = (1.0 - gamma) * np.power(float(gamma), steps)
    index = np.arange(n_sensors) * p.n_bins + trajectories.bins.astype(np.int64)  # (N, n_sensors)
    flat = trajectories.episode_index[:, None] * n_feat + index
    sums = np.bincount(
        flat.ravel(),
        weights=np.repeat(weight, n_sensors),
        minlength=trajectories.n_episodes * n_feat,
    )
    return sums.reshape(trajectories.n_episodes, n_feat)


def feature_expectations(trajectories: Trajectories, *, gamma: float) -> FeatureExpectations:
    """mu and its standard error from recorded episodes (module docstring for the definition)."""
    per_episode = episode_feature_sums(trajectories, gamma=gamma)
    return FeatureExpectations(*_mean_and_stderr(per_episode))


def _mean_and_stderr(per_episode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = per_episode.shape[0]
    mu = per_episode.mean(axis=0)
    if n < 2:
        return mu, np.full_like(mu, np.nan)
    return mu, per_episode.std(axis=0, ddof=1) / math.sqrt(n)


@partial(jax.jit, static_argnames=("n_bins",))
def batch_episode_feature_sums(batch: EpisodeBatch, gamma: jax.Array | float, *, n_bins: int) -> jax.Array:
    """(E, n_sensors * n_bins) float32: (1 - gamma) * sum_t gamma^t phi(s_t) of each rollout, over
    its valid states (s_0 .. s_length). Jitted; gamma may be traced."""
    _, t1, n_sensors = batch.bins.shape
    gamma = jnp.asarray(gamma, jnp.float32)
    steps = jnp.arange(t1, dtype=jnp.float32)
    weight = jnp.broadcast_to((1.0 - gamma) * gamma**steps, batch.valid.shape)  # (E, T+1)
    weight = jnp.where(batch.valid, weight, 0.0)
    index = feature_index(batch.bins, n_bins)  # (E, T+1, n_sensors)
    # A scatter-add per episode: no (E, T+1, n_features) one-hot array in memory.
    per_state = jnp.broadcast_to(weight[:, :, None], index.shape)

    def one(idx: jax.Array, w: jax.Array) -> jax.Array:
        return jnp.zeros(n_sensors * n_bins, jnp.float32).at[idx.reshape(-1)].add(w.reshape(-1))

    return jax.vmap(one)(index, per_state)


def feature_expectations_from_batch(
    batch: EpisodeBatch, *, gamma: float | jax.Array, n_bins: int = DEFAULT_N_BINS
) -> tuple[jax.Array, jax.Array]:
    """(mu, stderr), both (n_features,) float32 JAX arrays, from `rollout_episodes` output, without
    leaving JAX. Pass `n_bins=params.n_bins` when the simulator does not use the default 16 bins.
    gamma in [0, 1) (checked when it is a Python number)."""
    if isinstance(gamma, int | float):
        _check_gamma(gamma)
    if batch.bins.ndim != 3:
        raise ValueError(f"batch.bins must be (E, T+1, n_sensors), got shape {batch.bins.shape}")
    per_episode = batch_episode_feature_sums(batch, gamma, n_bins=n_bins)
    n = per_episode.shape[0]
    mu = jnp.mean(per_episode, axis=0)
    if n < 2:
        return mu, jnp.full_like(mu, jnp.nan)
    return mu, jnp.std(per_episode, axis=0, ddof=1) / math.sqrt(n)
