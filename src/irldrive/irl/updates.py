"""Weight updates of apprenticeship learning (Abbeel & Ng 2004), as pure NumPy functions.

All feature expectations are vectors of the same length d (208 here). Each update sees mu_E and the
feature expectations mu(0..i-1) of the policies found so far and returns the next weight vector w and
the margin t = ||w||_2 that Algorithm 1 compares with epsilon.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import minimize


class WeightUpdate(NamedTuple):
    """The next reward direction and the distance still to close."""

    w: np.ndarray
    """(d,) float64: mu_E - (the point of the policies' feature expectations nearest to it)."""
    t: float
    """||w||_2: the margin of Algorithm 1; the loop stops when t <= epsilon."""
    mu_bar: np.ndarray
    """(d,) float64: that nearest point (projection: mu_bar(i); max-margin: the hull point)."""


def projection_step(*, mu_expert: np.ndarray, mu_bar: np.ndarray, mu_new: np.ndarray) -> np.ndarray:
    """Step 2 of Algorithm 1: the orthogonal projection of mu_E onto the line through mu_bar(i-2)
    and mu(i-1), giving mu_bar(i-1).

        mu_bar' = mu_bar + [(mu_new - mu_bar)·(mu_E - mu_bar)] / ||mu_new - mu_bar||^2 (mu_new - mu_bar)

    If mu_new equals mu_bar (the new policy changed nothing), mu_bar is returned unchanged.
    """
    direction = mu_new - mu_bar
    denom = float(direction @ direction)
    if denom <= 1e-300:
        return mu_bar.copy()
    return mu_bar + (float(direction @ (mu_expert - mu_bar)) / denom) * direction


def projection_update(
    *, mu_expert: np.ndarray, mus: list[np.ndarray], mu_bar: np.ndarray | None
) -> WeightUpdate:
    """Steps 2-3 of Algorithm 1. With only mu(0) (mu_bar None) this is step 1: w(1) = mu_E - mu(0).

    `mu_bar` is the previous mu_bar(i-2) (None before the first projection); `mus[-1]` is mu(i-1).
    """
    mu_e = np.asarray(mu_expert, np.float64)
    newest = np.asarray(mus[-1], np.float64)
    bar = newest.copy() if mu_bar is None else projection_step(mu_expert=mu_e, mu_bar=mu_bar, mu_new=newest)
    w = mu_e - bar
    return WeightUpdate(w=w, t=float(np.linalg.norm(w)), mu_bar=bar)


def nearest_mixture(*, mu_expert: np.ndarray, mus: list[np.ndarray]) -> np.ndarray:
    """lambda in the probability simplex minimising ||mu_E - sum_j lambda_j mu_j||_2.

    A small convex QP (k = len(mus) unknowns) solved with SciPy's SLSQP; the answer is the mixing
    weights of Abbeel & Ng's final mixed policy and, via the nearest point, the max-margin update.
    """
    m = np.stack([np.asarray(mu, np.float64) for mu in mus])  # (k, d)
    k = m.shape[0]
    if k == 1:
        return np.ones(1)
    diff = m - np.asarray(mu_expert, np.float64)  # (k, d): rows d_j = mu_j - mu_E
    gram = diff @ diff.T
    scale = max(float(np.max(np.abs(gram))), 1e-300)
    g = gram / scale  # conditioning: the minimiser does not depend on the scale

    result = minimize(
        lambda lam: float(lam @ g @ lam),
        np.full(k, 1.0 / k),
        jac=lambda lam: 2.0 * g @ lam,
        bounds=[(0.0, 1.0)] * k,
        constraints=[
            {"type": "eq", "fun": lambda lam: float(np.sum(lam) - 1.0), "jac": lambda lam: np.ones(k)}
        ],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    lam = np.clip(result.x, 0.0, None)
    return lam / lam.sum()


def max_margin_update(*, mu_expert: np.ndarray, mus: list[np.ndarray]) -> WeightUpdate:
    """Abbeel & Ng's max-margin step: w = argmax_{||w||<=1} min_j w·(mu_E - mu_j), t its margin.

    Solved through its geometric dual: the margin equals the distance from mu_E to the convex hull of
    the mu_j, and the best direction points from the nearest hull point to mu_E. The returned w is
    that difference (its norm is t), matching the projection method's convention.
    """
    lam = nearest_mixture(mu_expert=mu_expert, mus=mus)
    hull_point = lam @ np.stack([np.asarray(mu, np.float64) for mu in mus])
    w = np.asarray(mu_expert, np.float64) - hull_point
    return WeightUpdate(w=w, t=float(np.linalg.norm(w)), mu_bar=hull_point)


def closest_policy(*, mu_expert: np.ndarray, mus: list[np.ndarray]) -> int:
    """Index of the policy whose feature expectations lie nearest to mu_E (Abbeel & Ng's 'pick the
    best one' choice, which a designer could also make by inspection)."""
    dists = [float(np.linalg.norm(np.asarray(mu_expert) - np.asarray(mu))) for mu in mus]
    return int(np.argmin(dists))


def nonnegative_reward(w: np.ndarray, n_sensors: int) -> np.ndarray:
    """(n_features,) float32: w with each sensor's n_bins weights shifted to a minimum of 0. For any phi
    with one active bin per sensor, w'·phi = w·phi - sum_k min_b w[k, b]: a constant shift."""
    blocks = np.asarray(w, np.float64).reshape(n_sensors, -1)
    return (blocks - blocks.min(axis=1, keepdims=True)).reshape(-1).astype(np.float32)


def unit_reward(w: np.ndarray) -> np.ndarray:
    """The RL step's reward weights: w scaled to ||w||_2 = 1 (the paper's constraint ||w|| <= 1); the
    optimal policy depends only on the direction of w. A zero w stays zero."""
    n = float(np.linalg.norm(w))
    return (w / n if n > 0 else w).astype(np.float32)
