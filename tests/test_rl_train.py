"""The training session: determinism, exact resume, one compilation for every w, learning, bad input.

Every test here uses the same small config and simulator (differing only in seed and budget), so the
chunk compiles once for the whole module.
"""

import dataclasses

import jax
import numpy as np
import pytest

from irldrive.errors import UserError
from irldrive.eval.evaluation import evaluate
from irldrive.eval.rollouts import greedy_policy_from_run
from irldrive.rewards import as_reward, handmade_weights
from irldrive.rl import dqn
from irldrive.rl.checkpoint import load_checkpoint, load_q_network, load_session, save_checkpoint
from irldrive.rl.monitor import read_metrics
from irldrive.rl.network import init_q_network
from irldrive.rl.session import TrainResult, train
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import random_policy, rollout_episodes
from irldrive.sim.scenarios import random_scenarios
from tests.small_configs import TINY_DQN

PARAMS = SimParams()
W = handmade_weights(PARAMS)
SMALL = TINY_DQN


def _leaves(tree):
    """The leaves of a TrainState, a network or a TrainResult (its state and selection), as NumPy."""
    if isinstance(tree, TrainResult):
        tree = (tree.state, tree.selection)
    return [
        np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
        for x in jax.tree.leaves(tree)
    ]


def _assert_same(a, b):
    """Equal bit for bit."""
    la, lb = _leaves(a), _leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        np.testing.assert_array_equal(x, y)


def test_same_seed_same_result_and_another_seed_differs():
    a = train(SMALL, W, PARAMS)
    b = train(SMALL, W, PARAMS)
    _assert_same(a, b)
    assert int(a.state.n_updates) > 0 and int(a.state.replay.size) == 800
    c = train(dataclasses.replace(SMALL, seed=1), W, PARAMS)
    assert not np.array_equal(
        np.asarray(a.q_network.layers[0].weight), np.asarray(c.q_network.layers[0].weight)
    )


def test_how_a_session_is_cut_into_chunks_changes_nothing():
    """Vector step i draws from fold_in(key, i): one chunk of 100 vector steps or two of 50 give the
    same learner bit for bit (one more compilation, of the longer tiny chunk)."""
    two = train(dataclasses.replace(SMALL, validation_episodes=0), W, PARAMS)
    one = train(dataclasses.replace(SMALL, validation_episodes=0, chunk_steps=800), W, PARAMS)
    assert len(two.metrics) == 2 and len(one.metrics) == 1
    _assert_same(one.state, two.state)


def test_a_new_w_budget_or_world_of_other_data_reuses_the_compiled_chunk():
    train(SMALL, W, PARAMS)
    traces = dqn.TRACE_COUNTS["chunk"]
    other_w = np.random.default_rng(0).normal(size=PARAMS.n_features).astype(np.float32)
    result = train(dataclasses.replace(SMALL, seed=3, total_steps=400), other_w, PARAMS)
    assert dqn.TRACE_COUNTS["chunk"] == traces
    assert int(result.state.step) * SMALL.n_envs == 400
    # A wider lane and slower traffic are data of the program (SimParams.DATA_FIELDS), not structure.
    wide = dataclasses.replace(PARAMS, lane_width=4.5, car_speed_min=6.0, car_speed_max=9.0)
    train(dataclasses.replace(SMALL, total_steps=400), W, wide)
    assert dqn.TRACE_COUNTS["chunk"] == traces


