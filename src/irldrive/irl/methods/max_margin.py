"""Max-margin: Abbeel & Ng's quadratic programme,

    w = argmax_{||w||_2 <= 1} min_j w·(mu_E - mu_j),   t = that margin,

solved through its geometric dual: the margin is the distance from mu_E to the convex hull of the
mu_j, and the best direction points from the nearest hull point to mu_E. The returned w is that
difference (its norm is t), the projection method's convention. No state: each update solves the
programme over all the mus again.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from irldrive.irl.methods.base import HullFinalPolicy, StateEvidence, Update, nearest_mixture


def max_margin_update(*, mu_expert: np.ndarray, mus: Sequence[np.ndarray]) -> Update:
    """w = mu_E - (the hull point of mu(0..i) nearest mu_E), t = ||w||."""
    lam = nearest_mixture(mu_expert=mu_expert, mus=mus)
    hull_point = lam @ np.stack([np.asarray(mu, np.float64) for mu in mus])
    w = np.asarray(mu_expert, np.float64) - hull_point
    return Update(w=w, t=float(np.linalg.norm(w)), state=None)


@dataclass(frozen=True)
class MaxMargin(HullFinalPolicy):
    """Abbeel & Ng's max-margin method; its final policy is chosen as `choice` says (`FINAL_CHOICES`)."""

    name: ClassVar[str] = "max_margin"
    label: ClassVar[str] = "max-margin"

    def update(
        self,
        *,
        mu_expert: np.ndarray,
        mus: Sequence[np.ndarray],
        state: np.ndarray | None,
        visits: StateEvidence | None = None,
    ) -> Update:
        return max_margin_update(mu_expert=mu_expert, mus=mus)
