"""Driving metrics and the Table 1 layout on hand-made inputs."""

from __future__ import annotations

import numpy as np
import pytest

from irldrive.eval.metrics import (
    collision_rate,
    lane_change_mask,
    lane_keeping,
    lateral_jerk,
    wilson_interval,
)
from irldrive.eval.table1 import gap_table, paper_table1, table1_cells, table1_csv, table1_markdown


def test_wilson_interval_contains_the_rate_and_is_sound_at_zero() -> None:
    r = wilson_interval(0, 200)
    assert r.value == 0.0 and r.low == 0.0 and 0.0 < r.high < 0.03
    r = wilson_interval(50, 100)
    assert r.low < 0.5 < r.high
    assert collision_rate(np.array([True, False, False, False])).value == 0.25


def test_lane_change_window() -> None:
    lane = np.array([[0, 0, 0, 0, 1, 1, 1, 1, 1, 1]])
    valid = np.ones_like(lane, bool)
    mask = lane_change_mask(lane, valid, window=2)
    assert mask[0].tolist() == [False, False, True, True, True, True, False, False, False, False]


def test_lane_keeping_ignores_lane_changes() -> None:
    lane = np.array([[0] * 20 + [1] * 20])
    offset = np.zeros(lane.shape)
    offset[0, 18:22] = 1.9  # in the middle of the change
    offset[0, 30] = 0.8  # a wobble outside it
    lk = lane_keeping(lane, offset, np.ones_like(lane, bool), lane_change_window=3)
    n_outside = 40 - 6
    assert lk.share_within == pytest.approx((n_outside - 1) / n_outside)
    assert lk.mean_abs_offset == pytest.approx(0.8 / n_outside)
    assert lk.lane_changes_per_episode == 1.0


def test_lateral_jerk_of_a_constant_turn_is_zero_and_of_a_step_is_known() -> None:
    dt, v = 0.1, 15.0
    heading = np.cumsum(np.full((1, 10), 0.1), axis=1)  # constant yaw rate 1 rad/s
    assert lateral_jerk(heading, np.ones((1, 10), bool), speed=v, dt=dt).maximum == pytest.approx(
        0.0, abs=1e-9
    )
    heading = np.array([[0.0, 0.0, 0.0, 0.1, 0.2, 0.3]])  # yaw rate jumps 0 -> 1 rad/s once
    j = lateral_jerk(heading, np.ones((1, 6), bool), speed=v, dt=dt)
    assert j.maximum == pytest.approx(v * 1.0 / dt)
    assert j.rms == pytest.approx(np.sqrt((v / dt) ** 2 / 4))


def test_table1_layout_and_paper_values() -> None:
    paper = paper_table1()
    assert paper.shape == (8, 7)
    assert paper[1, 4] == pytest.approx(0.209)  # the paper's largest gap
    assert paper.max() == pytest.approx(0.209)
    mu_e = np.zeros(208)
    mu_a = np.zeros(208)
    mu_a[16 * 3 + 5] = 0.25  # sensor 3, bin 5
    cells = table1_cells(gap_table(mu_e, mu_a, n_bins=16))
    assert cells.shape == (8, 7) and cells[5, 3] == 0.25 and cells.sum() == 0.25
    md = table1_markdown(cells, paper)
    assert "| 5 |" in md and "0.250 (0.000)" in md
    assert table1_csv(cells, paper).count("\n") == 1 + 56


def test_collision_kinds_from_terminal_states() -> None:
    from irldrive.eval.collisions import collision_kinds

    # Four collided episodes of one step each: wall, car ahead, car beside, car behind the centre.
    ego = np.zeros((4, 2, 3))
    ego[:, 1] = [[0, 0.9, 0], [0, 2, 0], [0, 4, 0.2], [0, 4, -0.2]]
    cars = np.zeros((4, 2, 1, 5))
    cars[:, 1, 0, :2] = [[50, 10], [4.4, 2], [1.0, 6], [-3.5, 2]]
    kinds = collision_kinds(
        ego, cars, np.ones((4, 2, 1), bool), np.ones(4, bool), np.ones(4, int),
        road_width=12.0, car_length=4.5, car_width=1.8,
    )  # fmt: skip
    assert kinds == (1, 1, 1, 1)


def test_collision_kinds_name_the_car_overlapped_not_the_nearest() -> None:
    from irldrive.eval.collisions import collision_kinds

    # Boxed in: 1 m left of lane 0's centre, the agent runs into the car ahead in lane 0 (4.45 m
    # ahead, overlapping by 1.8 - 1.0 m sideways) while a car in lane 1 is level with it but clear.
    ego = np.zeros((1, 2, 3))
    ego[0, 1] = [0.0, 3.0, 0.0]
    cars = np.zeros((1, 2, 2, 5))
    cars[0, 1, :, :2] = [[1.24, 6.0], [4.45, 2.0]]
    kinds = collision_kinds(
        ego, cars, np.ones((1, 2, 2), bool), np.ones(1, bool), np.ones(1, int),
        road_width=12.0, car_length=4.5, car_width=1.8,
    )  # fmt: skip
    assert kinds == (0, 1, 0, 0)


def test_a_mixtures_metrics_weigh_means_sum_counts_and_leave_medians_out() -> None:
    from irldrive.eval.evaluation import mix_metrics as _mix

    one = {
        "collision_rate": 0.1,
        "collisions_by_kind": {"wall": 1, "car_ahead": 2},
        "max_lateral_jerk": 5.0,
        "struck_car_speed": {"ahead": 8.5, "beside": None},
    }
    two = {
        "collision_rate": 0.3,
        "collisions_by_kind": {"wall": 0, "car_ahead": 1},
        "max_lateral_jerk": 7.0,
        "struck_car_speed": {"ahead": 9.5, "beside": 11.0},
    }
    mixed = _mix([one, two], [0.25, 0.75])
    assert mixed["collision_rate"] == pytest.approx(0.25)
    assert mixed["collisions_by_kind"] == {"wall": 1, "car_ahead": 3}
    assert mixed["max_lateral_jerk"] == 7.0
    assert mixed["struck_car_speed"] is None  # a median of the components' runs is not theirs
    assert _mix([one], [1.0]) == one  # one policy: its own record
