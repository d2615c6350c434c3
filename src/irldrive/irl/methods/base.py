"""The interface every IRL method implements, and the final-policy rules of the hull methods.

A method turns mu_E and the feature expectations mu(0..i) of the policies found so far (and, if it
`uses_states`, the states they visited) into the parameters w of the next RL step's reward, says
what reward those parameters are (`reward`), and which policy the loop returns at the end. Every mu is a
(d,) float64 vector of (1 - gamma)-normalised discounted feature expectations (d = 208 here); mus[0]
is the loop's initial (random) policy's, which no final policy includes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, NamedTuple, Protocol

import numpy as np
from scipy.optimize import minimize

from irldrive.data.visits import Visits

if TYPE_CHECKING:  # the methods load without JAX; a reward is made only when an RL step asks
    from irldrive.rewards import StateReward


def unit_reward(w: np.ndarray) -> np.ndarray:
    """(d,) float32 w scaled to ||w||_2 = 1 (the paper's constraint ||w|| <= 1): the optimal policy
    depends only on the direction of w. A zero w stays zero."""
    n = float(np.linalg.norm(w))
    return (w / n if n > 0 else w).astype(np.float32)


FINAL_CHOICES = ("last", "closest", "mixture")
"""How a hull method picks its final policy (`irl.final_policy`): the last one (the paper), the one
whose mu is nearest mu_E, or the nearest convex combination of them all (Abbeel & Ng)."""


@dataclass(frozen=True)
class IRLProblem:
    """What a method may need to know of the loop it runs in (the defaults are the paper's)."""

    iterations: int = 6
    """T: the RL steps the loop runs at most (MWAL sets its step size from it)."""
    gamma: float = 0.99
    """The discount of every mu."""
    n_sensors: int = 13
    """phi is n_sensors one-hot blocks of equal length (MWAL complements them)."""
    n_bins: int = 16
    """The length of each block."""
    seed: int = 0
    """The seed of a method's own randomness (the loop's irl.seed)."""


class StateEvidence(NamedTuple):
    """The states behind the mus, for a method that `uses_states`."""

    expert: Visits
    """The demonstrations' states."""
    policies: Sequence[Visits]
    """pi(0..i)'s states (the mu rollouts'), in the order of mus."""


class Update(NamedTuple):
    """A method's answer after each mu: the next reward and the distance still to close."""

    w: np.ndarray
    """(k,) float64 parameters of the next RL step's reward (`IRLMethod.reward`): for a linear
    method the weights (d,), unscaled (the RL step sees w / ||w||)."""
    t: float
    """The margin the loop compares with epsilon (for the hull methods ||w||)."""
    state: np.ndarray | None
    """What the method's next update needs besides the mus (projection: mu_bar), or None."""


class IRLMethod(Protocol):
    """One IRL method. Implement these four members in a module of `irldrive.irl.methods` as a frozen
    dataclass whose one field is an `IRLProblem`, and add it to the registry there."""

    name: ClassVar[str]
    """Its key in the registry (`irl.method`)."""
    label: ClassVar[str]
    """A short name for tables and figures."""
    uses_states: ClassVar[bool]
    """Whether `update` needs `visits` (the states behind the mus)."""

    def update(
        self,
        *,
        mu_expert: np.ndarray,
        mus: Sequence[np.ndarray],
        state: np.ndarray | None,
        visits: StateEvidence | None = None,
    ) -> Update:
        """The next w and t from mu_E and mu(0..i); state: the previous Update's (None at first)."""
        ...

    def reward(self, w: np.ndarray) -> StateReward:
        """The reward an RL step trains on, from an Update's w (a linear method: w / ||w|| · phi)."""
        ...

    def final_policy(
        self, *, mu_expert: np.ndarray, mus: Sequence[np.ndarray], choice: str
    ) -> dict[int, float]:
        """The loop's final policy as {iteration: probability}, iterations 1 .. len(mus) - 1."""
        ...

    def has_single_reward(self, choice: str) -> bool:
        """Whether `final_policy(choice)` is one iteration's policy, so that a final agent can be
        retrained on that iteration's reward (a mixture has no single reward)."""
        ...


def nearest_mixture(*, mu_expert: np.ndarray, mus: Sequence[np.ndarray]) -> np.ndarray:
    """(k,) lambda in the probability simplex minimising ||mu_E - sum_j lambda_j mu_j||_2.

    A small convex QP (k = len(mus) unknowns) solved with SciPy's SLSQP: the mixing weights of Abbeel
    & Ng's mixed policy and, through the nearest point, the max-margin update."""
    m = np.stack([np.asarray(mu, np.float64) for mu in mus])  # (k, d)
    k = m.shape[0]
    if k == 1:
        return np.ones(1)
    diff = m - np.asarray(mu_expert, np.float64)  # (k, d): rows d_j = mu_j - mu_E
    gram = diff @ diff.T
    g = gram / max(float(np.max(np.abs(gram))), 1e-300)  # conditioning: the minimiser is scale-free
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


def closest_policy(*, mu_expert: np.ndarray, mus: Sequence[np.ndarray]) -> int:
    """Index of the mu nearest mu_E (Abbeel & Ng's 'pick the best one', which a designer could also
    make by inspection)."""
    return int(np.argmin([np.linalg.norm(np.asarray(mu_expert) - np.asarray(mu)) for mu in mus]))


def hull_final_policy(*, mu_expert: np.ndarray, mus: Sequence[np.ndarray], choice: str) -> dict[int, float]:
    """The final policy of a method whose policies' mus span a hull around mu_E (projection,
    max-margin): one of FINAL_CHOICES. pi(0) never counts: it is random."""
    candidates = list(range(1, len(mus)))
    if not candidates:
        raise ValueError("no trained policy to choose from (mus holds mu(0) only)")
    trained = [mus[i] for i in candidates]
    if choice == "last":
        return {candidates[-1]: 1.0}
    if choice == "closest":
        return {candidates[closest_policy(mu_expert=mu_expert, mus=trained)]: 1.0}
    if choice == "mixture":
        lam = nearest_mixture(mu_expert=mu_expert, mus=trained)
        return {i: float(p) for i, p in zip(candidates, lam, strict=True) if p > 1e-6}
    raise ValueError(f"unknown final policy {choice!r} (known: {', '.join(FINAL_CHOICES)})")


@dataclass(frozen=True)
class LinearMethod:
    """What the linear methods share by inheritance: the problem, the reward w / ||w|| · phi, no states."""

    problem: IRLProblem = field(default_factory=IRLProblem)
    uses_states: ClassVar[bool] = False

    def reward(self, w: np.ndarray) -> StateReward:
        import jax.numpy as jnp

        from irldrive.rewards import LinearReward

        return LinearReward(weights=jnp.asarray(unit_reward(np.asarray(w))), n_bins=self.problem.n_bins)


class HullFinalPolicy(LinearMethod):
    """The final-policy rules of the hull methods (projection, max-margin), shared by inheritance."""

    def final_policy(
        self, *, mu_expert: np.ndarray, mus: Sequence[np.ndarray], choice: str
    ) -> dict[int, float]:
        return hull_final_policy(mu_expert=mu_expert, mus=mus, choice=choice)

    def has_single_reward(self, choice: str) -> bool:
        """A mixture of policies has no single reward to train a final agent on."""
        return choice != "mixture"
