"""MWAL's weight update: the reward mapping, its first round, its direction, and toy games with a
known value, played against an exact best-response oracle over a finite set of policies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irldrive.irl.methods import MWAL, IRLProblem
from irldrive.irl.methods.mwal import (
    complemented,
    game_value,
    game_weights,
    mwal_beta,
    mwal_mixture,
    mwal_update,
    reward_weights,
)

N_SENSORS = 2  # toy features: 2 sensors x 2 bins, one active bin per sensor per state


def _mu(alive: float, a: float, b: float) -> np.ndarray:
    """Toy feature expectations: sensor 0 in bin 0 a share a of the time, sensor 1 in bin 0 b of it,
    over a discounted time alive `alive`."""
    return alive * np.array([a, 1 - a, b, 1 - b])


def _play(mu_expert: np.ndarray, policies: list[np.ndarray], rounds: int) -> list[int]:
    """Run MWAL for `rounds` rounds with an exact best response among `policies`; returns the picks."""
    mus = [np.zeros_like(mu_expert)]  # the loop's pi(0): not a round of MWAL's game
    picks = []
    for _ in range(rounds):
        w = mwal_update(mu_expert=mu_expert, mus=mus, gamma=0.9, n_iterations=rounds, n_sensors=N_SENSORS).w
        best = int(np.argmax([w @ mu for mu in policies]))
        picks.append(best)
        mus.append(policies[best])
    return picks


def test_reward_weights_give_the_same_reward_as_the_game_weights() -> None:
    rng = np.random.default_rng(0)
    game_w = rng.dirichlet(np.ones(8))
    w = reward_weights(game_w, n_sensors=N_SENSORS)
    for _ in range(5):
        mu = _mu(rng.uniform(0.2, 1.0), rng.uniform(), rng.uniform())
        assert w @ mu == pytest.approx(game_w @ complemented(mu, n_sensors=N_SENSORS), abs=1e-12)
    # per state too: phi one-hot per sensor, 1 - phi its complement
    phi = np.array([0.0, 1.0, 1.0, 0.0])
    assert w @ phi == pytest.approx(game_w @ np.concatenate([phi, 1 - phi]), abs=1e-12)


def test_complement_uses_the_time_alive() -> None:
    mu = _mu(0.6, 0.25, 1.0)
    np.testing.assert_allclose(complemented(mu, n_sensors=N_SENSORS), np.concatenate([mu, 0.6 - mu]))


def test_first_round_is_uniform_a_constant_reward() -> None:
    mu_e = _mu(1.0, 0.3, 0.7)
    mu0 = _mu(0.2, 0.5, 0.5)
    update = mwal_update(mu_expert=mu_e, mus=[mu0], gamma=0.99, n_iterations=10, n_sensors=N_SENSORS)
    assert np.allclose(update.w, update.w[0]) and update.w[0] > 0
    assert update.t == pytest.approx(np.linalg.norm(mu_e - mu0))


def test_weight_moves_to_the_features_the_learner_lacks() -> None:
    mu_e = _mu(1.0, 0.5, 0.5)
    short_of_bin0 = _mu(1.0, 0.1, 0.5)  # sensor 0 in bin 0 less often than the expert
    game_w = game_weights(mu_expert=mu_e, rounds=[short_of_bin0], n_iterations=10, n_sensors=N_SENSORS)
    w = reward_weights(game_w, n_sensors=N_SENSORS)
    assert game_w[2] == pytest.approx(game_w[3])
    assert game_w[0] > game_w[2] > game_w[1]
    assert game_w[5] > game_w[6] > game_w[4]  # complements: 1 - phi_1 is what it lacks there
    assert w[0] > w[2] > w[1]  # the next reward prefers sensor 0's bin 0


def test_beta_matches_the_paper() -> None:
    assert mwal_beta(n_features=416, n_iterations=6) == pytest.approx(
        1 / (1 + math.sqrt(2 * math.log(416) / 6))
    )


def test_mixture_matches_the_expert_when_one_exists() -> None:
    """v* = 0: only the even mixture of A and B matches the expert, and MWAL's mixture approaches it."""
    a, b, worse = _mu(1.0, 1.0, 1.0), _mu(1.0, 0.0, 0.0), _mu(0.5, 0.5, 0.5)
    mu_e = 0.5 * (a + b)
    policies = [a, b, worse]
    rounds = 400
    picks = _play(mu_e, policies, rounds)
    mix = np.mean([policies[p] for p in picks], axis=0)
    assert np.linalg.norm(mix - mu_e) < 0.05
    assert game_value(mu=mix, mu_expert=mu_e, n_sensors=N_SENSORS) > -0.05
    assert picks.count(2) == 0  # the policy that dies early is never a best response


