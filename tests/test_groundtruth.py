"""The ground-truth benchmark's pieces: shipped rewards, the score (toy cases with known answers and
through real rollouts), the expert cache, and the harder traffic."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irldrive.errors import UserError
from irldrive.eval.collisions import CollisionKinds
from irldrive.eval.evaluation import Evaluation, evaluate
from irldrive.experts.scripted import ScriptedStyle, scripted_policy
from irldrive.groundtruth import experts
from irldrive.groundtruth.catalog import resolve_reward, shipped_rewards
from irldrive.groundtruth.score import Reference, mean_ci95, reference, score
from irldrive.rewards import LinearReward
from irldrive.sim.core import observe
from irldrive.sim.dense_traffic import harder_traffic
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import random_policy, rollout_episodes, straight_policy
from irldrive.sim.scenarios import fixed_scenario, random_scenarios
from irldrive.sim.sensors import features_from_bins
from tests.small_configs import TINY_DQN

PARAMS = SimParams()


def weights_of(spec: str | Path, params: SimParams) -> np.ndarray:
    """The weights of a linear reward given by name or file."""
    reward = resolve_reward(spec, params)[1]
    assert isinstance(reward, LinearReward)
    return np.asarray(reward.weights)


# Shipped rewards.


def _reward_at(w: np.ndarray, y: float, *, params: SimParams = PARAMS, scenario: str = "empty_road") -> float:
    state = fixed_scenario(scenario, params)._replace(ego_y=jnp.float32(y))
    phi = features_from_bins(observe(state, params).bins, params.n_bins)
    return float(np.asarray(phi) @ w)


def test_at_least_three_rewards_ship_and_resolve_by_name_and_path(tmp_path) -> None:
    shipped = shipped_rewards()
    assert {"keep_right", "keep_centre", "largest_gap"} <= set(shipped)
    for name, path in shipped.items():
        got_name, reward = resolve_reward(name, PARAMS)
        w = np.asarray(reward.weights)
        assert got_name == name and w.shape == (PARAMS.n_features,) and np.any(w)
        assert path.read_text().startswith("#")  # documented
        np.testing.assert_array_equal(weights_of(path, PARAMS), w)
    np.save(tmp_path / "mine.npy", np.linspace(-1, 1, PARAMS.n_features))
    assert resolve_reward(tmp_path / "mine.npy", PARAMS)[0] == "mine"


def test_resolve_reward_refuses_bad_specs(tmp_path) -> None:
    with pytest.raises(UserError, match="shipped reward"):
        resolve_reward("keep_lefft", PARAMS)
    np.save(tmp_path / "zero.npy", np.zeros(PARAMS.n_features))
    with pytest.raises(UserError, match="zero"):
        resolve_reward(tmp_path / "zero.npy", PARAMS)
    with pytest.raises(UserError, match="no such"):
        resolve_reward(tmp_path / "missing.toml", PARAMS)


DANGER = {0: (0, 1), 1: (0,), 2: (0,), 7: (0,), 8: (0,)}
"""Bins that mean contact is near: under 4.8 m straight ahead, under 2.4 m at 15 or 30 degrees."""


@pytest.mark.parametrize("name", sorted(shipped_rewards()))
def test_every_reward_makes_a_collision_bad(name: str) -> None:
    """Every state without a danger bin earns a positive reward (so a crash forfeits the rest of the
    episode), and a sensor reading a danger bin always earns less than the same sensor reading any
    other bin."""
    w = weights_of(name, PARAMS).reshape(PARAMS.n_sensors, PARAMS.n_bins).astype(np.float64)
    safe_min = 0.0
    for k in range(PARAMS.n_sensors):
        danger = list(DANGER.get(k, ()))
        safe = np.delete(w[k], danger)
        safe_min += safe.min()
        if danger:
            assert w[k, danger].max() < 0 and w[k, danger].max() < safe.min()
    assert safe_min > 0


def test_rewards_prefer_different_lanes() -> None:
    rewards = {name: weights_of(name, PARAMS) for name in shipped_rewards()}
    right, centre, left = 2.0, 6.0, 10.0
    kr, kc, lg = rewards["keep_right"], rewards["keep_centre"], rewards["largest_gap"]
    assert _reward_at(kr, right) > _reward_at(kr, centre) == pytest.approx(_reward_at(kr, left))
    assert _reward_at(kc, centre) > _reward_at(kc, right) == pytest.approx(_reward_at(kc, left))
    assert (
        _reward_at(lg, right) == pytest.approx(_reward_at(lg, centre)) == pytest.approx(_reward_at(lg, left))
    )
    # largest_gap: a car ahead in the agent's lane costs; the car-free lane next to it does not
    assert _reward_at(lg, right, scenario="car_ahead") < _reward_at(lg, centre, scenario="car_ahead")


# The score on toy cases.


def _toy(
    mus: np.ndarray | list[float], collisions: list[float] | None = None, gamma: float = 0.0
) -> Evaluation:
    """An evaluation of given per-episode mus (a list: one feature, so that with w = [1] and gamma 0
    the returns are the list)."""
    m = np.asarray(mus, np.float64)
    m = m[:, None] if m.ndim == 1 else m
    n = m.shape[0]
    c = np.zeros(n) if collisions is None else np.asarray(collisions, np.float64)
    return Evaluation(
        mus=m, collisions=c, lengths=np.ones(n), gamma=gamma, metrics={}, kinds=CollisionKinds(0, 0, 0, 0),
        sight=None, first_batch=None, first_views=None,  # type: ignore[arg-type]
    )  # fmt: skip


ONE = np.ones(1)


def test_score_of_known_returns() -> None:
    ref = Reference(reward=ONE, expert=_toy([10.0, 10.0, 10.0]), random=_toy([0.0, 0.0, 0.0]))
    s = score(_toy([5.0, 5.0, 5.0], collisions=[0.0, 1.0, 0.0]), ref)
    assert s.score == pytest.approx(0.5)
    assert s.ci95 == pytest.approx((0.5, 0.5))
    assert s.collision_rate == pytest.approx(1 / 3)
    assert score(ref.expert, ref).score == 1.0 and score(ref.random, ref).score == 0.0


def test_score_of_a_feature_expectation_exactly_in_between() -> None:
    """J is linear in mu: the midpoint of the expert's and the random policy's mu scores 0.5 on every
    scenario, and its feature gap is half theirs."""
    rng = np.random.default_rng(1)
    w, gamma = rng.uniform(0.1, 1.0, size=4), 0.9
    mu_e, mu_r = rng.uniform(0.5, 1.0, size=(20, 4)), rng.uniform(0.0, 0.3, size=(20, 4))
    ev = lambda mu: _toy(mu, gamma=gamma)  # noqa: E731
    ref = Reference(reward=w, expert=ev(mu_e), random=ev(mu_r))
    s = score(ev((mu_e + mu_r) / 2), ref)
    assert s.score == pytest.approx(0.5)
    lo, hi = s.ci95
    assert lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    assert s.feature_gap == pytest.approx(np.linalg.norm(mu_e.mean(0) - mu_r.mean(0)) / 2)


def test_score_interval_covers_noise_and_requires_the_same_scenarios() -> None:
    rng = np.random.default_rng(2)
    ref = Reference(
        reward=ONE, expert=_toy(list(10 + rng.normal(size=200))), random=_toy(list(rng.normal(size=200)))
    )
    s = score(_toy(list(5 + rng.normal(size=200))), ref)
    lo, hi = s.ci95
    assert lo < s.score < hi and lo > 0.4 and hi < 0.6
    with pytest.raises(ValueError, match="same scenarios"):
        score(_toy([1.0]), ref)
    with pytest.raises(ValueError, match="beat"):
        score(_toy([1.0, 2.0]), Reference(reward=ONE, expert=_toy([0.0, 0.0]), random=_toy([1.0, 1.0])))


def test_mean_ci95_over_seeds() -> None:
    mean, half = mean_ci95([1.0, 2.0, 3.0])
    assert mean == 2.0
    assert half == pytest.approx(4.302652729911275 / math.sqrt(3))
    assert math.isnan(mean_ci95([4.0])[1])


# The score through real rollouts: policies that go straight or steer at random, under a living
# bonus (1 per step alive: going straight survives far longer than random steering).

SHORT = dataclasses.replace(PARAMS, max_steps=60)
ALIVE = np.full(PARAMS.n_features, 1.0 / PARAMS.n_sensors, np.float32)


def test_rollout_scores_expert_random_and_their_even_mixture() -> None:
    kw = {"episodes": 24, "seed": 3, "gamma": 0.99}
    ref = reference(straight_policy, ALIVE, SHORT, **kw)
    assert ref.j_expert > ref.j_random
    # J = sum_t gamma^t over the states s_0 .. s_T of each episode
    lengths = ref.expert.lengths
    np.testing.assert_allclose(ref.expert.returns(ALIVE), (1 - 0.99 ** (lengths + 1)) / (1 - 0.99), rtol=1e-5)
    assert score(evaluate(straight_policy, SHORT, **kw), ref).score == pytest.approx(1.0)
    assert score(evaluate(random_policy, SHORT, **kw), ref).score == pytest.approx(0.0, abs=1e-9)
    mix = score(evaluate([(straight_policy, 0.5), (random_policy, 0.5)], SHORT, **kw), ref)
    assert mix.score == pytest.approx(0.5)
    assert mix.collision_rate == pytest.approx((ref.expert.collision_rate + ref.random.collision_rate) / 2)


# The expert cache.

# uniform replay, Huber delta 1 and 1-step targets: with the defaults, two sessions this short (800 env
# steps) can both learn a policy that drives every validation road alike, and the test needs their
# returns to differ
TINY = dataclasses.replace(TINY_DQN, prioritized_replay=False, huber_delta=1.0, n_step=1)


TWO_SEEDS = experts.ExpertSelection(seeds=2, validation_episodes=4)


def test_expert_is_the_best_of_its_seeds_cached_and_resumed(tmp_path, monkeypatch) -> None:
    w = weights_of("keep_right", PARAMS)
    q = experts.optimal_expert(w, PARAMS, TINY, tmp_path, selection=TWO_SEEDS)
    folder = experts.expert_dir(tmp_path, w, PARAMS, TINY, TWO_SEEDS)
    summary = json.loads((folder / "expert.json").read_text())
    returns = summary["validation_returns"]
    assert len(returns) == 2 and returns[0] != returns[1]  # two different sessions
    best = summary["chosen_session"]
    assert returns[best] == max(returns) and summary["chosen_seed"] == TINY.seed + best
    assert (folder / "q_network.npz").read_bytes() == (
        folder / f"seed-{best:02d}" / "q_network.npz"
    ).read_bytes()
    assert not list(folder.glob("seed-*/checkpoints"))  # the large checkpoints are gone

    def no_training(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise AssertionError("the expert was trained again")

    monkeypatch.setattr(experts, "train", no_training)
    again = experts.optimal_expert(3.0 * w, PARAMS, TINY, tmp_path, selection=TWO_SEEDS)  # same direction
    for a, b in zip(jax.tree.leaves(q), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # killed after training the last session but before rating it: finishing needs no training
    (folder / "q_network.npz").unlink()
    (folder / "seed-01" / "validation.json").unlink()
    experts.optimal_expert(w, PARAMS, TINY, tmp_path, selection=TWO_SEEDS)
    assert json.loads((folder / "expert.json").read_text())["validation_returns"] == returns

    other = weights_of("keep_centre", PARAMS)
    assert experts.expert_key(other, PARAMS, TINY) != experts.expert_key(w, PARAMS, TINY)
    reseeded = dataclasses.replace(TINY, seed=1)
    assert experts.expert_key(w, PARAMS, reseeded) != experts.expert_key(w, PARAMS, TINY)
    assert experts.expert_key(w, PARAMS, TINY, TWO_SEEDS) != experts.expert_key(w, PARAMS, TINY)


# The harder traffic.


def test_harder_traffic_is_denser_and_faster_and_still_drivable() -> None:
    hard = harder_traffic(PARAMS)
    assert hard.spawn_probability == 1.0
    assert (hard.car_speed_min, hard.car_speed_max) == pytest.approx((11.0, 14.0))
    assert hard.respawn_min_fraction < PARAMS.respawn_min_fraction
    assert (hard.n_sensors, hard.n_bins, hard.speed) == (PARAMS.n_sensors, PARAMS.n_bins, PARAMS.speed)
    short = dataclasses.replace(hard, max_steps=120)
    out = rollout_episodes(
        scripted_policy(ScriptedStyle(), short),
        jax.random.key(0),
        random_scenarios(jax.random.key(1), 16, short),
        short,
    )
    assert np.all(np.asarray(out.car_active)[np.asarray(out.valid)])  # every slot always holds a car
    assert int(np.sum(np.asarray(out.collision))) <= 1
