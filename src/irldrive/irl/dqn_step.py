"""irldrive's DQN as the loop's RL step, and greedy rollouts as its mu estimator
(`irldrive.irl.core`'s `rl_step` and `estimate_mu`, with a Q-network as the policy)."""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from irldrive.data.feature_expectations import feature_expectations_from_batch
from irldrive.data.visits import visits_from_batch
from irldrive.errors import UserError
from irldrive.eval.rollouts import rollout_greedy
from irldrive.irl.core import Estimate
from irldrive.rewards import StateReward
from irldrive.rl.checkpoint import load_checkpoint
from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import TrainState, init_train_state
from irldrive.rl.network import QNetwork
from irldrive.rl.session import train
from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE
from irldrive.sim.params import SimParams
from irldrive.sim.scenarios import random_scenarios


class DQNStep:
    """RL step i as one DQN session of `dqn.total_steps` env steps on the step's reward (w·phi for a
    linear method); pi(i) is the session's Q-network (greedy).

    warm_start: session i > 1 continues session i-1's learner (networks, optimizer, replay, roads:
    "update the DQN", the paper's step 5); otherwise each starts afresh from dqn.seed.
    session_dir: i -> the folder of session i (metrics.jsonl, checkpoints/, q_network.npz), or None to
    train in memory. With folders a session killed part-way continues from its checkpoint, and after a
    restart the warm start reads session i-1's learner from its checkpoint.
    """

    def __init__(
        self,
        dqn: DQNConfig,
        params: SimParams,
        *,
        warm_start: bool = True,
        session_dir: Callable[[int], Path] | None = None,
        progress: bool = False,
        log: Callable[[str], None] = print,
    ) -> None:
        self.dqn, self.params, self.warm_start = dqn, params, warm_start
        self.session_dir, self.progress, self.log = session_dir, progress, log
        self._learner: TrainState | None = None

    def initial_policy(self) -> QNetwork:
        """pi(0): the random network a fresh session 1 starts from (dqn.seed)."""
        return init_train_state(self.dqn, self.params).online

    def __call__(self, i: int, w: StateReward) -> QNetwork:
        folder = None if self.session_dir is None else Path(self.session_dir(i))
        iterations = self.dqn.total_steps // self.dqn.n_envs
        self.log(f"iteration {i}: training the DQN on reward {i} for {iterations} DQN iterations")
        if folder is not None and (folder / CHECKPOINT_DIR / CHECKPOINT_FILE).exists():
            # killed part-way: continue its own session exactly
            result = train(self.dqn, w, self.params, out_dir=folder, resume=True, progress=self.progress)
        else:
            if folder is not None and folder.exists():
                shutil.rmtree(folder)  # killed before its first checkpoint: nothing worth keeping
            init = self._start(i)
            result = train(self.dqn, w, self.params, init=init, out_dir=folder, progress=self.progress)
        self._learner = result.state
        return result.q_network

    def _start(self, i: int) -> TrainState | None:
        """What session i starts from: None (fresh from dqn.seed) or session i-1's learner."""
        if not self.warm_start or i == 1:
            return None
        if self._learner is not None:
            return self._learner
        if self.session_dir is None:
            raise UserError(
                f"RL step {i}: a warm start needs the learner of step {i - 1}, which ran elsewhere"
            )
        ckpt = Path(self.session_dir(i - 1)) / CHECKPOINT_DIR / CHECKPOINT_FILE
        return load_checkpoint(ckpt, config=self.dqn, params=self.params)[0]


@dataclasses.dataclass(frozen=True)
class RolloutMu:
    """mu(pi(i)) of a Q-network from `episodes` greedy rollouts on random roads seeded by (seed, i):
    an Estimate of mu (d,), its standard error (d,) (float64), the share of rollouts that collided
    and, with keep_states, the rollouts' states."""

    params: SimParams
    episodes: int
    seed: int
    gamma: float
    keep_states: bool = False

    def __call__(self, q: QNetwork, i: int) -> Estimate:
        k_init, k_run = jax.random.split(jax.random.fold_in(jax.random.key(self.seed), 1000 + i))
        initial = random_scenarios(k_init, self.episodes, self.params)
        batch = rollout_greedy(q, k_run, initial, self.params)
        mu, se = feature_expectations_from_batch(batch, gamma=self.gamma, n_bins=self.params.n_bins)
        crash = float(np.mean(np.asarray(batch.collision)))
        visits = visits_from_batch(batch, gamma=self.gamma) if self.keep_states else None
        return Estimate(np.asarray(mu, np.float64), np.asarray(se, np.float64), crash, visits)
