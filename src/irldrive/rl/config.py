"""DQNConfig: every hyperparameter of the learner, frozen, validated, loadable from TOML (`[dqn]`).

Budgets are counted in environment steps (transitions). One *vector step* (one iteration of the
jitted loop) steps all `n_envs` roads once, so it adds `n_envs` transitions to the replay; every
`train_frequency` vector steps the learner makes `gradient_steps` updates on minibatches of
`batch_size`. So a session of `total_steps` env steps makes
`total_steps / n_envs / train_frequency * gradient_steps` updates (fewer by the warm-up).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

from irldrive.sim.params import SimParams


@dataclass(frozen=True)
class DQNConfig:
    """Hyperparameters of the Deep Q-Network and its training loop."""

    hidden: tuple[int, ...] = (160, 160)
    """Widths of the hidden ReLU layers (the paper: two of 160)."""
    n_envs: int = 16
    """Roads simulated side by side; each vector step adds this many transitions (16 with batch 64:
    each transition is replayed 4 times on average; measured more sample-efficient here than 32)."""
    total_steps: int = 800_000
    """Env steps (transitions) of one training session, rounded up to whole chunks. 800,000: on the
    hand-made reward (1,000 test episodes per seed, a 2-core AMD EPYC, 2026-12-17; the session's
    result then the online network of the highest validation return) a mean of 98.9% collision-free
    over seeds 0-19 (sd 0.4, 98.1-99.6%, 10 of 20 seeds at 99% or more), against 98.4% (sd 0.5, 1 of
    20) with 400,000, the earlier default; training takes twice as long (~32 s). With today's choice
    of the result (`validation_metric`, `snapshot_average`) 99.2% (sd 0.4, 98.6-100%, 14 of 20);
    with the hand-made reward's centring term (today's) 99.1% (sd 0.3, 98.5-99.7%, 14 of 20)."""
    learning_starts: int = 5_000
    """Transitions in the replay before the first update."""
    train_frequency: int = 1
    """Vector steps between two rounds of updates."""
    gradient_steps: int = 1
    """Updates per round."""
    batch_size: int = 64
    """Transitions per minibatch. With the earlier defaults (uniform draw, Huber delta 1; a 2.0 GHz Xeon)
    256 trained 2.3x slower for a mean of 95.1% of 1,000 hand-made-reward episodes collision-free over
    seeds 0-19 against 93.6% with 64 (sd 2.4 and 3.9: within the seed spread, so 64 stays)."""
    buffer_size: int = 100_000
    """Capacity of the replay (transitions); the oldest are overwritten."""
    gamma: float = 0.99
    """Discount factor per step."""
    learning_rate: float = 5e-4
    """Adam step size."""
    learning_rate_end_fraction: float = 1.0
    """The step size at the session's end as a fraction of `learning_rate`, reached linearly over the
    session's vector steps (as epsilon decays, from each session's start; 1: constant). Measured for
    the paper run's final agent, not a default there (`irldrive.experiment.FINAL_DQN`)."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    max_grad_norm: float = 10.0
    """Gradients are clipped to this global L2 norm."""
    huber_delta: float = 10.0
    """The Huber loss is quadratic within this TD error and linear beyond. 10 rather than DQN's usual 1:
    the hand-made reward's values reach ~80, so a collision's TD error is tens of units, and with 1 its
    gradient was clipped like any other error above 1 (see `prioritized_replay` for the measurement)."""
    target_update_interval: int = 1
    """Updates between two target-network updates."""
    tau: float = 0.005
    """Target update: target <- tau * online + (1 - tau) * target (1 = a hard copy). Default: Polyak
    averaging after every update; on the hand-made reward at the default budget (uniform draw, Huber
    delta 1, on a 2.0 GHz Xeon) 96.4/97.5/95.8% of 1,000 episodes collision-free over seeds 0-2,
    against 94.8/95.0/93.1% with a hard copy every 250 updates (a copy every 1,000: 85.4% at seed 0). The IRL step and the ground-truth experts keep hard
    copies (`irldrive.experiment`, `irldrive.groundtruth.experts`)."""
    double_dqn: bool = False
    """Double DQN: the online network picks the next action, the target network values it."""
    quantiles: int = 0
    """QR-DQN (Dabney et al. 2018) with this many quantiles per action; 0: the expected-value DQN. The
    output layer then has n_actions * quantiles units, estimating the quantiles of each action's
    return at the levels (2i + 1) / (2 quantiles); an action's Q-value (what acting, the greedy policy
    and Double DQN's choice read) is their mean, and the loss is the quantile Huber loss (threshold
    `huber_delta`) against the target distribution r + gamma^n theta_target(s', a*)
    (`irldrive.rl.learner.quantile_loss`). On the paper run's final agent (the w(6) of loops S = 0..9,
    `irldrive train --weights ... --set dqn.learning_rate=1e-3 --eval-episodes 1000`, 2026-12-18) 32
    quantiles crashed on 1.2% of the test roads on average over twenty sessions (dqn.seed S and
    S + 10) against 1.9%, fewer in 15 of the 20 pairs (a mean difference of -0.67 points, standard
    error 0.26), at 1.4 times the training time (53 s against 36 s a session, two side by side);
    8 quantiles 1.3% (13 of 20 pairs fewer, -0.59 points, standard error 0.19) at 1.1 times the
    time (docs/paper_run.md). Not a default: the paper's network gives one value per action, and the
    paper run's figures would be re-measured with it."""
    n_step: int = 5
    """Steps of reward summed before the target bootstraps (1: plain DQN; n: sum_{k<n} gamma^k r_{t+k}
    + gamma^n V(s_{t+n}), cut at the episode's end), so a collision's cost reaches n steps back per
    update. 5: on the hand-made reward at the default budget (with hard target copies every 250
    updates), 94.8/95.0/93.1% of 1,000 episodes collision-free over seeds 0-2, against 93.1/92.1/92.7%
    with 1."""
    absorbing_collisions: bool = False
    """A collision state is absorbing: the episode stops, but its reward w·phi(s_T) counts for ever
    after (TD target r / (1 - gamma); mu adds gamma^(T+1) phi(s_T)). False: nothing after a collision
    (TD target r, mu stops at s_T). See irldrive.data.feature_expectations."""
    advantage_learning: float = 0.0
    """Advantage learning's alpha (Bellemare et al. 2016): each TD target is lowered by alpha (max_b
    Q_target(s, b) - Q_target(s, a)), which keeps the greedy action's value clear of the others'
    (0: plain Q-learning). Costs one more forward pass of the target network per update. With 0.9
    (uniform draw, Huber delta 1) seeds 0-9 of the hand-made reward gave a mean of 92.8% of episodes
    collision-free, against 89.8% without and 95.2% with prioritised replay instead: not a default."""
    prioritized_replay: bool = True
    """Draw minibatch rows with probability proportional to (|TD error| + priority_eps)^priority_alpha
    and weigh their loss by importance weights (Schaul et al. 2016; `irldrive.rl.priority`), so the
    few transitions before a collision are replayed more often than the many of free driving.
    On the hand-made reward at the default budget over training seeds 0-19 (`benchmarks/dqn_seeds.py`,
    1,000 episodes each, a 2-core AMD EPYC, 2026-12-17), with `huber_delta` 10: a mean of 94.1% of
    episodes collision-free (median 96.5%, 80.4-97.3%), against 89.2% (median 91.9%, 59.2-97.7%) with
    the uniform draw and delta 1, the earlier defaults; the draw alone (delta 1) 95.2%, delta 10 alone
    95.2% (seeds 0-9). It makes a vector step of the loop about 17% slower (`irldrive.rl.priority`)."""
    priority_alpha: float = 0.6
    """How strongly priorities skew the draw (0: uniform)."""
    priority_beta_start: float = 0.4
    """Exponent of the importance weights at the session's start; it rises linearly to 1 at its end."""
    priority_eps: float = 0.01
    """Added to |TD error| so that no drawable row has priority 0."""
    epsilon_start: float = 1.0
    """Exploration rate at the start of a session."""
    epsilon_end: float = 0.02
    """Exploration rate after the decay."""
    exploration_fraction: float = 0.3
    """Fraction of the session over which epsilon decays linearly."""
    dense_training_traffic: bool = True
    """Train and validate on roads whose every car slot holds a car (`SimParams.spawn_probability` = 1
    at reset and respawn, against the default 0.8), so that the rare situations with two cars ahead
    come up more often and tell the chunk networks apart; every evaluation keeps the simulator's own
    traffic (`training_params`). On the hand-made reward with 400,000 env steps (1,000 test episodes
    per seed in the default traffic, a 2-core AMD EPYC, 2026-12-17): a mean of 98.4% collision-free
    over seeds 0-19 (sd 0.5, 97.4-99.1%), against 98.1% (sd 1.0, 95.0-99.2%) without; validating in
    the default traffic instead gave 98.3% (sd 0.5)."""
    validation_episodes: int = 200
    """Greedy episodes on seeded validation roads after every chunk that ends once epsilon has decayed;
    the best network there (`validation_metric`, of the candidates of `snapshot_average`) is the
    session's result (`TrainResult.q_network`, `q_network.npz`), while training continues from the
    last one. 0: the result is the last network. Measured when the best was the highest return, of
    the online networks only, on the earlier hand-made reward at the default budget (seeds 0-9, 1,000 test episodes each) the last
    network drove 91.7% of the episodes without a collision on average (80.4-97.3%), the
    validation-best 96.7% (93.7-98.5%): DQN's greedy policy swings from chunk to chunk."""
    snapshot_average: float = 0.3
    """Weight of the newest chunk network in a running average of the session's chunk networks
    (average <- (1 - a) average + a online, after every chunk; the weights themselves are averaged,
    as in stochastic weight averaging); each validated chunk scores both the online network and the
    average, and the best of all is the result. 0: only the online networks are candidates. On the
    hand-made reward before its centring term (the same 20 sessions either way, 1,000 test episodes each, 2026-12-17): a mean
    of 99.2% collision-free (14 of 20 seeds at 99% or more) against 99.0% (10 of 20) with 0; a weight
    of 0.15 gave 99.1% against 0.3's 99.3% on seeds 0-9."""
    validation_seed: int = 777
    """Seed of the validation roads (the test roads of `irldrive train`/`evaluate` use other seeds)."""
    validation_metric: Literal["return", "collisions"] = "collisions"
    """What the validation compares chunk networks by: the mean return under w alone, or first the
    share of validation episodes without a collision and, among networks equal in that, the mean
    return. A collision ends the episode (it is part of the MDP, not of the reward), so the second
    reads no more than the first does; it matters because a reward w·phi can pay a risky driver more
    than a safe one (the hand-made reward does: see docs/dqn.md). With the online networks only, on
    the hand-made reward before its centring term (the same 20 sessions, 2026-12-17): 99.0% collision-free against 98.9% by
    the return alone; by 1,000 validation roads instead of 200, 99.1% (40% slower)."""
    seed: int = 0
    """Seed of the network's initial weights, the roads and the exploration."""
    chunk_steps: int = 16_000
    """Env steps per compiled chunk: metrics and checkpoints come once a chunk (rounded to vector steps)."""
    checkpoint_every: int = 4
    """Chunks between two checkpoints (the last chunk always writes one)."""

    def __post_init__(self) -> None:
        if not isinstance(self.hidden, tuple):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        if not self.hidden or not all(_is_int(h) and h >= 1 for h in self.hidden):
            raise ValueError(f"hidden must be a non-empty list of positive integers, got {list(self.hidden)}")
        for name in (
            "n_envs",
            "total_steps",
            "train_frequency",
            "gradient_steps",
            "batch_size",
            "buffer_size",
            "target_update_interval",
            "chunk_steps",
            "checkpoint_every",
            "n_step",
        ):
            value = getattr(self, name)
            if not (_is_int(value) and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not (_is_int(self.validation_episodes) and self.validation_episodes >= 0):
            raise ValueError(f"validation_episodes must be an integer >= 0, got {self.validation_episodes!r}")
        if not (_is_float(self.snapshot_average) and 0.0 <= self.snapshot_average <= 1.0):
            raise ValueError(f"snapshot_average must lie in [0, 1], got {self.snapshot_average!r}")
        if self.validation_metric not in ("return", "collisions"):
            raise ValueError(
                f"validation_metric must be 'return' or 'collisions', got {self.validation_metric!r}"
            )
        if not _is_int(self.validation_seed):
            raise ValueError(f"validation_seed must be an integer, got {self.validation_seed!r}")
        if not (_is_int(self.learning_starts) and self.learning_starts >= 0):
            raise ValueError(f"learning_starts must be an integer >= 0, got {self.learning_starts!r}")
        if not _is_int(self.seed):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        if self.buffer_size < self.n_envs:
            raise ValueError(
                f"buffer_size ({self.buffer_size}) must hold at least one vector step (n_envs = {self.n_envs})"
            )
        if self.learning_starts > self.buffer_size:
            raise ValueError(
                f"learning_starts ({self.learning_starts}) cannot exceed buffer_size ({self.buffer_size})"
            )
        if self.n_step > 1 and self.learning_starts <= (self.n_step - 1) * self.n_envs:
            raise ValueError(
                f"learning_starts ({self.learning_starts}) must exceed (n_step - 1) * n_envs = "
                f"{(self.n_step - 1) * self.n_envs}: an n-step minibatch needs the n - 1 following vector steps"
            )
        if self.batch_size > self.buffer_size:
            raise ValueError(f"batch_size ({self.batch_size}) cannot exceed buffer_size ({self.buffer_size})")
        if not (_is_float(self.gamma) and 0.0 <= self.gamma < 1.0):
            raise ValueError(f"gamma must lie in [0, 1), got {self.gamma!r}")
        for name in ("learning_rate", "adam_eps", "max_grad_norm", "huber_delta"):
            value = getattr(self, name)
            if not (_is_float(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (_is_float(self.learning_rate_end_fraction) and 0.0 <= self.learning_rate_end_fraction <= 1.0):
            raise ValueError(
                f"learning_rate_end_fraction must lie in [0, 1], got {self.learning_rate_end_fraction!r}"
            )
        if not (_is_float(self.tau) and 0.0 < self.tau <= 1.0):
            raise ValueError(f"tau must lie in (0, 1], got {self.tau!r}")
        for name in ("epsilon_start", "epsilon_end"):
            value = getattr(self, name)
            if not (_is_float(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
        if not (_is_float(self.exploration_fraction) and 0.0 <= self.exploration_fraction <= 1.0):
            raise ValueError(f"exploration_fraction must lie in [0, 1], got {self.exploration_fraction!r}")
        if not (_is_float(self.advantage_learning) and 0.0 <= self.advantage_learning < 1.0):
            raise ValueError(f"advantage_learning must lie in [0, 1), got {self.advantage_learning!r}")
        if not (_is_int(self.quantiles) and (self.quantiles == 0 or self.quantiles >= 2)):
            raise ValueError(
                f"quantiles must be 0 (expected values) or an integer >= 2, got {self.quantiles!r}"
            )
        if self.quantiles and self.advantage_learning:
            raise ValueError("advantage_learning works on expected values: it needs quantiles = 0")
        if not (_is_float(self.priority_alpha) and 0.0 <= self.priority_alpha <= 1.0):
            raise ValueError(f"priority_alpha must lie in [0, 1], got {self.priority_alpha!r}")
        if not (_is_float(self.priority_beta_start) and 0.0 <= self.priority_beta_start <= 1.0):
            raise ValueError(f"priority_beta_start must lie in [0, 1], got {self.priority_beta_start!r}")
        if not (_is_float(self.priority_eps) and self.priority_eps > 0):
            raise ValueError(f"priority_eps must be a positive number, got {self.priority_eps!r}")
        for name in ("double_dqn", "absorbing_collisions", "prioritized_replay", "dense_training_traffic"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")

    def training_params(self, params: SimParams) -> SimParams:
        """The simulator the learner trains in: `params`, with every car slot filled if
        dense_training_traffic."""
        if not self.dense_training_traffic:
            return params
        return dataclasses.replace(params, spawn_probability=1.0)

    def for_given_mdp(self) -> DQNConfig:
        """This config without `irldrive train`'s two departures from solving the MDP and reward it is
        given: dense training traffic (`dense_training_traffic`) and choosing the session's network by
        validation collisions first, among online and averaged ones (`validation_metric`,
        `snapshot_average`). The IRL loop's RL step and the ground-truth experts use it: Algorithm 1's
        RL step is to solve the MDP whose feature expectations it matches, for the reward it is given."""
        return dataclasses.replace(
            self, dense_training_traffic=False, validation_metric="return", snapshot_average=0.0
        )

    @property
    def chunk_iterations(self) -> int:
        """Vector steps per compiled chunk."""
        return max(1, math.ceil(self.chunk_steps / self.n_envs))

    def session_chunks(self, total_steps: int | None = None) -> int:
        """Chunks of a session of `total_steps` env steps (default: the configured budget)."""
        steps = self.total_steps if total_steps is None else total_steps
        return max(1, math.ceil(steps / (self.chunk_iterations * self.n_envs)))

    def validates_at(self, step: int, budget: int) -> bool:
        """Whether the chunk ending at vector step `step` of a `budget`-step session is validated: once
        epsilon has reached epsilon_end (and always the last chunk), if validation_episodes > 0."""
        if self.validation_episodes == 0:
            return False
        return step >= budget or step >= self.exploration_fraction * budget

    def session_iterations(self, total_steps: int | None = None) -> int:
        """Vector steps of a session: the budget rounded up to whole chunks."""
        return self.session_chunks(total_steps) * self.chunk_iterations

    def session_updates(self, total_steps: int | None = None) -> int:
        """Gradient updates of a fresh session (an empty replay waits for learning_starts)."""
        iters = self.session_iterations(total_steps)
        # vector step i learns once its transitions bring the replay to learning_starts
        first = max(0, math.ceil(self.learning_starts / self.n_envs) - 1)
        if iters <= first:
            return 0
        first_round = -(-first // self.train_frequency) * self.train_frequency  # next multiple
        rounds = max(0, -(-(iters - first_round) // self.train_frequency))
        return rounds * self.gradient_steps


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_float(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
