"""ExperimentConfig: the whole configuration of an IRL experiment, one TOML file with a section per
part ([sim], [demos], [dqn], [irl], [final], [eval]; configs/paper.toml); every field can be
overridden with `--set section.field=v`. The DQN sections start from the shipped presets
(configs/dqn/irl_step.toml for [dqn], final_agent.toml for [final.dqn]).

One "DQN iteration" of the paper's "6 IRL iterations with 3000 inner loop iterations each" is one
iteration of Mnih et al.'s algorithm: one vector step of `dqn.n_envs` roads (n_envs transitions), then
`dqn.gradient_steps` updates. So an RL step is `irl.rl_iterations` vector steps (`rl_steps` env
steps), and `[dqn]` has no `total_steps` (docs/paper_run.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from irldrive.config import apply_overrides, from_dict, is_int, preset, read_toml, to_dict
from irldrive.errors import UserError
from irldrive.experts.scripted import ScriptedStyle
from irldrive.irl.methods import get_method, method_names
from irldrive.irl.methods.adversarial import DiscriminatorSettings
from irldrive.rl.config import DQNConfig
from irldrive.sim.params import SimParams


def irl_step_dqn() -> DQNConfig:
    """The IRL step's DQN preset (configs/dqn/irl_step.toml); its total_steps is not read."""
    return preset(DQNConfig, "dqn/irl_step", "dqn")


def final_agent_dqn() -> DQNConfig:
    """The final agent's DQN preset (configs/dqn/final_agent.toml)."""
    return preset(DQNConfig, "dqn/final_agent", "dqn")


def _positive_int(value: object) -> bool:
    return is_int(value) and value >= 1


def _check_method(name: str) -> None:
    """ValueError naming the known methods unless `name` is a registered IRL method."""
    if name not in method_names():
        raise ValueError(f"unknown IRL method {name!r} (known: {', '.join(method_names())})")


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

    method: str = "projection"
    """The weight update, by its name in the IRL registry: "projection" (the paper's Algorithm 1),
    "max_margin" (Abbeel & Ng's QP) or "mwal" (Syed & Schapire; its final policy is the uniform
    mixture of its rounds)."""
    iterations: int = 6
    """IRL iterations, i.e. RL steps (the paper: 6)."""
    epsilon: float = 0.005
    """Stop once t = ||mu_E - mu_bar|| <= epsilon (feature expectations scaled by 1 - gamma)."""
    rl_iterations: int = 3000
    """DQN iterations (vector steps of dqn.n_envs roads) per RL step (the paper: 3000)."""
    warm_start: bool = True
    """Each RL step continues from the previous Q-network ("update the DQN", step 5)."""
    mu_episodes: int = 256
    """Rollouts of each greedy policy to estimate its feature expectations mu(i)."""
    final_policy: Literal["last", "closest", "mixture"] = "last"
    """Which policy the loop returns, and whose reward the final agent trains on: the last one (the
    paper), the one whose mu is nearest mu_E (Abbeel & Ng), or the nearest convex combination of them
    (no single reward, so `final.retrain = false`)."""
    seed: int = 1
    """Seed of pi(0), the RL steps and the rollouts for mu(i) (the demos use their own)."""
    adversarial: DiscriminatorSettings = field(default_factory=DiscriminatorSettings)
    """The adversarial method's discriminator (`[irl.adversarial]`): a table of settings of its own
    per method that has some; the other methods do not read it."""

    def method_settings(self) -> object | None:
        """The chosen method's own settings (its table of the same name), or None if it has none."""
        return {"adversarial": self.adversarial}.get(self.method)

    def __post_init__(self) -> None:
        _check_method(self.method)
        for name in ("iterations", "rl_iterations", "mu_episodes"):
            if not _positive_int(getattr(self, name)):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if not (isinstance(self.epsilon, int | float) and self.epsilon >= 0):
            raise ValueError(f"epsilon must be a number >= 0, got {self.epsilon!r}")


@dataclass(frozen=True)
class FinalAgentConfig:
    """The agent the experiment evaluates (`[final]`): with `retrain`, a fresh `irldrive train` run
    on the reward of the loop's final policy (the paper, section 3b: "We trained the DQN using the
    rewards computed by the final weights. Then, we let the agent drive"), with the loop's own policy
    evaluated beside it; without, the loop's final policy itself."""

    retrain: bool = True
    """Train the final agent on the final weights; false: the loop's final policy is the agent."""
    dqn: DQNConfig = field(default_factory=final_agent_dqn)
    """The final agent's DQN (`[final.dqn]`, configs/dqn/final_agent.toml)."""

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
    dqn: DQNConfig = field(default_factory=irl_step_dqn)
    """The RL step (configs/dqn/irl_step.toml); its session is `rl_steps` env steps, not total_steps."""
    irl: IRLConfig = field(default_factory=IRLConfig)
    final: FinalAgentConfig = field(default_factory=FinalAgentConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if self.final.retrain and not get_method(self.irl.method).has_single_reward(self.irl.final_policy):
            raise ValueError(
                "final.retrain: a mixture of policies (irl.final_policy = 'mixture', or MWAL's) has no "
                "single reward to train the final agent on; set final.retrain = false"
            )

    @property
    def rl_steps(self) -> int:
        """Env steps (transitions) of one RL step: rl_iterations vector steps of n_envs roads."""
        return self.irl.rl_iterations * self.dqn.n_envs


IGNORED_KEYS = {
    ("dqn", "total_steps"): "the IRL step's budget is irl.rl_iterations (DQN iterations of dqn.n_envs roads)"
}
"""Fields of a section's type that an experiment does not read: (section, key) -> why."""


def load_experiment(path: Path | str | None, overrides: list[str] | None = None) -> ExperimentConfig:
    """The config of a TOML file (None: the defaults, configs/paper.toml) with `section.field=value`
    overrides applied. Unknown sections or fields, fields the experiment does not read (IGNORED_KEYS)
    and values of the wrong type are UserErrors naming the file and field."""
    data: dict[str, Any] = read_toml(Path(path)) if path is not None else {}
    data = apply_overrides(data, overrides or [])
    where = str(path) if path is not None else "config"
    refuse_unread_keys(data, where)
    return from_dict(ExperimentConfig, data, where=where)


def refuse_unread_keys(data: dict[str, Any], where: str) -> None:
    """UserError if the (TOML) dict of an experiment sets a field that it does not read (IGNORED_KEYS)."""
    for (section, key), why in IGNORED_KEYS.items():
        table = data.get(section)
        if isinstance(table, dict) and key in table:
            raise UserError(f"{where}: [{section}] {key} is not read: {why}")


def experiment_to_dict(config: ExperimentConfig) -> dict[str, Any]:
    """The fully resolved config as a TOML-ready dict (what a run's config.toml holds): every field
    the experiment reads, none it does not (IGNORED_KEYS)."""
    data = to_dict(config)
    for section, key in IGNORED_KEYS:
        data[section].pop(key, None)
    return data
