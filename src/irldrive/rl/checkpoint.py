"""Checkpoints and saved Q-networks: one `.npz` each (arrays + a JSON header), written atomically.

A checkpoint holds every leaf of the TrainState (networks, optimizer state, replay, roads, RNG key,
counters) and of the session's Selection (`irldrive.rl.selection`), the reward (its leaves) and the
configs, so `--resume` continues the session bit for bit. A saved Q-network
holds the online network's leaves and what is needed to rebuild it (layer sizes, simulator params).
Loading checks every leaf's shape against the network the config describes: a file of another network
shape is a UserError naming both shapes, never a broadcast or a crash deep inside JAX.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import jax
import numpy as np

from irldrive.config import from_dict, to_dict
from irldrive.errors import UserError
from irldrive.io import atomic_save_npz
from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import TrainState, init_train_state
from irldrive.rl.network import N_ACTIONS, QNetwork, init_q_network
from irldrive.rl.selection import Selection, start_selection
from irldrive.sim.params import SimParams

# 5: optax's optimizer state, the session's Selection apart from the TrainState, fewer DQN options
FORMAT = "irldrive-dqn-checkpoint-5"
NETWORK_FORMAT = "irldrive-q-network-3"  # 3: fewer DQN options in the saved config


def _leaves(tree: Any) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def _plain(state: TrainState) -> TrainState:
    """The state with its PRNG key as raw uint32 data (what a file can hold)."""
    return state._replace(key=jax.random.key_data(state.key))


def save_checkpoint(
    path: Path | str,
    state: TrainState,
    *,
    selection: Selection,
    weights: np.ndarray,
    config: DQNConfig,
    params: SimParams,
) -> None:
    """Write the learner's state and the session's selection atomically to `path` (.npz)."""
    meta = {"format": FORMAT, "dqn": to_dict(config), "sim": params.to_dict()}
    arrays = {f"leaf_{i:04d}": leaf for i, leaf in enumerate(_leaves(_plain(state)))}
    arrays.update({f"selection_{i:04d}": leaf for i, leaf in enumerate(_leaves(selection))})
    arrays["weights"] = np.asarray(weights, np.float32)
    arrays["meta"] = np.asarray(json.dumps(meta))
    atomic_save_npz(Path(path), arrays)


def _read_npz(path: Path, expected_format: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if not path.exists():
        raise UserError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
    # (json's JSONDecodeError is a ValueError)
    except (ValueError, OSError, KeyError, zipfile.BadZipFile) as e:
        raise UserError(f"{path}: not a readable irldrive file ({e})") from None
    found = meta.get("format") if isinstance(meta, dict) else None
    if found != expected_format:
        kind = expected_format.rsplit("-", 1)[0]
        if isinstance(found, str) and found.startswith(kind + "-"):
            raise UserError(
                f"{path}: written by an older irldrive (format {found}; this one reads {expected_format}): "
                "train it again"
            )
        raise UserError(f"{path}: expected a file of format {expected_format}, got {found!r}")
    return meta, arrays


def _configs(meta: dict[str, Any], path: Path) -> tuple[DQNConfig, SimParams]:
    config = from_dict(DQNConfig, meta["dqn"], where=f"{path} [dqn]")
    return config, from_dict(SimParams, meta["sim"], where=f"{path} [sim]")


def _check_shapes(path: Path, stored: list[np.ndarray], template: Sequence[Any], what: str) -> None:
    """`template`: arrays or `jax.ShapeDtypeStruct`s (only shapes and dtypes are read)."""
    if len(stored) != len(template):
        raise UserError(f"{path}: holds {len(stored)} arrays, but {what} has {len(template)}")
    for i, (s, t) in enumerate(zip(stored, template, strict=True)):
        if s.shape != t.shape or s.dtype != t.dtype:
            raise UserError(
                f"{path}: array {i} is {s.dtype}{list(s.shape)}, but {what} expects {t.dtype}{list(t.shape)}"
            )


def load_session(
    path: Path | str, *, config: DQNConfig, params: SimParams
) -> tuple[TrainState, Selection, np.ndarray]:
    """Read a checkpoint written for `config` and `params`; returns (state, selection, weights)."""
    path = Path(path)
    meta, arrays = _read_npz(path, FORMAT)
    saved_config, saved_params = _configs(meta, path)
    if saved_config.hidden != config.hidden:
        raise UserError(
            f"{path}: written for a Q-network with hidden layers {list(saved_config.hidden)}, "
            f"but the config asks for {list(config.hidden)}"
        )
    if saved_params.n_features != params.n_features:
        raise UserError(
            f"{path}: written for {saved_params.n_features} input features, the simulator has {params.n_features}"
        )

    def fresh() -> tuple[TrainState, Selection]:
        state = init_train_state(config, params)
        return _plain(state), start_selection(state.online)

    plain, selection = jax.eval_shape(fresh)  # shapes only, no work
    state = _unflatten(path, arrays, "leaf_", plain, "this run's config (n_envs, buffer_size, network)")
    state = state._replace(key=jax.random.wrap_key_data(state.key))
    kept = _unflatten(path, arrays, "selection_", selection, "the session's selection")
    return state, kept, arrays["weights"]


def _unflatten(path: Path, arrays: dict[str, np.ndarray], prefix: str, template: Any, what: str) -> Any:
    """The pytree shaped like `template` (shapes and dtypes only) from the arrays named prefix + index."""
    stored = [arrays[f"{prefix}{i:04d}"] for i in range(sum(k.startswith(prefix) for k in arrays))]
    _check_shapes(path, stored, jax.tree.leaves(template), what)
    return jax.tree.unflatten(jax.tree.structure(template), [jax.numpy.asarray(x) for x in stored])


def load_checkpoint(
    path: Path | str, *, config: DQNConfig, params: SimParams
) -> tuple[TrainState, np.ndarray]:
    """The learner's state and the reward weights of a checkpoint (`load_session` without the selection)."""
    state, _, weights = load_session(path, config=config, params=params)
    return state, weights


def checkpoint_configs(path: Path | str) -> tuple[DQNConfig, SimParams]:
    """The configs a checkpoint was written with."""
    path = Path(path)
    meta, _ = _read_npz(path, FORMAT)
    return _configs(meta, path)


def save_q_network(path: Path | str, network: QNetwork, *, config: DQNConfig, params: SimParams) -> None:
    """Write a trained Q-network (with the configs to rebuild it) atomically to `path` (.npz)."""
    meta = {"format": NETWORK_FORMAT, "dqn": to_dict(config), "sim": params.to_dict()}
    arrays = {f"leaf_{i:04d}": leaf for i, leaf in enumerate(_leaves(network))}
    arrays["meta"] = np.asarray(json.dumps(meta))
    atomic_save_npz(Path(path), arrays)


def load_q_network(path: Path | str) -> tuple[QNetwork, DQNConfig, SimParams]:
    """Read a Q-network written by `save_q_network`; returns (network, its DQN config, its sim params)."""
    path = Path(path)
    meta, arrays = _read_npz(path, NETWORK_FORMAT)
    config, params = _configs(meta, path)
    template = jax.eval_shape(  # shapes only, no work
        partial(
            init_q_network,
            n_features=params.n_features,
            n_actions=N_ACTIONS,
            hidden=config.hidden,
            n_bins=params.n_bins,
        ),
        jax.random.key(0),
    )
    network = _unflatten(path, arrays, "leaf_", template, f"a network of hidden layers {list(config.hidden)}")
    return network, config, params
