"""Batched rollouts of a policy: one episode per road, all roads in one jitted `lax.scan`.

A policy is a pure function `policy(key, state, obs) -> action` for one road (vmapped here), where
`obs` is the `Observation` of `state`. Scripted experts read the state; learned policies read only
`obs.bins` (the features), which is all the agent is allowed to see.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from irldrive.sim.core import Observation, observe, step, step_info
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState

Policy = Callable[[jax.Array, SimState, Observation], jax.Array]
"""(key, state of one road, its observation) -> action, a () int32 in {0, 1, 2}."""


class EpisodeBatch(NamedTuple):
    """E episodes of at most T = max_steps steps. Index t in [0, T] is the state s_t; step t takes
    the action actions[:, t] in s_t. Entries past an episode's end repeat its last state and are
    masked out by `valid`."""

    bins: jax.Array
    """(E, T+1, n_sensors) int32: the bin of each sensor in s_t."""
    distances: jax.Array
    """(E, T+1, n_sensors) float32: the sensor readings in s_t (m)."""
    ego: jax.Array
    """(E, T+1, 3) float32: x, y, heading of the agent (m, m, rad)."""
    cars: jax.Array
    """(E, T+1, max_cars, 5) float32: x, y, heading, length, width of each car slot."""
    car_active: jax.Array
    """(E, T+1, max_cars) bool: which car slots hold a car."""
    lane: jax.Array
    """(E, T+1) int32: the agent's lane."""
    lateral_offset: jax.Array
    """(E, T+1) float32: offset from that lane's centre (m)."""
    actions: jax.Array
    """(E, T) int32: the action taken in s_t (repeated after the end; masked by valid[:, 1:])."""
    valid: jax.Array
    """(E, T+1) bool: s_t belongs to the episode (t <= its length)."""
    collision: jax.Array
    """(E,) bool: the episode ended in a collision."""
    length: jax.Array
    """(E,) int32: steps taken (the last state is s_length)."""


@partial(jax.jit, static_argnames=("policy",))
def rollout_episodes(policy: Policy, key: jax.Array, initial: SimState, params: SimParams) -> EpisodeBatch:
    """Run one episode from each initial state (a batched SimState with E roads) to its end.

    Deterministic given `key`: road e uses its own stream split from it.
    """
    n_envs = initial.t.shape[0]
    act = jax.vmap(policy)
    stepper = jax.vmap(lambda k, s, a: step(k, s, a, params))
    info_of = jax.vmap(lambda s: step_info(s, params))

    def record(state: SimState, obs: Observation) -> dict[str, jax.Array]:
        info = info_of(state)
        return {
            "bins": obs.bins,
            "distances": obs.distances,
            "ego": info.ego,
            "cars": info.cars,
            "car_active": info.car_active,
            "lane": info.lane,
            "lateral_offset": info.lateral_offset,
        }

    obs0 = jax.vmap(lambda s: observe(s, params))(initial)

    def body(carry, key_t):
        state, obs, done, collided = carry
        k_act, k_step = jax.random.split(key_t)
        action = act(jax.random.split(k_act, n_envs), state, obs)
        new_state, out = stepper(jax.random.split(k_step, n_envs), state, action)
        new_obs = Observation(out.distances, out.bins)
        keep = lambda new, old: jnp.where(  # noqa: E731
            done.reshape(done.shape + (1,) * (new.ndim - 1)), old, new
        )
        state = jax.tree.map(keep, new_state, state)
        obs = jax.tree.map(keep, new_obs, obs)
        collided = collided | (~done & out.terminated)
        now_done = done | out.terminated | out.truncated
        return (state, obs, now_done, collided), (record(state, obs), action, ~done)

    init = (initial, obs0, jnp.zeros(n_envs, bool), jnp.zeros(n_envs, bool))
    (_, _, _, collided), (recs, actions, stepped) = jax.lax.scan(
        body, init, jax.random.split(key, params.max_steps)
    )
    first = record(initial, obs0)
    swap = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731  (T, E, ...) -> (E, T, ...)
    fields = {k: jnp.concatenate([first[k][:, None], swap(recs[k])], axis=1) for k in first}
    stepped = swap(stepped)  # (E, T): step t was taken
    valid = jnp.concatenate([jnp.ones((n_envs, 1), bool), stepped], axis=1)
    return EpisodeBatch(
        **fields,
        actions=swap(actions).astype(jnp.int32),
        valid=valid,
        collision=collided,
        length=jnp.sum(stepped, axis=1).astype(jnp.int32),
    )


def random_policy(key: jax.Array, state: SimState, obs: Observation) -> jax.Array:
    """Uniformly random steering."""
    del state, obs
    return jax.random.randint(key, (), 0, 3, dtype=jnp.int32)


def straight_policy(key: jax.Array, state: SimState, obs: Observation) -> jax.Array:
    """Never steer."""
    del key, state, obs
    return jnp.int32(0)
