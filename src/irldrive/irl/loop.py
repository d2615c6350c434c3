"""The IRL loop of an experiment: `irldrive.irl.core` with irldrive's DQN as the RL step, set up
from an ExperimentConfig, in memory (`irl_in_memory`) or in a resumable run folder (`run_irl`).

Run folder layout (under `out`), each file written as soon as it exists:
    irl_state.npz          mu_E, every mu(i), its standard error, w(i), t(i), the method's state, seconds
    metrics.jsonl          one JSON record per IRL iteration
    iterations/NN/         the reward of RL step NN (a linear method's unit w in weights.npy, a reward
                           network in reward_net.npz), rl/ (its DQN session: metrics.jsonl,
                           checkpoints/, q_network.npz); iteration 00 holds pi(0)'s q_network.npz
    q_network.npz          the final policy's network (so `irldrive play/render` accept the run)
`resume=True` continues a killed run: finished iterations are read back, an interrupted RL step
continues from its own checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from irldrive.data.visits import Visits
from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig
from irldrive.io import atomic_write_text
from irldrive.irl.core import IRLHistory, IRLResult, apprenticeship_learning, final_policy
from irldrive.irl.dqn_step import DQNStep, RolloutMu
from irldrive.irl.methods import IRLMethod, IRLProblem, get_method
from irldrive.rewards import StateReward, save_reward
from irldrive.rl.checkpoint import load_q_network, save_q_network
from irldrive.rl.config import DQNConfig
from irldrive.rl.network import QNetwork
from irldrive.runfiles import METRICS_FILE, Q_NETWORK_FILE, STATE_FILE, iteration_dir


def irl_method(config: ExperimentConfig) -> IRLMethod:
    """The config's IRL method (`irl.method`), set up for its loop."""
    problem = IRLProblem(
        iterations=config.irl.iterations,
        gamma=config.dqn.gamma,
        n_sensors=config.sim.n_sensors,
        n_bins=config.sim.n_bins,
        seed=config.irl.seed,
    )
    return get_method(config.irl.method, problem, config.irl.method_settings())


def rl_step_dqn(config: ExperimentConfig) -> DQNConfig:
    """The DQN of one RL step: `irl.rl_iterations` DQN iterations (the paper's 3000 inner iterations)
    of `dqn.n_envs` roads each, so rl_iterations * n_envs env steps. The IRL step's budget is set
    here, from `[irl]`; an experiment has no `[dqn] total_steps`."""
    return dataclasses.replace(config.dqn, total_steps=config.irl.rl_iterations * config.dqn.n_envs)


def rollout_mu(config: ExperimentConfig) -> RolloutMu:
    """The loop's mu estimator: `irl.mu_episodes` greedy rollouts per policy, seeded by irl.seed
    (keeping their states for a method that uses them)."""
    return RolloutMu(
        config.sim,
        episodes=config.irl.mu_episodes,
        seed=config.irl.seed,
        gamma=config.dqn.gamma,
        keep_states=irl_method(config).uses_states,
    )


def final_choice(config: ExperimentConfig, history: IRLHistory) -> dict[int, float]:
    """The loop's final policy as {iteration: probability} (`irl.final_policy`, as the method reads it)."""
    return final_policy(irl_method(config), history, config.irl.final_policy)


def irl_in_memory(
    config: ExperimentConfig,
    mu_expert: np.ndarray,
    *,
    expert_visits: Visits | None = None,
    progress: bool = False,
    log: Callable[[str], None] = print,
) -> IRLResult[QNetwork]:
    """The loop on mu_E (d,) with the config's method and DQN, writing nothing; the result holds every
    pi(i) as a Q-network (`final_choice(config, result.history)` says which the loop returns).
    expert_visits: the demonstrations' states, for a method that uses them."""
    step = DQNStep(
        rl_step_dqn(config), config.sim, warm_start=config.irl.warm_start, progress=progress, log=log
    )
    return apprenticeship_learning(
        mu_expert,
        method=irl_method(config),
        rl_step=step,
        estimate_mu=rollout_mu(config),
        iterations=config.irl.iterations,
        epsilon=config.irl.epsilon,
        initial_policy=step.initial_policy(),
        expert_visits=expert_visits,
        log=log,
    )


