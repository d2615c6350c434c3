"""The final agent: a DQN trained on the final weights once the IRL loop is done (`[final]`).

The paper evaluates "the DQN [trained] using the rewards computed by the final weights" (section 3b),
so the experiment trains one more DQN, fresh and with `irldrive train`'s full budget and defaults
but twice its step size (`final.dqn`, `irldrive.experiment.FINAL_DQN`), on the reward of
the loop's final policy: w(N) of the last RL step for `irl.final_policy = "last"` (of the chosen one
for `"closest"`), scaled to unit norm as the loop's RL steps saw it.
The weights figure, the loop's final policy and this agent thus share one reward; the loop's policy
is evaluated beside it (`loop_agent`).

Measured on the paper run (`python benchmarks/paper_seeds.py --seeds 0-4`, seeds S = 0..4 of
`dqn.seed`, `irl.seed` and `final.dqn.seed`, 200 held-out scenarios, a 2-core AMD EPYC), at
`irldrive train`'s own constant step size 5e-4 (2026-12-17): the retrained agent collided in
4.5/2.0/3.0/4.0/5.5% of the scenarios (mean 3.8%) where the loop's own pi(6) collided in
7.0/13.5/12.0/10.0/4.5% (mean 9.4%), with largest Table 1 gaps 0.594/0.448/0.183/0.203/0.229
against 0.584/0.235/0.174/0.144/0.153: fewer collisions on four seeds of five, at feature
expectations as close or a little further (w(6) is the projection's correction of the mixture, and
a DQN that optimises it fully can leave the expert's lane: seed 1's drove the left lane 63% of its
time). At the default 1e-3 (`FINAL_DQN`; 2026-12-18, the same loops) 3.0/1.0/2.5/1.5/2.0% (mean
2.0%, fewer on every seed) with gaps 0.586/0.485/0.168/0.240/0.168. Training on w(7) = mu_E -
mu_bar(6) instead, the loop's last computed weights, gave (at 5e-4) 2.5/5.5/1.0/1.0/3.0% but gaps
0.167/0.213/0.580/0.540/0.588 (three of five in the middle lane), so w(6), the reward the figures
and pi(6) share, stays.

Files (under the run directory): final/weights.npy (the unit w, unshifted, as iterations/NN/), final/rl/
(the DQN session: metrics.jsonl, checkpoints/, q_network.npz; a killed session continues where its
checkpoint left it), and the run's q_network.npz becomes this agent's.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig
from irldrive.io import atomic_save_npy
from irldrive.irl.loop import IRLHistory, final_choice, iteration_dir, load_iteration_network
from irldrive.rl.checkpoint import load_q_network, save_q_network
from irldrive.rl.network import QNetwork
from irldrive.rl.session import train
from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE, Q_NETWORK_FILE

FINAL_DIR = "final"
"""The final agent's folder in a run directory."""


def final_rl_dir(out: Path) -> Path:
    """The final agent's DQN session in run directory `out` (metrics.jsonl, checkpoints/, q_network.npz)."""
    return Path(out) / FINAL_DIR / "rl"


Agent = list[tuple[QNetwork, float]]
"""A policy as its component networks with their probabilities (one network, or a mixture)."""


def final_iteration(config: ExperimentConfig, history: IRLHistory) -> int:
    """The IRL iteration whose reward the final agent trains on (the loop's final policy's)."""
    choice = final_choice(config, history)
    if len(choice) != 1:
        raise UserError("final.retrain: the loop's final policy is a mixture; set final.retrain = false")
    return next(iter(choice))


def train_final_agent(
    config: ExperimentConfig,
    history: IRLHistory,
    out: Path,
    *,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> QNetwork:
    """Train (or continue, or read back) the final agent of a finished loop; writes final/ and the
    run's q_network.npz."""
    q = train_final_session(config, out, final_iteration(config, history), progress=progress, log=log)
    save_q_network(Path(out) / Q_NETWORK_FILE, q, config=config.final.dqn, params=config.sim)
    return q


def train_final_session(
    config: ExperimentConfig,
    out: Path,
    i: int,
    *,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> QNetwork:
    """The final agent's DQN session on the reward of iteration i (its weights.npy must exist): trained,
    continued from its checkpoint, or read back when done. Writes final/ only, not the run's
    q_network.npz (which the loop writes too, so `irldrive.irl.final_ahead` can run this beside it)."""
    rl_dir = final_rl_dir(out)
    network_path = rl_dir / Q_NETWORK_FILE
    if network_path.exists():  # written last, once the session is done
        return load_q_network(network_path)[0]
    w = np.load(iteration_dir(out, i) / "weights.npy")
    dqn, params = config.final.dqn, config.sim
    atomic_save_npy(rl_dir.parent / "weights.npy", w)
    resume = (rl_dir / CHECKPOINT_DIR / CHECKPOINT_FILE).exists()
    what = "continuing its DQN session from its checkpoint" if resume else "training a fresh DQN"
    log(f"final agent: {what} on r = w({i})·phi for {dqn.total_steps:,} env steps")
    if not resume and rl_dir.exists():
        shutil.rmtree(rl_dir)  # killed before its first checkpoint: nothing worth keeping
    result = train(dqn, w, params, out_dir=rl_dir, resume=resume, progress=progress)
    log(f"final agent: trained in {result.seconds:.1f} s")
    return result.q_network


def own_reward(config: ExperimentConfig, history: IRLHistory, out: Path) -> tuple[int, np.ndarray] | None:
    """(i, w(i)): the reward weights the evaluated agent and the loop's final policy were trained on
    (unit norm, unshifted), when that policy is a single iteration's; None for a mixture, whose
    components each had their own."""
    choice = final_choice(config, history)
    if len(choice) != 1:
        return None
    i = next(iter(choice))
    return i, np.load(iteration_dir(out, i) / "weights.npy")


def loop_agent(config: ExperimentConfig, history: IRLHistory, out: Path) -> Agent:
    """The loop's own final policy (`irl.final_policy`) as its networks and probabilities."""
    return [(load_iteration_network(out, i), p) for i, p in final_choice(config, history).items()]


def final_agent(config: ExperimentConfig, history: IRLHistory, out: Path) -> Agent:
    """The agent the experiment evaluates: the retrained DQN (`final.retrain`) or the loop's policy."""
    if not config.final.retrain:
        return loop_agent(config, history, out)
    path = final_rl_dir(out) / Q_NETWORK_FILE
    if not path.exists():
        raise UserError(f"{path}: missing; the final agent is not trained yet (run `irldrive irl --resume`)")
    return [(load_q_network(path)[0], 1.0)]
