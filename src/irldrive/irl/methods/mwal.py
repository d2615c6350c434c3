"""MWAL: Syed & Schapire's multiplicative-weights apprenticeship learning (NIPS 2007).

A zero-sum game: the learner picks a (mixed) policy psi, nature picks reward weights w in the simplex
over k features, the learner's payoff is w·(mu(psi) - mu_E). Nature plays multiplicative weights, the
learner best-responds with an RL step:

    beta = 1 / (1 + sqrt(2 ln k / T));   G(i, mu) = ((1 - gamma)(mu^i - mu_E^i) + 2) / 4 in [0, 1]
    W^(1)(i) = 1
    for t = 1 .. T:  w^(t) = W^(t) / sum W^(t);  pi^(t) <- RL step on w^(t)·phi;  mu^(t) <- mu(pi^(t))
                     W^(t+1)(i) = W^(t)(i) beta^G(i, mu^(t))
    return the uniform mixture of pi^(1..T)

Our mus are (1 - gamma)-normalised already, so G(i) = (mu^i - mu_E^i + 2) / 4.

- Sign freedom by complemented features: the simplex only says "more of feature i is better", and a
  good driver wants less of some bins (an obstacle near). So the game runs over k = 2d features, phi
  and 1 - phi. With one active bin per sensor, each sensor's block of mu sums to m, the discounted
  time alive, so mu(1 - phi) = m - mu(phi) needs no new rollouts.
- Back to d weights: w+·phi + w-·(1 - phi) = (w+ - w-)·phi + sum(w-), and the constant is
  (sum(w-) / n_sensors)·phi summed over phi's n_sensors ones. The constant matters: an episode ends at
  a collision, so a positive reward per step makes survival worth something.
- The loop's mu(0) (a random network) is not a round: rounds are mus[1:], and w^(1) is uniform (a
  constant reward: survive). t = ||mu_E - mean(mus[1:])||, the uniform mixture's distance (its mu by
  linearity), for reporting and epsilon; MWAL is meant to run its T rounds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from irldrive.irl.methods.base import LinearMethod, StateEvidence, Update


def mwal_beta(*, n_features: int, n_iterations: int) -> float:
    """beta = 1 / (1 + sqrt(2 ln k / T)) for k game features (here 2d) and T rounds."""
    if n_features < 2 or n_iterations < 1:
        raise ValueError(
            f"MWAL needs k >= 2 features and T >= 1 rounds, got k={n_features}, T={n_iterations}"
        )
    return 1.0 / (1.0 + math.sqrt(2.0 * math.log(n_features) / n_iterations))


def complemented(mu: np.ndarray, *, n_sensors: int) -> np.ndarray:
    """(2d,) float64 feature expectations of (phi, 1 - phi) from mu (d,) of phi; the time alive m is
    sum(mu) / n_sensors, since every sensor has one active bin per state."""
    mu = np.asarray(mu, np.float64)
    return np.concatenate([mu, float(mu.sum()) / n_sensors - mu])


def game_weights(
    *, mu_expert: np.ndarray, rounds: Sequence[np.ndarray], n_iterations: int, n_sensors: int
) -> np.ndarray:
    """(2d,) float64 w^(t+1) in the simplex over (phi, 1 - phi) after rounds mu^(1..t), computed in
    log space (a softmax of ln(beta) sum_s G(i, mu^(s))), so no weight underflows."""
    mu_e = complemented(mu_expert, n_sensors=n_sensors)
    beta = mwal_beta(n_features=mu_e.shape[0], n_iterations=n_iterations)
    g_sum = np.zeros_like(mu_e)
    for mu in rounds:
        g_sum += (complemented(mu, n_sensors=n_sensors) - mu_e + 2.0) / 4.0
    log_w = math.log(beta) * g_sum
    w = np.exp(log_w - log_w.max())
    return w / w.sum()


def reward_weights(game_w: np.ndarray, *, n_sensors: int) -> np.ndarray:
    """(d,) float64 weights over phi of the reward w+·phi + w-·(1 - phi): w+ - w- + sum(w-) / n_sensors."""
    d = game_w.shape[0] // 2
    w_pos, w_neg = game_w[:d], game_w[d:]
    return w_pos - w_neg + float(w_neg.sum()) / n_sensors


def mwal_update(
    *, mu_expert: np.ndarray, mus: Sequence[np.ndarray], gamma: float, n_iterations: int, n_sensors: int
) -> Update:
    """The reward of the next round from mu_E and the loop's mu(0..i) (d = n_sensors * n_bins each);
    n_iterations: T, which sets beta. gamma only checks that the mus are normalised as assumed."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must lie in [0, 1), got {gamma}")
    if not mus:
        raise ValueError("mwal_update needs mu(0) at least")
    mu_e = np.asarray(mu_expert, np.float64)
    d = mu_e.shape[0]
    if d % n_sensors != 0:
        raise ValueError(f"{d} features do not split into {n_sensors} sensors")
    stacked = np.stack([np.asarray(mu, np.float64) for mu in mus])
    if stacked.shape[1] != d:
        raise ValueError(f"mu_expert has {d} features but the policies' mus have {stacked.shape[1]}")
    for name, arr in (("mu_expert", mu_e[None]), ("mus", stacked)):
        # (1 - gamma)-normalised mus lie in [0, 1]; unnormalised ones would reach 1 / (1 - gamma).
        if np.any(arr < -1e-9) or np.any(arr > 1.0 + 1e-6):
            raise ValueError(f"{name} must be (1 - gamma)-normalised feature expectations in [0, 1]")
    rounds = list(stacked[1:])
    game_w = game_weights(mu_expert=mu_e, rounds=rounds, n_iterations=n_iterations, n_sensors=n_sensors)
    mixture_mu = stacked[1:].mean(axis=0) if rounds else stacked[0]
    w = reward_weights(game_w, n_sensors=n_sensors)
    return Update(w=w, t=float(np.linalg.norm(mu_e - mixture_mu)), state=None)


