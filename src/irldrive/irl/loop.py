"""Algorithm 1 of the paper: apprenticeship learning with a DQN as the reinforcement-learning step.

    mu(0)  <- feature expectations of pi(0), the greedy policy of a randomly initialised DQN
    w(1)   <- mu_E - mu(0),  t(1) = ||w(1)||,  mu_bar(0) = mu(0)
    for i = 1 .. iterations:
        stop if t(i) <= epsilon
        pi(i)  <- DQN trained on r = w(i)/||w(i)|| · phi   (warm: continuing pi(i-1)'s learner)
        mu(i)  <- feature expectations of greedy pi(i), from batched rollouts
        w(i+1), t(i+1), mu_bar(i) <- weight update from mu_E and mu(0..i): projection (Algorithm 1),
                                     max-margin (Abbeel & Ng's QP) or MWAL (Syed & Schapire)

The RL step sees the direction of w only (||w|| = 1, the paper's constraint ||w|| <= 1); t keeps the
unscaled distance. Everything an iteration produces is written into the run directory as soon as it
exists, and `resume=True` continues a killed run: finished iterations are read back, an interrupted
RL step continues from its own checkpoint.

Run directory layout (under `out`):
    irl_state.npz          mu_E, every mu(i), its standard error, w(i), t(i), mu_bar, seconds
    metrics.jsonl          one JSON record per IRL iteration
    iterations/NN/         weights.npy (the unit reward of RL step NN), rl/ (the DQN run: metrics.jsonl,
                           checkpoints/, q_network.npz); iteration 00 is pi(0)
    q_network.npz          the final policy's network (so `irldrive play/render` accept the run)
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from irldrive.data.feature_expectations import feature_expectations_from_batch
from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig
from irldrive.io import atomic_save_npy, atomic_save_npz, atomic_write_text
from irldrive.irl.mwal import mwal_mixture, mwal_update
from irldrive.irl.updates import (
    WeightUpdate,
    closest_policy,
    max_margin_update,
    nearest_mixture,
    projection_update,
    unit_reward,
)
from irldrive.rl.checkpoint import load_checkpoint, load_q_network, save_q_network
from irldrive.rl.network import QNetwork
from irldrive.rl.policy import CHECKPOINT_DIR, CHECKPOINT_FILE, Q_NETWORK_FILE, rollout_greedy
from irldrive.rl.session import train
from irldrive.rl.state import TrainState, init_train_state
from irldrive.sim.scenarios import random_scenarios

STATE_FILE = "irl_state.npz"
METRICS_FILE = "metrics.jsonl"


def iteration_dir(out: Path, i: int) -> Path:
    """Folder of IRL iteration i (0 = the initial random policy)."""
    return out / "iterations" / f"{i:02d}"


@dataclasses.dataclass
class IRLHistory:
    """What the loop has learned so far (arrays of float64; k = iterations done + 1)."""

    mu_expert: np.ndarray
    """(d,) the expert's feature expectations."""
    mus: list[np.ndarray]
    """mu(0..k-1), each (d,)."""
    mu_ses: list[np.ndarray]
    """Their standard errors over rollout episodes, each (d,)."""
    ws: list[np.ndarray]
    """w(1..k): w(i) is the (unscaled) weight vector RL step i trains on; ws[k-1] is the next one."""
    ts: list[float]
    """t(1..k) = ||w(i)||."""
    mu_bar: np.ndarray | None
    """The projection method's mu_bar after the last update."""
    seconds: list[float]
    """Wall time of each iteration (iteration 0: estimating mu(0))."""
    collision_rates: list[float]
    """Share of the mu rollouts of pi(i) that ended in a collision."""

    @property
    def done(self) -> int:
        """IRL iterations (RL steps) completed."""
        return len(self.mus) - 1

    def save(self, path: Path) -> None:
        atomic_save_npz(
            path,
            {
                "mu_expert": self.mu_expert,
                "mus": np.stack(self.mus),
                "mu_ses": np.stack(self.mu_ses),
                "ws": np.stack(self.ws),
                "ts": np.asarray(self.ts),
                "mu_bar": self.mu_bar if self.mu_bar is not None else np.full_like(self.mu_expert, np.nan),
                "seconds": np.asarray(self.seconds),
                "collision_rates": np.asarray(self.collision_rates),
            },
        )

    @classmethod
    def load(cls, path: Path) -> IRLHistory:
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
            mu_bar = d["mu_bar"]
            return cls(
                mu_expert=d["mu_expert"],
                mus=list(d["mus"]),
                mu_ses=list(d["mu_ses"]),
                ws=list(d["ws"]),
                ts=[float(t) for t in d["ts"]],
                mu_bar=None if np.all(np.isnan(mu_bar)) else mu_bar,
                seconds=[float(s) for s in d["seconds"]],
                collision_rates=[float(c) for c in d["collision_rates"]],
            )
        except (OSError, KeyError, ValueError) as e:
            raise UserError(f"{path}: not a readable IRL state ({e})") from None


