"""Are a learned reward's crashes one network's, or the reward's? Several DQNs trained on the same
weights, alone and as ensembles acting on their mean (or smallest) Q-values, on the same roads.

    python benchmarks/q_ensemble.py RUN RUN [RUN ...] [--sizes 1,2,4] [--episodes 1000] [--eval-seed 12345]

Each RUN is a trained run directory (`irldrive train --weights W --set dqn.seed=S --out RUN`, one
per seed). Every combination of `--sizes` runs is driven greedily on the `--episodes` seeded roads
of `--eval-seed` (the defaults are `irldrive train --eval-episodes 1000`'s, so a single run's line
matches its own evaluation), acting on the mean Q-values of the members and, for two or more, on the
smallest (a pessimistic ensemble). It prints each line's collision-free share and what the
collisions were with. Measured on the paper run's w(6), four seeds (docs/paper_run.md): the
ensembles are as safe as their average member.
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.cpu_threads import limit_xla_threads
from irldrive.errors import UserError
from irldrive.eval.collisions import CollisionKinds, batch_collision_kinds
from irldrive.eval.rollouts import load_run_network
from irldrive.rl.network import QNetwork
from irldrive.sim.core import Observation
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import Policy, rollout_episodes
from irldrive.sim.scenarios import seeded_road_batches
from irldrive.sim.state import SimState


def stack(members: Sequence[QNetwork]) -> QNetwork:
    """The members as one network whose every array has a leading (members,) axis."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *members)


def ensemble_policy(stacked: QNetwork, combine: str) -> Policy:
    """Greedy on the Q-values of `stack`ed members, combined by "mean" or "min" over them."""

    def policy(key: jax.Array, state: SimState, obs: Observation) -> jax.Array:
        del key, state
        values = jax.vmap(lambda q: q.q_values_from_bins(obs.bins))(stacked)  # (members, actions)
        combined = values.mean(axis=0) if combine == "mean" else values.min(axis=0)
        return jnp.argmax(combined).astype(jnp.int32)

    return policy


@partial(jax.jit, static_argnames=("combine", "params"))
def _rollout(stacked: QNetwork, key: jax.Array, initial: SimState, combine: str, params: SimParams) -> Any:
    # The members are an argument, not a constant of the program: one compilation per ensemble size
    # and combination rule, not per choice of members.
    return rollout_episodes(ensemble_policy(stacked, combine), key, initial, params)


def drive(
    members: Sequence[QNetwork], combine: str, params: SimParams, *, episodes: int, seed: int
) -> tuple[int, CollisionKinds]:
    """Collisions of the ensemble on the seeded roads, and what they were with."""
    stacked = stack(members)
    collisions, kinds = 0, np.zeros(len(CollisionKinds._fields), np.int64)
    for key, initial in seeded_road_batches(seed, episodes, params, batch=500):
        out = jax.device_get(_rollout(stacked, key, initial, combine, params))
        collisions += int(np.sum(out.collision))
        kinds += np.asarray(batch_collision_kinds(out, params))
    return collisions, CollisionKinds(*(int(k) for k in kinds))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="trained run directories (one per seed)")
    ap.add_argument("--sizes", default="1,2,4", help="ensemble sizes, e.g. 1,2,4")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--eval-seed", type=int, default=12345)
    args = ap.parse_args()
    limit_xla_threads(1)
    try:
        loaded = [load_run_network(run) for run in args.runs]
    except UserError as e:
        raise SystemExit(f"q_ensemble: error: {e}") from None
    params = loaded[0][1]
    if any(p != params for _, p in loaded):
        raise SystemExit("q_ensemble: error: the runs were trained with different simulator parameters")
    networks = [q for q, _ in loaded]
    sizes = [int(s) for s in args.sizes.split(",") if 1 <= int(s) <= len(networks)]
    print(f"{'members':<16} {'combine':<8} {'collision-free':>14}  wall / car ahead / beside / unseen")
    for size in sizes:
        for members in itertools.combinations(range(len(networks)), size):
            for combine in ("mean",) if size == 1 else ("mean", "min"):
                collisions, kinds = drive(
                    [networks[i] for i in members],
                    combine,
                    params,
                    episodes=args.episodes,
                    seed=args.eval_seed,
                )
                share = 100 * (1 - collisions / args.episodes)
                print(
                    f"{','.join(args.runs[i].name for i in members):<16} {combine:<8} {share:>13.1f}%  "
                    f"{kinds.wall} / {kinds.car_ahead} / {kinds.car_beside} / {kinds.car_unseen}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
