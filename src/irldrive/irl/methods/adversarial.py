"""Adversarial IRL with a nonlinear, state-only reward: a discriminator between the expert's states
and the learner's, with irldrive's DQN as the RL step (why this formulation: docs/nonlinear.md).

After each RL step a network f(phi(s)) is trained as the logit of D = sigmoid(f), telling the
demonstrations' states (label 1) from those of every policy so far, pi(0..i) pooled with equal
weight (label 0), by the logistic loss (minimised at f* = log d_E / d_mix) plus a gradient penalty;
states weigh as in the discounted distribution (`irldrive.data.visits`). The next RL step trains on
r(s') = c softplus(f(s')) = -c log(1 - D(s')) (`irldrive.reward_net.RewardNet`), c setting its mean
over the expert's states to 1. GAIL's discriminator on states only (Ho & Ermon 2016), against a
replay of past policies with DAC's gradient penalty (Kostrikov et al. 2019); the discriminator
continues from the previous update's network. t, which the loop compares with epsilon, is
||mu_E - mu(i)||.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from irldrive.config import is_int, is_number
from irldrive.irl.methods.base import IRLProblem, StateEvidence, Update, hull_final_policy

if TYPE_CHECKING:  # JAX loads when the method first updates (the registry loads without it)
    from irldrive.reward_net import RewardNet
    from irldrive.rewards import StateReward


@dataclass(frozen=True)
class DiscriminatorSettings:
    """How the discriminator is trained at each update (`irldrive.irl.methods.discriminator`): the
    `[irl.adversarial]` table of a config."""

    hidden: tuple[int, ...] = (64, 64)
    """Its hidden ReLU layers."""
    steps: int = 1500
    """Adam steps per update."""
    batch: int = 512
    """States per step from each side."""
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    """AdamW's decoupled weight decay."""
    gradient_penalty: float = 10.0
    """lambda of the gradient penalty lambda E[(||grad_phi f|| - 1)^2] at points between expert and
    policy features (Gulrajani et al. 2017, as Discriminator-Actor-Critic uses it; 0: none)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        if not self.hidden or not all(is_int(n) and n >= 1 for n in self.hidden):
            raise ValueError(f"hidden must be a non-empty list of positive integers, got {list(self.hidden)}")
        for name in ("steps", "batch"):
            if not (is_int(getattr(self, name)) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if not (is_number(self.learning_rate) and self.learning_rate > 0):
            raise ValueError(f"learning_rate must be a positive number, got {self.learning_rate!r}")
        for name in ("weight_decay", "gradient_penalty"):
            if not (is_number(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Adversarial:
    """The nonlinear, state-only adversarial method (module docstring). Its w is the reward
    network's parameters, raveled; its final policy follows `choice` as projection's does."""

    problem: IRLProblem = field(default_factory=IRLProblem)
    settings: DiscriminatorSettings = field(default_factory=DiscriminatorSettings)
    name: ClassVar[str] = "adversarial"
    label: ClassVar[str] = "adversarial"
    uses_states: ClassVar[bool] = True

    def template(self) -> RewardNet:
        """The network the first update starts from (seeded by the problem's seed)."""
        import jax

        from irldrive.reward_net import init_reward_net

        p = self.problem
        return init_reward_net(
            jax.random.key(p.seed),
            n_features=p.n_sensors * p.n_bins,
            n_bins=p.n_bins,
            hidden=self.settings.hidden,
        )

    def reward(self, w: np.ndarray) -> StateReward:
        import jax.numpy as jnp
        from jax.flatten_util import ravel_pytree

        _, unravel = ravel_pytree(self.template())
        net: RewardNet = unravel(jnp.asarray(np.asarray(w), jnp.float32))
        return net

    def update(
        self,
        *,
        mu_expert: np.ndarray,
        mus: Sequence[np.ndarray],
        state: np.ndarray | None,
        visits: StateEvidence | None = None,
    ) -> Update:
        import jax
        import jax.numpy as jnp
        from jax.flatten_util import ravel_pytree

        from irldrive.irl.methods.discriminator import expert_mean, pooled, train_discriminator
        from irldrive.reward_net import RewardNet

        if visits is None:
            raise ValueError("the adversarial method learns from states: pass visits")
        start = self.template() if state is None else self.reward(state)
        assert isinstance(start, RewardNet)
        key = jax.random.fold_in(jax.random.key(self.problem.seed), len(mus))
        net, _ = train_discriminator(
            start.net, visits.expert, pooled(visits.policies), key=key, settings=self.settings
        )
        unscaled = RewardNet(net=net, scale=jnp.float32(1.0), n_bins=start.n_bins)
        reward = RewardNet(
            net=net, scale=jnp.float32(1.0 / expert_mean(unscaled, visits.expert)), n_bins=start.n_bins
        )
        w = np.asarray(ravel_pytree(reward)[0], np.float64)
        gap = float(np.linalg.norm(np.asarray(mu_expert, np.float64) - np.asarray(mus[-1], np.float64)))
        return Update(w=w, t=gap, state=w)

    def final_policy(
        self, *, mu_expert: np.ndarray, mus: Sequence[np.ndarray], choice: str
    ) -> dict[int, float]:
        return hull_final_policy(mu_expert=mu_expert, mus=mus, choice=choice)

    def has_single_reward(self, choice: str) -> bool:
        return choice != "mixture"
