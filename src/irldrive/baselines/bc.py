"""Behaviour cloning: a classifier from the features phi of a state to the action the expert took in it.

The supervised approach the paper's introduction argues against: it copies the expert's actions in
the states the expert visited, with no notion of why, so it is only as good as those states cover the
ones the learner meets (it never sees the consequences of its own mistakes).

The classifier is the DQN's own network (`irldrive.rl.network.QNetwork`: 208 one-hot inputs, the same
hidden ReLU layers, 3 outputs) read as logits, trained with softmax cross-entropy and Adam on uniform
minibatches of the (state, action) pairs of a `Trajectories`. Because it is a QNetwork, its policy is
the DQN's greedy policy (argmax of the logits), and every rollout helper for Q-networks serves it
(`rollout_greedy` compiles once for all of them).

Compilation. The (state, action) table is padded to a power of two rows and minibatches are drawn
from its first n rows with n a traced argument, so datasets of different sizes (1 to 90
demonstrations) share one compiled training step per padded size.
"""

from __future__ import annotations

import math
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from irldrive.data.trajectories import Trajectories
from irldrive.errors import UserError
from irldrive.eval.rollouts import greedy_policy
from irldrive.rl.network import N_ACTIONS, QNetwork, init_q_network
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import Policy

STEPS_PER_CALL = 64
"""Minibatch updates per compiled call (a `lax.scan`); the last call may run a few extra."""


def state_action_pairs(trajectories: Trajectories) -> tuple[np.ndarray, np.ndarray]:
    """(bins (M, n_sensors) int32, actions (M,) int32) of every state in which an action was taken
    (all but each episode's last state)."""
    acting = trajectories.actions >= 0
    return trajectories.bins[acting], trajectories.actions[acting]


def _loss(net: QNetwork, bins: jax.Array, actions: jax.Array) -> jax.Array:
    logits = net.q_values_from_bins(bins)
    return jnp.mean(optax.softmax_cross_entropy_with_integer_labels(logits, actions))


@partial(jax.jit, static_argnames=("optimizer", "batch_size"), donate_argnums=(0, 1))
def _train_steps(
    net: QNetwork,
    opt_state: optax.OptState,
    key: jax.Array,
    bins: jax.Array,
    actions: jax.Array,
    n_rows: jax.Array,
    *,
    optimizer: optax.GradientTransformation,
    batch_size: int,
) -> tuple[QNetwork, optax.OptState, jax.Array]:
    """STEPS_PER_CALL Adam steps on minibatches drawn uniformly from rows [0, n_rows); returns the
    network, the optimizer state and the mean minibatch loss."""

    def body(carry, k):  # type: ignore[no-untyped-def]
        net, opt_state = carry
        idx = jax.random.randint(k, (batch_size,), 0, n_rows)
        loss, grads = jax.value_and_grad(_loss)(net, bins[idx], actions[idx])
        updates, opt_state = optimizer.update(grads, opt_state, net)
        return (eqx.apply_updates(net, updates), opt_state), loss

    (net, opt_state), losses = jax.lax.scan(body, (net, opt_state), jax.random.split(key, STEPS_PER_CALL))
    return net, opt_state, jnp.mean(losses)


@jax.jit
def _predict(net: QNetwork, bins: jax.Array) -> jax.Array:
    return jnp.argmax(net.q_values_from_bins(bins), axis=-1).astype(jnp.int32)


