"""EPIC distance: a hand-computed case, invariance to positive scale and constants, negation, symmetry,
range, constant rewards, and the linear rewards over pooled coverage states."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from irldrive.eval.epic import CONSTANT_TOLERANCE, coverage_states, epic_distance, linear_epic, state_rewards
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch

rewards = st.lists(st.floats(-100, 100), min_size=2, max_size=30).map(np.asarray)


def test_a_hand_computed_case() -> None:
    # a = [0, 1, 2, 3], b = [1, 0, 3, 2]: both have mean 1.5, so the canonical rewards are
    # a' = [-1.5, -0.5, 0.5, 1.5], b' = [-0.5, -1.5, 1.5, 0.5]; a'·b' = 0.75 * 4 = 3,
    # |a'|^2 = |b'|^2 = 2.25 + 0.25 + 0.25 + 2.25 = 5, rho = 3 / 5, EPIC = sqrt((1 - 0.6) / 2) = sqrt(0.2).
    assert epic_distance(np.array([0.0, 1, 2, 3]), np.array([1.0, 0, 3, 2])) == pytest.approx(math.sqrt(0.2))


def test_a_hand_computed_linear_case() -> None:
    # 2 sensors x 2 bins: phi's index of sensor k in bin b is 2k + b. States (bins of sensors 0, 1):
    # (0, 0) -> features 0, 2; (1, 0) -> 1, 2; (0, 1) -> 0, 3.
    bins = np.array([[0, 0], [1, 0], [0, 1]])
    np.testing.assert_allclose(state_rewards(np.array([1.0, 2, 3, 4]), bins, 2), [4, 5, 5])
    # w_a = e_0 gives r_a = [1, 0, 1], w_b = e_3 gives r_b = [0, 0, 1]. Means 2/3 and 1/3:
    # a' = [1, -2, 1] / 3, b' = [-1, -1, 2] / 3; a'·b' = 3 / 9, |a'|^2 = |b'|^2 = 6 / 9, rho = 1 / 2,
    # EPIC = sqrt((1 - 0.5) / 2) = 0.5.
    w_a, w_b = np.eye(4)[0], np.eye(4)[3]
    assert linear_epic(w_a, w_b, bins, 2) == pytest.approx(0.5)


@settings(max_examples=60, deadline=None)
@given(rewards, st.floats(1e-3, 1e3), st.floats(-1e3, 1e3))
def test_positive_scale_and_a_constant_leave_the_distance_zero(r: np.ndarray, c: float, shift: float) -> None:
    assume(np.ptp(r) > 1e-3)
    # ... and c r + shift not constant by CONSTANT_TOLERANCE (a spread of 1e-6 on a shift of 528 is)
    assume(c * np.ptp(r) > 1e3 * CONSTANT_TOLERANCE * np.linalg.norm(c * r + shift))
    assert epic_distance(r, c * r + shift) == pytest.approx(0.0, abs=1e-6)
    assert epic_distance(r, -c * r + shift) == pytest.approx(1.0, abs=1e-6)  # a negated reward


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 30).flatmap(
        lambda n: st.tuples(*[st.lists(st.floats(-100, 100), min_size=n, max_size=n)] * 2)
    )
)
def test_symmetric_and_within_zero_and_one(pair: tuple[list[float], list[float]]) -> None:
    a, b = (np.asarray(x) for x in pair)
    d = epic_distance(a, b)
    assert 0.0 <= d <= 1.0
    assert d == epic_distance(b, a)


def test_constant_rewards() -> None:
    assert epic_distance(np.full(5, 2.0), np.full(5, -3.0)) == 0.0  # both canonicalise to 0
    r = np.array([0.0, 1.0, 5.0, 2.0, 0.3])
    assert epic_distance(np.full(5, 0.1), r) == pytest.approx(1 / math.sqrt(2))  # no correlation
    assert epic_distance(r, np.zeros(5)) == pytest.approx(1 / math.sqrt(2))


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="same N"):
        epic_distance(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="same N"):
        epic_distance(np.zeros(1), np.zeros(1))
    with pytest.raises(ValueError, match="finite"):
        epic_distance(np.array([0.0, np.nan]), np.zeros(2))
    with pytest.raises(ValueError, match="n_bins"):
        state_rewards(np.zeros(5), np.zeros((3, 2), int), 2)
    with pytest.raises(ValueError, match="at least one"):
        coverage_states([])


def _batch(rng: np.random.Generator, lengths: list[int], horizon: int, params: SimParams) -> EpisodeBatch:
    """Episodes of random bins that end after `lengths` steps (the fields coverage_states ignores are
    zeros): a hand-made stand-in for a rollout, without compiling one."""
    e, t1, k = len(lengths), horizon + 1, params.n_sensors
    valid = np.arange(t1)[None, :] <= np.asarray(lengths)[:, None]
    return EpisodeBatch(
        bins=rng.integers(0, params.n_bins, size=(e, t1, k)).astype(np.int32),
        distances=np.zeros((e, t1, k), np.float32),
        ego=np.zeros((e, t1, 3), np.float32),
        cars=np.zeros((e, t1, params.max_cars, 5), np.float32),
        car_active=np.zeros((e, t1, params.max_cars), bool),
        lane=np.zeros((e, t1), np.int32),
        lateral_offset=np.zeros((e, t1), np.float32),
        actions=np.zeros((e, horizon), np.int32),
        valid=valid,
        collision=np.zeros(e, bool),
        length=np.asarray(lengths, np.int32),
    )


def test_coverage_pools_the_valid_states_of_several_batches() -> None:
    params = SimParams(max_steps=10)
    rng = np.random.default_rng(1)
    a = _batch(rng, [10, 3, 0], 10, params)
    b = _batch(rng, [7, 10, 1], 10, params)
    states = coverage_states([a, b])
    n = (10 + 3 + 0) + (7 + 10 + 1) + 6  # s_0 .. s_length of 6 episodes
    assert states.shape == (n, params.n_sensors) and states.dtype == np.int32
    np.testing.assert_array_equal(states[0], np.asarray(a.bins)[0, 0])
    np.testing.assert_array_equal(states[11:15], np.asarray(a.bins)[1, :4])  # episode 2 after 11 states
    np.testing.assert_array_equal(states[15], np.asarray(a.bins)[2, 0])  # a length-0 episode: s_0 only
    np.testing.assert_array_equal(states[-2:], np.asarray(b.bins)[2, :2])
    w = np.random.default_rng(0).normal(size=params.n_features)
    assert linear_epic(w, 3.0 * w, states, params.n_bins) == pytest.approx(0.0, abs=1e-5)
    assert linear_epic(w, -w, states, params.n_bins) == pytest.approx(1.0, abs=1e-5)
