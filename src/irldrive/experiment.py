"""ExperimentConfig: the whole configuration of an IRL experiment, one TOML file with a section per
part ([sim], [demos], [dqn], [irl], [final], [eval]); every field can be overridden with
`--set section.field=v`.

What one "DQN iteration" is. The paper runs "6 IRL iterations with 3000 inner loop iterations each"
without saying what an inner iteration holds. We read it as one iteration of the DQN algorithm of
Mnih et al.: act in the environment, store the transitions, update the network on minibatches. Our
environment is a batch of `dqn.n_envs` = 16 roads stepped together, so one iteration adds 16
transitions; it then makes `dqn.gradient_steps` = 4 updates on minibatches of 64. `irl.rl_iterations`
= 3000 thus gives 48,000 transitions and 12,000 updates per IRL iteration, each transition replayed
16 times on average. With one update per iteration the final agent collided in 71% of the held-out
scenarios, with four in 31.5% (one seed each, `irldrive reproduce --set dqn.gradient_steps=1|4`, measured
before passed cars left the road and before the 5-step targets);
four still fit the 3-minute budget. Reading an iteration as one episode (3000 episodes of up to 300
steps) would be about 20 times the work.

The updates use 5-step targets (`dqn.n_step` = 5; plain DQN is 1). Over seeds 0-2 the final agent
collided in 13.0%, 8.5% and 13.5% of the held-out scenarios (largest Table 1 gaps 0.315, 0.088,
0.396; XLA on one core, 2026-12-14); eight updates per iteration instead of four gave no clear gain
(16.5% and 10.5%, gaps 0.158 and 0.397, seeds 0-1). On the hand-made reward the 5-step targets were
better (see `DQNConfig.n_step`). Minibatches of 256 instead of 64 (2026-12-16, `irl.seed` 1 and 2):
collisions 6.0% and 12.0% against 13.0% and 24.5%, but largest gaps 0.342 and 0.597 against 0.315
and 0.119, and each IRL iteration 3-4x slower (past the 3-minute budget), so 64 stays.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from irldrive.config import apply_overrides, from_dict, read_toml, to_dict
from irldrive.errors import UserError
from irldrive.experts.scripted import ScriptedStyle
from irldrive.rl.config import DQNConfig
from irldrive.sim.params import SimParams

IRL_DQN = DQNConfig(gradient_steps=4, n_step=5, target_update_interval=250, tau=1.0).for_given_mdp()
"""The IRL step's DQN: 4 updates per iteration, 5-step targets, a hard target copy every 250 updates,
trained in the demonstrations' own traffic and choosing its chunk network by the return under w
alone (`DQNConfig.for_given_mdp`): Algorithm 1's RL step solves the MDP whose feature expectations
it matches, for the reward it is given. With DQNConfig's choice instead (the fewest validation collisions first, the average of
the chunk networks a candidate: `--set dqn.validation_metric=collisions --set
dqn.snapshot_average=0.3`, seeds 0-4 as below, 2026-12-17) the final agent collided in
9.0/7.5/4.5/8.0/6.5% (mean 7.1% against 9.4%) with largest Table 1 gaps 0.156/0.519/0.468/0.162/
0.154 (three within the paper's 0.209, as without); the default seeds 4.5% and 0.415 (against 7.0%
and 0.155): within the seed-to-seed spread. With DQNConfig's dense training traffic instead (`--set
dqn.dense_training_traffic=true`, seeds 0-4 as below, 2026-12-17) the final agent collided in
11.5/4.5/5.0/4.0/13.0% (mean 7.6% against 9.4%), with largest Table 1 gaps 0.413/0.377/0.170/0.227/
0.102 (two within the paper's 0.209, against three): within the seed-to-seed spread either way.
DQNConfig's Polyak default (better for `irldrive train` on the hand-made reward) measured on the paper
run, seeds 0/1: collisions 10.5/9.0%, largest Table 1 gaps 0.403/0.132, against 13.0/8.5% and
0.315/0.088 with hard copies: no clear gain, and every IRL and benchmark figure of the README is
measured with hard copies. The rest are DQNConfig's defaults: prioritised replay, Huber delta 10 and
the validation-best chunk network (by return) as each iteration's policy. On the paper run over seeds 0-4
(`--set dqn.seed=S --set irl.seed=S`, a 2-core AMD EPYC, 2026-12-17) the final agent collided in
7.0/13.5/12.0/10.0/4.5% (largest Table 1 gaps 0.584/0.235/0.174/0.144/0.153), against
12/26/40/12/12% (0.132/0.271/0.411/0.623/0.233) with the earlier uniform replay, Huber delta 1 and
last network."""

FINAL_DQN = DQNConfig(learning_rate=1e-3)
"""The final agent's DQN: `irldrive train`'s defaults at twice its Adam step size. The learned
rewards need it and the hand-made one does not. On the five seeds' w(6) of the paper run (`irldrive
train --weights .../iterations/06/weights.npy --set dqn.seed=S --eval-episodes 1000`, S = 0..4,
1,000 test roads each, 2026-12-18, a 2-core AMD EPYC) the mean share of roads with a collision fell
with the step size: 4.8% at 2.5e-4, 3.6% at 5e-4 (3.3/2.6/3.3/4.0/5.0%), 2.5% at 7e-4, 2.1% at 1e-3
(3.6/1.0/1.5/1.8/2.4%), 2.0% at 1.5e-3, 1.7% at 2e-3; on five seeds chosen after (S = 5..9) 3.3% at
5e-4 against 1.4% at 1e-3, fewer on every seed. A step size falling linearly over the session
(`learning_rate_end_fraction`) gave 1.2% from 2e-3 to 5e-4 on S = 0..4 (1.2% to 2.5e-4, 1.5% from
3e-3 to 2.5e-4, 1.7% from 1e-3 to 2.5e-4, 2.5% from 1e-3 to 0) but 1.6% on S = 5..9, where 1e-3
gave 1.4%: over the ten seeds 1.4% against 1.7%, within their spread, so the constant step stays.
Twice the budget at 5e-4 gave 1.2% on S = 0..4 for twice the time (at 1e-3 1.6%), two updates per
vector step 2.3% (1.6 times the time), a longer exploration (`exploration_fraction=0.6`) 4.2%. On the
hand-made reward 1e-3 gains nothing (seeds 0-9: a mean of 98.9% collision-free against 99.1% at
5e-4), so `irldrive train` keeps 5e-4; nor does the loop's RL step gain from 1e-3 (the README's
five-seed table). A reading of why (not measured further): the DQN must climb to the learned
rewards' Q-values (returns of ~450 per 300-step validation episode, about 1.5 a step, Q near 150)
from near 0, about twice the hand-made reward's, and Adam's steps are of a size set by the step
size, not by the gradient's scale."""


def _positive_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


@dataclass(frozen=True)
class DemosConfig:
    """The expert demonstrations: how many, from which seed, driven how."""

    episodes: int = 90
    """Demonstrations (the paper: 90)."""
    seed: int = 0
    """Seed of their initial situations and traffic."""
    expert: ScriptedStyle = field(default_factory=ScriptedStyle)
    """The scripted expert's style (the paper's expert kept to the lane next to the wall)."""

    def __post_init__(self) -> None:
        if not _positive_int(self.episodes):
            raise ValueError(f"episodes must be an integer >= 1, got {self.episodes!r}")


@dataclass(frozen=True)
class IRLConfig:
    """The outer loop (Algorithm 1 and its variants)."""

    method: Literal["projection", "max_margin", "mwal"] = "projection"
    """Weight update: Abbeel & Ng's projection (the paper's Algorithm 1), their max-margin QP, or
    Syed & Schapire's multiplicative weights (MWAL; its final policy is always the uniform mixture)."""
    iterations: int = 6
    """IRL iterations, i.e. RL steps (the paper: 6)."""
    epsilon: float = 0.005
    """Stop once t = ||mu_E - mu_bar|| <= epsilon (feature expectations scaled by 1 - gamma)."""
    rl_iterations: int = 3000
    """DQN iterations per IRL iteration (the paper: 3000); see the module docstring."""
    warm_start: bool = True
    """Each RL step continues from the previous Q-network ("update the DQN", step 5)."""
    mu_episodes: int = 256
    """Rollouts of each greedy policy to estimate its feature expectations mu(i)."""
    final_policy: Literal["last", "closest", "mixture"] = "last"
    """Which policy the loop returns, and whose reward the final agent trains on (`[final]`): the last
    one (the paper), the one whose mu is nearest mu_E (Abbeel & Ng), or their mixture with the
    weights of the nearest convex combination (evaluated exactly through the linearity of
    expectations over the component policies; no single reward, so `final.retrain = false`)."""
    seed: int = 1
    """Seed of pi(0), the RL steps and the rollouts for mu(i) (the demos use their own)."""
    reward_shift: Literal["none", "nonnegative"] = "none"
    """What the RL step trains on: w itself (the paper), or w with each sensor's weights shifted so
    that their minimum is 0 (`irldrive.irl.updates.nonnegative_reward`). Every state has one active
    bin per sensor, so the shift lowers every step's reward by the same constant: no policy changes in
    an endless episode, but as a collision ends the episode, surviving is then never worse than
    crashing (the expert never crashes). The IRL updates and weights.npy keep the unshifted w."""

    def __post_init__(self) -> None:
        for name in ("iterations", "rl_iterations", "mu_episodes"):
            if not _positive_int(getattr(self, name)):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if not (isinstance(self.epsilon, int | float) and self.epsilon >= 0):
            raise ValueError(f"epsilon must be a number >= 0, got {self.epsilon!r}")


@dataclass(frozen=True)
class FinalAgentConfig:
    """The agent the experiment evaluates (`[final]`). The paper, section 3b: "We trained the DQN using
    the rewards computed by the final weights. Then, we let the agent drive": after the loop, a fresh
    DQN is trained on the reward of the final policy's RL step (w(6) for `irl.final_policy = "last"`,
    shifted as the loop's with `irl.reward_shift`), with `irldrive train`'s DQN at twice its step size
    (`dqn`, `FINAL_DQN`: 800,000 env steps), and that DQN is the final agent; the loop's own policy is
    evaluated beside it (`loop_agent` in evaluation.json). On the paper run over seeds 0-4 the
    retrained agent collided in 2.0% of the held-out scenarios on average (3.8% at `irldrive train`'s
    step size) against the loop's pi(6)'s 9.4% (`irldrive.irl.final_agent` gives the figures)."""

    retrain: bool = True
    """Train the final agent on the final weights (above); false: the loop's final policy is the agent."""
    dqn: DQNConfig = field(default_factory=lambda: FINAL_DQN)
    """The final agent's DQN (`[final.dqn]`): irldrive train's defaults at a step size of 1e-3
    (`FINAL_DQN`)."""

    def __post_init__(self) -> None:
        if not isinstance(self.retrain, bool):
            raise ValueError(f"retrain must be true or false, got {self.retrain!r}")


@dataclass(frozen=True)
class EvalConfig:
    """The evaluation of section 3 on held-out scenarios."""

    episodes: int = 200
    """Held-out seeded random scenarios for the agent and the expert alike."""
    seed: int = 1_000_003
    """Their seed; distinct from the demos' and the IRL loop's, so the scenarios are held out."""
    lane_tolerance: float = 0.5
    """Lane keeping counts steps within this distance of a lane centre (m)."""
    lane_change_window: int = 10
    """Steps on either side of a lane-index change that count as part of the lane change."""
    figure_iterations: tuple[int, ...] = (1, 4, 6)
    """IRL iterations whose policies Figure 3 draws (the paper: 1, 4 and 6)."""
    figure_steps: int = 80
    """Steps of each Figure 3 episode drawn (80 steps = 120 m)."""

    def __post_init__(self) -> None:
        if not _positive_int(self.episodes):
            raise ValueError(f"episodes must be an integer >= 1, got {self.episodes!r}")
        if not _positive_int(self.lane_change_window):
            raise ValueError(f"lane_change_window must be an integer >= 1, got {self.lane_change_window!r}")
        if not _positive_int(self.figure_steps):
            raise ValueError(f"figure_steps must be an integer >= 1, got {self.figure_steps!r}")
        if not all(_positive_int(i) for i in self.figure_iterations):
            raise ValueError(f"figure_iterations must be integers >= 1, got {list(self.figure_iterations)}")


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything an IRL run needs."""

    name: str = "paper"
    """A label for reports."""
    sim: SimParams = field(default_factory=SimParams)
    demos: DemosConfig = field(default_factory=DemosConfig)
    dqn: DQNConfig = field(default_factory=lambda: IRL_DQN)
    """The RL step; 4 updates per DQN iteration (see the module docstring)."""
    irl: IRLConfig = field(default_factory=IRLConfig)
    final: FinalAgentConfig = field(default_factory=FinalAgentConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if self.final.retrain and (self.irl.method == "mwal" or self.irl.final_policy == "mixture"):
            raise ValueError(
                "final.retrain: a mixture of policies (irl.final_policy = 'mixture', or MWAL's) has no "
                "single reward to train the final agent on; set final.retrain = false"
            )

    @property
    def rl_steps(self) -> int:
        """Env steps (transitions) of one RL step: rl_iterations vector steps of n_envs roads."""
        return self.irl.rl_iterations * self.dqn.n_envs


def load_experiment(path: Path | None, overrides: list[str] | None = None) -> ExperimentConfig:
    """The config of a TOML file (None: the defaults) with `section.field=value` overrides applied.
    Unknown sections or fields and values of the wrong type are UserErrors naming the file and field."""
    data: dict[str, Any] = read_toml(path) if path is not None else {}
    data = apply_overrides(data, overrides or [])
    return from_dict(ExperimentConfig, data, where=str(path) if path is not None else "config")


def experiment_to_dict(config: ExperimentConfig) -> dict[str, Any]:
    """The fully resolved config as a TOML-ready dict (what runs/<name>/config.toml holds)."""
    return to_dict(config)


def require(condition: bool, message: str) -> None:
    """Raise a UserError unless condition holds."""
    if not condition:
        raise UserError(message)
