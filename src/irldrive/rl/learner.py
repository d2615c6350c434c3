"""The DQN update: the reward of a transition, the TD target, the Huber loss and one clipped Adam step.

The reward of the transition (s, a, s') is `r = w·phi(s')`, the features of the state *reached*. Summed
along an episode s_0, s_1, ..., s_T this gives `sum_{t>=1} gamma^(t-1) w·phi(s_t)`: the paper's
`w·mu = w·sum_{t>=0} gamma^t phi(s_t)` minus the term of s_0 (which no action can change), over gamma.
So the Q-learner maximises exactly the value the IRL's feature expectations measure, and the features
of a collision state (the last one counted in mu) are rewarded before the episode stops.

Two options of `DQNConfig` change the target and keep that agreement: `n_step` sums n rewards of the
same road before bootstrapping (cut at the episode's end), which changes only how fast values
propagate; `absorbing_collisions` makes a collision state absorbing, its reward counting for ever,
as `irldrive.data.feature_expectations` then counts its tail in mu. With `quantiles` > 0 the network
estimates quantiles of the return and `quantile_loss` replaces the Huber loss (QR-DQN); the targets
are the same, atom by atom.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from irldrive.rl.config import DQNConfig
from irldrive.rl.network import QNetwork, quantile_levels
from irldrive.rl.replay import Batch
from irldrive.sim.sensors import feature_index


def linear_reward(weights: jax.Array, bins: jax.Array, n_bins: int) -> jax.Array:
    """w·phi(s) from the bins: (n_features,) weights, (..., n_sensors) bins -> (...) float32."""
    return jnp.take(weights, feature_index(bins.astype(jnp.int32), n_bins)).sum(axis=-1)


def td_target(
    *,
    reward: jax.Array,
    terminated: jax.Array,
    next_q_target: jax.Array,
    gamma: float,
    next_q_online: jax.Array | None = None,
    absorbing: bool = False,
    discount: jax.Array | None = None,
    last_reward: jax.Array | None = None,
) -> jax.Array:
    """The bootstrapped target y = r + gamma * (1 - terminated) * V(s'), shape (B,).

    V(s') = max_a Q_target(s', a), or with `next_q_online` given (Double DQN)
    Q_target(s', argmax_a Q_online(s', a)). A truncated step is not terminated, so it bootstraps.
    With `absorbing`, a terminal s' repeats for ever with the reward of its last step: gamma * r / (1 -
    gamma) is added instead of gamma * V(s'), so y = r / (1 - gamma) for one step. An n-step target
    passes the discounted reward sum as `reward`, gamma^m as `discount` (m steps taken) and the last
    step's reward as `last_reward`. next_q_* are (B, n_actions); the rest (B,).
    """
    if next_q_online is None:
        next_v = jnp.max(next_q_target, axis=-1)
    else:
        best = jnp.argmax(next_q_online, axis=-1)
        next_v = jnp.take_along_axis(next_q_target, best[:, None], axis=-1)[:, 0]
    discount = jnp.float32(gamma) if discount is None else discount
    last_reward = reward if last_reward is None else last_reward
    # after a collision: nothing, or (absorbing) its reward for ever: r + gamma r + gamma^2 r + ...
    after_collision = last_reward / (1.0 - gamma) if absorbing else jnp.zeros_like(reward)
    return reward + discount * jnp.where(terminated, after_collision, next_v)


class NStepReturn(NamedTuple):
    """The n-step part of a target, each (B,)."""

    reward: jax.Array
    """sum_{k < m} gamma^k r_{t+k}: the discounted rewards up to the episode's end or n steps."""
    discount: jax.Array
    """gamma^m."""
    last: jax.Array
    """m - 1 (int32): the index of the state the target bootstraps from."""
    last_reward: jax.Array
    """r_{t+m-1}."""


def n_step_return(rewards: jax.Array, done: jax.Array, gamma: float) -> NStepReturn:
    """Sum (B, n) rewards until the first `done` (inclusive) or n steps: m = steps taken."""
    n = rewards.shape[1]
    ended_before = jnp.cumsum(done.astype(jnp.int32), axis=1) - done.astype(jnp.int32)
    alive = (ended_before == 0).astype(jnp.float32)  # step k belongs to the same episode as t
    powers = jnp.float32(gamma) ** jnp.arange(n, dtype=jnp.float32)
    m = jnp.sum(alive, axis=1)
    last = (m - 1).astype(jnp.int32)
    return NStepReturn(
        reward=jnp.sum(alive * powers[None, :] * rewards, axis=1),
        discount=jnp.float32(gamma) ** m,
        last=last,
        last_reward=jnp.take_along_axis(rewards, last[:, None], axis=1)[:, 0],
    )


class LossInfo(NamedTuple):
    """Diagnostics of one update."""

    loss: jax.Array
    """() Mean (importance-weighted) Huber loss of the minibatch."""
    q_mean: jax.Array
    """() Mean Q(s, a) of the minibatch."""
    td_error: jax.Array
    """(B,) y - Q(s, a) of each transition (the new priorities of a prioritised replay)."""


def dqn_loss(
    online: QNetwork,
    target: QNetwork,
    batch: Batch,
    weights: jax.Array,
    config: DQNConfig,
    importance: jax.Array | None = None,
) -> tuple[jax.Array, LossInfo]:
    """Mean Huber loss between Q_online(s, a) and the (constant) TD target of each transition
    (n-step when the batch holds n following states), each weighed by `importance` (B,) if given."""
    discount: jax.Array | None = None
    last_reward: jax.Array | None = None
    if batch.next_bins.ndim == 2:  # one step
        next_bins, terminated = batch.next_bins, batch.terminated
        reward = linear_reward(weights, next_bins, online.n_bins)
    else:
        assert batch.done is not None, "an n-step batch needs done flags"
        ret = n_step_return(linear_reward(weights, batch.next_bins, online.n_bins), batch.done, config.gamma)
        reward, discount, last_reward = ret.reward, ret.discount, ret.last_reward
        pick = ret.last[:, None]
        next_bins = jnp.take_along_axis(batch.next_bins, pick[:, :, None], axis=1)[:, 0]
        terminated = jnp.take_along_axis(batch.terminated, pick, axis=1)[:, 0]
    if config.quantiles:
        return quantile_loss(
            online, target, batch, next_bins, terminated, reward, config, importance, discount, last_reward
        )
    next_q_target = target.q_values_from_bins(next_bins)
    next_q_online = online.q_values_from_bins(next_bins) if config.double_dqn else None
    y = jax.lax.stop_gradient(
        td_target(
            reward=reward,
            terminated=terminated,
            next_q_target=next_q_target,
            next_q_online=next_q_online,
            gamma=config.gamma,
            absorbing=config.absorbing_collisions,
            discount=discount,
            last_reward=last_reward,
        )
    )
    if config.advantage_learning > 0.0:
        # Bellemare et al. 2016: lower the target of an action by alpha times its advantage gap under the
        # target network, which widens the gap between the best action and the others
        q_s = jax.lax.stop_gradient(target.q_values_from_bins(batch.bins))
        gap = jnp.max(q_s, axis=-1) - jnp.take_along_axis(q_s, batch.actions[:, None], axis=-1)[:, 0]
        y = y - config.advantage_learning * gap
    q = jnp.take_along_axis(online.q_values_from_bins(batch.bins), batch.actions[:, None], axis=-1)[:, 0]
    per_row = optax.huber_loss(q, y, delta=config.huber_delta)
    loss = jnp.mean(per_row if importance is None else importance * per_row)
    return loss, LossInfo(loss=loss, q_mean=jnp.mean(q), td_error=y - q)


def quantile_loss(
    online: QNetwork,
    target: QNetwork,
    batch: Batch,
    next_bins: jax.Array,
    terminated: jax.Array,
    reward: jax.Array,
    config: DQNConfig,
    importance: jax.Array | None = None,
    discount: jax.Array | None = None,
    last_reward: jax.Array | None = None,
) -> tuple[jax.Array, LossInfo]:
    """QR-DQN's loss (Dabney et al. 2018, eq. 10 with the Huber threshold kappa = huber_delta).

    The target distribution of transition b is the N atoms y_bj = r_b + discount_b theta_target(s'_b,
    a*)_j (`td_target` per atom, so a collision gives r alone, or the absorbing tail), where a* is the
    action of the largest mean quantile under the target network (the online network with
    `double_dqn`). With u_bij = y_bj - theta_online(s_b, a_b)_i, the loss of row b is sum_i mean_j
    |tau_i - 1{u_bij < 0}| Huber_kappa(u_bij) / kappa, at tau_i = `quantile_levels(N)`; rows are
    weighed by `importance` as in `dqn_loss`. Shapes: next_bins (B, n_sensors), terminated, reward,
    discount, last_reward (B,). The TD error given to the priorities is the mean target minus the
    mean estimate (the expected-value TD error of the two distributions)."""
    next_theta = target.quantiles_from_bins(next_bins)  # (B, A, N)
    chooser = online.q_values_from_bins(next_bins) if config.double_dqn else next_theta.mean(axis=-1)
    best = jnp.argmax(chooser, axis=-1)
    atoms = jnp.take_along_axis(next_theta, best[:, None, None], axis=1)[:, 0]  # (B, N)
    # each atom as a one-action target: td_target's max over a single column is that column
    y = jax.vmap(
        lambda column: td_target(
            reward=reward,
            terminated=terminated,
            next_q_target=column[:, None],
            gamma=config.gamma,
            absorbing=config.absorbing_collisions,
            discount=discount,
            last_reward=last_reward,
        ),
        in_axes=1,
        out_axes=1,
    )(atoms)
    y = jax.lax.stop_gradient(y)  # (B, N)
    theta = jnp.take_along_axis(online.quantiles_from_bins(batch.bins), batch.actions[:, None, None], axis=1)[
        :, 0
    ]
    u = y[:, None, :] - theta[:, :, None]  # (B, N_i, N_j)
    tau = quantile_levels(config.quantiles)
    weight = jnp.abs(tau[None, :, None] - (u < 0).astype(jnp.float32))
    huber = optax.huber_loss(u, delta=config.huber_delta) / config.huber_delta
    per_row = jnp.sum(jnp.mean(weight * huber, axis=2), axis=1)
    loss = jnp.mean(per_row if importance is None else importance * per_row)
    q = jnp.mean(theta, axis=1)
    return loss, LossInfo(loss=loss, q_mean=jnp.mean(q), td_error=jnp.mean(y, axis=1) - q)


class AdamState(NamedTuple):
    """Adam's step count and moment estimates (pytrees shaped like the network)."""

    steps: jax.Array
    """() int32: updates made."""
    mu: QNetwork
    """First-moment (mean) estimate of the gradients."""
    nu: QNetwork
    """Second-moment (uncentred variance) estimate of the gradients."""


def adam_init(params: QNetwork) -> AdamState:
    """Zero moments, count 0."""
    zeros = lambda: jax.tree.map(jnp.zeros_like, params)  # noqa: E731
    return AdamState(steps=jnp.int32(0), mu=zeros(), nu=zeros())


def clipped_adam_step(
    params: QNetwork,
    grads: QNetwork,
    state: AdamState,
    config: DQNConfig,
    learning_rate: jax.Array | None = None,
) -> tuple[QNetwork, AdamState]:
    """Clip the gradients to a global L2 norm of max_grad_norm, then one Adam step.

    The arithmetic of `optax.chain(optax.clip_by_global_norm(c), optax.adam(lr, eps=eps))` (the tests
    compare them), written as one pass per layer: optax's chain walks the ~60k parameters in several
    passes, which on CPU costs more than the network's own backward pass. The bias corrections are
    folded into two scalars (Kingma & Ba's "epsilon hat" form of section 2):
    lr (m / c1) / (sqrt(v / c2) + eps) = [lr sqrt(c2) / c1] m / (sqrt(v) + eps sqrt(c2)), which saves two
    of the five element-wise multiplies and divides per parameter (about 15 us of the update's 220).
    """
    b1, b2 = 0.9, 0.999
    leaves = jax.tree.leaves(grads)
    norm = jnp.sqrt(sum(jnp.vdot(g.ravel(), g.ravel()) for g in leaves))
    scale = jnp.where(norm < config.max_grad_norm, 1.0, config.max_grad_norm / norm)
    count = state.steps + 1
    c1 = 1.0 - b1 ** count.astype(jnp.float32)
    root_c2 = jnp.sqrt(1.0 - b2 ** count.astype(jnp.float32))
    lr = config.learning_rate if learning_rate is None else learning_rate  # a constant unless it decays
    step_size = lr * root_c2 / c1
    eps = config.adam_eps * root_c2

    def one(p: jax.Array, g: jax.Array, m: jax.Array, v: jax.Array) -> tuple[jax.Array, ...]:
        g = g * scale
        m = (1.0 - b1) * g + b1 * m
        v = (1.0 - b2) * jnp.square(g) + b2 * v
        return p - step_size * m / (jnp.sqrt(v) + eps), m, v

    flat, treedef = jax.tree.flatten(params)
    out = [
        one(*a) for a in zip(flat, leaves, jax.tree.leaves(state.mu), jax.tree.leaves(state.nu), strict=True)
    ]
    pick = lambda i: jax.tree.unflatten(treedef, [o[i] for o in out])  # noqa: E731
    return pick(0), AdamState(steps=count, mu=pick(1), nu=pick(2))


def update_step(
    online: QNetwork,
    target: QNetwork,
    opt_state: AdamState,
    batch: Batch,
    weights: jax.Array,
    config: DQNConfig,
    importance: jax.Array | None = None,
    learning_rate: jax.Array | None = None,
) -> tuple[QNetwork, AdamState, LossInfo]:
    """One gradient step on one minibatch (each row's loss weighed by `importance` (B,) if given; at
    the step size `learning_rate` () if given, else config.learning_rate); returns the new online
    network and optimizer state."""
    grads, info = jax.grad(dqn_loss, has_aux=True)(online, target, batch, weights, config, importance)
    online, opt_state = clipped_adam_step(online, grads, opt_state, config, learning_rate)
    return online, opt_state, info


def update_target(online: QNetwork, target: QNetwork, tau: float) -> QNetwork:
    """Polyak averaging, target <- tau * online + (1 - tau) * target; tau = 1 copies."""
    if tau >= 1.0:
        return online
    return jax.tree.map(lambda o, t: tau * o + (1.0 - tau) * t, online, target)
