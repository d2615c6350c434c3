"""Rollouts of agents on seeded roads: the greedy policy of a Q-network, any `Policy`, or a mixture.

`greedy_policy(q)` is a plain `irldrive.sim.rollout.Policy`. Passed to `rollout_episodes` it becomes a
static argument, so each new network compiles the rollout again; `rollout_greedy` takes the network as
an array argument instead, as the data fields of `SimParams` are, and compiles once per simulator
structure and multiple of `ROLLOUT_BATCH` roads (the IRL loop's mu estimates, the validations and the
evaluations share it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from irldrive import runfiles
from irldrive.errors import UserError
from irldrive.rewards import StateReward
from irldrive.rl.network import QNetwork
from irldrive.sim.core import Observation
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch, Policy, rollout_episodes
from irldrive.sim.scenarios import random_scenarios
from irldrive.sim.state import SimState

Agent = QNetwork | Policy
"""A greedy Q-network (one compilation for every network) or any `Policy` (one per function)."""

Mixture = Sequence[tuple[Agent, float]]
"""A mixed policy: at the start of each episode, component j is drawn with probability p_j."""


def greedy_policy(q: QNetwork) -> Policy:
    """(key, state, obs) -> argmax_a Q(phi(obs.bins), a) as () int32; reads only the bins."""

    def policy(key: jax.Array, state: SimState, obs: Observation) -> jax.Array:
        del key, state
        return jnp.argmax(q.q_values_from_bins(obs.bins)).astype(jnp.int32)

    return policy


ROLLOUT_BATCH = 256
"""`rollout_greedy` runs a multiple of this many roads, padding the batch with copies of its first
road and dropping them from the result, so that rollouts of 4, 200 or 256 roads share one compiled
program. No result changes: a road's episode does not depend on the others' (its random stream is its
index's share of the batch's key, and `split(key, n)[:m] == split(key, m)`; tested)."""

POLICY_ROLLOUT_BATCH = 64
"""`rollout_agent` pads the roads of any other policy to a multiple of this many, as ROLLOUT_BATCH
does for greedy rollouts: the scripted expert's Figure 3 paths (4 roads) and small evaluations share
the program of its demonstrations (64 at a time). Smaller than ROLLOUT_BATCH because the scripted
expert runs far slower per road than a Q-network's argmax."""


def _padded_rollout(
    rollout: Callable[[SimState], EpisodeBatch], initial: SimState, multiple: int
) -> EpisodeBatch:
    """`rollout(initial)` on the roads padded to a multiple of `multiple` with copies of the first,
    as host (NumPy) arrays of the original roads."""
    n = int(initial.t.shape[0])
    padded = -(-n // multiple) * multiple
    if padded != n:
        # On the host: slicing the device arrays would compile a program per field and shape.
        initial = jax.tree.map(
            lambda a: np.concatenate([a, np.repeat(a[:1], padded - n, axis=0)]), jax.device_get(initial)
        )
    out = jax.device_get(rollout(initial))
    return out if padded == n else jax.tree.map(lambda a: a[:n], out)


@jax.jit
def _rollout_greedy(q: QNetwork, key: jax.Array, initial: SimState, params: SimParams) -> EpisodeBatch:
    return rollout_episodes(greedy_policy(q), key, initial, params)


def rollout_greedy(
    q: QNetwork, key: jax.Array, initial: SimState, params: SimParams, *, pad: bool = True
) -> EpisodeBatch:
    """`rollout_episodes(greedy_policy(q), key, initial, params)`, compiled once for every q, as host
    (NumPy) arrays. pad: run a multiple of ROLLOUT_BATCH roads (False: exactly the batch's, for a
    rollout whose program no other shares)."""
    multiple = ROLLOUT_BATCH if pad else 1
    return _padded_rollout(lambda roads: _rollout_greedy(q, key, roads, params), initial, multiple)


def rollout_agent(agent: Agent, key: jax.Array, initial: SimState, params: SimParams) -> EpisodeBatch:
    """One episode of `agent` from each initial road (a Q-network acts greedily), as host (NumPy)
    arrays; the roads are padded to a multiple of ROLLOUT_BATCH or POLICY_ROLLOUT_BATCH."""
    if isinstance(agent, QNetwork):
        return rollout_greedy(agent, key, initial, params)
    if callable(agent):
        return _padded_rollout(
            lambda roads: rollout_episodes(agent, key, roads, params), initial, POLICY_ROLLOUT_BATCH
        )
    raise TypeError(f"expected a QNetwork or a Policy, got {type(agent).__name__}")


def mixture_components(agent: Agent | Mixture) -> list[tuple[Agent, float]]:
    """A policy as [(component, probability), ...]: one entry for a single policy."""
    if isinstance(agent, QNetwork) or callable(agent):
        return [(agent, 1.0)]
    parts = [(a, float(p)) for a, p in agent]
    probs = np.asarray([p for _, p in parts])
    if not parts or np.any(probs < 0) or not math.isclose(float(probs.sum()), 1.0, abs_tol=1e-6):
        raise ValueError(f"a mixture needs probabilities >= 0 summing to 1, got {probs.tolist()}")
    return parts


@jax.jit
def _returns(reward: StateReward, bins: jax.Array, valid: jax.Array) -> jax.Array:
    """(E,) undiscounted returns sum_{t>=1} r(s_t) of E episodes (bins (E, T+1, n_sensors))."""
    rewards = reward(bins[:, 1:])  # (E, T)
    return jnp.sum(jnp.where(valid[:, 1:], rewards, 0.0), axis=1)


class ValidationScore(NamedTuple):
    """How a network drove the validation roads: what a training session compares its networks by."""

    mean_return: float
    """Mean undiscounted return under the session's reward r(s') (a collision forfeits the rest of the
    episode)."""
    collision_free: float
    """Share of the episodes without a collision."""


def greedy_validation(
    q: QNetwork, reward: StateReward, params: SimParams, *, episodes: int, seed: int, pad: bool = True
) -> ValidationScore:
    """The greedy policy on `episodes` random roads of `seed` (`DQNConfig.validation_episodes`);
    `pad` as in `rollout_greedy`."""
    k_init, k_run = jax.random.split(jax.random.key(seed))
    out = rollout_greedy(q, k_run, random_scenarios(k_init, episodes, params), params, pad=pad)
    returns = _returns(reward, out.bins, out.valid)
    return ValidationScore(
        mean_return=float(jnp.mean(returns)), collision_free=float(1.0 - jnp.mean(out.collision))
    )


def load_run_network(run_dir: Path | str) -> tuple[QNetwork, SimParams]:
    """The trained network of a run directory (its q_network.npz, else its latest checkpoint)."""
    from irldrive.rl.checkpoint import checkpoint_configs, load_checkpoint, load_q_network

    run_dir = Path(run_dir)
    net_file = run_dir / runfiles.Q_NETWORK_FILE
    if net_file.exists():
        q, _, params = load_q_network(net_file)
        return q, params
    ckpt = runfiles.checkpoint(run_dir)
    if ckpt.exists():
        config, params = checkpoint_configs(ckpt)
        state, _ = load_checkpoint(ckpt, config=config, params=params)
        return state.online, params
    raise UserError(
        f"{run_dir}: not a trained run (no {runfiles.Q_NETWORK_FILE} nor "
        f"{runfiles.CHECKPOINT_DIR}/{runfiles.CHECKPOINT_FILE})"
    )


def greedy_policy_from_run(run_dir: Path | str) -> tuple[Policy, SimParams]:
    """The greedy policy of a trained run and the simulator parameters it was trained with."""
    q, params = load_run_network(run_dir)
    return greedy_policy(q), params
