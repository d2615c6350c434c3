"""mu_E: the expert's feature expectations from a demonstrations file, checked against the config."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from irldrive.data.feature_expectations import feature_expectations
from irldrive.data.trajectories import Trajectories
from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig


def expert_feature_expectations(path: Path, config: ExperimentConfig) -> np.ndarray:
    """(n_features,) float64 mu_E of the demonstrations in `path`, discounted with dqn.gamma.

    Refuses (before any training) a file whose simulator parameters differ from the config's: features
    binned with other sensors or bins would make mu_E meaningless."""
    if not Path(path).exists():
        raise UserError(f"{path}: no such demonstrations file (make one with `irldrive demos`)")
    demos = Trajectories.load(path)
    if demos.params != config.sim:
        theirs, ours = demos.params.to_dict(), config.sim.to_dict()
        diff = [k for k in ours if theirs.get(k) != ours[k]]
        raise UserError(
            f"{path}: recorded with other simulator parameters than the config's [sim] "
            f"({', '.join(f'{k}: {theirs.get(k)!r} vs {ours[k]!r}' for k in diff)})"
        )
    mu, _ = feature_expectations(demos, gamma=config.dqn.gamma)
    return np.asarray(mu, np.float64)
