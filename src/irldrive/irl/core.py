"""The outer loop of apprenticeship learning in memory (the paper's Algorithm 1, any IRL method).

    mu(0) <- estimate_mu(pi(0), 0);  w(1), t(1) <- method.update(mu_E, [mu(0)])
    for i = 1 .. iterations, while t(i) > epsilon:
        pi(i) <- rl_step(i, method.reward(w(i)))      linear: w(i) / ||w(i)|| · phi (||w|| <= 1)
        mu(i), its standard error, collision rate <- estimate_mu(pi(i), i)
        w(i+1), t(i+1) <- method.update(mu_E, mu(0..i))

A method that `uses_states` also gets the states behind the mus: the expert's (`expert_visits`)
and each policy's (the estimator's `Estimate.visits`), kept in the history.

The RL step and the mu estimator are functions, a policy any object they agree on: no files and no
JAX here. `irldrive.irl.loop` runs it with irldrive's DQN, in memory or in a resumable run folder.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Generic, NamedTuple, TypeVar

import numpy as np

from irldrive.data.visits import Visits
from irldrive.errors import UserError
from irldrive.io import atomic_save_npz
from irldrive.irl.methods.base import IRLMethod, StateEvidence, unit_reward

if TYPE_CHECKING:  # the core runs without JAX: rewards are whatever the method and RL step agree on
    from irldrive.rewards import StateReward

P = TypeVar("P")
"""A policy: whatever the RL step returns and the mu estimator rolls out."""

RLStep = Callable[[int, "StateReward"], P]
"""(i, reward) -> pi(i): a policy for the reward (a linear method's: w·phi, w (d,) of unit norm)."""


class Estimate(NamedTuple):
    """What the mu estimator says of a policy."""

    mu: np.ndarray
    """(d,) its feature expectations."""
    stderr: np.ndarray
    """(d,) their standard error."""
    collision_rate: float
    """The share of its rollouts that collided."""
    visits: Visits | None = None
    """The states of its rollouts (needed by a method that `uses_states`)."""


MuEstimator = Callable[[P, int], Estimate | tuple[np.ndarray, np.ndarray, float]]
"""(policy, i) -> its Estimate (or the tuple (mu, stderr, collision rate))."""


def _as_estimate(value: Estimate | tuple[np.ndarray, np.ndarray, float]) -> Estimate:
    return value if isinstance(value, Estimate) else Estimate(*value)


__all__ = ["Estimate", "IRLHistory", "IRLResult", "apprenticeship_learning", "final_policy", "unit_reward"]


@dataclasses.dataclass
class IRLHistory:
    """What the loop has learned so far (float64 arrays; k = iterations done + 1)."""

    mu_expert: np.ndarray
    """(d,) the expert's feature expectations."""
    mus: list[np.ndarray]
    """mu(0..k-1), each (d,)."""
    mu_ses: list[np.ndarray]
    """Their standard errors over rollout episodes, each (d,)."""
    ws: list[np.ndarray]
    """w(1..k), unscaled: RL step i trains on ws[i-1] / ||ws[i-1]||; ws[k-1] is the next one."""
    ts: list[float]
    """t(1..k), the method's margins."""
    method_state: np.ndarray | None
    """The method's state after the last update (projection: mu_bar), or None."""
    seconds: list[float]
    """Wall time of each iteration (s; iteration 0: estimating mu(0))."""
    collision_rates: list[float]
    """Share of the mu rollouts of pi(i) that ended in a collision."""
    visits: list[Visits] = dataclasses.field(default_factory=list)
    """pi(0..k-1)'s states, kept only for a method that `uses_states` (else empty)."""

    @property
    def done(self) -> int:
        """IRL iterations (RL steps) completed."""
        return len(self.mus) - 1

    def save(self, path: Path | str) -> None:
        """Write the history as one .npz (atomically)."""
        state = self.method_state
        atomic_save_npz(
            Path(path),
            {
                "mu_expert": self.mu_expert,
                "mus": np.stack(self.mus),
                "mu_ses": np.stack(self.mu_ses),
                "ws": np.stack(self.ws),
                "ts": np.asarray(self.ts),
                "method_state": np.full_like(self.mu_expert, np.nan) if state is None else state,
                "seconds": np.asarray(self.seconds),
                "collision_rates": np.asarray(self.collision_rates),
                **{f"visit_bins_{i:02d}": v.bins for i, v in enumerate(self.visits)},
                **{f"visit_weights_{i:02d}": v.weights for i, v in enumerate(self.visits)},
            },
        )

    @classmethod
    def load(cls, path: Path | str) -> IRLHistory:
        """The history `save` wrote; UserError naming the file if it is not one."""
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
            state = d["method_state"] if "method_state" in d else d["mu_bar"]  # older runs: "mu_bar"
            return cls(
                mu_expert=d["mu_expert"],
                mus=list(d["mus"]),
                mu_ses=list(d["mu_ses"]),
                ws=list(d["ws"]),
                ts=[float(t) for t in d["ts"]],
                method_state=None if np.all(np.isnan(state)) else state,
                seconds=[float(s) for s in d["seconds"]],
                collision_rates=[float(c) for c in d["collision_rates"]],
                visits=[
                    Visits(d[f"visit_bins_{i:02d}"], d[f"visit_weights_{i:02d}"])
                    for i in range(sum(k.startswith("visit_bins_") for k in d))
                ],
            )
        except (OSError, KeyError, ValueError) as e:
            raise UserError(f"{path}: not a readable IRL state ({e})") from None


@dataclasses.dataclass(frozen=True)
class IRLResult(Generic[P]):
    """What `apprenticeship_learning` returns."""

    history: IRLHistory
    policies: dict[int, P]
    """pi(i) of the iterations this call ran (pi(0) too when it estimated mu(0))."""


def final_policy(method: IRLMethod, history: IRLHistory, choice: str = "last") -> dict[int, float]:
    """The loop's final policy as {iteration: probability} (`IRLMethod.final_policy`)."""
    if history.done == 0:
        raise UserError("the IRL run has no trained policy yet")
    return method.final_policy(mu_expert=history.mu_expert, mus=history.mus, choice=choice)


def apprenticeship_learning(
    mu_expert: np.ndarray,
    *,
    method: IRLMethod,
    rl_step: RLStep[P],
    estimate_mu: MuEstimator[P],
    iterations: int,
    epsilon: float,
    initial_policy: P | None = None,
    history: IRLHistory | None = None,
    on_iteration: Callable[[IRLHistory], None] | None = None,
    expert_visits: Visits | None = None,
    log: Callable[[str], None] = print,
) -> IRLResult[P]:
    """Run the loop (module docstring) until `iterations` RL steps are done or t <= epsilon.

    mu_expert: (d,) the demonstrations' feature expectations, as estimate_mu computes the policies'.
    expert_visits: the demonstrations' states, required by a method that `uses_states`.
    initial_policy: pi(0), needed unless `history` is given; history: continue that loop (e.g. one
    read back from a file; it is extended in place) instead of starting one. on_iteration(history):
    called once each iteration (0 included) is in the history, e.g. to save it.
    """
    mu_e = np.asarray(mu_expert, np.float64)
    if method.uses_states and expert_visits is None:
        raise ValueError(f"the {method.label} method learns from states: pass expert_visits")
    record = partial(_record, method=method, expert_visits=expert_visits)
    policies: dict[int, P] = {}
    if history is None:
        if initial_policy is None:
            raise ValueError("apprenticeship_learning needs initial_policy (pi(0)) or a history")
        t0 = time.perf_counter()
        estimate0 = _as_estimate(estimate_mu(initial_policy, 0))
        history = IRLHistory(
            mu_expert=mu_e, mus=[], mu_ses=[], ws=[], ts=[], method_state=None, seconds=[], collision_rates=[]
        )
        record(history, estimate0, started=t0)
        policies[0] = initial_policy
        if on_iteration is not None:
            on_iteration(history)
        log(
            f"iteration 0: initial policy, t = {history.ts[0]:.4f}, collisions {estimate0.collision_rate:.0%}"
        )
    elif not np.array_equal(history.mu_expert, mu_e):
        raise ValueError("history: it was started from another mu_expert")

    while history.done < iterations and history.ts[-1] > epsilon:
        i = history.done + 1
        t0 = time.perf_counter()
        policy = rl_step(i, method.reward(history.ws[-1]))
        estimate = _as_estimate(estimate_mu(policy, i))
        mu, crash = estimate.mu, estimate.collision_rate
        record(history, estimate, started=t0)
        policies[i] = policy
        if on_iteration is not None:
            on_iteration(history)
        log(
            f"iteration {i}: t = {history.ts[-1]:.4f}, ||mu_E - mu({i})|| = {np.linalg.norm(mu_e - mu):.4f}, "
            f"collisions in mu rollouts {crash:.1%}, {history.seconds[-1]:.1f} s"
        )
    if history.ts[-1] <= epsilon:
        log(f"converged: t = {history.ts[-1]:.4f} <= epsilon = {epsilon}")
    return IRLResult(history=history, policies=policies)


def _record(
    history: IRLHistory,
    estimate: Estimate,
    *,
    method: IRLMethod,
    expert_visits: Visits | None,
    started: float,
) -> None:
    """Append pi(i)'s mu (and states, for a method that uses them), the method's next update and the
    iteration's time since `started`."""
    history.mus.append(np.asarray(estimate.mu, np.float64))
    history.mu_ses.append(np.asarray(estimate.stderr, np.float64))
    history.collision_rates.append(float(estimate.collision_rate))
    evidence = None
    if method.uses_states:
        if estimate.visits is None or expert_visits is None:
            raise ValueError(f"the {method.label} method learns from states: the mu estimator gave none")
        history.visits.append(estimate.visits)
        evidence = StateEvidence(expert=expert_visits, policies=history.visits)
    update = method.update(
        mu_expert=history.mu_expert, mus=history.mus, state=history.method_state, visits=evidence
    )
    history.ws.append(np.asarray(update.w, np.float64))
    history.ts.append(float(update.t))
    history.method_state = update.state
    history.seconds.append(time.perf_counter() - started)