def test_mixture_beats_an_expert_that_dies_early() -> None:
    """The expert lives half as long; the best mixture is better under every simplex reward by
    v* = 0.25 (each feature of (phi, 1 - phi): 0.5 against the expert's 0.25). MWAL gets within its
    regret bound of v*; imitating the expert's feature distribution exactly would not."""
    a, b = _mu(1.0, 1.0, 1.0), _mu(1.0, 0.0, 0.0)
    mu_e = _mu(0.5, 0.5, 0.5)
    rounds = 800
    picks = _play(mu_e, [a, b, mu_e], rounds)
    mix = np.mean([[a, b, mu_e][p] for p in picks], axis=0)
    k = 8
    regret = math.sqrt(2 * math.log(k) / rounds) + math.log(k) / rounds
    assert game_value(mu=mix, mu_expert=mu_e, n_sensors=N_SENSORS) >= 0.25 - 4 * regret
    assert game_value(mu=mu_e, mu_expert=mu_e, n_sensors=N_SENSORS) == 0.0


def test_mixture_is_uniform_over_the_rounds() -> None:
    assert mwal_mixture(4) == {1: 0.25, 2: 0.25, 3: 0.25, 4: 0.25}
    with pytest.raises(ValueError):
        mwal_mixture(0)
    method = MWAL(IRLProblem(iterations=4, n_sensors=N_SENSORS))
    mus = [_mu(1.0, 0.5, 0.5)] * 4  # mu(0) and three rounds
    for choice in ("last", "closest", "mixture"):  # MWAL's final policy is always its mixture
        assert method.final_policy(mu_expert=mus[0], mus=mus, choice=choice) == mwal_mixture(3)
        assert not method.has_single_reward(choice)


def test_the_method_plays_the_games_rounds_after_mu_0() -> None:
    """MWAL's method object: T and the sensors from its IRLProblem; t is the mixture's distance."""
    mu_e, mu0, r1, r2 = _mu(1.0, 0.3, 0.7), _mu(0.2, 0.5, 0.5), _mu(1.0, 0.1, 0.9), _mu(1.0, 0.5, 0.5)
    method = MWAL(IRLProblem(iterations=7, gamma=0.9, n_sensors=N_SENSORS))
    up = method.update(mu_expert=mu_e, mus=[mu0, r1, r2], state=None)
    direct = mwal_update(mu_expert=mu_e, mus=[mu0, r1, r2], gamma=0.9, n_iterations=7, n_sensors=N_SENSORS)
    np.testing.assert_array_equal(up.w, direct.w)
    assert up.t == pytest.approx(np.linalg.norm(mu_e - (r1 + r2) / 2)) and up.state is None


def test_rejects_unnormalised_feature_expectations() -> None:
    mu_e = _mu(1.0, 0.5, 0.5)
    with pytest.raises(ValueError, match="normalised"):
        mwal_update(mu_expert=mu_e * 100, mus=[mu_e], gamma=0.99, n_iterations=5, n_sensors=N_SENSORS)
    with pytest.raises(ValueError, match="gamma"):
        mwal_update(mu_expert=mu_e, mus=[mu_e], gamma=1.0, n_iterations=5, n_sensors=N_SENSORS)
