"""Which network a session returns: the best of its chunk networks and their running average on
seeded validation roads (`DQNConfig.validation_episodes`, `validation_metric`, `snapshot_average`).

DQN's greedy policy swings from chunk to chunk, so the last network is a poor result. After every
chunk the session blends the online network into a running average of the chunk networks' weights;
once epsilon has decayed it scores both on the validation roads and keeps the better of them and the
best so far. Training always continues from the last online network. `Selection` is the session's
own small carry, beside the learner's `TrainState`, and is saved in the checkpoint with it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.rewards import StateReward
from irldrive.rl.config import DQNConfig
from irldrive.rl.network import QNetwork
from irldrive.sim.params import SimParams

if TYPE_CHECKING:  # eval.rollouts imports rl.network: imported at run time where validated
    from irldrive.eval.rollouts import ValidationScore


class Selection(NamedTuple):
    """The candidates for a session's result."""

    average: QNetwork
    """The running average of this session's chunk networks: average <- (1 - a) average + a online
    after each chunk (a = snapshot_average), from the network the session started with."""
    best: QNetwork
    """The network of the best validation score so far, online or averaged (the session's result)."""
    best_score: jax.Array
    """(2,) float32: `best`'s score as (collision-free share, mean return), compared lexicographically
    (the share is 0 for every network under validation_metric "return"); -inf before a validation."""

    @property
    def validated(self) -> bool:
        """Whether a chunk of this session was validated (else `best` is only the starting network)."""
        return bool(np.isfinite(np.asarray(self.best_score)).all())


def start_selection(online: QNetwork) -> Selection:
    """A new session's selection: nothing validated yet, the average starts at `online`."""
    return Selection(average=online, best=online, best_score=jnp.asarray(np.full(2, -np.inf, np.float32)))


def after_chunk(
    selection: Selection,
    online: QNetwork,
    reward: StateReward,
    config: DQNConfig,
    params: SimParams,
    *,
    step: int,
    budget: int,
    pad: bool,
) -> tuple[Selection, dict[str, ValidationScore], str | None]:
    """Blend the chunk's `online` network into the average; if the chunk ending at vector step `step`
    is validated (`DQNConfig.validates_at`), score the online network and (with snapshot_average) the
    average, and keep any at least as good as the best so far (ties keep the later, the average after
    the online network). Returns (selection, the scores by candidate name, "online" or "average" if one
    of this chunk's networks became the best, else None). pad: validate in the batches of the run's
    other rollouts (`irldrive.eval.rollouts.ROLLOUT_BATCH`)."""
    a = config.snapshot_average
    if a > 0.0:
        average = jax.tree.map(lambda m, o: (1.0 - a) * m + a * o, selection.average, online)
        selection = selection._replace(average=average)
    if not config.validates_at(step, budget):
        return selection, {}, None
    from irldrive.eval.rollouts import greedy_validation

    candidates = {"online": online}
    if a > 0.0:
        candidates["average"] = selection.average
    scores: dict[str, ValidationScore] = {}
    kept = None
    for name, network in candidates.items():
        score = greedy_validation(
            network,
            reward,
            params,
            episodes=config.validation_episodes,
            seed=config.validation_seed,
            pad=pad,
        )
        scores[name] = score
        safety = score.collision_free if config.validation_metric == "collisions" else 0.0
        key = np.asarray([safety, score.mean_return], np.float32)
        if tuple(key) >= tuple(np.asarray(selection.best_score)):
            selection = selection._replace(best=network, best_score=jnp.asarray(key))
            kept = name
    return selection, scores, kept


def validation_record(scores: dict[str, ValidationScore], kept: str | None) -> dict[str, Any]:
    """The metrics.jsonl fields of a chunk's validation (None where the chunk was not validated)."""
    online, average = scores.get("online"), scores.get("average")
    return {
        "validation_return": None if online is None else online.mean_return,
        "validation_collision_free": None if online is None else online.collision_free,
        "average_validation_return": None if average is None else average.mean_return,
        "average_validation_collision_free": None if average is None else average.collision_free,
        "validation_best": kept,  # the network the session keeps so far: "online", "average" or None
    }
