"""The ground-truth score: a policy's true return under r*, between a random policy's and the expert's.

True return. For an episode s_0 .. s_T (T its length: a collision or the time limit) the true
discounted return is J = sum_{t=0}^{T} gamma^t r*(s_t); for a linear r* = w*·phi that is
w*·mu / (1 - gamma), with mu the episode's (1 - gamma)-normalised feature expectations as
`irldrive.data.feature_expectations` defines them (so J counts s_0 and stops at a collision, like mu). J(pi) is its mean over the held-out scenarios.

Held-out scenarios: `irldrive.eval.evaluation.evaluate`'s seeded roads, so every policy meets the
same roads and the same respawn draws and the comparison is paired. Keep `seed` apart from the
demonstrations' and the IRL loop's seeds.

The score. score(A) = (J(A) - J(random)) / (J(expert) - J(random)): 0 for the uniformly random
policy, 1 for the expert, above 1 for a policy better than the expert under w*. Its 95% confidence
interval is a paired bootstrap over the scenarios: one resample of the scenarios recomputes all three
means, so the expert's and the random policy's sampling noise enter it too. `mean_ci95` gives the
interval over seeds (Student's t) for figures that repeat a method over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy import stats

from irldrive.errors import UserError
from irldrive.eval.evaluation import Evaluation, evaluate
from irldrive.eval.rollouts import Agent, Mixture
from irldrive.rewards import StateReward, as_reward
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import random_policy


class Reference(NamedTuple):
    """The two ends of the score's scale on one reward and one set of held-out scenarios."""

    reward: StateReward | np.ndarray
    """r*, the true reward (weights w* stand for w*·phi)."""
    expert: Evaluation
    """The optimal expert (score 1)."""
    random: Evaluation
    """The uniformly random policy (score 0)."""

    def j(self, evaluation: Evaluation) -> float:
        """J(pi): a policy's mean true discounted return under r* on these scenarios."""
        return float(evaluation.returns(self.reward).mean())

    @property
    def j_expert(self) -> float:
        return self.j(self.expert)

    @property
    def j_random(self) -> float:
        return self.j(self.random)


def reference(
    expert: Agent | Mixture,
    reward: StateReward | np.ndarray,
    params: SimParams,
    *,
    episodes: int,
    seed: int,
    gamma: float,
) -> Reference:
    """Evaluate the expert and the random policy on the held-out scenarios of `seed`; UserError if
    the expert does not beat the random policy (then no score is defined)."""
    ref = Reference(
        reward=as_reward(reward, params, source="reward weights"),
        expert=evaluate(expert, params, episodes=episodes, seed=seed, gamma=gamma),
        random=evaluate(random_policy, params, episodes=episodes, seed=seed, gamma=gamma),
    )
    if not ref.j_expert > ref.j_random:
        raise UserError(
            f"the expert's true return ({ref.j_expert:.4g}) does not exceed the random policy's "
            f"({ref.j_random:.4g}): no score can be defined under this reward"
        )
    return ref


class Score(NamedTuple):
    """How well a policy does under the ground-truth reward."""

    score: float
    """(J(A) - J(random)) / (J(expert) - J(random))."""
    ci95: tuple[float, float]
    """95% paired-bootstrap interval of the score over the held-out scenarios."""
    j_agent: float
    """J(A), the agent's mean true discounted return."""
    j_expert: float
    """J(expert)."""
    j_random: float
    """J(random)."""
    collision_rate: float
    """Share of the agent's held-out episodes that ended in a collision."""
    feature_gap: float
    """||mu_expert - mu_agent||_2 on the held-out scenarios ((1 - gamma)-normalised mu)."""


def normalised_score(*, j_agent: float, j_expert: float, j_random: float) -> float:
    """(j_agent - j_random) / (j_expert - j_random); ValueError unless j_expert > j_random."""
    if not j_expert > j_random:
        raise ValueError(f"the expert ({j_expert}) must beat the random policy ({j_random})")
    return (j_agent - j_random) / (j_expert - j_random)


def score(agent: Evaluation, ref: Reference, *, n_bootstrap: int = 2000, seed: int = 0) -> Score:
    """The score of `agent`, evaluated on the same held-out scenarios as `ref` (ValueError otherwise)."""
    n = agent.episodes
    if ref.expert.episodes != n or ref.random.episodes != n:
        raise ValueError(
            f"agent, expert and random policy must be evaluated on the same scenarios, got "
            f"{n}, {ref.expert.episodes} and {ref.random.episodes} episodes"
        )
    j_a, j_e, j_r = ref.j(agent), ref.j_expert, ref.j_random
    value = normalised_score(j_agent=j_a, j_expert=j_e, j_random=j_r)
    idx = np.random.default_rng(seed).integers(0, n, size=(n_bootstrap, n))
    a, e, r = (x.returns(ref.reward)[idx].mean(axis=1) for x in (agent, ref.expert, ref.random))
    denom = e - r
    # A resample where the expert does not beat the random policy has no score; such resamples are
    # vanishingly rare unless the reference itself is too noisy, which the interval then shows as NaN.
    boot = np.where(denom > 0, (a - r) / np.where(denom > 0, denom, 1.0), np.nan)
    if np.mean(np.isnan(boot)) > 0.025:
        lo = hi = math.nan
    else:
        lo, hi = (float(v) for v in np.nanpercentile(boot, [2.5, 97.5]))
    return Score(
        score=value,
        ci95=(lo, hi),
        j_agent=j_a,
        j_expert=j_e,
        j_random=j_r,
        collision_rate=agent.collision_rate,
        feature_gap=float(np.linalg.norm(ref.expert.mu - agent.mu)),
    )


def mean_ci95(values: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """(mean, half-width of its 95% Student-t interval) of repeated measurements, e.g. over seeds;
    the half-width is NaN for a single value."""
    x = np.asarray(values, np.float64)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"expected a non-empty list of numbers, got shape {x.shape}")
    if x.size == 1:
        return float(x[0]), math.nan
    half = float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return float(x.mean()), half
