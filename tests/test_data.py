"""Trajectories: layout, validation, the file (round trip, every kind of bad file), feature
expectations (hand-computed, a property, numpy against JAX) and the summary."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import hypothesis.strategies as st
import jax
import numpy as np
import pytest
from hypothesis import given

from irldrive.data.feature_expectations import (
    episode_feature_sums,
    feature_expectations,
    feature_expectations_from_batch,
)
from irldrive.data.summary import summarise
from irldrive.data.trajectories import NO_ACTION, SCHEMA_VERSION, Trajectories
from irldrive.errors import UserError
from irldrive.eval.metrics import near_lane_change
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import random_policy, rollout_episodes
from irldrive.sim.scenarios import random_scenarios

TINY = SimParams(n_sensors=2, sensor_angles_deg=(0.0, 90.0), n_bins=4, max_steps=10)


def synthetic(
    lengths: list[int], params: SimParams = TINY, *, seed: int = 0, collide_last: bool = False
) -> Trajectories:
    """Random but valid trajectories with the given episode lengths."""
    rng = np.random.default_rng(seed)
    lengths_a = np.asarray(lengths, np.int32)
    n = int(lengths_a.sum() + len(lengths))
    last = np.cumsum(lengths_a + 1) - 1
    actions = rng.integers(0, 3, n).astype(np.int32)
    actions[last] = NO_ACTION
    collision = np.zeros(n, bool)
    if collide_last:
        collision[last[-1]] = True
    return Trajectories(
        bins=rng.integers(0, params.n_bins, (n, params.n_sensors)).astype(np.int32),
        distances=rng.uniform(0, params.sensor_range, (n, params.n_sensors)).astype(np.float32),
        ego=rng.normal(size=(n, 3)).astype(np.float32),
        cars=rng.normal(size=(n, params.max_cars, 5)).astype(np.float32),
        car_active=rng.integers(0, 2, (n, params.max_cars)).astype(bool),
        lane=rng.integers(0, params.n_lanes, n).astype(np.int32),
        lateral_offset=rng.uniform(-2, 2, n).astype(np.float32),
        actions=actions,
        collision=collision,
        episode_lengths=lengths_a,
        params=params,
        source={"expert": "scripted", "style": {"home_lane": 0}},
        seed=seed,
    )


def assert_same(a: Trajectories, b: Trajectories) -> None:
    for name in Trajectories._ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name  # bit-exact, NaN-safe
    assert a.params == b.params and a.source == b.source and a.seed == b.seed


# ---------------------------------------------------------------- layout and bookkeeping


def test_bookkeeping_of_the_flat_layout() -> None:
    tr = synthetic([3, 1, 2])
    assert (tr.n_episodes, tr.n_states, tr.n_steps) == (3, 9, 6)
    assert tr.episode_starts.tolist() == [0, 4, 6]
    assert tr.step_index.tolist() == [0, 1, 2, 3, 0, 1, 0, 1, 2]
    assert tr.episode_index.tolist() == [0, 0, 0, 0, 1, 1, 2, 2, 2]
    assert tr.episode(1) == slice(4, 6) and tr.episode(-1) == slice(6, 9)
    phi = tr.features()
    assert phi.shape == (9, TINY.n_features) and np.all(phi.sum(1) == TINY.n_sensors)
    assert np.all(phi[np.arange(9), tr.bins[:, 1] + TINY.n_bins] == 1)
    with pytest.raises(IndexError):
        tr.episode(3)


def test_arrays_are_read_only_copies() -> None:
    tr = synthetic([2])
    with pytest.raises(ValueError):
        tr.bins[0, 0] = 1


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda a: a.update(actions=np.where(a["actions"] == NO_ACTION, 0, a["actions"]).astype(np.int32)),
            "-1 in the last",
        ),
        (lambda a: a["collision"].__setitem__(0, True), "not the last of its episode"),
        (lambda a: a.update(bins=a["bins"].astype(np.int64)), "dtype int64"),
        (lambda a: a.update(episode_lengths=np.array([2, 99], np.int32)), "max_steps"),
        (lambda a: a.update(lane=np.full_like(a["lane"], 3)), "'lane'"),
        (lambda a: a["actions"].__setitem__(0, 5), "0, 1 or 2"),
    ],
)
def test_construction_refuses_broken_bookkeeping(change, message) -> None:  # type: ignore[no-untyped-def]
    tr = synthetic([2, 3])
    arrays = {name: np.array(getattr(tr, name)) for name in Trajectories._ARRAYS}
    change(arrays)
    with pytest.raises(ValueError, match=message):
        Trajectories(**arrays, params=tr.params, source=tr.source, seed=tr.seed)


def test_concatenate_keeps_episodes_in_order_and_refuses_other_params() -> None:
    a, b = synthetic([2, 1], seed=1), synthetic([3], seed=2)
    both = Trajectories.concatenate([a, b])
    assert both.episode_lengths.tolist() == [2, 1, 3]
    assert np.array_equal(both.bins[both.episode(2)], b.bins)
    other = synthetic([1], SimParams(n_sensors=2, sensor_angles_deg=(0.0, 90.0), n_bins=4, max_steps=11))
    with pytest.raises(ValueError, match="different simulator parameters"):
        Trajectories.concatenate([a, other])


# ---------------------------------------------------------------- from rollouts, and mu in JAX


@pytest.fixture(scope="module")
def rollout():  # type: ignore[no-untyped-def]
    params = SimParams(max_steps=60)  # the quick runs' roads, 64 of them: their random rollout's program
    initial = random_scenarios(jax.random.key(0), 64, params)
    batch = rollout_episodes(random_policy, jax.random.key(1), initial, params)
    return batch, params


def test_from_episode_batch_keeps_every_valid_state(rollout) -> None:  # type: ignore[no-untyped-def]
    batch, params = rollout
    tr = Trajectories.from_episode_batch(batch, params, {"expert": "random"}, 1)
    length = np.asarray(batch.length)
    assert tr.episode_lengths.tolist() == length.tolist()
    assert np.array_equal(tr.episode_collision, np.asarray(batch.collision))
    assert tr.episode_collision.any()  # random steering crashes: terminal states are kept
    for e in range(tr.n_episodes):
        rows = tr.episode(e)
        assert np.array_equal(tr.bins[rows], np.asarray(batch.bins)[e, : length[e] + 1])
        assert np.array_equal(tr.ego[rows], np.asarray(batch.ego)[e, : length[e] + 1])
        assert np.array_equal(tr.actions[rows][:-1], np.asarray(batch.actions)[e, : length[e]])


def test_numpy_and_jax_feature_expectations_agree(rollout) -> None:  # type: ignore[no-untyped-def]
    batch, params = rollout
    tr = Trajectories.from_episode_batch(batch, params, "person", None)
    mu, se = feature_expectations(tr, gamma=0.9)
    mu_j, se_j = feature_expectations_from_batch(batch, gamma=0.9, n_bins=params.n_bins)
    np.testing.assert_allclose(np.asarray(mu_j), mu, atol=2e-6)
    np.testing.assert_allclose(np.asarray(se_j), se, atol=2e-6)
    expected = np.mean(1.0 - 0.9 ** (np.asarray(batch.length) + 1.0))
    np.testing.assert_allclose(mu.reshape(params.n_sensors, params.n_bins).sum(1), expected, rtol=1e-12)


def test_feature_expectations_refuse_a_bad_gamma() -> None:
    with pytest.raises(ValueError, match="gamma"):
        feature_expectations(synthetic([2]), gamma=1.0)


# ---------------------------------------------------------------- feature expectations by hand


def test_feature_expectations_against_a_hand_computed_example() -> None:
    # Two episodes; 2 sensors x 4 bins; gamma = 0.5.
    # Episode 0 (1 step):  bins (0, 3), (1, 3).
    # Episode 1 (2 steps): bins (2, 0), (2, 0), (2, 1).
    tr = synthetic([1, 2])
    arrays = {name: np.array(getattr(tr, name)) for name in Trajectories._ARRAYS}
    arrays["bins"] = np.array([[0, 3], [1, 3], [2, 0], [2, 0], [2, 1]], np.int32)
    tr = Trajectories(**arrays, params=TINY, source="person", seed=None)
    g = 0.5
    # (1 - g) * sum_t g^t phi(s_t), per episode; features: sensor 0 bins 0..3, then sensor 1 bins 0..3.
    ep0 = (1 - g) * np.array([1, g, 0, 0, 0, 0, 0, 1 + g])
    ep1 = (1 - g) * np.array([0, 0, 1 + g + g * g, 0, 1 + g, g * g, 0, 0])
    np.testing.assert_allclose(episode_feature_sums(tr, gamma=g), np.stack([ep0, ep1]))
    mu, se = feature_expectations(tr, gamma=g)
    np.testing.assert_allclose(mu, (ep0 + ep1) / 2)
    # Standard error of a mean of two: |a - b| / 2.
    np.testing.assert_allclose(se, np.abs(ep0 - ep1) / 2)
    # Each sensor sums to the mean of 1 - g^(T+1): (0.75 + 0.875) / 2.
    np.testing.assert_allclose(mu.reshape(2, 4).sum(1), [0.8125, 0.8125])


def test_a_collision_stops_the_sums_at_its_last_state() -> None:
    # One episode of 2 steps ending in a collision; gamma = 0.5; bins (0, 1), (1, 1), (3, 2).
    tr = synthetic([2], collide_last=True)
    arrays = {name: np.array(getattr(tr, name)) for name in Trajectories._ARRAYS}
    arrays["bins"] = np.array([[0, 1], [1, 1], [3, 2]], np.int32)
    tr = Trajectories(**arrays, params=TINY, source="person", seed=None)
    g = 0.5
    stopped = (1 - g) * np.array([1, g, 0, g * g, 0, 1 + g, g * g, 0])
    np.testing.assert_allclose(episode_feature_sums(tr, gamma=g), stopped[None])


def test_one_episode_has_no_standard_error() -> None:
    mu, se = feature_expectations(synthetic([4]), gamma=0.9)
    assert np.all(np.isfinite(mu)) and np.all(np.isnan(se))


@given(
    lengths=st.lists(st.integers(1, TINY.max_steps), min_size=1, max_size=6),
    gamma=st.floats(0.0, 0.999),
    seed=st.integers(0, 2**16),
)
def test_each_sensor_sums_to_one_minus_gamma_to_the_length(
    lengths: list[int], gamma: float, seed: int
) -> None:
    tr = synthetic(lengths, seed=seed)
    mu, _ = feature_expectations(tr, gamma=gamma)
    per_sensor = mu.reshape(TINY.n_sensors, TINY.n_bins).sum(axis=1)
    expected = np.mean([1.0 - gamma ** (t + 1) for t in lengths])
    np.testing.assert_allclose(per_sensor, expected, rtol=1e-9, atol=1e-12)
    assert np.all(mu >= 0)


# ---------------------------------------------------------------- the file


def test_save_load_round_trip_is_bit_exact(tmp_path: Path) -> None:
    tr = synthetic([3, 10, 1], collide_last=True)
    path = tmp_path / "sub" / "demos.npz"
    tr.save(path)
    assert_same(tr, Trajectories.load(path))
    assert_same(tr, Trajectories.load(path, TINY))
    assert [p.name for p in path.parent.iterdir()] == ["demos.npz"]  # no temporary file left behind


def test_round_trip_of_a_rollout(tmp_path: Path, rollout) -> None:  # type: ignore[no-untyped-def]
    batch, params = rollout
    tr = Trajectories.from_episode_batch(batch, params, {"expert": "random", "note": ("a", 1)}, 7)
    tr.save(tmp_path / "r.npz")
    back = Trajectories.load(tmp_path / "r.npz", params)
    assert_same(tr, back)
    assert back.source == {"expert": "random", "note": ["a", 1]}


def _good_file(tmp_path: Path) -> Path:
    path = tmp_path / "good.npz"
    synthetic([2, 3]).save(path)
    return path


def _rewrite(path: Path, change) -> Path:  # type: ignore[no-untyped-def]
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    change(arrays)
    out = path.with_name("bad.npz")
    np.savez(out, **arrays)
    return out


def _meta(change):  # type: ignore[no-untyped-def]
    def apply(arrays):  # type: ignore[no-untyped-def]
        meta = json.loads(str(arrays["metadata"]))
        change(meta)
        arrays["metadata"] = np.array(json.dumps(meta))

    return apply


BAD_FILES = {
    "truncated": (
        lambda p: p.with_name("bad.npz").write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
        "truncated or corrupt",
    ),
    "empty": (lambda p: p.with_name("bad.npz").write_bytes(b""), "empty file"),
    "not an npz": (lambda p: p.with_name("bad.npz").write_text("bins,actions\n1,2\n"), "not an .npz file"),
    "wrong shape": (
        lambda p: _rewrite(p, lambda a: a.update(ego=a["ego"][:, :2])),
        "array 'ego' has shape",
    ),
    "NaN": (
        lambda p: _rewrite(p, lambda a: a["distances"].__setitem__((1, 0), np.nan)),
        "'distances' holds NaN or infinite values",
    ),
    "infinite": (
        lambda p: _rewrite(p, lambda a: a["lateral_offset"].__setitem__(0, np.inf)),
        "'lateral_offset' holds NaN or infinite values",
    ),
    "wrong feature count": (
        lambda p: _rewrite(p, lambda a: a.update(bins=a["bins"][:, :1])),
        "wrong feature count: array 'bins' has 1 sensors",
    ),
    "bin out of range": (
        lambda p: _rewrite(p, lambda a: a["bins"].__setitem__((0, 0), TINY.n_bins)),
        "wrong feature count: array 'bins' holds bins",
    ),
    "missing key": (lambda p: _rewrite(p, lambda a: a.pop("lane")), "missing array 'lane'"),
    "missing metadata": (lambda p: _rewrite(p, lambda a: a.pop("metadata")), "missing array 'metadata'"),
    "metadata not JSON": (
        lambda p: _rewrite(p, lambda a: a.update(metadata=np.array("{not json"))),
        "'metadata' is not valid JSON",
    ),
    "unknown schema version": (
        lambda p: _rewrite(p, _meta(lambda m: m.update(schema_version=SCHEMA_VERSION + 1))),
        f"unknown schema version {SCHEMA_VERSION + 1}",
    ),
    "bad params": (
        lambda p: _rewrite(p, _meta(lambda m: m["params"].update(n_bins=-3))),
        "bad simulator parameters",
    ),
    "unknown params field": (
        lambda p: _rewrite(p, _meta(lambda m: m["params"].update(colour="red"))),
        "unknown key",
    ),
    "another format": (lambda p: _rewrite(p, _meta(lambda m: m.update(format="x"))), "not an irldrive"),
    "wrong dtype": (
        lambda p: _rewrite(p, lambda a: a.update(actions=a["actions"].astype(np.float64))),
        "array 'actions' has dtype float64",
    ),
    "bad bookkeeping": (
        lambda p: _rewrite(p, lambda a: a.update(episode_lengths=np.array([2, 2], np.int32))),
        "episode bookkeeping: episode_lengths add up to 6 states",
    ),
    "unexpected array": (
        lambda p: _rewrite(p, lambda a: a.update(extra=np.zeros(2))),
        "unexpected array 'extra'",
    ),
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_every_kind_of_bad_file_gets_its_own_one_line_error(tmp_path: Path, kind: str) -> None:
    make, message = BAD_FILES[kind]
    make(_good_file(tmp_path))
    bad = tmp_path / "bad.npz"
    with pytest.raises(UserError) as info:
        Trajectories.load(bad)
    text = str(info.value)
    assert text.startswith(f"{bad}: ") and "\n" not in text
    assert message in text, text


def test_the_bad_file_messages_are_distinct(tmp_path: Path) -> None:
    seen = {}
    for kind, (make, _) in BAD_FILES.items():
        make(_good_file(tmp_path))
        with pytest.raises(UserError) as info:
            Trajectories.load(tmp_path / "bad.npz")
        seen[kind] = str(info.value).split(": ", 1)[1]
    assert len(set(seen.values())) == len(seen), seen


def test_load_refuses_a_missing_file_and_another_feature_layout(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="no such file"):
        Trajectories.load(tmp_path / "nothing.npz")
    path = _good_file(tmp_path)
    other = SimParams(n_sensors=2, sensor_angles_deg=(0.0, 90.0), n_bins=8, max_steps=10)
    with pytest.raises(UserError, match=r"wrong feature count: the file has 2 sensors x 4 bins = 8 features"):
        Trajectories.load(path, other)


def test_a_truncated_file_is_a_real_zip_cut_short(tmp_path: Path) -> None:
    path = _good_file(tmp_path)
    assert zipfile.is_zipfile(path)
    BAD_FILES["truncated"][0](path)
    assert (tmp_path / "bad.npz").read_bytes()[:4] == b"PK\x03\x04"


# ---------------------------------------------------------------- the summary


def test_summary_counts_lane_changes_collisions_and_lane_keeping() -> None:
    tr = synthetic([6, 4], collide_last=True)
    arrays = {name: np.array(getattr(tr, name)) for name in Trajectories._ARRAYS}
    # Episode 0 (7 states): lanes 0 0 0 1 1 1 1; episode 1 (5 states): 2 2 2 2 0 (a jump of two lanes).
    arrays["lane"] = np.array([0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 0], np.int32)
    arrays["lateral_offset"] = np.array(
        [0.1, -0.1, 0.5, -1.5, 0.3, 0.1, 0.1, 0.2, 0.2, 0.2, 0.2, 1.0], np.float32
    )
    tr = Trajectories(**arrays, params=tr.params, source="person", seed=None)
    mask = near_lane_change(tr.lane, tr.episode_index, 1)
    # Change 0|1 between rows 2 and 3 marks rows 2, 3; change in episode 1 between rows 10, 11 marks 10, 11.
    assert np.flatnonzero(mask).tolist() == [2, 3, 10, 11]
    s = summarise(tr, change_window=1)
    assert (s.episodes, s.steps, s.collisions, s.collision_episodes) == (2, 10, 1, (1,))
    assert s.lane_changes == 3
    assert s.lane_fractions == pytest.approx((4 / 12, 4 / 12, 4 / 12))
    assert s.mean_abs_offset == pytest.approx(np.abs(arrays["lateral_offset"]).mean(), rel=1e-6)
    keep = [0, 1, 4, 5, 6, 7, 8, 9]
    assert s.keeping_abs_offset == pytest.approx(np.abs(arrays["lateral_offset"][keep]).mean(), rel=1e-6)
