"""EPIC: how far apart two rewards are, whatever any policy does with them (Gleave et al. 2021,
"Quantifying differences in reward functions").

EPIC canonicalises each reward, removing potential shaping, then takes the Pearson distance of the
canonical rewards over a coverage distribution D of transitions. For a state-only reward r(s') with
S, S' drawn from the same state distribution D_S, the canonical reward is

    C(r)(s') = r(s') + E[gamma r(S')] - E[r(S')] - gamma E[r(S')] = r(s') - E_{D_S}[r],

so EPIC(r_a, r_b) = sqrt((1 - rho) / 2), rho the Pearson correlation of r_a and r_b over states drawn
from D_S. It lies in [0, 1]: 0 for rewards equal up to a positive scale and a constant (the same
optimal policies in every world), 1/sqrt(2) for uncorrelated ones, 1 for a negated reward.

Constant rewards. A constant reward's canonical reward is 0 (every policy is optimal under it). Two
of them are equivalent: distance 0. A constant reward against a non-constant one has covariance 0 and
no correlation; we take rho = 0 there (distance 1/sqrt(2)): they share nothing.

The coverage states here are the valid states of rollouts (`coverage_states`): in the benchmarks the
expert's, the random policy's and the learned policy's on the held-out roads, pooled.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from irldrive.rewards import LinearReward, StateReward
from irldrive.rewards import state_rewards as reward_values
from irldrive.sim.rollout import EpisodeBatch

CONSTANT_TOLERANCE = 1e-9
"""A reward whose deviations from its mean are below this share of its size counts as constant."""


def epic_distance(rewards_a: np.ndarray, rewards_b: np.ndarray) -> float:
    """EPIC distance in [0, 1] of two state-only rewards given on the same N coverage states:
    (N,) and (N,) -> sqrt((1 - rho) / 2) (module docstring; constant rewards there too).
    ValueError unless both are finite (N,) arrays with N >= 2."""
    a, b = (np.asarray(r, np.float64) for r in (rewards_a, rewards_b))
    if a.ndim != 1 or a.shape != b.shape or a.size < 2:
        raise ValueError(
            f"expected two rewards on the same N >= 2 states, got shapes {a.shape} and {b.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("rewards must be finite")
    # exactly rounded sums (math.fsum): the same distance whatever the arrays' alignment in memory
    da, db = a - math.fsum(a) / a.size, b - math.fsum(b) / b.size  # the canonical rewards
    na, nb = (math.sqrt(math.fsum(d * d)) for d in (da, db))
    const_a, const_b = (n <= CONSTANT_TOLERANCE * float(np.linalg.norm(r)) for n, r in ((na, a), (nb, b)))
    if const_a and const_b:
        return 0.0
    if const_a or const_b:
        return 1.0 / math.sqrt(2.0)
    rho = float(np.clip(math.fsum(da * db) / (na * nb), -1.0, 1.0))
    return math.sqrt((1.0 - rho) / 2.0)


def state_rewards(weights: np.ndarray, bins: np.ndarray, n_bins: int) -> np.ndarray:
    """w·phi(s) of each state from its bins: (n_features,) weights, (N, n_sensors) bins -> (N,)
    float64 (`irldrive.rewards.linear_reward`)."""
    w = jnp.asarray(np.asarray(weights, np.float32))
    b = np.asarray(bins)
    if b.ndim != 2 or w.shape != (b.shape[1] * n_bins,):
        raise ValueError(
            f"expected (n_sensors * n_bins,) weights and (N, n_sensors) bins, got {w.shape} and {b.shape} "
            f"with n_bins = {n_bins}"
        )
    return reward_values(LinearReward(weights=w, n_bins=n_bins), b)


def reward_epic(reward_a: StateReward, reward_b: StateReward, bins: np.ndarray) -> float:
    """EPIC distance of two state-only rewards (any kind: linear, a network, a nonlinear ground
    truth) over the coverage states (N, n_sensors) bins (`coverage_states`)."""
    return epic_distance(reward_values(reward_a, bins), reward_values(reward_b, bins))


def linear_epic(weights_a: np.ndarray, weights_b: np.ndarray, bins: np.ndarray, n_bins: int) -> float:
    """EPIC distance of two linear rewards w_a·phi and w_b·phi (each (n_features,)) over the coverage
    states (N, n_sensors) bins (`coverage_states`)."""
    return epic_distance(state_rewards(weights_a, bins, n_bins), state_rewards(weights_b, bins, n_bins))


def coverage_states(batches: Sequence[EpisodeBatch]) -> np.ndarray:
    """The bins of every valid state of every episode of the batches, pooled: each batch's (E, T+1,
    n_sensors) bins masked by its (E, T+1) valid -> (N, n_sensors) int32, batch after batch (the
    initial states s_0 included). ValueError for no batches or batches of different sensors."""
    if not batches:
        raise ValueError("coverage_states needs at least one batch of episodes")
    parts = [np.asarray(b.bins)[np.asarray(b.valid)] for b in batches]
    if len({p.shape[1] for p in parts}) != 1:
        raise ValueError(f"batches of different sensors: {sorted({p.shape[1] for p in parts})}")
    return np.concatenate(parts).astype(np.int32)
