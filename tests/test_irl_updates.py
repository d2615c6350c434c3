"""The projection and max-margin methods and the hull's final-policy rules, on small problems with
answers worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from irldrive.irl.core import unit_reward
from irldrive.irl.methods import MaxMargin, Projection
from irldrive.irl.methods.base import closest_policy, hull_final_policy, nearest_mixture
from irldrive.irl.methods.max_margin import max_margin_update
from irldrive.irl.methods.projection import projection_step, projection_update


def test_projection_on_a_hand_computed_2d_example() -> None:
    # mu_E = (1, 1); mu_bar = (0, 0); mu_new = (2, 0): projection of mu_E on the x axis is (1, 0).
    bar = projection_step(mu_expert=np.array([1.0, 1.0]), mu_bar=np.zeros(2), mu_new=np.array([2.0, 0.0]))
    np.testing.assert_allclose(bar, [1.0, 0.0])
    # mu_new = (0, 2) from mu_bar = (1, 0): the line x + y/2 = 1; the foot of mu_E = (1,1) is (0.6, 0.8).
    bar2 = projection_step(mu_expert=np.array([1.0, 1.0]), mu_bar=bar, mu_new=np.array([0.0, 2.0]))
    np.testing.assert_allclose(bar2, [0.6, 0.8])


def test_first_update_is_mu_e_minus_mu_0_and_t_is_its_norm() -> None:
    up = projection_update(mu_expert=np.array([3.0, 4.0]), mus=[np.zeros(2)], mu_bar=None)
    np.testing.assert_allclose(up.w, [3.0, 4.0])
    assert up.t == pytest.approx(5.0)


def test_the_projection_method_carries_mu_bar_as_its_state() -> None:
    mu_e, method = np.array([1.0, 1.0]), Projection()
    first = method.update(mu_expert=mu_e, mus=[np.zeros(2)], state=None)
    np.testing.assert_array_equal(first.state, np.zeros(2))  # mu_bar(0) = mu(0)
    second = method.update(mu_expert=mu_e, mus=[np.zeros(2), np.array([2.0, 0.0])], state=first.state)
    np.testing.assert_allclose(second.state, [1.0, 0.0])
    np.testing.assert_allclose(second.w, [0.0, 1.0])


def test_projection_reaches_the_expert_when_a_policy_matches_it() -> None:
    mu_e = np.array([0.3, 0.7])
    up = projection_update(mu_expert=mu_e, mus=[np.zeros(2), mu_e.copy()], mu_bar=np.zeros(2))
    assert up.t == pytest.approx(0.0, abs=1e-12)


@given(arrays(np.float64, 5, elements=st.floats(-1, 1)), arrays(np.float64, 5, elements=st.floats(-1, 1)))
def test_projection_never_moves_away_from_the_expert(mu_bar: np.ndarray, mu_new: np.ndarray) -> None:
    mu_e = np.array([0.5, 0.1, -0.2, 0.3, 0.0])
    bar = projection_step(mu_expert=mu_e, mu_bar=mu_bar, mu_new=mu_new)
    assert np.linalg.norm(mu_e - bar) <= np.linalg.norm(mu_e - mu_bar) + 1e-9
    # The residual is orthogonal to the line's direction.
    d = mu_new - mu_bar
    if d @ d > 1e-9:
        assert abs((mu_e - bar) @ d) <= 1e-7 * max(1.0, np.linalg.norm(d))


def test_max_margin_on_a_toy_problem_with_a_known_answer() -> None:
    # mu_E at the origin, policies at (1, 0) and (0, 1): the hull's nearest point is (0.5, 0.5).
    up = max_margin_update(mu_expert=np.zeros(2), mus=[np.array([1.0, 0.0]), np.array([0.0, 1.0])])
    np.testing.assert_allclose(-up.w, [0.5, 0.5], atol=1e-6)  # w = mu_E - the hull point
    assert up.t == pytest.approx(np.sqrt(0.5), abs=1e-6)
    # The max-margin direction: min_j w·(mu_E - mu_j) over unit w is maximal at -(1, 1)/sqrt(2).
    np.testing.assert_allclose(unit_reward(up.w), -np.ones(2) / np.sqrt(2), atol=1e-5)
    assert MaxMargin().update(mu_expert=np.zeros(2), mus=[np.eye(2)[0], np.eye(2)[1]], state=None).t == up.t


def test_max_margin_inside_the_hull_has_zero_margin() -> None:
    mus = [np.array([1.0, 0.0]), np.array([-1.0, 1.0]), np.array([-1.0, -1.0])]
    up = max_margin_update(mu_expert=np.zeros(2), mus=mus)
    assert up.t == pytest.approx(0.0, abs=1e-6)


def test_max_margin_beats_every_random_direction() -> None:
    rng = np.random.default_rng(0)
    mu_e = rng.normal(size=6) + 3.0
    mus = [rng.normal(size=6) for _ in range(4)]
    up = max_margin_update(mu_expert=mu_e, mus=mus)
    w = unit_reward(up.w).astype(np.float64)
    margin = min(w @ (mu_e - m) for m in mus)
    assert margin == pytest.approx(up.t, rel=1e-4)
    for _ in range(2000):
        v = rng.normal(size=6)
        v /= np.linalg.norm(v)
        assert min(v @ (mu_e - m) for m in mus) <= up.t + 1e-6


def test_mixture_weights_and_closest_policy() -> None:
    lam = nearest_mixture(mu_expert=np.array([0.25, 0.0]), mus=[np.zeros(2), np.array([1.0, 0.0])])
    np.testing.assert_allclose(lam, [0.75, 0.25], atol=1e-6)
    assert closest_policy(mu_expert=np.array([0.9, 0.0]), mus=[np.zeros(2), np.array([1.0, 0.0])]) == 1


def test_the_hull_final_policies_leave_out_pi_0() -> None:
    # mu(0) = mu_E would be the closest, but pi(0) is random: it never counts.
    mu_e = np.array([0.25, 0.0])
    mus = [mu_e.copy(), np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    assert hull_final_policy(mu_expert=mu_e, mus=mus, choice="last") == {3: 1.0}
    assert hull_final_policy(mu_expert=mu_e, mus=mus, choice="closest") == {1: 1.0}
    mixture = hull_final_policy(mu_expert=mu_e, mus=mus, choice="mixture")
    assert set(mixture) == {1, 2} and mixture[1] == pytest.approx(0.75, abs=1e-6)
    with pytest.raises(ValueError, match="known: last, closest, mixture"):
        hull_final_policy(mu_expert=mu_e, mus=mus, choice="best")
    for method in (Projection(), MaxMargin()):
        assert method.has_single_reward("last") and not method.has_single_reward("mixture")