def train_bc(
    trajectories: Trajectories,
    params: SimParams,
    *,
    epochs: int,
    seed: int,
    hidden: tuple[int, ...] = (160, 160),
    batch_size: int = 256,
    learning_rate: float = 1e-3,
) -> QNetwork:
    """A behaviour-cloning classifier of the expert's actions in `trajectories`.

    epochs: passes over the M (state, action) pairs, i.e. about epochs * M / batch_size Adam steps
    (rounded up to whole calls of STEPS_PER_CALL); minibatches of min(batch_size, M) pairs drawn
    uniformly with replacement. seed: the network's initialisation and the minibatches.
    UserError if the demonstrations' features (sensors x bins) differ from `params`' or hold no action.
    """
    if (trajectories.params.n_sensors, trajectories.params.n_bins) != (params.n_sensors, params.n_bins):
        raise UserError(
            f"demonstrations have {trajectories.params.n_sensors} sensors x {trajectories.params.n_bins} "
            f"bins, the simulator {params.n_sensors} x {params.n_bins}"
        )
    for name, value in (("epochs", epochs), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    bins, actions = state_action_pairs(trajectories)
    if bins.shape[0] == 0:
        raise UserError("the demonstrations hold no (state, action) pair to clone")
    return fit_classifier(
        bins,
        actions,
        params,
        updates=math.ceil(epochs * bins.shape[0] / min(batch_size, bins.shape[0])),
        seed=seed,
        hidden=hidden,
        batch_size=batch_size,
        learning_rate=learning_rate,
    )


def fit_classifier(
    bins: np.ndarray,
    actions: np.ndarray,
    params: SimParams,
    *,
    updates: int,
    seed: int,
    hidden: tuple[int, ...] = (160, 160),
    batch_size: int = 256,
    learning_rate: float = 1e-3,
) -> QNetwork:
    """A freshly initialised QNetwork fitted to (state, action) pairs: bins (M, n_sensors) int,
    actions (M,) int in {0, 1, 2}. `updates` Adam steps (rounded up to whole calls of STEPS_PER_CALL)
    on minibatches of min(batch_size, M) pairs drawn uniformly with replacement; `seed` draws the
    initial weights and the minibatches. ValueError on empty or mismatched input."""
    if bins.ndim != 2 or bins.shape[1] != params.n_sensors or actions.shape != bins.shape[:1]:
        raise ValueError(
            f"expected bins (M, {params.n_sensors}) and actions (M,), got {bins.shape} and {actions.shape}"
        )
    for name, value in (("updates", updates), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not (learning_rate > 0 and math.isfinite(learning_rate)):
        raise ValueError(f"learning_rate must be a positive number, got {learning_rate!r}")
    m = bins.shape[0]
    if m == 0:
        raise ValueError("no (state, action) pair to fit")
    padded = max(1024, 1 << (m - 1).bit_length())
    bins_p = np.zeros((padded, params.n_sensors), np.int32)
    bins_p[:m] = bins
    actions_p = np.zeros(padded, np.int32)
    actions_p[:m] = actions

    k_net, k_train = jax.random.split(jax.random.key(seed))
    net = init_q_network(
        k_net, n_features=params.n_features, n_actions=N_ACTIONS, hidden=tuple(hidden), n_bins=params.n_bins
    )
    optimizer = _optimizer(learning_rate)
    opt_state = optimizer.init(net)
    batch = min(batch_size, m)
    n_calls = max(1, math.ceil(updates / STEPS_PER_CALL))
    bins_j, actions_j, n_rows = jnp.asarray(bins_p), jnp.asarray(actions_p), jnp.int32(m)
    for i in range(n_calls):
        net, opt_state, _ = _train_steps(
            net,
            opt_state,
            jax.random.fold_in(k_train, i),
            bins_j,
            actions_j,
            n_rows,
            optimizer=optimizer,
            batch_size=batch,
        )
    return net


_OPTIMIZERS: dict[float, optax.GradientTransformation] = {}


def _optimizer(learning_rate: float) -> optax.GradientTransformation:
    # One optimizer object per learning rate: it is a static argument of the compiled step, so a fresh
    # object per call would compile the step again.
    if learning_rate not in _OPTIMIZERS:
        _OPTIMIZERS[learning_rate] = optax.adam(learning_rate)
    return _OPTIMIZERS[learning_rate]


def bc_accuracy(net: QNetwork, trajectories: Trajectories) -> float:
    """Share of the (state, action) pairs of `trajectories` where the classifier's argmax is the
    expert's action."""
    bins, actions = state_action_pairs(trajectories)
    if bins.shape[0] == 0:
        raise UserError("the trajectories hold no (state, action) pair")
    predicted = np.asarray(_predict(net, jnp.asarray(bins)))
    return float(np.mean(predicted == actions))


def bc_policy(net: QNetwork) -> Policy:
    """The cloned policy: the classifier's most likely action, from the features only."""
    return greedy_policy(net)
