"""DAgger (Ross, Gordon & Bagnell 2011): behaviour cloning that asks the expert about the learner's states.

Behaviour cloning sees only the states the expert visits, so its mistakes take it where it never
learned what to do. DAgger fixes that with an expert it can query: round 0 clones the expert's own
episodes; every later round lets the current classifier drive, labels each state it reaches with the
action the expert would take there, adds those pairs to the dataset and fits a fresh classifier on
all of it.

Here the oracle is the scripted expert (`irldrive.experts.scripted`), which reads the whole
`SimState`, while the classifier (`baselines.bc.fit_classifier`: the DQN's network, 208 one-hot
inputs, read as logits) sees only the features. That makes DAgger a measurement of the features:
how well *any* memoryless policy of the paper's network on the 208 features can drive, a ceiling
that no other learner here has the means to set (`benchmarks/feature_ceiling.py`). It is not an IRL
method: it needs an expert to ask, not demonstrations.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.baselines.bc import fit_classifier
from irldrive.experts.scripted import ScriptedStyle, scripted_action
from irldrive.rl.network import QNetwork
from irldrive.sim.core import Observation, observe, step
from irldrive.sim.params import SimParams
from irldrive.sim.scenarios import seeded_road_batches
from irldrive.sim.state import SimState


class LabelledStates(NamedTuple):
    """The states of E episodes of at most T = max_steps steps, each with the expert's action in it."""

    bins: np.ndarray
    """(M, n_sensors) int32: the bins of every state in which an action was taken, episode by episode."""
    labels: np.ndarray
    """(M,) int32: the scripted expert's action in that state (whoever was driving)."""
    collisions: int
    """Episodes of the batch that ended in a collision (the driver's, not the expert's)."""


@partial(jax.jit, static_argnames=("style", "params", "expert_drives"))
def _labelled_rollout(
    net: QNetwork | None,
    key: jax.Array,
    initial: SimState,
    *,
    style: ScriptedStyle,
    params: SimParams,
    expert_drives: bool,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """One episode per road driven by the expert or by the classifier's argmax (the episodes of
    `rollout_episodes` with the same key and roads); returns per step
    the bins (T, E, n_sensors), the expert's action (T, E), whether the step was taken (T, E), and
    per road (E,) whether it ended in a collision."""
    n = initial.t.shape[0]
    expert = jax.vmap(lambda s: scripted_action(s, style=style, params=params))
    stepper = jax.vmap(lambda k, s, a: step(k, s, a, params))

    def body(carry, key_t):  # type: ignore[no-untyped-def]
        state, obs, done, crashed = carry
        _, k_step = jax.random.split(key_t)  # the key discipline of rollout_episodes: the same roads
        label = expert(state)
        if expert_drives:
            action = label
        else:
            assert net is not None
            action = jnp.argmax(net.q_values_from_bins(obs.bins), axis=-1).astype(jnp.int32)
        new_state, out = stepper(jax.random.split(k_step, n), state, action)
        # finished roads stay frozen (their later steps are masked out)
        keep = lambda new, old: jnp.where(done.reshape(done.shape + (1,) * (new.ndim - 1)), old, new)  # noqa: E731
        record = (obs.bins, label, ~done)
        state = jax.tree.map(keep, new_state, state)
        obs = jax.tree.map(keep, Observation(out.distances, out.bins), obs)
        crashed = crashed | (~done & out.terminated)
        return (state, obs, done | out.terminated | out.truncated, crashed), record

    obs0 = jax.vmap(lambda s: observe(s, params))(initial)
    init = (initial, obs0, jnp.zeros(n, bool), jnp.zeros(n, bool))
    (_, _, _, crashed), (bins, labels, taken) = jax.lax.scan(
        body, init, jax.random.split(key, params.max_steps)
    )
    return bins, labels, taken, crashed


def labelled_states(
    net: QNetwork | None,
    style: ScriptedStyle,
    params: SimParams,
    *,
    episodes: int,
    seed: int,
    batch: int = 500,
) -> LabelledStates:
    """Drive `episodes` random roads of `seed` with the classifier `net` (None: the expert itself)
    and label every state reached with the scripted expert's action, `batch` roads at a time."""
    if episodes < 1 or batch < 1:
        raise ValueError(f"episodes and batch must be >= 1, got {episodes} and {batch}")
    bins, labels, collisions = [], [], 0
    for k_run, initial in seeded_road_batches(seed, episodes, params, batch=batch):
        b, lab, taken, crashed = jax.device_get(
            _labelled_rollout(
                net,
                k_run,
                initial,
                style=style,
                params=params,
                expert_drives=net is None,
            )
        )
        # (T, E, ...) -> episode by episode, each in time order
        taken = taken.T
        bins.append(np.swapaxes(b, 0, 1)[taken])
        labels.append(lab.T[taken])
        collisions += int(np.sum(crashed))
    return LabelledStates(
        np.concatenate(bins).astype(np.int32), np.concatenate(labels).astype(np.int32), collisions
    )


class DaggerRound(NamedTuple):
    """What one round of `dagger` produced."""

    round: int
    """0 = behaviour cloning of the expert's own episodes."""
    network: QNetwork
    """The classifier fitted on the dataset so far."""
    rows: int
    """(state, action) pairs it was fitted on."""
    driver_collisions: int
    """Collisions of the driver of the episodes this round added (round 0: the expert)."""


def dagger(
    style: ScriptedStyle,
    params: SimParams,
    *,
    rounds: int,
    episodes: int,
    seed: int,
    updates: int,
    hidden: tuple[int, ...] = (160, 160),
    batch_size: int = 512,
    learning_rate: float = 1e-3,
    on_round: Callable[[DaggerRound], None] | None = None,
) -> list[DaggerRound]:
    """`rounds` rounds of DAgger with the scripted expert of `style` as the oracle.

    Each round adds `episodes` labelled episodes on fresh roads (round r uses seed + r) and fits a
    fresh classifier with `updates` Adam steps on minibatches of `batch_size` drawn from all pairs so
    far (seed + r also seeds the fit). `on_round` sees each round as it finishes (for progress).
    """
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    bins = np.zeros((0, params.n_sensors), np.int32)
    labels = np.zeros(0, np.int32)
    driver: QNetwork | None = None
    done: list[DaggerRound] = []
    for r in range(rounds):
        new = labelled_states(driver, style, params, episodes=episodes, seed=seed + r)
        bins, labels = np.concatenate([bins, new.bins]), np.concatenate([labels, new.labels])
        driver = fit_classifier(
            bins,
            labels,
            params,
            updates=updates,
            seed=seed + r,
            hidden=hidden,
            batch_size=batch_size,
            learning_rate=learning_rate,
        )
        done.append(DaggerRound(r, driver, int(labels.shape[0]), new.collisions))
        if on_round is not None:
            on_round(done[-1])
    return done
