"""The shipped ground-truth rewards and resolving a reward given by name or file.

The linear ones are files (`rewards/*.toml`), each documenting its reward in its comments; the
nonlinear ones are functions of phi (`nonlinear.NONLINEAR`). All share two traits so that each is a
fair test: a collision is bad (every surviving step earns something, so a crash forfeits the rest of the
episode, and an obstacle within 4.8 m straight ahead costs -1), and the optimal behaviours differ
(keep the right lane; keep the centre lane; keep the most free road ahead, in any lane).
"""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np

from irldrive.errors import UserError
from irldrive.groundtruth.nonlinear import NONLINEAR
from irldrive.rewards import LinearReward, StateReward, load_weights
from irldrive.sim.params import SimParams

REWARDS_DIR = Path(__file__).resolve().parent / "rewards"
"""Folder of the shipped reward files (package data)."""


def shipped_rewards() -> dict[str, Path]:
    """{name: path} of the shipped reward files, sorted by name (the name is the file's stem)."""
    return {p.stem: p for p in sorted(REWARDS_DIR.glob("*.toml"))}


def reward_names() -> tuple[str, ...]:
    """Every shipped ground truth's name: the linear files', then the nonlinear ones'."""
    return (*shipped_rewards(), *NONLINEAR)


def resolve_reward(spec: str | Path, params: SimParams) -> tuple[str, StateReward]:
    """(name, reward) of a shipped reward's name or of a `.toml`/`.npy` file of weights (a
    `LinearReward` of float32 weights).

    A file's name is its stem. UserError for an unknown name, a missing or malformed file, or a
    reward that weighs nothing (all zero: no behaviour is better than another under it).
    """
    shipped = shipped_rewards()
    text = str(spec)
    if text in NONLINEAR:
        return text, NONLINEAR[text](params)
    if text in shipped:
        name, path = text, shipped[text]
    else:
        path = Path(spec)
        if path.suffix not in (".toml", ".npy"):
            raise UserError(
                f"reward {text!r}: expected a shipped reward ({', '.join(reward_names())}) or a .toml/.npy file"
            )
        name = path.stem
    weights = load_weights(path, params)
    if not np.any(weights):
        raise UserError(f"{path}: every weight is zero; a ground-truth reward must prefer something")
    return name, LinearReward(weights=jnp.asarray(weights), n_bins=params.n_bins)
