"""mu_E: the expert's feature expectations from demonstrations, checked against the config (and
their states, for a method that learns from states)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from irldrive.data.feature_expectations import feature_expectations
from irldrive.data.trajectories import Trajectories
from irldrive.data.visits import Visits, visits_from_trajectories
from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig


def demonstrations_mu(
    demos: Trajectories, config: ExperimentConfig, *, source: str = "demonstrations"
) -> np.ndarray:
    """(n_features,) float64 mu_E of the demonstrations, discounted with dqn.gamma as the loop's mus.

    Refuses demonstrations whose simulator parameters differ from the config's [sim] (UserError naming
    `source`): features binned with other sensors or bins would make mu_E meaningless."""
    if demos.params != config.sim:
        theirs, ours = demos.params.to_dict(), config.sim.to_dict()
        diff = [k for k in ours if theirs.get(k) != ours[k]]
        raise UserError(
            f"{source}: recorded with other simulator parameters than the config's [sim] "
            f"({', '.join(f'{k}: {theirs.get(k)!r} vs {ours[k]!r}' for k in diff)})"
        )
    mu, _ = feature_expectations(demos, gamma=config.dqn.gamma)
    return np.asarray(mu, np.float64)


def expert_feature_expectations(path: Path | str, config: ExperimentConfig) -> np.ndarray:
    """`demonstrations_mu` of the demonstrations file `path` (checked before any training)."""
    if not Path(path).exists():
        raise UserError(f"{path}: no such demonstrations file (make one with `irldrive demos`)")
    return demonstrations_mu(Trajectories.load(path), config, source=str(path))


def expert_visits(path: Path | str, config: ExperimentConfig) -> Visits:
    """The states of the demonstrations file `path`, weighted by dqn.gamma (`irldrive.data.visits`)."""
    return visits_from_trajectories(Trajectories.load(path), gamma=config.dqn.gamma)
