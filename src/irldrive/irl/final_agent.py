"""The final agent: an `irldrive train` run on the final weights once the IRL loop is done (`[final]`).

The paper evaluates "the DQN [trained] using the rewards computed by the final weights" (section 3b),
so the experiment trains a fresh DQN (`final.dqn`, configs/dqn/final_agent.toml) on w(N), the unit
reward of the loop's final policy's RL step (of the chosen one for `irl.final_policy = "closest"`).
The weights figure, the loop's final policy and this agent thus share one reward; the loop's policy
is evaluated beside it (`loop_agent`). The run is `<run>/final/`, made and trained by the same
functions as `irldrive train` (`irldrive.commands.train`), so a killed one continues from its
checkpoint; the run's q_network.npz becomes the agent's.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from irldrive.commands.train import read_run, start_run, train_run
from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig
from irldrive.io import atomic_write_bytes
from irldrive.irl.loop import IRLHistory, final_choice, load_iteration_network
from irldrive.rewards import StateReward, load_reward, reward_vector
from irldrive.rl.checkpoint import load_q_network
from irldrive.rl.network import QNetwork
from irldrive.runfiles import CONFIG_FILE, Q_NETWORK_FILE, final_dir, irl_dir, iteration_dir, reward_file

Agent = list[tuple[QNetwork, float]]
"""A policy as its component networks with their probabilities (one network, or a mixture)."""


def final_iteration(config: ExperimentConfig, history: IRLHistory) -> int:
    """The IRL iteration whose reward the final agent trains on (the loop's final policy's)."""
    choice = final_choice(config, history)
    if len(choice) != 1:
        raise UserError("final.retrain: the loop's final policy is a mixture; set final.retrain = false")
    return next(iter(choice))


def final_weights_file(run: Path | str, i: int) -> Path:
    """The reward file of RL step i of a run (a linear method's unit w(i) in weights.npy; the loop
    writes it before the step trains)."""
    return reward_file(iteration_dir(irl_dir(run), i))


def train_final_agent(
    config: ExperimentConfig,
    history: IRLHistory,
    run: Path | str,
    *,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> QNetwork:
    """Train (or continue, or read back) the final agent of a finished loop in `<run>/final/`; the
    run's q_network.npz becomes its network. A final/ of another DQN or reward is refused."""
    i = final_iteration(config, history)
    folder = final_dir(run)
    weights_file = final_weights_file(run, i)
    w = load_reward(weights_file, config.sim)
    if (folder / CONFIG_FILE).exists():
        dqn, sim, stored, _ = read_run(folder)
        if (
            dqn != config.final.dqn
            or sim != config.sim
            or not np.array_equal(reward_vector(stored), reward_vector(w))
        ):
            raise UserError(
                f"{folder}: holds a final agent of another config or reward; delete it to retrain"
            )
    else:
        start_run(folder, config.final.dqn, config.sim, w, source=weights_file.relative_to(run).as_posix())
    if not (folder / Q_NETWORK_FILE).exists():  # written last: the run is finished
        log(f"final agent: a DQN on reward {i} for {config.final.dqn.total_steps:,} env steps in {folder}")
        train_run(folder, progress=progress, eval_episodes=0, log=log)
    atomic_write_bytes(Path(run) / Q_NETWORK_FILE, (folder / Q_NETWORK_FILE).read_bytes())
    return load_q_network(folder / Q_NETWORK_FILE)[0]


def own_reward(
    config: ExperimentConfig, history: IRLHistory, run: Path | str
) -> tuple[int, StateReward] | None:
    """(i, reward i): the reward the evaluated agent and the loop's final policy were trained on
    (a linear one of unit norm), when that policy is a single iteration's; None for a mixture, whose
    components each had their own."""
    choice = final_choice(config, history)
    if len(choice) != 1:
        return None
    i = next(iter(choice))
    return i, load_reward(final_weights_file(run, i), config.sim)


def loop_agent(config: ExperimentConfig, history: IRLHistory, run: Path | str) -> Agent:
    """The loop's own final policy (`irl.final_policy`) as its networks and probabilities."""
    return [(load_iteration_network(irl_dir(run), i), p) for i, p in final_choice(config, history).items()]


def final_agent(config: ExperimentConfig, history: IRLHistory, run: Path | str) -> Agent:
    """The agent the experiment evaluates: the retrained DQN (`final.retrain`) or the loop's policy."""
    if not config.final.retrain:
        return loop_agent(config, history, run)
    path = final_dir(run) / Q_NETWORK_FILE
    if not path.exists():
        raise UserError(f"{path}: missing; the final agent is not trained yet (run `irldrive irl --resume`)")
    return [(load_q_network(path)[0], 1.0)]
