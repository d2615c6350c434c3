"""The DQN's maths against NumPy: on a tiny network and a three-row batch, the n-step targets, the
Huber loss and one optax Adam step worked out by hand; Double DQN's target; the n-step window cut at
an episode's end (n = 1 its case); the target update; acting; the config's checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irldrive.config import from_dict
from irldrive.errors import UserError
from irldrive.rewards import LinearReward, linear_reward
from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import act, epsilon_at, loss_fn, n_step_target, optimizer, update, update_target
from irldrive.rl.network import init_q_network, network_flops
from irldrive.rl.replay import Batch
from irldrive.sim.sensors import features_from_bins

HIDDEN = (4, 3)


def _net(seed, hidden=HIDDEN):
    return init_q_network(jax.random.key(seed), n_features=208, n_actions=3, hidden=hidden, n_bins=16)


# ---- a NumPy reference of the network: (in, out) weights, float64 ----


def _layers(q):
    first, *rest = q.layers
    layers = [(np.asarray(first.weight, np.float64), np.asarray(first.bias, np.float64))]
    return layers + [(np.asarray(lin.weight, np.float64).T, np.asarray(lin.bias, np.float64)) for lin in rest]


def _one_hot(bins):
    bins = np.asarray(bins)
    x = np.zeros((*bins.shape[:-1], 208))
    np.put_along_axis(x, np.arange(13) * 16 + bins, 1.0, axis=-1)
    return x


def _forward(layers, x):
    """Q-values, and each layer's input and pre-activation (for the backward pass)."""
    inputs, pre = [], []
    h = x
    for i, (w, b) in enumerate(layers):
        inputs.append(h)
        pre.append(h @ w + b)
        h = np.maximum(pre[-1], 0.0) if i < len(layers) - 1 else pre[-1]
    return h, inputs, pre


def _backward(layers, x, d_q):
    """dL/d(weight, bias) of every layer, given dL/dQ (B, n_actions)."""
    _, inputs, pre = _forward(layers, x)
    grads = []
    delta = d_q
    for i in reversed(range(len(layers))):
        grads.insert(0, (inputs[i].T @ delta, delta.sum(axis=0)))
        if i > 0:
            delta = (delta @ layers[i][0].T) * (pre[i - 1] > 0)
    return grads


def _np_reward(w, bins):
    return np.asarray(w.weights, np.float64)[np.arange(13) * 16 + np.asarray(bins)].sum(axis=-1)


def _np_target(batch, w, online, target, gamma, double):
    """The n-step target written as a loop over each row's window."""
    rewards = _np_reward(w, batch.next_bins)  # (B, n)
    ys = []
    for b in range(rewards.shape[0]):
        y, k = 0.0, 0
        for k in range(rewards.shape[1]):
            y += gamma**k * rewards[b, k]
            if batch.done[b, k]:
                break
        if not batch.terminated[b, k]:  # bootstrap from s_{t+k+1}
            x = _one_hot(batch.next_bins[b, k])[None]
            q_t = _forward(target, x)[0][0]
            a = int(np.argmax(_forward(online, x)[0][0])) if double else int(np.argmax(q_t))
            y += gamma ** (k + 1) * q_t[a]
        ys.append(y)
    return np.asarray(ys)


def _bins(seed, shape, high=16):
    """Random int32 test data, drawn by NumPy: `jax.random.randint` compiles a program per shape."""
    return jnp.asarray(np.random.default_rng(seed).integers(0, high, shape), jnp.int32)


def _random_batch(seed, rows, n):
    return Batch(
        bins=_bins(seed, (rows, 13)),
        actions=_bins(seed + 1, (rows,), high=3),
        next_bins=_bins(seed + 2, (rows, n, 13)),
        terminated=jnp.zeros((rows, n), bool),
        done=jnp.zeros((rows, n), bool),
    )


W = LinearReward(weights=jax.random.normal(jax.random.key(7), (208,)) * 0.3, n_bins=16)