def test_killed_and_resumed_run_equals_the_uninterrupted_run(tmp_path):
    cfg = dataclasses.replace(SMALL, total_steps=1200)
    whole = train(cfg, W, PARAMS)

    def kill_after_first_chunk(record):
        if record["env_steps"] == 400:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cfg, W, PARAMS, out_dir=tmp_path, on_chunk=kill_after_first_chunk)
    with pytest.raises(UserError, match="already holds"):
        train(cfg, W, PARAMS, out_dir=tmp_path)
    resumed = train(cfg, W, PARAMS, out_dir=tmp_path, resume=True)
    _assert_same(whole, resumed)
    assert [r["env_steps"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [400, 800, 1200]
    assert [r["env_steps"] for r in resumed.metrics] == [800, 1200]
    # the run's saved network is the final one, with the simulator it was trained in
    q, _, params = load_q_network(tmp_path / "q_network.npz")
    np.testing.assert_array_equal(
        np.asarray(q.layers[-1].weight), np.asarray(whole.q_network.layers[-1].weight)
    )
    policy, params2 = greedy_policy_from_run(tmp_path)
    assert params == params2 == PARAMS and callable(policy)
    # the public loaders take a path as str too
    q_str, _, _ = load_q_network(str(tmp_path / "q_network.npz"))
    state, weights = load_checkpoint(str(tmp_path / "checkpoints" / "latest.npz"), config=cfg, params=PARAMS)
    _assert_same(q_str, q)
    _assert_same(state, whole.state)
    np.testing.assert_array_equal(weights, W)


def test_resume_refuses_other_weights_or_config(tmp_path):
    train(dataclasses.replace(SMALL, total_steps=400), W, PARAMS, out_dir=tmp_path)
    with pytest.raises(UserError, match="another reward than the run"):
        train(dataclasses.replace(SMALL, total_steps=400), -W, PARAMS, out_dir=tmp_path, resume=True)
    with pytest.raises(UserError, match="gamma"):
        train(
            dataclasses.replace(SMALL, total_steps=400, gamma=0.9), W, PARAMS, out_dir=tmp_path, resume=True
        )


def test_warm_start_continues_the_learner_in_a_new_session():
    """continue_session keeps the networks, optimizer, replay and roads, restarts the session's
    counters under a new key, and the new session's selection starts from the network it keeps."""
    first = train(SMALL, W, PARAMS)
    second = train(SMALL, -W, PARAMS, init=first.state)
    assert int(second.state.step) == int(first.state.step)  # a new session of the same budget
    assert int(second.state.replay.size) == 1600  # the old transitions are kept (relabelled by -W)
    assert second.metrics[0]["updates"] > first.metrics[0]["updates"]  # no warm-up: the replay is full
    warm = dqn.continue_session(first.state)
    assert int(warm.step) == int(warm.n_updates) == 0
    assert not np.array_equal(jax.random.key_data(warm.key), jax.random.key_data(first.state.key))
    _assert_same(
        warm._replace(key=first.state.key, step=first.state.step, n_updates=first.state.n_updates),
        first.state,
    )
    adam = jax.tree.leaves(warm.opt_state)[0]
    assert int(adam) == int(first.state.n_updates)  # Adam's step count carries over
    again = train(SMALL, -W, PARAMS, init=first.state)
    _assert_same(second, again)


def test_a_short_run_learns_to_keep_off_the_walls():
    """Random steering hits a wall in almost every episode; a few seconds of training mostly does not."""
    key = jax.random.key(42)
    initial = random_scenarios(key, 64, PARAMS)  # 64 roads: a rollout other tests compile too
    random_rate = float(np.mean(np.asarray(rollout_episodes(random_policy, key, initial, PARAMS).collision)))
    cfg = dataclasses.replace(SMALL, total_steps=16_000)  # SMALL's compiled chunk: only the budget differs
    result = train(cfg, W, PARAMS)
    trained = evaluate(result.q_network, PARAMS, episodes=100, seed=42)
    assert random_rate > 0.95
    # 16,000 env steps: 8-12% over training seeds 0-2 (4-8% at 48,000)
    assert trained.collision_rate < 0.4 and trained.lengths.mean() > 200


def test_bad_weights_are_one_line_user_errors():
    with pytest.raises(UserError, match="expected 208 weights"):
        train(SMALL, np.zeros(207), PARAMS)
    bad = W.copy()
    bad[3] = np.nan
    with pytest.raises(UserError, match="NaN"):
        train(SMALL, bad, PARAMS)


def test_a_checkpoint_or_network_of_another_shape_is_a_user_error(tmp_path):
    result = train(dataclasses.replace(SMALL, total_steps=400), W, PARAMS, out_dir=tmp_path)
    path = tmp_path / "ckpt.npz"
    save_checkpoint(path, result.state, selection=result.selection, weights=W, config=SMALL, params=PARAMS)
    with pytest.raises(UserError, match=r"hidden layers \[32, 32\].*\[16, 16\]"):
        load_checkpoint(path, config=dataclasses.replace(SMALL, hidden=(16, 16)), params=PARAMS)
    with pytest.raises(UserError, match="n_envs"):
        load_checkpoint(path, config=dataclasses.replace(SMALL, n_envs=4), params=PARAMS)
    wrong = init_q_network(jax.random.key(0), n_features=208, n_actions=3, hidden=(16,), n_bins=16)
    with pytest.raises(UserError, match="hidden layers"):
        train(SMALL, W, PARAMS, init=wrong)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(UserError, match=r"junk\.npz"):
        load_checkpoint(tmp_path / "junk.npz", config=SMALL, params=PARAMS)


def test_the_update_budget_the_config_announces_is_the_one_made():
    result = train(SMALL, W, PARAMS)
    assert int(result.state.n_updates) == SMALL.session_updates()
    assert int(result.state.step) == SMALL.session_iterations() == 100


@pytest.mark.parametrize(
    "n_envs, learning_starts, train_frequency, gradient_steps",
    [(8, 200, 3, 2), (5, 0, 4, 1), (16, 1000, 7, 3)],
)
def test_announced_updates_count_the_loops_learning_condition(
    n_envs, learning_starts, train_frequency, gradient_steps
):
    cfg = dataclasses.replace(
        SMALL,
        n_envs=n_envs,
        learning_starts=learning_starts,
        train_frequency=train_frequency,
        gradient_steps=gradient_steps,
        n_step=1,  # learning_starts 0 leaves no room for a longer window
    )
    # the loop learns at vector step i when the replay (filled by steps 0..i) holds learning_starts
    # transitions and i is a multiple of train_frequency
    rounds = sum(
        1
        for i in range(cfg.session_iterations())
        if min((i + 1) * n_envs, cfg.buffer_size) >= learning_starts and i % train_frequency == 0
    )
    assert cfg.session_updates() == rounds * gradient_steps


def test_tensorboard_event_files_hold_the_metrics(tmp_path):
    pytest.importorskip("tensorboardX")
    from irldrive.rl.monitor import MetricsLog

    log = MetricsLog(tmp_path, tensorboard=True)
    log.write({"env_steps": 400, "loss": 0.5, "episode_return": None, "collision_rate": 0.25})
    log.close()
    events = list((tmp_path / "tensorboard").iterdir())
    assert len(events) == 1 and b"dqn/loss" in events[0].read_bytes()
    assert (
        b"dqn/collision_rate" in events[0].read_bytes()
        and b"dqn/episode_return" not in events[0].read_bytes()
    )
    assert read_metrics(tmp_path / "metrics.jsonl")[0]["loss"] == 0.5


def _candidates(metrics):
    """(chunk, name, (collision-free share, return)) of every validated network, in the session's order."""
    out = []
    for i, r in enumerate(metrics):
        if r["validation_return"] is not None:
            out.append((i, "online", (r["validation_collision_free"], r["validation_return"])))
        if r["average_validation_return"] is not None:
            out.append(
                (i, "average", (r["average_validation_collision_free"], r["average_validation_return"]))
            )
    return out


def test_the_session_result_is_the_validation_best_chunk_network():
    """Every chunk after the exploration decay scores its online network and the running average of
    the chunk networks on the validation roads; the result is the best of all (by default: fewest
    collisions, then the highest return; with validation_metric "return": the highest return; ties:
    the later), training goes on from the last online network, and with validation off the result is
    the last network."""
    from irldrive.eval.rollouts import greedy_validation

    cfg = dataclasses.replace(SMALL, total_steps=1600, validation_episodes=20)
    result = train(cfg, W, PARAMS)
    # 4 chunks of 50 vector steps; epsilon has decayed at step 0.3 x 200 = 60, after the first chunk
    assert result.metrics[0]["validation_return"] is None
    candidates = _candidates(result.metrics)
    assert [(i, name) for i, name, _ in candidates] == [
        (i, n) for i in (1, 2, 3) for n in ("online", "average")
    ]
    chunk, name, score = max(reversed(candidates), key=lambda c: c[2])  # ties: the later one
    assert [r["validation_best"] for r in result.metrics if r["validation_best"]][-1] == name
    assert result.metrics[chunk]["validation_best"] == name
    assert np.asarray(result.selection.best_score) == pytest.approx(score, rel=1e-6)
    # the validation roads are those of the training traffic (dense by default)
    roads = cfg.training_params(PARAMS)
    again = greedy_validation(
        result.q_network, as_reward(W, roads, source="w"), roads, episodes=20, seed=cfg.validation_seed
    )
    assert (again.collision_free, again.mean_return) == pytest.approx(score, rel=1e-6)
    if (chunk, name) != (3, "online"):
        assert not np.array_equal(
            np.asarray(result.q_network.layers[-1].weight), np.asarray(result.state.online.layers[-1].weight)
        )
    by_return = train(dataclasses.replace(cfg, validation_metric="return"), W, PARAMS)
    assert _candidates(by_return.metrics) == candidates  # the same session, chosen otherwise
    assert np.asarray(by_return.selection.best_score) == pytest.approx(
        (0.0, max(c[2][1] for c in candidates)), rel=1e-6
    )
    online_only = train(dataclasses.replace(cfg, snapshot_average=0.0), W, PARAMS)
    assert [(i, n) for i, n, _ in _candidates(online_only.metrics)] == [(i, "online") for i in (1, 2, 3)]


def test_the_average_blends_each_chunk_network_into_the_last_average(tmp_path):
    """average <- (1 - a) average + a online after each chunk, from the session's first network."""
    cfg = dataclasses.replace(SMALL, total_steps=800, snapshot_average=0.25)  # 2 chunks

    def stop_after_first_chunk(record):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cfg, W, PARAMS, out_dir=tmp_path, on_chunk=stop_after_first_chunk)
    after_one, kept, _ = load_session(tmp_path / "checkpoints" / "latest.npz", config=cfg, params=PARAMS)
    done = train(cfg, W, PARAMS, out_dir=tmp_path, resume=True)
    first = dqn.init_train_state(cfg, cfg.training_params(PARAMS)).online

    def blend(average, online):
        return jax.tree.map(lambda m, o: 0.75 * m + 0.25 * o, average, online)

    for got, want in (
        (kept.average, blend(first, after_one.online)),
        (done.selection.average, blend(kept.average, done.state.online)),
    ):
        for g, e in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(np.asarray(g), np.asarray(e), rtol=1e-5, atol=1e-6)


def test_validation_starts_once_epsilon_has_decayed():
    cfg = dataclasses.replace(SMALL, exploration_fraction=0.3, validation_episodes=10)
    assert [cfg.validates_at(s, 100) for s in (10, 29, 30, 60, 100)] == [False, False, True, True, True]
    assert cfg.validates_at(100, 100) and not dataclasses.replace(cfg, validation_episodes=0).validates_at(
        100, 100
    )
    with pytest.raises(ValueError, match="validation_episodes"):
        dataclasses.replace(cfg, validation_episodes=-1)


def test_dense_training_traffic_fills_the_training_roads_only():
    """With dense_training_traffic the learner's roads hold a car in every slot at reset and respawn."""
    sparse = SimParams(spawn_probability=0.3)
    cfg = dataclasses.replace(SMALL, dense_training_traffic=True)
    plain = dataclasses.replace(SMALL, dense_training_traffic=False)
    assert cfg.training_params(sparse) == dataclasses.replace(sparse, spawn_probability=1.0)
    assert plain.training_params(sparse) is sparse
    dense_run = train(cfg, W, sparse)
    # passed cars leave their slot until they respawn ahead, so not every slot is full at every step;
    # the plain session trains on `sparse` itself, whose roads hold a car in about 30% of the slots
    assert float(np.mean(np.asarray(dense_run.state.env.car_active))) > 0.6
    sparse_roads = random_scenarios(jax.random.key(0), 64, sparse)
    assert float(np.mean(np.asarray(sparse_roads.car_active))) < 0.5
    with pytest.raises(ValueError, match="dense_training_traffic"):
        dataclasses.replace(SMALL, dense_training_traffic=1)
