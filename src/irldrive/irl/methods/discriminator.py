"""The discriminator of the adversarial method (`irldrive.irl.methods.adversarial`): its loss,
its training on weighted states, and the reward's scale, in JAX.

The states of each side are drawn by their weights (the discounted state distribution of
`irldrive.data.visits`): a minibatch of `batch` states from each side per Adam step, all steps in
one compiled `lax.scan` (arrays padded to powers of two, so that few shapes are compiled).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from irldrive.data.visits import Visits
from irldrive.irl.methods.adversarial import DiscriminatorSettings
from irldrive.reward_net import RewardNet
from irldrive.rewards import state_rewards
from irldrive.rl.network import QNetwork
from irldrive.sim.sensors import features_from_bins


def discriminator_loss(net: QNetwork, expert_bins: jax.Array, policy_bins: jax.Array) -> jax.Array:
    """() float32 L(f) of `irldrive.irl.methods.adversarial` on two equal-weight minibatches of bins."""
    f_e = net.q_values_from_bins(expert_bins)[..., 0]
    f_p = net.q_values_from_bins(policy_bins)[..., 0]
    return jnp.mean(jax.nn.softplus(-f_e)) + jnp.mean(jax.nn.softplus(f_p))


def gradient_penalty(
    net: QNetwork, key: jax.Array, expert_bins: jax.Array, policy_bins: jax.Array
) -> jax.Array:
    """() float32 E[(||grad_x f(x)|| - 1)^2] at x = a phi_E + (1 - a) phi_P, a ~ U(0, 1) per pair:
    the one-hot features of paired minibatch rows, mixed (f on dense inputs: `QNetwork.q_values`)."""
    n_bins = net.n_bins
    a = jax.random.uniform(key, (expert_bins.shape[0], 1))
    x = a * features_from_bins(expert_bins, n_bins) + (1.0 - a) * features_from_bins(policy_bins, n_bins)
    grads = jax.vmap(jax.grad(lambda xi: net.q_values(xi)[0]))(x)
    return jnp.mean((jnp.linalg.norm(grads, axis=-1) - 1.0) ** 2)


MIN_PADDED_STATES = 1 << 14
"""The states of each side are padded to a power of two of at least this many: the pooled history
grows every iteration, and each new size would compile the training again. Padding draws nothing
(zero weight) and costs a few more steps of the binary search per draw."""


def _padded(visits: Visits) -> tuple[jax.Array, jax.Array]:
    """(bins, cumulative weights) padded with zero weight to a power of two (few compilations)."""
    n = visits.weights.shape[0]
    size = max(1 << int(np.ceil(np.log2(max(n, 1)))), MIN_PADDED_STATES)
    bins = np.zeros((size, visits.bins.shape[1]), np.int32)
    bins[:n] = visits.bins
    weights = np.zeros(size, np.float64)
    weights[:n] = visits.weights
    cdf = np.cumsum(weights / weights.sum())
    return jnp.asarray(bins), jnp.asarray(cdf, jnp.float32)


@partial(jax.jit, static_argnames=("steps", "batch", "learning_rate", "weight_decay", "penalty"))
def _train(
    net: QNetwork,
    key: jax.Array,
    expert: tuple[jax.Array, jax.Array],
    policy: tuple[jax.Array, jax.Array],
    *,
    steps: int,
    batch: int,
    learning_rate: float,
    weight_decay: float,
    penalty: float,
) -> tuple[QNetwork, jax.Array]:
    opt = optax.adamw(learning_rate, weight_decay=weight_decay)

    def draw(key: jax.Array, side: tuple[jax.Array, jax.Array]) -> jax.Array:
        bins, cdf = side
        u = jax.random.uniform(key, (batch,)) * cdf[-1]
        # u can round up to cdf[-1]: keep it on the last state of positive weight, not the padding
        last = jnp.searchsorted(cdf, cdf[-1], side="left")
        return bins[jnp.minimum(jnp.searchsorted(cdf, u, side="right"), last)]

    def body(
        carry: tuple[QNetwork, optax.OptState], k: jax.Array
    ) -> tuple[tuple[QNetwork, optax.OptState], jax.Array]:
        net, state = carry
        k_e, k_p, k_gp = jax.random.split(k, 3)
        expert_bins, policy_bins = draw(k_e, expert), draw(k_p, policy)

        def loss_of(net: QNetwork) -> jax.Array:
            loss = discriminator_loss(net, expert_bins, policy_bins)
            if penalty > 0.0:
                loss = loss + penalty * gradient_penalty(net, k_gp, expert_bins, policy_bins)
            return loss

        loss, grads = jax.value_and_grad(loss_of)(net)
        updates, state = opt.update(grads, state, net)
        return (optax.apply_updates(net, updates), state), loss

    (net, _), losses = jax.lax.scan(body, (net, opt.init(net)), jax.random.split(key, steps))
    return net, losses


def train_discriminator(
    net: QNetwork, expert: Visits, policy: Visits, *, key: jax.Array, settings: DiscriminatorSettings
) -> tuple[QNetwork, np.ndarray]:
    """The one-output network `net` trained as the logit f of D(s) = P(expert | s), states drawn by
    their weights from each side; returns it and the (steps,) losses (with the penalty)."""
    net, losses = _train(
        net,
        key,
        _padded(expert),
        _padded(policy),
        steps=settings.steps,
        batch=settings.batch,
        learning_rate=settings.learning_rate,
        weight_decay=settings.weight_decay,
        penalty=settings.gradient_penalty,
    )
    return net, np.asarray(losses)


def pooled(policies: Sequence[Visits]) -> Visits:
    """The equal-weight mixture of the policies' state distributions."""
    return Visits(
        bins=np.concatenate([v.bins for v in policies]),
        weights=np.concatenate([v.weights / (v.weights.sum() * len(policies)) for v in policies]),
    )


def expert_mean(reward: RewardNet, expert: Visits) -> float:
    """The reward's mean over the expert's discounted state distribution."""
    values = state_rewards(reward, expert.bins)
    return float(np.sum(values * expert.weights) / np.sum(expert.weights))
