"""Generated demonstration sets: batched rollouts of the scripted expert on seeded random roads.

Episodes are rolled out in chunks of `chunk` roads, always full chunks (the last one is cut after the
rollout), so one compilation serves every chunk and episode i depends only on (seed, chunk, i): a set
of 90 episodes is the first 90 of a set of 1,000 with the same seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax

from irldrive.data.trajectories import Trajectories
from irldrive.eval.rollouts import rollout_agent
from irldrive.experts.scripted import ScriptedStyle, scripted_policy
from irldrive.sim.params import SimParams
from irldrive.sim.scenarios import random_scenarios

DEFAULT_CHUNK = 64
"""Roads rolled out together in one jitted call."""


def scripted_source(style: ScriptedStyle) -> dict[str, Any]:
    """The `source` metadata of scripted demonstrations."""
    return {"expert": "scripted", "style": style.to_dict()}


def scripted_demonstrations(
    style: ScriptedStyle,
    params: SimParams,
    *,
    episodes: int,
    seed: int,
    chunk: int = DEFAULT_CHUNK,
    on_chunk: Callable[[int], None] | None = None,
) -> Trajectories:
    """`episodes` episodes of the scripted expert on random roads drawn from `seed`.

    `on_chunk(n)` is called after each chunk with the episodes it added (for a progress bar).
    ValueError if the style does not fit params or the counts are not positive."""
    if episodes < 1 or chunk < 1:
        raise ValueError(f"episodes and chunk must be >= 1, got {episodes} and {chunk}")
    policy = scripted_policy(style, params)
    key = jax.random.key(seed)
    parts = []
    for c in range(math.ceil(episodes / chunk)):
        k_init, k_run = jax.random.split(jax.random.fold_in(key, c))
        batch = rollout_agent(policy, k_run, random_scenarios(k_init, chunk, params), params)
        n = min(chunk, episodes - c * chunk)
        batch = jax.tree.map(lambda a, n=n: a[:n], batch)  # host arrays: no program per leaf
        parts.append(Trajectories.from_episode_batch(batch, params, scripted_source(style), seed))
        if on_chunk is not None:
            on_chunk(n)
    return Trajectories.concatenate(parts)