@pytest.mark.parametrize("max_grad_norm", [1e3, 0.05])  # never clips / always clips
def test_targets_loss_and_one_adam_step_on_a_hand_checked_batch(max_grad_norm):
    """Three 3-step transitions: row 0 drives on for all three steps, row 1 meets the time limit at
    its second step (it bootstraps from the state reached there), row 2 collides at once (its target is
    its first reward alone). Importance weights as a prioritised draw gives them; the Huber threshold
    between the rows' errors, so both of its regimes count."""
    online, target = _net(0), _net(1)
    batch = _random_batch(3, 3, 3)._replace(
        actions=jnp.array([0, 2, 1]),
        done=jnp.array([[False, False, False], [False, True, False], [True, False, True]]),
        terminated=jnp.array([[False, False, False], [False, False, False], [True, False, False]]),
    )
    importance = jnp.array([1.0, 0.5, 0.8])
    gamma, lr = 0.9, 1e-2
    on, tg = _layers(online), _layers(target)
    r = _np_reward(W, batch.next_bins)
    v = lambda k, row: _forward(tg, _one_hot(batch.next_bins[row, k])[None])[0][0].max()  # noqa: E731
    y = np.array([r[0, 0] + gamma * r[0, 1] + gamma**2 * r[0, 2] + gamma**3 * v(2, 0)])
    y = np.append(y, [r[1, 0] + gamma * r[1, 1] + gamma**2 * v(1, 1), r[2, 0]])
    x = _one_hot(batch.bins)
    q = _forward(on, x)[0][np.arange(3), np.asarray(batch.actions)]
    err = np.abs(q - y)
    delta = float(np.sort(err)[:2].mean())
    assert err.min() < delta < err.max()
    huber = np.where(err <= delta, 0.5 * err**2, delta * (err - 0.5 * delta))
    loss = np.mean(np.asarray(importance) * huber)

    cfg = DQNConfig(
        hidden=HIDDEN, gamma=gamma, n_step=3, huber_delta=delta, learning_rate=lr, max_grad_norm=max_grad_norm
    )
    np.testing.assert_allclose(n_step_target(online, target, batch, W, cfg), y, rtol=1e-5)
    got_loss, info = loss_fn(online, target, batch, W, importance, cfg)
    np.testing.assert_allclose(got_loss, loss, rtol=1e-5)
    np.testing.assert_allclose(info.td_error, y - q, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(info.q_mean, q.mean(), rtol=1e-5)

    # dL/dQ(s, a) = importance * clip(Q - y, -delta, delta) / B, then backpropagation
    d_q = np.zeros((3, 3))
    d_q[np.arange(3), np.asarray(batch.actions)] = np.asarray(importance) * np.clip(q - y, -delta, delta) / 3
    grads = [g for pair in _backward(on, x, d_q) for g in pair]
    norm = np.sqrt(sum(np.sum(g**2) for g in grads))
    scale = min(1.0, max_grad_norm / norm)
    assert (scale < 1.0) == (max_grad_norm < 1.0)
    # Adam's first step: m / (1 - b1) = g and v / (1 - b2) = g^2, so each parameter moves by
    # -lr g / (|g| + eps)
    expected = [
        p - lr * scale * g / (np.abs(scale * g) + cfg.adam_eps)
        for p, g in zip([p for pair in on for p in pair], grads, strict=True)
    ]
    new, opt_state, _ = update(online, target, optimizer(cfg).init(online), batch, W, importance, cfg)
    got = [np.asarray(a, np.float64) for a in jax.tree.leaves(new)]  # weight, bias of each layer
    got = [g.T if i >= 2 and i % 2 == 0 else g for i, g in enumerate(got)]  # Linear's are (out, in)
    for g, e in zip(got, expected, strict=True):
        np.testing.assert_allclose(g, e, rtol=1e-4, atol=1e-7)
    assert int(jax.tree.leaves(opt_state)[0]) == 1  # Adam's step count


def test_double_dqn_values_the_online_networks_choice_with_the_target_network():
    online, target = _net(0), _net(1)
    batch = _random_batch(5, 16, 1)
    cfg = DQNConfig(hidden=HIDDEN, gamma=0.5, n_step=1, double_dqn=True)
    on, tg = _layers(online), _layers(target)
    nx = _one_hot(batch.next_bins[:, 0])
    assert np.any(np.argmax(_forward(on, nx)[0], 1) != np.argmax(_forward(tg, nx)[0], 1))  # a real test
    want = _np_target(batch, W, on, tg, 0.5, double=True)
    np.testing.assert_allclose(n_step_target(online, target, batch, W, cfg), want, rtol=1e-5, atol=1e-6)
    plain = DQNConfig(hidden=HIDDEN, gamma=0.5, n_step=1)
    want_plain = _np_target(batch, W, on, tg, 0.5, double=False)
    np.testing.assert_allclose(
        n_step_target(online, target, batch, W, plain), want_plain, rtol=1e-5, atol=1e-6
    )
    assert not np.allclose(want, want_plain)


@settings(max_examples=20, deadline=None)
@given(
    n=st.integers(1, 4),
    ends=st.lists(st.sampled_from(["on", "time limit", "collision"]), min_size=16, max_size=16),
    double=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_the_n_step_window_stops_at_the_episodes_end(n, ends, double, seed):
    """Each of 4 rows ends (or not) at a drawn step of its window: the target is the loop's (rewards
    to the end, then a bootstrap unless it was a collision), and with n = 1 it is r + gamma (1 -
    terminated) V(s')."""
    kinds = np.asarray(ends).reshape(4, 4)[:, :n]
    batch = _random_batch(seed, 4, n)._replace(
        done=jnp.asarray(kinds != "on"), terminated=jnp.asarray(kinds == "collision")
    )
    online, target = _net(seed % 7), _net(seed % 7 + 1)
    cfg = DQNConfig(hidden=HIDDEN, gamma=0.8, n_step=n, double_dqn=double)
    want = _np_target(batch, W, _layers(online), _layers(target), 0.8, double)
    np.testing.assert_allclose(n_step_target(online, target, batch, W, cfg), want, rtol=1e-5, atol=1e-5)
    if n == 1:
        q_next = _forward(_layers(target), _one_hot(batch.next_bins[:, 0]))[0]
        if double:
            q_next = q_next[
                np.arange(4), np.argmax(_forward(_layers(online), _one_hot(batch.next_bins[:, 0]))[0], 1)
            ]
        else:
            q_next = q_next.max(axis=1)
        one_step = (
            _np_reward(W, batch.next_bins[:, 0]) + 0.8 * (1 - np.asarray(batch.terminated[:, 0])) * q_next
        )
        np.testing.assert_allclose(want, one_step, rtol=1e-6)


def test_a_window_cut_at_step_k_is_the_window_of_k_plus_one_steps():
    batch = _random_batch(11, 6, 4)
    cut = batch._replace(done=batch.done.at[:, 1].set(True), terminated=batch.terminated.at[:3, 1].set(True))
    short = jax.tree.map(lambda a: a[:, :2] if a.ndim >= 2 and a.shape[1] == 4 else a, cut)
    online, target = _net(0), _net(1)
    cfg = DQNConfig(hidden=HIDDEN, n_step=4)
    np.testing.assert_allclose(
        n_step_target(online, target, cut, W, cfg), n_step_target(online, target, short, W, cfg), rtol=1e-6
    )


def test_the_target_network_moves_by_polyak_averaging_or_is_copied():
    online, target = _net(0), _net(1)
    moved = update_target(online, target, 0.25)
    for m, o, t in zip(jax.tree.leaves(moved), jax.tree.leaves(online), jax.tree.leaves(target), strict=True):
        np.testing.assert_allclose(m, 0.25 * np.asarray(o) + 0.75 * np.asarray(t), rtol=1e-6)
    assert update_target(online, target, 1.0) is online


def test_loss_gradient_does_not_flow_into_the_target():
    online = _net(0)
    batch = _random_batch(6, 8, 2)
    g_target = jax.grad(lambda t: loss_fn(online, t, batch, W, jnp.ones(8), DQNConfig(hidden=HIDDEN))[0])(
        online
    )
    assert all(float(jnp.abs(x).max()) == 0.0 for x in jax.tree.leaves(g_target))


def test_acting_is_greedy_at_epsilon_0_and_uniform_at_1():
    q = _net(2)
    bins = _bins(0, (2000, 13))
    greedy = np.argmax(np.asarray(q.q_values_from_bins(bins)), axis=1)
    np.testing.assert_array_equal(act(jax.random.key(1), q, bins, jnp.float32(0.0)), greedy)
    counts = np.bincount(np.asarray(act(jax.random.key(1), q, bins, jnp.float32(1.0))), minlength=3)
    assert counts.min() > 580 and counts.max() < 750  # about 667 each


def test_epsilon_falls_linearly_over_the_exploration_fraction():
    cfg = DQNConfig(epsilon_start=1.0, epsilon_end=0.1, exploration_fraction=0.5)
    at = lambda s: float(epsilon_at(jnp.int32(s), jnp.int32(100), cfg))  # noqa: E731
    assert (
        at(0) == 1.0 and at(25) == pytest.approx(0.55) and at(50) == pytest.approx(0.1) and at(99) == at(50)
    )


def test_reward_is_w_dot_phi_of_the_bins():
    bins = _bins(0, (5, 13))
    expected = features_from_bins(bins, 16) @ W.weights
    np.testing.assert_allclose(linear_reward(W.weights, bins, 16), expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(W(bins), expected, rtol=1e-5, atol=1e-6)


def test_network_shape_and_flops_match_the_paper():
    q = _net(0, hidden=(160, 160))
    assert q.n_features == 208 and q.hidden == (160, 160) and q.n_actions == 3
    assert q.q_values_from_bins(jnp.zeros((4, 13), jnp.int32)).shape == (4, 3)
    assert network_flops(n_features=208, n_actions=3, hidden=(160, 160)) == 2 * (
        208 * 160 + 160 * 160 + 160 * 3
    )


def test_gathered_first_layer_equals_the_dense_one_hot_product():
    """phi(bins) @ W1 + b1 = b1 + sum_k W1[16k + b_k], through the whole network."""
    q = _net(0, hidden=(16, 16))
    bins = _bins(3, (6, 13))
    np.testing.assert_allclose(
        q.q_values_from_bins(bins), _forward(_layers(q), _one_hot(bins))[0], rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(
        q.q_values_from_bins(bins), q.q_values(features_from_bins(bins, 16)), rtol=1e-5, atol=1e-6
    )


@pytest.mark.parametrize(
    "field, value",
    [
        ("gamma", 1.0),
        ("batch_size", 0),
        ("hidden", ()),
        ("tau", 0.0),
        ("epsilon_end", 1.5),
        ("learning_starts", 10**9),
        ("double_dqn", "yes"),
        ("n_step", 0),
        ("priority_beta_start", -0.1),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(UserError, match=field):
        from_dict(DQNConfig, {field: value}, where="test [dqn]")


@pytest.mark.parametrize(
    "removed", ["quantiles", "advantage_learning", "absorbing_collisions", "learning_rate_end_fraction"]
)
def test_a_removed_option_is_an_unknown_key(removed):
    with pytest.raises(UserError, match=rf"test \[dqn\]: unknown key '{removed}'"):
        from_dict(DQNConfig, {removed: 1}, where="test [dqn]")


def test_config_refuses_an_n_step_window_longer_than_the_warm_up():
    with pytest.raises(UserError, match="n_step"):
        from_dict(DQNConfig, {"n_step": 5, "n_envs": 16, "learning_starts": 64}, where="test [dqn]")


def test_config_rejects_unknown_keys():
    with pytest.raises(UserError, match="learning_rte"):
        from_dict(DQNConfig, {"learning_rte": 1e-3}, where="test [dqn]")
