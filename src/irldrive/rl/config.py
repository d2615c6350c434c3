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

from irldrive.config import is_int, is_number
from irldrive.sim.params import SimParams


@dataclass(frozen=True)
class DQNConfig:
    """Hyperparameters of the Deep Q-Network and its training loop."""

    hidden: tuple[int, ...] = (160, 160)
    """Widths of the hidden ReLU layers (the paper: two of 160)."""
    n_envs: int = 16
    """Roads simulated side by side; each vector step adds this many transitions."""
    total_steps: int = 800_000
    """Env steps (transitions) of one training session, rounded up to whole chunks."""
    learning_starts: int = 5_000
    """Transitions in the replay before the first update."""
    train_frequency: int = 1
    """Vector steps between two rounds of updates."""
    gradient_steps: int = 1
    """Updates per round."""
    batch_size: int = 64
    """Transitions per minibatch."""
    buffer_size: int = 100_000
    """Capacity of the replay (transitions); the oldest are overwritten."""
    gamma: float = 0.99
    """Discount factor per step."""
    learning_rate: float = 5e-4
    """Adam step size."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    max_grad_norm: float = 10.0
    """Gradients are clipped to this global L2 norm before the Adam step."""
    huber_delta: float = 10.0
    """The Huber loss is quadratic within this TD error and linear beyond. 10 rather than DQN's usual 1:
    the hand-made reward's values reach ~80, so a collision's TD error is tens of units."""
    target_update_interval: int = 1
    """Updates between two target-network updates."""
    tau: float = 0.005
    """Target update: target <- tau * online + (1 - tau) * target (1 = a hard copy); the default is
    Polyak averaging after every update."""
    double_dqn: bool = False
    """Double DQN: the online network picks the next action, the target network values it."""
    n_step: int = 5
    """Steps of reward summed before the target bootstraps (1: plain DQN), cut at the episode's end,
    so that a collision's cost reaches n steps back per update."""
    prioritized_replay: bool = True
    """Draw minibatch rows by priority (|TD error| + priority_eps)^priority_alpha and weigh their loss
    by importance weights (Schaul et al. 2016), so that the few transitions before a collision are
    replayed more often than the many of free driving; false: the uniform draw."""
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
    """Train and validate on roads whose every car slot holds a car (`SimParams.spawn_probability` = 1),
    so that the rare situations with two cars ahead come up more often; evaluations keep the
    simulator's own traffic (`training_params`)."""
    validation_episodes: int = 200
    """Greedy episodes on seeded validation roads after every chunk once epsilon has decayed; the best
    network there is the session's result (`TrainResult.q_network`) while training continues from the
    last one (DQN's greedy policy swings from chunk to chunk). 0: the result is the last network."""
    snapshot_average: float = 0.3
    """Weight a of the newest chunk network in a running average of the chunk networks' weights
    (average <- (1 - a) average + a online); the validation scores the average too, as a candidate
    for the result. 0: only the online networks are candidates."""
    validation_seed: int = 777
    """Seed of the validation roads (the test roads of `irldrive train`/`evaluate` use other seeds)."""
    validation_metric: Literal["return", "collisions"] = "collisions"
    """How the validation compares networks: by the mean return under w, or first by the share of
    episodes without a collision and then by the mean return (a reward w·phi can pay a risky driver
    more than a safe one; docs/dqn.md)."""
    seed: int = 0
    """Seed of the network's initial weights, the roads and the exploration."""
    chunk_steps: int = 16_000
    """Env steps per compiled chunk: metrics and checkpoints come once a chunk (rounded to vector steps)."""
    checkpoint_every: int = 4
    """Chunks between two checkpoints (the last chunk always writes one)."""

    def __post_init__(self) -> None:
        if not isinstance(self.hidden, tuple):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        if not self.hidden or not all(is_int(h) and h >= 1 for h in self.hidden):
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
            if not (is_int(value) and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not (is_int(self.validation_episodes) and self.validation_episodes >= 0):
            raise ValueError(f"validation_episodes must be an integer >= 0, got {self.validation_episodes!r}")
        if not (is_number(self.snapshot_average) and 0.0 <= self.snapshot_average <= 1.0):
            raise ValueError(f"snapshot_average must lie in [0, 1], got {self.snapshot_average!r}")
        if self.validation_metric not in ("return", "collisions"):
            raise ValueError(
                f"validation_metric must be 'return' or 'collisions', got {self.validation_metric!r}"
            )
        if not is_int(self.validation_seed):
            raise ValueError(f"validation_seed must be an integer, got {self.validation_seed!r}")
        if not (is_int(self.learning_starts) and self.learning_starts >= 0):
            raise ValueError(f"learning_starts must be an integer >= 0, got {self.learning_starts!r}")
        if not is_int(self.seed):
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
        if not (is_number(self.gamma) and 0.0 <= self.gamma < 1.0):
            raise ValueError(f"gamma must lie in [0, 1), got {self.gamma!r}")
        for name in ("learning_rate", "adam_eps", "max_grad_norm", "huber_delta"):
            value = getattr(self, name)
            if not (is_number(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (is_number(self.tau) and 0.0 < self.tau <= 1.0):
            raise ValueError(f"tau must lie in (0, 1], got {self.tau!r}")
        for name in ("epsilon_start", "epsilon_end"):
            value = getattr(self, name)
            if not (is_number(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
        if not (is_number(self.exploration_fraction) and 0.0 <= self.exploration_fraction <= 1.0):
            raise ValueError(f"exploration_fraction must lie in [0, 1], got {self.exploration_fraction!r}")
        if not (is_number(self.priority_alpha) and 0.0 <= self.priority_alpha <= 1.0):
            raise ValueError(f"priority_alpha must lie in [0, 1], got {self.priority_alpha!r}")
        if not (is_number(self.priority_beta_start) and 0.0 <= self.priority_beta_start <= 1.0):
            raise ValueError(f"priority_beta_start must lie in [0, 1], got {self.priority_beta_start!r}")
        if not (is_number(self.priority_eps) and self.priority_eps > 0):
            raise ValueError(f"priority_eps must be a positive number, got {self.priority_eps!r}")
        for name in ("double_dqn", "prioritized_replay", "dense_training_traffic"):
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
        given: dense training traffic, and choosing the session's network by validation collisions
        first among online and averaged ones (Algorithm 1's RL step solves the given MDP and reward)."""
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
