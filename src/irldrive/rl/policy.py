"""The greedy policy of a Q-network, its batched rollouts and evaluation, and loading it from a run.

`greedy_policy(q)` is a plain `irldrive.sim.rollout.Policy`. Passed to `rollout_episodes` it becomes a
static argument, so each new network compiles the rollout again; `rollout_greedy` takes the network as
an array argument instead and compiles once per simulator configuration and multiple of
`ROLLOUT_BATCH` roads (use it in loops, e.g. to compute the feature expectations of every IRL
iteration's policy).
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.errors import UserError
from irldrive.eval.metrics import Jerk, LaneKeeping, lane_keeping, lateral_jerk
from irldrive.rewards import linear_reward
from irldrive.rl.network import QNetwork
from irldrive.sim.collision_kinds import CollisionKinds, batch_collision_kinds
from irldrive.sim.collision_sight import CollisionSight, StruckCarViews, sight_of, struck_car_views
from irldrive.sim.core import Observation
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch, Policy, rollout_episodes
from irldrive.sim.scenarios import random_scenarios, seeded_road_batches
from irldrive.sim.state import SimState

Q_NETWORK_FILE = "q_network.npz"
CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_FILE = "latest.npz"


def greedy_policy(q: QNetwork) -> Policy:
    """(key, state, obs) -> argmax_a Q(phi(obs.bins), a) as () int32; reads only the bins."""

    def policy(key: jax.Array, state: SimState, obs: Observation) -> jax.Array:
        del key, state
        return jnp.argmax(q.q_values_from_bins(obs.bins)).astype(jnp.int32)

    return policy


ROLLOUT_BATCH = 256
"""`rollout_greedy` runs a multiple of this many roads, padding the batch with copies of its first
road and dropping them from the result, so that the loop's mu estimates (`irl.mu_episodes` = 256
roads), its validations and the evaluation (200) and Figure 3 (4) share one compiled program: on a
fresh machine each shape is a compilation of the whole rollout, about 8 s. No result changes: a road's
episode does not depend on the others' (its random stream is its index's share of the batch's key,
and `split(key, n)[:m] == split(key, m)`; tested)."""


@partial(jax.jit, static_argnames=("params",))
def _rollout_greedy(q: QNetwork, key: jax.Array, initial: SimState, params: SimParams) -> EpisodeBatch:
    return rollout_episodes(greedy_policy(q), key, initial, params)


def rollout_greedy(
    q: QNetwork, key: jax.Array, initial: SimState, params: SimParams, *, pad: bool = True
) -> EpisodeBatch:
    """`rollout_episodes(greedy_policy(q), key, initial, params)`, compiled once for every q, as host
    (NumPy) arrays. pad: run a multiple of ROLLOUT_BATCH roads (False: exactly the batch's, for a
    rollout whose program no other shares)."""
    n = int(initial.t.shape[0])
    padded = -(-n // ROLLOUT_BATCH) * ROLLOUT_BATCH if pad else n
    if padded != n:
        initial = jax.tree.map(lambda a: np.concatenate([a, np.repeat(a[:1], padded - n, axis=0)]), initial)
    out = jax.device_get(_rollout_greedy(q, key, initial, params))
    return out if padded == n else jax.tree.map(lambda a: a[:n], out)


@partial(jax.jit, static_argnames=("n_bins",))
def _returns(weights: jax.Array, bins: jax.Array, valid: jax.Array, n_bins: int) -> jax.Array:
    """(E,) undiscounted returns sum_{t>=1} w·phi(s_t) of E episodes (bins (E, T+1, n_sensors))."""
    rewards = linear_reward(weights, bins[:, 1:], n_bins)  # (E, T)
    return jnp.sum(jnp.where(valid[:, 1:], rewards, 0.0), axis=1)


class ValidationScore(NamedTuple):
    """How a network drove the validation roads: what a session compares its chunk networks by."""

    mean_return: float
    """Mean undiscounted return under r = w·phi(s') (a collision forfeits the rest of the episode)."""
    collision_free: float
    """Share of the episodes without a collision."""


def greedy_validation(
    q: QNetwork, weights: jax.Array, params: SimParams, *, episodes: int, seed: int, pad: bool = True
) -> ValidationScore:
    """The greedy policy on `episodes` random roads of `seed` (`DQNConfig.validation_episodes`);
    `pad` as in `rollout_greedy`."""
    k_init, k_run = jax.random.split(jax.random.key(seed))
    out = rollout_greedy(q, k_run, random_scenarios(k_init, episodes, params), params, pad=pad)
    returns = _returns(weights, out.bins, out.valid, params.n_bins)
    return ValidationScore(
        mean_return=float(jnp.mean(returns)), collision_free=float(1.0 - jnp.mean(out.collision))
    )


class Evaluation(NamedTuple):
    """Greedy episodes from seeded random initial roads."""

    episodes: int
    """Episodes run."""
    collisions: int
    """Episodes that ended in a collision."""
    mean_length: float
    """Mean episode length (steps; max_steps for an episode without a collision)."""
    kinds: CollisionKinds
    """What the collisions were with (they sum to `collisions`)."""
    sight: CollisionSight
    """How long the car struck had been in view before each collision with a car."""
    lane_keeping: LaneKeeping
    """Lane keeping over all episodes (`irldrive.eval.metrics.lane_keeping`)."""
    jerk: Jerk
    """Lateral jerk over all episodes (m/s^3; `irldrive.eval.metrics.lateral_jerk`)."""
    first_batch: EpisodeBatch
    """The first `batch` episodes as host arrays (for figures)."""
    first_views: StruckCarViews
    """`struck_car_views` of first_batch."""

    @property
    def collision_rate(self) -> float:
        return self.collisions / self.episodes

    def summary(self) -> str:
        k = self.kinds
        return (
            f"{self.episodes - self.collisions}/{self.episodes} episodes without a collision "
            f"({100 * (1 - self.collision_rate):.1f}%), mean length {self.mean_length:.1f} steps; "
            f"collisions with a wall {k.wall}, a car ahead {k.car_ahead}, beside {k.car_beside}, "
            f"unseen behind {k.car_unseen}"
            + (f"; {self.sight.describe()}" if self.sight.collisions else "")
            + f"; {100 * self.lane_keeping.share_within:.1f}% of the time within 0.5 m of a lane centre "
            f"outside lane changes, {self.lane_keeping.lane_changes_per_episode:.1f} lane changes per "
            f"episode, RMS lateral jerk {self.jerk.rms:.0f} m/s^3"
        )


def evaluate_greedy(
    q: QNetwork, params: SimParams, *, episodes: int = 200, seed: int = 0, batch: int = 500
) -> Evaluation:
    """Run the greedy policy on `episodes` random roads drawn from `seed`, `batch` at a time."""
    if episodes < 1:
        raise UserError(f"evaluation episodes must be >= 1, got {episodes}")
    collisions, lengths = 0, []
    kinds = np.zeros(len(CollisionKinds._fields), np.int64)
    sights: list[CollisionSight] = []
    tracks: list[tuple[np.ndarray, ...]] = []  # (lane, lateral offset, heading, valid) per batch
    first: tuple[EpisodeBatch, StruckCarViews] | None = None
    for k_run, initial in seeded_road_batches(seed, episodes, params, batch=batch):
        out = rollout_greedy(q, k_run, initial, params)
        collisions += int(np.sum(np.asarray(out.collision)))
        lengths.append(np.asarray(out.length))
        kinds += np.asarray(batch_collision_kinds(out, params))
        views = struck_car_views(out, params)
        sights.append(sight_of(views, params.dt))
        tracks.append(jax.device_get((out.lane, out.lateral_offset, out.ego[..., 2], out.valid)))
        first = (jax.device_get(out), views) if first is None else first
    assert first is not None  # episodes >= 1: at least one batch ran
    lane, offset, heading, valid = (np.concatenate(parts) for parts in zip(*tracks, strict=True))
    return Evaluation(
        episodes=episodes,
        collisions=collisions,
        mean_length=float(np.concatenate(lengths).mean()),
        kinds=CollisionKinds(*(int(k) for k in kinds)),
        sight=CollisionSight(*(np.concatenate(parts) for parts in zip(*sights, strict=True))),
        lane_keeping=lane_keeping(lane, offset, valid),
        jerk=lateral_jerk(heading, valid, speed=params.speed, dt=params.dt),
        first_batch=first[0],
        first_views=first[1],
    )


def load_run_network(run_dir: Path | str) -> tuple[QNetwork, SimParams]:
    """The trained network of a run directory (its q_network.npz, else its latest checkpoint)."""
    from irldrive.rl.checkpoint import checkpoint_configs, load_checkpoint, load_q_network

    run_dir = Path(run_dir)
    net_file = run_dir / Q_NETWORK_FILE
    if net_file.exists():
        q, _, params = load_q_network(net_file)
        return q, params
    ckpt = run_dir / CHECKPOINT_DIR / CHECKPOINT_FILE
    if ckpt.exists():
        config, params = checkpoint_configs(ckpt)
        state, _ = load_checkpoint(ckpt, config=config, params=params)
        return state.online, params
    raise UserError(
        f"{run_dir}: not a trained run (no {Q_NETWORK_FILE} nor {CHECKPOINT_DIR}/{CHECKPOINT_FILE})"
    )


def greedy_policy_from_run(run_dir: Path | str) -> tuple[Policy, SimParams]:
    """The greedy policy of a trained run and the simulator parameters it was trained with."""
    q, params = load_run_network(run_dir)
    return greedy_policy(q), params
