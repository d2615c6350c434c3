"""The ground-truth score: a policy's true return under w*, between a random policy's and the expert's.

True return. For an episode s_0 .. s_T (T its length: a collision or the time limit) the true
discounted return is J = sum_{t=0}^{T} gamma^t w*·phi(s_t) = w*·mu / (1 - gamma), with mu the episode's
(1 - gamma)-normalised feature expectations as `irldrive.data.feature_expectations` defines them (so
J counts s_0 and stops at a collision, like mu). J(pi) is its mean over the held-out scenarios.

Held-out scenarios. `seed` (with `batch`) fixes the initial roads and the traffic's random stream,
in the scheme of `irldrive.rl.policy.evaluate_greedy` (the batch of episodes from `start` on draws from
`fold_in(key(seed), start)`), and every policy meets the same roads and the same respawn draws: the
comparison is paired. Keep `seed` apart from the demonstrations' and the IRL loop's seeds.

The score. score(A) = (J(A) - J(random)) / (J(expert) - J(random)): 0 for the uniformly random
policy, 1 for the expert, above 1 for a policy better than the expert under w*. Its 95% confidence
interval is a paired bootstrap over the scenarios: one resample of the scenarios recomputes all three
means, so the expert's and the random policy's sampling noise enter it too. `mean_ci95` gives the
interval over seeds (Student's t) for figures that repeat a method over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import numpy as np
from scipy import stats

from irldrive.data.feature_expectations import batch_episode_feature_sums
from irldrive.errors import UserError
from irldrive.rewards import check_weights
from irldrive.rl.network import QNetwork
from irldrive.rl.policy import rollout_greedy
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch, Policy, random_policy, rollout_episodes
from irldrive.sim.scenarios import seeded_road_batches
from irldrive.sim.state import SimState

Agent = QNetwork | Policy
"""A greedy Q-network (one compilation for every network) or any `Policy` (one per function)."""

Mixture = Sequence[tuple[Agent, float]]
"""A mixed policy: at the start of each episode, component j is drawn with probability p_j."""


class Evaluation(NamedTuple):
    """A policy on E held-out scenarios; for a mixture, each entry is the expectation over its
    components on that scenario (the mixture's exact conditional mean, given the scenario)."""

    returns: np.ndarray
    """(E,) float64 true discounted return w*·mu_e / (1 - gamma) of each scenario."""
    mus: np.ndarray
    """(E, n_features) float64 (1 - gamma)-normalised feature expectations of each scenario."""
    collisions: np.ndarray
    """(E,) float64 1 where the episode ended in a collision (a mixture: its probability)."""
    lengths: np.ndarray
    """(E,) float64 episode lengths (steps)."""

    @property
    def j(self) -> float:
        """J(pi): the mean true return."""
        return float(self.returns.mean())

    @property
    def mu(self) -> np.ndarray:
        """(n_features,) float64 mean feature expectations."""
        return self.mus.mean(axis=0)

    @property
    def collision_rate(self) -> float:
        """Share of the episodes that ended in a collision."""
        return float(self.collisions.mean())


def _rollout(agent: Agent, key: jax.Array, initial: SimState, params: SimParams) -> EpisodeBatch:
    if isinstance(agent, QNetwork):
        return rollout_greedy(agent, key, initial, params)
    if callable(agent):
        return rollout_episodes(agent, key, initial, params)
    raise TypeError(f"expected a QNetwork or a Policy, got {type(agent).__name__}")


def _components(agent: Agent | Mixture) -> list[tuple[Agent, float]]:
    if isinstance(agent, QNetwork) or callable(agent):
        return [(agent, 1.0)]
    parts = [(a, float(p)) for a, p in agent]
    probs = np.asarray([p for _, p in parts])
    if not parts or np.any(probs < 0) or not math.isclose(float(probs.sum()), 1.0, abs_tol=1e-6):
        raise ValueError(f"a mixture needs probabilities >= 0 summing to 1, got {probs.tolist()}")
    return parts


def evaluate(
    agent: Agent | Mixture,
    weights: np.ndarray,
    params: SimParams,
    *,
    episodes: int,
    seed: int,
    gamma: float,
    batch: int = 256,
) -> Evaluation:
    """Run `agent` (a policy or a mixture) on `episodes` held-out scenarios drawn from `seed` (module
    docstring), `batch` roads at a time; true returns under `weights` ((n_features,) w*)."""
    if episodes < 1 or batch < 1:
        raise ValueError(f"episodes and batch must be >= 1, got {episodes} and {batch}")
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must lie in [0, 1), got {gamma}")
    w = check_weights(np.asarray(weights), params, source="reward weights").astype(np.float64)
    parts = _components(agent)
    mus, collisions, lengths = [], [], []
    for k_run, initial in seeded_road_batches(seed, episodes, params, batch=batch):
        n = initial.t.shape[0]
        mu = np.zeros((n, params.n_features))
        coll, length = np.zeros(n), np.zeros(n)
        for component, p in parts:
            out = _rollout(component, k_run, initial, params)
            sums = batch_episode_feature_sums(out, gamma, n_bins=params.n_bins)
            mu += p * np.asarray(sums, np.float64)
            coll += p * np.asarray(out.collision, np.float64)
            length += p * np.asarray(out.length, np.float64)
        mus.append(mu)
        collisions.append(coll)
        lengths.append(length)
    mu_all = np.concatenate(mus)
    return Evaluation(
        returns=mu_all @ w / (1.0 - gamma),
        mus=mu_all,
        collisions=np.concatenate(collisions),
        lengths=np.concatenate(lengths),
    )


class Reference(NamedTuple):
    """The two ends of the score's scale on one reward and one set of held-out scenarios."""

    expert: Evaluation
    """The optimal expert (score 1)."""
    random: Evaluation
    """The uniformly random policy (score 0)."""


def reference(
    expert: Agent | Mixture,
    weights: np.ndarray,
    params: SimParams,
    *,
    episodes: int,
    seed: int,
    gamma: float,
) -> Reference:
    """Evaluate the expert and the random policy on the held-out scenarios of `seed`; UserError if
    the expert does not beat the random policy (then no score is defined)."""
    run: Callable[[Agent | Mixture], Evaluation] = lambda a: evaluate(  # noqa: E731
        a, weights, params, episodes=episodes, seed=seed, gamma=gamma
    )
    ref = Reference(expert=run(expert), random=run(random_policy))
    if not ref.expert.j > ref.random.j:
        raise UserError(
            f"the expert's true return ({ref.expert.j:.4g}) does not exceed the random policy's "
            f"({ref.random.j:.4g}): no score can be defined under this reward"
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
    n = agent.returns.shape[0]
    if ref.expert.returns.shape[0] != n or ref.random.returns.shape[0] != n:
        raise ValueError(
            f"agent, expert and random policy must be evaluated on the same scenarios, got "
            f"{n}, {ref.expert.returns.shape[0]} and {ref.random.returns.shape[0]} episodes"
        )
    j_a, j_e, j_r = agent.j, ref.expert.j, ref.random.j
    value = normalised_score(j_agent=j_a, j_expert=j_e, j_random=j_r)
    idx = np.random.default_rng(seed).integers(0, n, size=(n_bootstrap, n))
    a, e, r = (x.returns[idx].mean(axis=1) for x in (agent, ref.expert, ref.random))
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