def run_irl(
    config: ExperimentConfig,
    mu_expert: np.ndarray,
    out: Path | str,
    *,
    expert_visits: Visits | None = None,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> IRLHistory:
    """Run (or with `resume` continue) the loop in run folder `out` (module docstring); returns the
    history. resume=True on a folder without a state file starts afresh. expert_visits: the
    demonstrations' states, for a method that uses them."""
    out = Path(out)
    dqn, params = rl_step_dqn(config), config.sim
    state_path = out / STATE_FILE
    step = DQNStep(
        dqn,
        params,
        warm_start=config.irl.warm_start,
        session_dir=lambda i: iteration_dir(out, i) / "rl",
        progress=progress,
        log=log,
    )
    history: IRLHistory | None = None
    initial: QNetwork | None = None
    if resume and state_path.exists():
        history = IRLHistory.load(state_path)
        if not np.array_equal(history.mu_expert, np.asarray(mu_expert, np.float64)):
            raise UserError(f"{state_path}: the run was started from other demonstrations")
        log(f"resuming after IRL iteration {history.done} (t = {history.ts[-1]:.4f})")
    else:
        if state_path.exists():
            raise UserError(
                f"{out} already holds an IRL run; pass --resume to continue it or choose another --out"
            )
        initial = step.initial_policy()
        save_q_network(iteration_dir(out, 0) / Q_NETWORK_FILE, initial, config=dqn, params=params)
        (out / METRICS_FILE).unlink(missing_ok=True)

    def rl_step(i: int, reward: StateReward) -> QNetwork:
        save_reward(iteration_dir(out, i), reward)
        return step(i, reward)

    def save(h: IRLHistory) -> None:
        h.save(state_path)
        _append_metrics(out, _iteration_record(h, h.done))

    history = apprenticeship_learning(
        mu_expert,
        method=irl_method(config),
        rl_step=rl_step,
        estimate_mu=rollout_mu(config),
        iterations=config.irl.iterations,
        epsilon=config.irl.epsilon,
        initial_policy=initial,
        history=history,
        on_iteration=save,
        expert_visits=expert_visits,
        log=log,
    ).history
    choice = final_choice(config, history)
    best = max(choice, key=lambda k: choice[k])
    save_q_network(out / Q_NETWORK_FILE, load_iteration_network(out, best), config=dqn, params=params)
    return history


def load_iteration_network(out: Path | str, i: int) -> QNetwork:
    """The Q-network of iteration i of a run folder."""
    path = iteration_dir(out, i) / ("" if i == 0 else "rl") / Q_NETWORK_FILE
    if not path.exists():
        raise UserError(f"{path}: missing; the run did not finish iteration {i}")
    return load_q_network(path)[0]


def _iteration_record(history: IRLHistory, i: int) -> dict[str, Any]:
    mu = history.mus[i]
    return {
        "iteration": i,
        "t": history.ts[i],
        "gap_l2": float(np.linalg.norm(history.mu_expert - mu)),
        "gap_max": float(np.max(np.abs(history.mu_expert - mu))),
        "collision_rate": history.collision_rates[i],
        "seconds": history.seconds[i],
        "mu": [round(float(v), 6) for v in mu],
        # a linear method's next weights (a reward network's parameters are in irl_state.npz only)
        **(
            {"w_next": [round(float(v), 6) for v in history.ws[i]]} if history.ws[i].shape == mu.shape else {}
        ),
    }


def _append_metrics(out: Path, record: dict[str, Any]) -> None:
    path = out / METRICS_FILE
    lines = path.read_text().splitlines() if path.exists() else []
    # Keep the file in step with the state: drop records of iterations a resumed run redoes.
    lines = [ln for ln in lines if json.loads(ln)["iteration"] < record["iteration"]]
    lines.append(json.dumps(record))
    atomic_write_text(path, "\n".join(lines) + "\n")
