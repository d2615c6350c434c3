"""The discounted state distribution of a set of episodes, as weighted states (`Visits`).

mu is the expectation of phi under this distribution (`irldrive.data.feature_expectations`): state
s_t of one of E episodes weighs (1 - gamma) gamma^t / E, so sum_s weight(s) phi(s) = mu. A method that
learns a reward from states rather than from mu (`irl.methods.adversarial`) reads these.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:  # the IRL core reads Visits without loading JAX
    from irldrive.data.trajectories import Trajectories
    from irldrive.sim.rollout import EpisodeBatch


class Visits(NamedTuple):
    """N weighted states."""

    bins: np.ndarray
    """(N, n_sensors) unsigned ints: each state's bins."""
    weights: np.ndarray
    """(N,) float64 >= 0: (1 - gamma) gamma^t / E for s_t of one of E episodes."""


def _small(bins: np.ndarray) -> np.ndarray:
    return bins.astype(np.min_scalar_type(max(int(bins.max(initial=0)), 0)))


def visits_from_batch(batch: EpisodeBatch, *, gamma: float) -> Visits:
    """The valid states of rollouts (bins (E, T+1, n_sensors), valid (E, T+1)), weighted."""
    bins, valid = np.asarray(batch.bins), np.asarray(batch.valid)
    n_episodes, t1 = valid.shape
    weight = np.broadcast_to((1.0 - gamma) * gamma ** np.arange(t1, dtype=np.float64), valid.shape)
    return Visits(bins=_small(bins[valid]), weights=weight[valid] / n_episodes)


def visits_from_trajectories(trajectories: Trajectories, *, gamma: float) -> Visits:
    """The recorded states of demonstrations, weighted."""
    steps = trajectories.step_index.astype(np.float64)
    weight = (1.0 - gamma) * np.power(float(gamma), steps) / trajectories.n_episodes
    return Visits(bins=_small(np.asarray(trajectories.bins)), weights=weight)
