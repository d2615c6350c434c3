"""Nonlinear rewards: the adversarial method's discriminator on a toy case with a known optimum, the
method in the IRL core, the reward network's file, the nonlinear ground truths and their best linear
fit, and returns of a nonlinear reward along evaluated episodes."""

from __future__ import annotations

from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irldrive.data.visits import Visits
from irldrive.eval.epic import reward_epic
from irldrive.eval.evaluation import evaluate
from irldrive.groundtruth.catalog import resolve_reward
from irldrive.groundtruth.nonlinear import linear_fit, right_unless_blocked, safety_weights
from irldrive.irl import core
from irldrive.irl.methods import IRLProblem, get_method
from irldrive.irl.methods.adversarial import DiscriminatorSettings
from irldrive.irl.methods.discriminator import pooled, train_discriminator
from irldrive.reward_net import RewardNet, init_reward_net
from irldrive.rewards import LinearReward, StateReward, load_reward, save_reward, state_rewards
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import random_policy
from tests.small_configs import QUICK_DISCRIMINATOR

PARAMS = SimParams()
RNG = np.random.default_rng(0)


def test_the_discriminator_learns_the_log_density_ratio_on_a_toy_case() -> None:
    """One sensor of four bins: the logistic loss's minimiser is f*(s) = log p_E(s) / p_P(s)."""
    p_e, p_p = np.array([0.4, 0.3, 0.2, 0.1]), np.array([0.1, 0.2, 0.3, 0.4])
    states = np.arange(4, dtype=np.uint8)[:, None]
    net = init_reward_net(jax.random.key(0), n_features=4, n_bins=4, hidden=(8,)).net
    fit = DiscriminatorSettings(
        hidden=(8,), steps=3000, batch=256, learning_rate=1e-2, weight_decay=0.0, gradient_penalty=0.0
    )
    trained, losses = train_discriminator(
        net, Visits(states, p_e), Visits(states, p_p), key=jax.random.key(1), settings=fit
    )
    logits = np.asarray(trained.q_values_from_bins(jnp.asarray(states, jnp.int32))[:, 0])
    np.testing.assert_allclose(logits, np.log(p_e / p_p), atol=0.15)
    # the loss at the optimum: sum_s p_E softplus(-f*) + p_P softplus(f*)
    optimum = float(np.sum(p_e * np.log1p(p_p / p_e) + p_p * np.log1p(p_e / p_p)))
    assert abs(float(losses[-500:].mean()) - optimum) < 0.03 and losses[0] > optimum


def test_pooled_policies_weigh_equally_whatever_their_sizes() -> None:
    a = Visits(np.zeros((3, 2), np.uint8), np.full(3, 0.1))
    b = Visits(np.ones((5, 2), np.uint8), np.full(5, 0.5))
    mixed = pooled([a, b])
    assert mixed.bins.shape == (8, 2)
    assert mixed.weights[:3].sum() == pytest.approx(0.5) and mixed.weights[3:].sum() == pytest.approx(0.5)


def _visits(n: int, high: int) -> Visits:
    return Visits(RNG.integers(0, high, (n, PARAMS.n_sensors)).astype(np.uint8), np.full(n, 1.0 / n))


def test_the_adversarial_method_runs_in_the_core_and_its_history_keeps_the_states(tmp_path: Path) -> None:
    """Fake policies are their mus and states; the method's rewards tell expert states from the rest."""
    expert = _visits(400, 16)
    policies = [_visits(300, 6) for _ in range(4)]
    # the quick runs' discriminator (200 steps of 128 states): one program beside theirs
    method = get_method("adversarial", IRLProblem(iterations=3, seed=3), QUICK_DISCRIMINATOR)
    assert method.settings == QUICK_DISCRIMINATOR  # type: ignore[attr-defined]

    def rl_step(i: int, reward: StateReward) -> int:
        assert isinstance(reward, RewardNet)
        return i

    def estimate(policy: int, i: int) -> core.Estimate:
        return core.Estimate(np.full(208, 0.1 * i), np.zeros(208), 0.0, policies[policy])

    result = core.apprenticeship_learning(
        np.full(208, 0.5),
        method=method,
        rl_step=rl_step,
        estimate_mu=estimate,
        iterations=3,
        epsilon=0.0,
        initial_policy=0,
        expert_visits=expert,
        log=lambda _: None,
    )
    h = result.history
    assert h.done == 3 and len(h.visits) == 4 and h.ts[-1] == pytest.approx(np.linalg.norm(np.full(208, 0.2)))
    reward = method.reward(h.ws[-1])
    on_expert, on_policy = state_rewards(reward, expert.bins), state_rewards(reward, policies[0].bins)
    assert np.all(on_expert >= 0) and on_expert.mean() == pytest.approx(1.0, rel=1e-3)  # c sets it to 1
    assert on_expert.mean() > 3 * on_policy.mean()
    h.save(tmp_path / "h.npz")
    again = core.IRLHistory.load(tmp_path / "h.npz")
    assert len(again.visits) == 4
    np.testing.assert_array_equal(again.visits[2].bins, h.visits[2].bins)
    with pytest.raises(ValueError, match="expert_visits"):
        core.apprenticeship_learning(
            np.zeros(208), method=method, rl_step=rl_step, estimate_mu=estimate,
            iterations=1, epsilon=0.0, initial_policy=0, log=lambda _: None,
        )  # fmt: skip


