"""Projection: Abbeel & Ng's projection method, the paper's Algorithm 1 (steps 2-3).

    mu_bar(0) = mu(0)
    mu_bar(i-1) = mu_bar(i-2) + [(mu(i-1) - mu_bar(i-2))·(mu_E - mu_bar(i-2))]
                                / ||mu(i-1) - mu_bar(i-2)||^2  (mu(i-1) - mu_bar(i-2))
    w(i) = mu_E - mu_bar(i-1),   t(i) = ||w(i)||_2

mu_bar(i-1) is the orthogonal projection of mu_E onto the line through mu_bar(i-2) and mu(i-1): a
point of the policies' convex hull, never further from mu_E than the one before. It is the method's
state between updates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from irldrive.irl.methods.base import HullFinalPolicy, StateEvidence, Update


def projection_step(*, mu_expert: np.ndarray, mu_bar: np.ndarray, mu_new: np.ndarray) -> np.ndarray:
    """(d,) mu_bar(i-1) from mu_bar = mu_bar(i-2) and mu_new = mu(i-1) (module docstring); mu_bar
    unchanged if mu_new equals it (the new policy changed nothing)."""
    direction = mu_new - mu_bar
    denom = float(direction @ direction)
    if denom <= 1e-300:
        return mu_bar.copy()
    return mu_bar + (float(direction @ (mu_expert - mu_bar)) / denom) * direction


def projection_update(
    *, mu_expert: np.ndarray, mus: Sequence[np.ndarray], mu_bar: np.ndarray | None
) -> Update:
    """w(i), t(i) and mu_bar(i-1) from mu(0..i-1) and mu_bar(i-2); with mu_bar None (only mu(0)) this
    is step 1: w(1) = mu_E - mu(0)."""
    mu_e = np.asarray(mu_expert, np.float64)
    newest = np.asarray(mus[-1], np.float64)
    bar = newest.copy() if mu_bar is None else projection_step(mu_expert=mu_e, mu_bar=mu_bar, mu_new=newest)
    w = mu_e - bar
    return Update(w=w, t=float(np.linalg.norm(w)), state=bar)


@dataclass(frozen=True)
class Projection(HullFinalPolicy):
    """The paper's Algorithm 1; its final policy is chosen as `choice` says (`FINAL_CHOICES`)."""

    name: ClassVar[str] = "projection"
    label: ClassVar[str] = "projection"

    def update(
        self,
        *,
        mu_expert: np.ndarray,
        mus: Sequence[np.ndarray],
        state: np.ndarray | None,
        visits: StateEvidence | None = None,
    ) -> Update:
        return projection_update(mu_expert=mu_expert, mus=mus, mu_bar=state)
