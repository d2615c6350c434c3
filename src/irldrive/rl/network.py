"""The Q-network of the paper: 208 binary features -> 160 ReLU -> 160 ReLU -> 3 action values.

`QNetwork` is an equinox module whose leaves are all arrays (the layer sizes are static fields), so it
travels through `jax.jit`, `lax.scan` carries and optax as it is, with no partitioning.

The input is one-hot per sensor, so the first layer `phi @ W1 + b1` equals `b1` plus the sum of the 13
rows of W1 picked by the bins. `q_values_from_bins` (what training, acting and evaluation call) takes
that sum instead of multiplying all 208 inputs, and `FeatureLayer` stores W1 as (in, out) rows so that
the 13 rows are contiguous and their gradient is a scatter-add of rows (faster than the dense product
on CPU; `benchmarks/learner_speed.py`). `q_values` keeps the dense product for inputs that are not
one-hot.
"""

from __future__ import annotations

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp

from irldrive.sim.sensors import feature_index

N_ACTIONS = 3
"""The simulator's actions: 0 straight, 1 steer left, 2 steer right."""


class FeatureLayer(eqx.Module):
    """The input layer: phi @ weight + bias, with the weight as (in, out) rows, one per feature."""

    weight: jax.Array
    """(in_features, out_features) float32: row i is what feature i adds to the first hidden layer."""
    bias: jax.Array
    """(out_features,) float32."""
    in_features: int = eqx.field(static=True)
    out_features: int = eqx.field(static=True)

    def __call__(self, features: jax.Array) -> jax.Array:
        """Dense: (..., in_features) float32 -> (..., out_features) float32."""
        return features @ self.weight + self.bias

    def from_active(self, active: jax.Array) -> jax.Array:
        """The same for one-hot inputs given by the indices of their active features:
        (..., k) int32 -> (..., out_features) float32, bias + the sum of the k rows."""
        return jnp.take(self.weight, active, axis=0).sum(axis=-2) + self.bias


class QNetwork(eqx.Module):
    """A fully connected network from features to one value per action (its expected return)."""

    layers: tuple[FeatureLayer | eqx.nn.Linear, ...]
    """Input layer (a FeatureLayer: weight (in, out)), then the hidden and output layers
    (`eqx.nn.Linear`: weight (out, in)); float32, biases (out,)."""
    n_bins: int = eqx.field(static=True)
    """Bins per sensor of the one-hot input (16)."""

    @property
    def n_features(self) -> int:
        """Input size (208)."""
        return self.layers[0].in_features  # type: ignore[return-value]

    @property
    def n_actions(self) -> int:
        """Actions (3)."""
        return self.layers[-1].out_features  # type: ignore[return-value]

    @property
    def hidden(self) -> tuple[int, ...]:
        """Widths of the hidden layers."""
        return tuple(int(layer.out_features) for layer in self.layers[:-1])

    def q_values(self, features: jax.Array) -> jax.Array:
        """The dense forward pass: (..., n_features) float32 -> (..., n_actions) float32."""
        first = self.layers[0]
        assert isinstance(first, FeatureLayer)
        return self._above_first(first(features))

    def q_values_from_bins(self, bins: jax.Array) -> jax.Array:
        """Q-values of the one-hot features of `bins`: (..., n_sensors) int -> (..., n_actions) float32.

        Equal to `q_values(features_from_bins(bins))` up to the order of the float sums."""
        first = self.layers[0]
        assert isinstance(first, FeatureLayer)
        return self._above_first(first.from_active(feature_index(bins.astype(jnp.int32), self.n_bins)))

    def _above_first(self, h: jax.Array) -> jax.Array:
        """ReLU of the first layer's output, then the layers above it."""
        for layer in self.layers[1:]:
            assert isinstance(layer, eqx.nn.Linear) and layer.bias is not None
            h = jax.nn.relu(h) @ layer.weight.T + layer.bias
        return h


def init_q_network(
    key: jax.Array,
    *,
    n_features: int,
    n_actions: int,
    hidden: tuple[int, ...],
    n_bins: int,
) -> QNetwork:
    """A fresh network with equinox's default (uniform fan-in) initialisation, as torch's Linear
    (the input layer: the same draw as `eqx.nn.Linear`, stored transposed)."""
    sizes = (n_features, *hidden, n_actions)
    keys = jax.random.split(key, len(sizes) - 1)
    linear = [eqx.nn.Linear(i, o, key=k) for i, o, k in zip(sizes[:-1], sizes[1:], keys, strict=True)]
    first = linear[0]
    assert first.bias is not None
    feature_layer = FeatureLayer(
        weight=first.weight.T, bias=first.bias, in_features=n_features, out_features=sizes[1]
    )
    return QNetwork(layers=(feature_layer, *linear[1:]), n_bins=n_bins)


def network_flops(*, n_features: int, n_actions: int, hidden: tuple[int, ...]) -> int:
    """Multiply-add FLOPs (2 per MAC) of one dense forward pass of one input."""
    sizes = (n_features, *hidden, n_actions)
    return sum(2 * i * o for i, o in itertools.pairwise(sizes))