def estimate_mu(
    q: QNetwork, config: ExperimentConfig, iteration: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """mu(pi), its standard error and the collision rate, from `irl.mu_episodes` greedy rollouts
    on random roads seeded by (irl.seed, iteration)."""
    key = jax.random.fold_in(jax.random.key(config.irl.seed), 1000 + iteration)
    k_init, k_run = jax.random.split(key)
    batch = rollout_greedy(q, k_run, random_scenarios(k_init, config.irl.mu_episodes, config.sim), config.sim)
    mu, se = feature_expectations_from_batch(
        batch, gamma=config.dqn.gamma, n_bins=config.sim.n_bins, absorbing=config.dqn.absorbing_collisions
    )
    return np.asarray(mu, np.float64), np.asarray(se, np.float64), float(np.mean(np.asarray(batch.collision)))


def weight_update(config: ExperimentConfig, history: IRLHistory) -> WeightUpdate:
    """The next w and t from the history (the last mu is the newest)."""
    if config.irl.method == "max_margin":
        return max_margin_update(mu_expert=history.mu_expert, mus=history.mus)
    if config.irl.method == "mwal":
        return mwal_update(
            mu_expert=history.mu_expert,
            mus=history.mus,
            gamma=config.dqn.gamma,
            n_iterations=config.irl.iterations,
            n_sensors=config.sim.n_sensors,
        )
    return projection_update(mu_expert=history.mu_expert, mus=history.mus, mu_bar=history.mu_bar)


def final_choice(config: ExperimentConfig, history: IRLHistory) -> dict[int, float]:
    """The final policy as {iteration: probability}: one entry for `last` and `closest`, the
    nearest convex combination's weights for `mixture` (pi(0) never counts: it is random)."""
    candidates = list(range(1, history.done + 1))
    if not candidates:
        raise UserError("the IRL run has no trained policy yet")
    if config.irl.method == "mwal":  # MWAL's guarantee is for the uniform mixture of its rounds
        return mwal_mixture(history.done)
    mus = [history.mus[i] for i in candidates]
    if config.irl.final_policy == "last":
        return {candidates[-1]: 1.0}
    if config.irl.final_policy == "closest":
        return {candidates[closest_policy(mu_expert=history.mu_expert, mus=mus)]: 1.0}
    lam = nearest_mixture(mu_expert=history.mu_expert, mus=mus)
    return {i: float(p) for i, p in zip(candidates, lam, strict=True) if p > 1e-6}


def load_iteration_network(out: Path, i: int) -> QNetwork:
    """The Q-network of iteration i of a run."""
    path = iteration_dir(out, i) / ("" if i == 0 else "rl") / Q_NETWORK_FILE
    if not path.exists():
        raise UserError(f"{path}: missing; the run did not finish iteration {i}")
    return load_q_network(path)[0]


def run_irl(
    config: ExperimentConfig,
    mu_expert: np.ndarray,
    out: Path,
    *,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
    on_rl_step: Callable[[int], None] | None = None,
) -> IRLHistory:
    """Run (or continue) Algorithm 1; returns the history. See the module docstring for the files.

    on_rl_step: called with i once RL step i is certain to run (the termination test passed) and its
    weights are written, just before it trains (`irldrive.irl.final_ahead` starts the final agent
    there)."""
    params, dqn = config.sim, dataclasses.replace(config.dqn, total_steps=config.rl_steps)
    state_path = out / STATE_FILE
    if resume and state_path.exists():
        history = IRLHistory.load(state_path)
        if not np.array_equal(history.mu_expert, mu_expert):
            raise UserError(f"{state_path}: the run was started from other demonstrations")
        log(f"resuming after IRL iteration {history.done} (t = {history.ts[-1]:.4f})")
    else:
        if state_path.exists():
            raise UserError(
                f"{out} already holds an IRL run; pass --resume to continue it or choose another --out"
            )
        history = _initial_history(config, dqn, mu_expert, out)
        log(
            f"iteration 0: random policy, t = {history.ts[0]:.4f}, collisions {history.collision_rates[0]:.0%}"
        )

    learner: TrainState | None = None
    while history.done < config.irl.iterations and history.ts[-1] > config.irl.epsilon:
        i = history.done + 1
        t0 = time.perf_counter()
        folder = iteration_dir(out, i)
        w = unit_reward(history.ws[-1])
        atomic_save_npy(folder / "weights.npy", w)
        if on_rl_step is not None:
            on_rl_step(i)
        rl_dir = folder / "rl"
        ckpt = rl_dir / CHECKPOINT_DIR / CHECKPOINT_FILE
        log(f"iteration {i}: training the DQN on r = w({i})·phi for {config.irl.rl_iterations} iterations")
        if ckpt.exists():  # an RL step killed part-way: continue its own session exactly
            result = train(dqn, w, params, out_dir=rl_dir, resume=True, progress=progress)
        else:
            if rl_dir.exists():
                shutil.rmtree(rl_dir)  # killed before its first checkpoint: nothing worth keeping
            init = _warm_start(config, dqn, out, i, learner)
            result = train(dqn, w, params, init=init, out_dir=rl_dir, progress=progress)
        learner = result.state
        mu, se, crash = estimate_mu(result.q_network, config, i)
        history.mus.append(mu)
        history.mu_ses.append(se)
        history.collision_rates.append(crash)
        update = weight_update(config, history)
        history.ws.append(update.w)
        history.ts.append(update.t)
        history.mu_bar = update.mu_bar
        history.seconds.append(time.perf_counter() - t0)
        history.save(state_path)
        _append_metrics(out, _iteration_record(history, i))
        log(
            f"iteration {i}: t = {update.t:.4f}, ||mu_E - mu({i})|| = {np.linalg.norm(mu_expert - mu):.4f}, "
            f"collisions in mu rollouts {crash:.1%}, {history.seconds[-1]:.1f} s"
        )
    if history.ts[-1] <= config.irl.epsilon:
        log(f"converged: t = {history.ts[-1]:.4f} <= epsilon = {config.irl.epsilon}")
    choice = final_choice(config, history)
    best = max(choice, key=lambda k: choice[k])
    save_q_network(out / Q_NETWORK_FILE, load_iteration_network(out, best), config=dqn, params=params)
    return history


def _initial_history(config: ExperimentConfig, dqn: Any, mu_expert: np.ndarray, out: Path) -> IRLHistory:
    t0 = time.perf_counter()
    q0 = init_train_state(dqn, config.sim).online  # the network RL step 1 starts from
    save_q_network(iteration_dir(out, 0) / Q_NETWORK_FILE, q0, config=dqn, params=config.sim)
    mu0, se0, crash0 = estimate_mu(q0, config, 0)
    history = IRLHistory(
        mu_expert=np.asarray(mu_expert, np.float64),
        mus=[mu0],
        mu_ses=[se0],
        ws=[],
        ts=[],
        mu_bar=None,
        seconds=[],
        collision_rates=[crash0],
    )
    update = weight_update(config, history)
    history.ws.append(update.w)
    history.ts.append(update.t)
    history.mu_bar = update.mu_bar
    history.seconds.append(time.perf_counter() - t0)
    history.save(out / STATE_FILE)
    (out / METRICS_FILE).unlink(missing_ok=True)
    _append_metrics(out, _iteration_record(history, 0))
    return history


def _warm_start(config: ExperimentConfig, dqn: Any, out: Path, i: int, learner: TrainState | None) -> Any:
    """What RL step i starts from: the previous learner (warm) or a fresh network from the seed."""
    if not config.irl.warm_start or i == 1:
        return None
    if learner is not None:
        return learner
    return load_learner(out, i - 1, dqn, config)


def load_learner(out: Path, i: int, dqn: Any, config: ExperimentConfig) -> TrainState:
    """The learner (networks, optimizer, replay, roads) at the end of RL step i, from its checkpoint."""
    ckpt = iteration_dir(out, i) / "rl" / CHECKPOINT_DIR / CHECKPOINT_FILE
    return load_checkpoint(ckpt, config=dqn, params=config.sim)[0]


def _iteration_record(history: IRLHistory, i: int) -> dict[str, Any]:
    mu = history.mus[i]
    return {
        "iteration": i,
        "t": history.ts[i],
        "gap_l2": float(np.linalg.norm(history.mu_expert - mu)),
        "gap_max": float(np.max(np.abs(history.mu_expert - mu))),
        "collision_rate": history.collision_rates[i],
        "seconds": history.seconds[i],
        "w_next": [round(float(v), 6) for v in history.ws[i]],
        "mu": [round(float(v), 6) for v in mu],
    }


def _append_metrics(out: Path, record: dict[str, Any]) -> None:
    path = out / METRICS_FILE
    lines = path.read_text().splitlines() if path.exists() else []
    # Keep the file in step with the state: drop records of iterations a resumed run redoes.
    lines = [ln for ln in lines if json.loads(ln)["iteration"] < record["iteration"]]
    lines.append(json.dumps(record))
    atomic_write_text(path, "\n".join(lines) + "\n")