def test_a_saved_reward_network_reloads_bit_for_bit(tmp_path: Path) -> None:
    net = init_reward_net(jax.random.key(5), n_features=208, n_bins=16, hidden=(16, 8))
    net = RewardNet(net=net.net, scale=jnp.float32(0.37), n_bins=16)
    path = save_reward(tmp_path, net)
    assert path.name == "reward_net.npz"
    back = load_reward(path, PARAMS)
    assert isinstance(back, RewardNet) and back.hidden == (16, 8)
    for a, b in zip(jax.tree.leaves(net), jax.tree.leaves(back), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    bins = RNG.integers(0, 16, (50, 13))
    np.testing.assert_array_equal(state_rewards(net, bins), state_rewards(back, bins))


def test_a_reward_network_of_another_feature_space_is_refused(tmp_path: Path) -> None:
    save_reward(tmp_path, init_reward_net(jax.random.key(0), n_features=10 * 16, n_bins=16, hidden=(4,)))
    with pytest.raises(Exception, match="160 features, expected 208"):
        load_reward(tmp_path / "reward_net.npz", PARAMS)


def _bins(**readings: int) -> np.ndarray:
    """A state of free road everywhere (the last bin) but for the given sensor readings."""
    b = np.full((1, PARAMS.n_sensors), PARAMS.n_bins - 1)
    for key, value in readings.items():
        b[0, int(key[1:])] = value
    return b


def test_right_unless_blocked_by_hand() -> None:
    r = right_unless_blocked(PARAMS)
    value = lambda b: float(state_rewards(r, b)[0])  # noqa: E731
    assert value(_bins(s6=0)) == pytest.approx(1.3)  # right lane, free ahead: +1 and the living 0.3
    assert value(_bins(s6=0, s0=5)) == pytest.approx(0.3)  # right lane, a car 12 m ahead: no bonus
    assert value(_bins(s6=2, s12=2, s0=5)) == pytest.approx(1.3)  # blocked: the centre lane earns it
    assert value(_bins(s6=2, s12=2)) == pytest.approx(0.3)  # centre lane, free ahead: nothing more
    assert value(_bins(s6=0, s0=1)) == pytest.approx(-1.0 + 0.0)  # about to crash, blocked, right lane


def test_centre_unboxed_by_hand() -> None:
    r = resolve_reward("centre_unboxed", PARAMS)[1]
    value = lambda b: float(state_rewards(r, b)[0])  # noqa: E731
    assert value(_bins(s6=2, s12=2)) == pytest.approx(1.3)  # the centre lane, nothing beside
    assert value(_bins(s6=2, s12=2, s5=1, s10=1)) == pytest.approx(0.3)  # boxed in: cars on both sides
    assert value(_bins(s6=2, s12=2, s5=1)) == pytest.approx(1.3)  # a car on one side only


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_linear_fit_of_a_linear_reward_is_the_reward_itself(seed: int) -> None:
    """Over states that vary every sensor, w·phi's least-squares fit is w·phi up to a constant per
    sensor block: EPIC 0; a nonlinear ground truth's fit is not."""
    rng = np.random.default_rng(seed)
    states = rng.integers(0, 16, (600, 13))
    w = LinearReward(weights=jnp.asarray(rng.normal(size=208), jnp.float32), n_bins=16)
    assert reward_epic(linear_fit(w, states, 16), w, states) == pytest.approx(0.0, abs=1e-3)


def test_the_nonlinear_ground_truths_are_beyond_a_linear_fit() -> None:
    states = RNG.integers(0, 16, (3000, 13))
    for name in ("right_unless_blocked", "centre_unboxed"):
        truth = resolve_reward(name, PARAMS)[1]
        assert not isinstance(truth, LinearReward)
        assert reward_epic(linear_fit(truth, states, 16), truth, states) > 0.05, name
    np.testing.assert_array_equal(safety_weights(PARAMS).reshape(13, 16)[0, :2], [-1.0, -1.0])


class _Opaque(StateReward):
    """A linear reward the evaluation cannot see is linear: its returns go through the states."""

    inner: LinearReward
    n_bins: int = eqx.field(static=True)

    def __call__(self, bins: jax.Array) -> jax.Array:
        return self.inner(bins)


def test_returns_of_a_nonlinear_reward_sum_its_values_along_the_episodes() -> None:
    ev = evaluate(random_policy, PARAMS, episodes=6, seed=4, gamma=0.9, batch=6)
    w = LinearReward(weights=jnp.asarray(RNG.normal(size=208), jnp.float32), n_bins=16)
    np.testing.assert_allclose(ev.returns(_Opaque(inner=w, n_bins=16)), ev.returns(w), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(ev.returns(w), ev.mus @ np.asarray(w.weights, np.float64) / (1 - 0.9))