def mwal_mixture(n_rounds: int) -> dict[int, float]:
    """MWAL's final policy as {iteration: probability}: the uniform mixture of rounds 1 .. n_rounds."""
    if n_rounds < 1:
        raise ValueError(f"MWAL's mixture needs at least one round, got {n_rounds}")
    return {i: 1.0 / n_rounds for i in range(1, n_rounds + 1)}


def game_value(*, mu: np.ndarray, mu_expert: np.ndarray, n_sensors: int) -> float:
    """min over the simplex of w·(mu - mu_E) over (phi, 1 - phi): how much better than the expert a
    policy with feature expectations mu is under the worst of MWAL's rewards (<= 0 unless it is at
    least as good under every one)."""
    gap = complemented(mu, n_sensors=n_sensors) - complemented(mu_expert, n_sensors=n_sensors)
    return float(gap.min())


@dataclass(frozen=True)
class MWAL(LinearMethod):
    """Syed & Schapire's MWAL over (phi, 1 - phi); its final policy is always the uniform mixture of
    its rounds (its guarantee is for that mixture), whatever `choice` says."""

    name: ClassVar[str] = "mwal"
    label: ClassVar[str] = "MWAL"

    def update(
        self,
        *,
        mu_expert: np.ndarray,
        mus: Sequence[np.ndarray],
        state: np.ndarray | None,
        visits: StateEvidence | None = None,
    ) -> Update:
        p = self.problem
        return mwal_update(
            mu_expert=mu_expert, mus=mus, gamma=p.gamma, n_iterations=p.iterations, n_sensors=p.n_sensors
        )

    def final_policy(
        self, *, mu_expert: np.ndarray, mus: Sequence[np.ndarray], choice: str
    ) -> dict[int, float]:
        return mwal_mixture(len(mus) - 1)

    def has_single_reward(self, choice: str) -> bool:
        return False
