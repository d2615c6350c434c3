"""The Q-network of the paper: 208 binary features -> 160 ReLU -> 160 ReLU -> 3 action values.

`QNetwork` is an equinox module whose leaves are all arrays (the layer sizes are static fields), so it
travels through `jax.jit` and `lax.scan` carries as it is, with no partitioning.

The input is one-hot per sensor, so the first layer `W1 @ phi + b1` equals `b1` plus the sum of the 13
columns of W1 picked by the bins. Gathering them was tried and measured twice. Gathering columns of
the (out, in) weight of an `eqx.nn.Linear` (and scatter-adding its gradient) is 2x slower than the
dense matmul over all 208 inputs at batch 32-64. Storing W1 as (in, out) rows makes the gather-sum
alone ~2.5x faster than building phi and multiplying (25 vs 65 us at batch 32) and its scatter-add
gradient ~2x faster than the dense weight gradient, yet the whole compiled update was no faster
(369 vs 369 us, `benchmarks/learner_speed.py`'s timing, one process): XLA's CPU update is bound by
a ~2.4 us dispatch per dot (11 dots and 4 YNNPACK reductions in an update) and by Adam's square roots and divisions, not by the
first layer's multiplies. So the network multiplies the one-hot features, as the paper's
architecture reads.
"""

from __future__ import annotations

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp

from irldrive.sim.sensors import features_from_bins


class QNetwork(eqx.Module):
    """A fully connected network from features to one value per action."""

    layers: tuple[eqx.nn.Linear, ...]
    """Input layer, hidden layers and output layer; weights (out, in) float32, biases (out,)."""
    n_bins: int = eqx.field(static=True)
    """Bins per sensor of the one-hot input (16)."""

    @property
    def n_features(self) -> int:
        """Input size (208)."""
        return self.layers[0].in_features  # type: ignore[return-value]

    @property
    def n_actions(self) -> int:
        """Output size (3)."""
        return self.layers[-1].out_features  # type: ignore[return-value]

    @property
    def hidden(self) -> tuple[int, ...]:
        """Widths of the hidden layers."""
        return tuple(int(layer.out_features) for layer in self.layers[:-1])  # type: ignore[arg-type]

    def q_values(self, features: jax.Array) -> jax.Array:
        """The dense forward pass: (..., n_features) float32 -> (..., n_actions) float32."""
        h = features
        for i, layer in enumerate(self.layers):
            assert layer.bias is not None  # every layer is built with a bias
            h = h @ layer.weight.T + layer.bias
            if i < len(self.layers) - 1:
                h = jax.nn.relu(h)
        return h

    def q_values_from_bins(self, bins: jax.Array) -> jax.Array:
        """Q-values of the one-hot features of `bins`: (..., n_sensors) int -> (..., n_actions) float32."""
        return self.q_values(features_from_bins(bins.astype(jnp.int32), self.n_bins))


def init_q_network(
    key: jax.Array, *, n_features: int, n_actions: int, hidden: tuple[int, ...], n_bins: int
) -> QNetwork:
    """A fresh network with equinox's default (uniform fan-in) initialisation, as torch's Linear."""
    sizes = (n_features, *hidden, n_actions)
    keys = jax.random.split(key, len(sizes) - 1)
    layers = tuple(eqx.nn.Linear(i, o, key=k) for i, o, k in zip(sizes[:-1], sizes[1:], keys, strict=True))
    return QNetwork(layers=layers, n_bins=n_bins)


def network_flops(*, n_features: int, n_actions: int, hidden: tuple[int, ...]) -> int:
    """Multiply-add FLOPs (2 per MAC) of one dense forward pass of one input."""
    sizes = (n_features, *hidden, n_actions)
    return sum(2 * i * o for i, o in itertools.pairwise(sizes))
