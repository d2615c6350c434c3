"""A learned nonlinear reward of the state: a small network on phi, and its file.

    r(s') = scale * softplus(f(phi(s')))

f is an MLP (208 -> hidden ReLU layers -> 1, the Q-network's layers with one output), trained by
`irldrive.irl.methods.adversarial` as the logit of a discriminator between the expert's states and
the learner's. softplus(f) = -log(1 - D) is GAIL's reward form: positive, so that every step
survived earns something, as under the shipped ground truths (Kostrikov et al. 2019 discuss this
survival bias). `scale` (> 0) sets its mean over the expert's states to 1, which changes no optimal
policy and keeps the DQN's targets of the same size in every IRL iteration.

File: one `.npz` (arrays + a JSON header), written atomically; `load_reward_net` rebuilds the module
bit for bit and refuses a file of another format or shape.
"""

from __future__ import annotations

import json
import zipfile
from functools import partial
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from irldrive.errors import UserError
from irldrive.io import atomic_save_npz
from irldrive.rewards import StateReward
from irldrive.rl.network import QNetwork, init_q_network

FORMAT = "irldrive-reward-net-1"
FILE = "reward_net.npz"
"""The file name of a reward network in a run folder (beside or instead of weights.npy)."""


class RewardNet(StateReward):
    """scale * softplus(f(phi(s'))) with f a one-output network on the one-hot features."""

    net: QNetwork
    """f: n_features -> hidden -> 1 (`QNetwork` with one output)."""
    scale: jax.Array
    """() float32 > 0."""
    n_bins: int = eqx.field(static=True)

    def logit(self, bins: jax.Array) -> jax.Array:
        """f(phi(s)): (..., n_sensors) int -> (...) float32, the discriminator's logit."""
        return self.net.q_values_from_bins(bins)[..., 0]

    def __call__(self, bins: jax.Array) -> jax.Array:
        return self.scale * jax.nn.softplus(self.logit(bins))

    @property
    def hidden(self) -> tuple[int, ...]:
        return self.net.hidden


def init_reward_net(key: jax.Array, *, n_features: int, n_bins: int, hidden: tuple[int, ...]) -> RewardNet:
    """A fresh reward network (equinox's default initialisation), scale 1."""
    net = init_q_network(key, n_features=n_features, n_actions=1, hidden=hidden, n_bins=n_bins)
    return RewardNet(net=net, scale=jnp.float32(1.0), n_bins=n_bins)


def save_reward_net(path: Path | str, reward: RewardNet) -> None:
    """Write the network's leaves and shape to `path` (.npz), atomically."""
    meta = {
        "format": FORMAT,
        "n_features": reward.net.n_features,
        "hidden": list(reward.hidden),
        "n_bins": reward.n_bins,
    }
    arrays = {f"leaf_{i:04d}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(reward))}
    arrays["meta"] = np.asarray(json.dumps(meta))
    atomic_save_npz(Path(path), arrays)


def load_reward_net(path: Path | str, *, n_features: int | None = None) -> RewardNet:
    """The network `save_reward_net` wrote. UserError naming the file if it is missing, of another
    format, or (with n_features) made for another feature space."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such reward network file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
        if meta.get("format") != FORMAT:
            raise UserError(
                f"{path}: expected a reward network of format {FORMAT}, got {meta.get('format')!r}"
            )
        n_features_stored, n_bins = int(meta["n_features"]), int(meta["n_bins"])
        hidden = tuple(int(h) for h in meta["hidden"])
    # (json's JSONDecodeError is a ValueError)
    except (ValueError, OSError, KeyError, TypeError, zipfile.BadZipFile) as e:
        raise UserError(f"{path}: not a readable reward network ({e})") from None
    if n_features is not None and n_features_stored != n_features:
        raise UserError(f"{path}: a reward of {n_features_stored} features, expected {n_features}")
    template = jax.eval_shape(
        partial(init_reward_net, n_features=n_features_stored, n_bins=n_bins, hidden=hidden),
        jax.random.key(0),
    )
    stored = [arrays.get(f"leaf_{i:04d}") for i in range(len(jax.tree.leaves(template)))]
    for i, (s, t) in enumerate(zip(stored, jax.tree.leaves(template), strict=True)):
        if s is None or s.shape != t.shape or s.dtype != t.dtype:
            got = "nothing" if s is None else f"{s.dtype}{list(s.shape)}"
            raise UserError(f"{path}: array {i} is {got}, expected {t.dtype}{list(t.shape)}")
    return jax.tree.unflatten(jax.tree.structure(template), [jnp.asarray(x) for x in stored])
