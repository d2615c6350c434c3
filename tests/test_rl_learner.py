"""The DQN's maths: the reward w·phi(s'), the TD target, the network's forward pass and one update."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irldrive.errors import UserError
from irldrive.rl.config import DQNConfig
from irldrive.rl.learner import (
    adam_init,
    clipped_adam_step,
    dqn_loss,
    linear_reward,
    n_step_return,
    td_target,
    update_step,
)
from irldrive.rl.network import init_q_network, network_flops, quantile_levels
from irldrive.rl.replay import Batch
from irldrive.sim.sensors import features_from_bins


def _net(seed=0, hidden=(8, 8)):
    return init_q_network(jax.random.key(seed), n_features=208, n_actions=3, hidden=hidden, n_bins=16)


def test_td_target_on_a_hand_computed_batch():
    reward = jnp.array([1.0, -0.5, 0.25, 2.0])
    terminated = jnp.array([False, True, False, False])
    next_q = jnp.array([[0.0, 3.0, 1.0], [10.0, 10.0, 10.0], [-1.0, -2.0, -3.0], [4.0, 0.0, 5.0]])
    y = td_target(reward=reward, terminated=terminated, next_q_target=next_q, gamma=0.9)
    # 1 + 0.9 * 3; the collision stops at its reward; 0.25 + 0.9 * -1; 2 + 0.9 * 5
    np.testing.assert_allclose(y, [3.7, -0.5, -0.65, 6.5], rtol=1e-6)


def test_double_dqn_target_values_the_online_networks_choice_with_the_target_network():
    next_target = jnp.array([[1.0, 2.0, 3.0], [5.0, 0.0, 0.0]])
    next_online = jnp.array([[9.0, 0.0, 0.0], [0.0, 0.0, 7.0]])  # picks actions 0 and 2
    y = td_target(
        reward=jnp.zeros(2),
        terminated=jnp.zeros(2, bool),
        next_q_target=next_target,
        next_q_online=next_online,
        gamma=0.5,
    )
    np.testing.assert_allclose(y, [0.5 * 1.0, 0.5 * 0.0])


def test_truncation_bootstraps_and_termination_does_not():
    next_q = jnp.array([[2.0, 4.0, 1.0]] * 2)
    y = td_target(reward=jnp.ones(2), terminated=jnp.array([False, True]), next_q_target=next_q, gamma=0.99)
    np.testing.assert_allclose(y, [1.0 + 0.99 * 4.0, 1.0])


def test_an_absorbing_collision_is_worth_its_reward_for_ever():
    next_q = jnp.array([[2.0, 4.0, 1.0]] * 2)
    y = td_target(
        reward=jnp.array([1.0, -0.5]),
        terminated=jnp.array([False, True]),
        next_q_target=next_q,
        gamma=0.9,
        absorbing=True,
    )
    # a truncation still bootstraps; the collision: -0.5 * (1 + 0.9 + 0.81 + ...) = -0.5 / 0.1
    np.testing.assert_allclose(y, [1.0 + 0.9 * 4.0, -5.0], rtol=1e-6)


def test_reward_is_w_dot_phi_of_the_bins():
    rng = np.random.default_rng(0)
    w = jnp.asarray(rng.normal(size=208).astype(np.float32))
    bins = jnp.asarray(rng.integers(0, 16, size=(5, 13)))
    expected = features_from_bins(bins, 16) @ w
    np.testing.assert_allclose(linear_reward(w, bins, 16), expected, rtol=1e-5, atol=1e-6)


def test_network_shape_and_flops_match_the_paper():
    q = _net(hidden=(160, 160))
    assert q.n_features == 208 and q.hidden == (160, 160) and q.n_actions == 3
    assert q.q_values_from_bins(jnp.zeros((4, 13), jnp.int32)).shape == (4, 3)
    assert network_flops(n_features=208, n_actions=3, hidden=(160, 160)) == 2 * (
        208 * 160 + 160 * 160 + 160 * 3
    )


def test_gathered_first_layer_equals_the_dense_one_hot_product():
    """The identity q_values_from_bins relies on: phi(bins) @ W1 + b1 = b1 + sum_k W1[16k + b_k], checked
    against a plain NumPy matmul of the one-hot features, and through the whole network."""
    q = _net(hidden=(16, 16))
    bins = jax.random.randint(jax.random.key(3), (6, 13), 0, 16)
    w1, b1 = np.asarray(q.layers[0].weight), np.asarray(q.layers[0].bias)
    assert w1.shape == (208, 16)
    one_hot = np.zeros((6, 208), np.float32)
    for i, row in enumerate(np.asarray(bins)):
        one_hot[i, np.arange(13) * 16 + row] = 1.0
    gathered = q.layers[0].from_active(jnp.arange(13) * 16 + bins)
    np.testing.assert_allclose(gathered, one_hot @ w1 + b1, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        q.q_values_from_bins(bins), q.q_values(features_from_bins(bins, 16)), rtol=1e-5, atol=1e-6
    )


def _batch(key, n=32):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    return Batch(
        bins=jax.random.randint(k1, (n, 13), 0, 16),
        actions=jax.random.randint(k2, (n,), 0, 3),
        next_bins=jax.random.randint(k3, (n, 13), 0, 16),
        terminated=jax.random.uniform(k4, (n,)) < 0.2,
    )


def test_loss_is_the_huber_loss_of_the_td_error_and_an_update_reduces_it():
    cfg = DQNConfig(hidden=(8, 8), learning_rate=1e-2, huber_delta=1.0, gamma=0.9)
    online, target = _net(0), _net(1)
    batch = _batch(jax.random.key(5))
    w = jnp.linspace(-1, 1, 208)
    loss, info = dqn_loss(online, target, batch, w, cfg)
    r = linear_reward(w, batch.next_bins, 16)
    y = r + 0.9 * (1 - batch.terminated) * target.q_values_from_bins(batch.next_bins).max(-1)
    q = online.q_values_from_bins(batch.bins)[jnp.arange(32), batch.actions]
    err = jnp.abs(q - y)
    huber = jnp.where(err <= 1.0, 0.5 * err**2, err - 0.5)
    np.testing.assert_allclose(loss, huber.mean(), rtol=1e-5)
    np.testing.assert_allclose(info.q_mean, q.mean(), rtol=1e-5)
    opt_state = adam_init(online)
    for _ in range(20):
        online, opt_state, _ = update_step(online, target, opt_state, batch, w, cfg)
    assert dqn_loss(online, target, batch, w, cfg)[0] < 0.5 * loss


def test_advantage_learning_lowers_each_target_by_alpha_times_its_gap_under_the_target_network():
    """A target network whose Q is [1, 3, 2] in every state: the gaps of actions 0, 1, 2 are 2, 0, 1, so
    with alpha = 0.5 the (collision) targets r drop by 1, 0 and 0.5; the importance weights scale each
    row's Huber loss."""
    cfg = DQNConfig(hidden=(8, 8), gamma=0.9, n_step=1, huber_delta=1.0, advantage_learning=0.5)
    net = _net(0)
    last = net.layers[-1]
    target = eqx.tree_at(
        lambda n: (n.layers[-1].weight, n.layers[-1].bias), net, (0 * last.weight, jnp.array([1.0, 3.0, 2.0]))
    )
    batch = _batch(jax.random.key(2), n=6)._replace(
        actions=jnp.array([0, 1, 2, 0, 1, 2]), terminated=jnp.ones(6, bool)
    )
    w = jnp.linspace(-1, 1, 208)
    r = linear_reward(w, batch.next_bins, 16)
    q = net.q_values_from_bins(batch.bins)[jnp.arange(6), batch.actions]
    _, info = dqn_loss(net, target, batch, w, cfg)
    np.testing.assert_allclose(
        info.td_error, r - jnp.array([1.0, 0.0, 0.5, 1.0, 0.0, 0.5]) - q, rtol=1e-5, atol=1e-6
    )
    plain = dqn_loss(net, target, batch, w, DQNConfig(hidden=(8, 8), gamma=0.9, n_step=1))[1]
    np.testing.assert_allclose(plain.td_error, r - q, rtol=1e-5, atol=1e-6)
    importance = jnp.array([1.0, 0.5, 0.25, 1.0, 0.0, 2.0])
    weighted, _ = dqn_loss(net, target, batch, w, cfg, importance)
    err = jnp.abs(info.td_error)
    huber = jnp.where(err <= 1.0, 0.5 * err**2, err - 0.5)
    np.testing.assert_allclose(weighted, jnp.mean(importance * huber), rtol=1e-5)


@pytest.mark.parametrize("max_grad_norm", [1e3, 0.05])  # never clips / always clips
def test_clipped_adam_is_optax_clip_by_global_norm_then_adam(max_grad_norm):
    cfg = DQNConfig(hidden=(8, 8), learning_rate=3e-3, max_grad_norm=max_grad_norm, adam_eps=1e-6)
    ours = theirs = _net(0)
    opt = optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(3e-3, eps=1e-6))
    state, opt_state = adam_init(ours), opt.init(theirs)
    for i in range(5):
        grads = jax.tree.map(lambda x, i=i: jnp.sin(x * (i + 1)), ours)  # some gradient-shaped pytree
        ours, state = clipped_adam_step(ours, grads, state, cfg)
        updates, opt_state = opt.update(grads, opt_state, theirs)
        theirs = optax.apply_updates(theirs, updates)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(theirs), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    assert int(state.steps) == 5


def test_a_decaying_step_size_is_optax_adam_on_a_linear_schedule():
    """The step size learning_rate_at gives each update is optax's linear schedule over the session,
    applied as optax.adam applies a schedule (the update count k of a session of 4 vector steps)."""
    from irldrive.rl.loop import learning_rate_at

    cfg = DQNConfig(hidden=(8, 8), learning_rate=3e-3, learning_rate_end_fraction=0.25, adam_eps=1e-6)
    budget = 4
    schedule = optax.linear_schedule(3e-3, 3e-3 * 0.25, transition_steps=budget)
    ours = theirs = _net(0)
    opt = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(schedule, eps=1e-6))
    state, opt_state = adam_init(ours), opt.init(theirs)
    for i in range(budget):
        grads = jax.tree.map(lambda x, i=i: jnp.cos(x * (i + 2)), ours)
        lr = learning_rate_at(jnp.int32(i), jnp.int32(budget), cfg)
        ours, state = clipped_adam_step(ours, grads, state, cfg, lr)
        updates, opt_state = opt.update(grads, opt_state, theirs)
        theirs = optax.apply_updates(theirs, updates)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(theirs), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)


@settings(max_examples=60, deadline=None)
@given(
    budget=st.integers(1, 10**6),
    fraction=st.floats(0.0, 0.999),
    steps=st.lists(st.integers(0, 2 * 10**6), min_size=2, max_size=2),
)
def test_the_step_size_falls_linearly_from_learning_rate_to_its_end_fraction(budget, fraction, steps):
    from irldrive.rl.loop import learning_rate_at

    cfg = DQNConfig(learning_rate=1e-3, learning_rate_end_fraction=fraction)
    at = lambda i: float(learning_rate_at(jnp.int32(i), jnp.int32(budget), cfg))  # noqa: E731
    lo, hi = sorted(steps)
    assert at(0) == pytest.approx(1e-3, rel=1e-6)
    # float32: 1 - (1 - fraction) rounds to within an epsilon (1.2e-7) of 1, times the step size
    assert at(budget) == pytest.approx(1e-3 * fraction, rel=1e-5, abs=1e-3 * 2.4e-7)
    assert 1e-3 * fraction - 1e-9 <= at(hi) <= at(lo) <= 1e-3 + 1e-9  # never rises, stays in range
    mid = budget // 2
    expected = 1e-3 * (1 - (mid / budget) * (1 - fraction))
    assert at(mid) == pytest.approx(expected, rel=1e-4, abs=1e-10)


def test_a_constant_step_size_stays_the_configs_constant():
    from irldrive.rl.loop import learning_rate_at

    assert learning_rate_at(jnp.int32(3), jnp.int32(10), DQNConfig()) is None


def test_loss_gradient_does_not_flow_into_the_target():
    cfg = DQNConfig(hidden=(8, 8))
    online = _net(0)
    batch = _batch(jax.random.key(6))
    w = jnp.ones(208) / 208**0.5
    g_target = jax.grad(lambda t: dqn_loss(online, t, batch, w, cfg)[0])(online)
    assert all(float(jnp.abs(x).max()) == 0.0 for x in jax.tree.leaves(g_target))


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
        ("absorbing_collisions", 1),
        ("n_step", 0),
        ("advantage_learning", 1.0),
        ("priority_beta_start", -0.1),
        ("learning_rate_end_fraction", 1.5),
        ("learning_rate_end_fraction", -0.1),
        ("quantiles", 1),
        ("quantiles", -2),
        ("quantiles", 2.5),
    ],
)
def test_config_rejects_bad_values(field, value):
    from irldrive.config import from_dict

    with pytest.raises(UserError, match=field):
        from_dict(DQNConfig, {field: value}, where="test [dqn]")


def test_config_refuses_an_n_step_window_longer_than_the_warm_up():
    from irldrive.config import from_dict

    with pytest.raises(UserError, match="n_step"):
        from_dict(DQNConfig, {"n_step": 5, "n_envs": 16, "learning_starts": 64}, where="test [dqn]")


def test_config_rejects_unknown_keys():
    from irldrive.config import from_dict

    with pytest.raises(UserError, match="learning_rte"):
        from_dict(DQNConfig, {"learning_rte": 1e-3}, where="test [dqn]")


def test_n_step_return_on_a_hand_computed_batch():
    gamma = 0.5
    rewards = jnp.array([[1.0, 2.0, 4.0], [1.0, 2.0, 4.0], [1.0, 2.0, 4.0]])
    # row 0: three steps of one episode; row 1: the episode ends at k = 1; row 2: at k = 0
    done = jnp.array([[False, False, False], [False, True, False], [True, False, True]])
    ret = n_step_return(rewards, done, gamma)
    np.testing.assert_allclose(ret.reward, [1 + 0.5 * 2 + 0.25 * 4, 1 + 0.5 * 2, 1.0])
    np.testing.assert_allclose(ret.discount, [0.125, 0.25, 0.5])
    np.testing.assert_array_equal(ret.last, [2, 1, 0])
    np.testing.assert_allclose(ret.last_reward, [4.0, 2.0, 1.0])


def test_an_n_step_target_bootstraps_from_the_last_state_and_stops_at_a_collision():
    # Two transitions of 3 steps: the first runs on, the second collides at k = 1.
    terminated = jnp.array([False, True])
    y = td_target(
        reward=jnp.array([2.0, 3.0]),
        terminated=terminated,
        next_q_target=jnp.array([[8.0, 0.0, 0.0], [100.0, 0.0, 0.0]]),
        gamma=0.5,
        discount=jnp.array([0.125, 0.25]),
        last_reward=jnp.array([4.0, 2.0]),
    )
    np.testing.assert_allclose(y, [2.0 + 0.125 * 8.0, 3.0])
    y_abs = td_target(
        reward=jnp.array([3.0]),
        terminated=jnp.array([True]),
        next_q_target=jnp.zeros((1, 3)),
        gamma=0.5,
        absorbing=True,
        discount=jnp.array([0.25]),
        last_reward=jnp.array([2.0]),
    )
    # 1 + 0.5 * 2 (the steps), then 2 for ever from k = 2: 0.25 * 2 / (1 - 0.5)
    np.testing.assert_allclose(y_abs, [3.0 + 1.0])


def test_a_one_step_batch_in_the_n_step_layout_gives_the_one_step_loss():
    online, target = _net(0), _net(1)
    batch = _batch(jax.random.key(3), 16)
    n_step = batch._replace(
        next_bins=batch.next_bins[:, None, :],
        terminated=batch.terminated[:, None],
        done=batch.terminated[:, None],
    )
    w = jax.random.normal(jax.random.key(4), (208,))
    for absorbing in (False, True):
        config = DQNConfig(hidden=(8, 8), absorbing_collisions=absorbing)
        a, _ = dqn_loss(online, target, batch, w, config)
        b, _ = dqn_loss(online, target, n_step, w, config)
        np.testing.assert_allclose(a, b, rtol=1e-6)


# ---- QR-DQN (dqn.quantiles) ----


def _quantile_net(seed, n_quantiles, hidden=(8, 8)):
    return init_q_network(
        jax.random.key(seed), n_features=208, n_actions=3, hidden=hidden, n_bins=16, quantiles=n_quantiles
    )


def test_a_quantile_networks_q_values_are_the_mean_of_each_actions_quantiles():
    q = _quantile_net(0, 5)
    bins = jax.random.randint(jax.random.key(1), (7, 13), 0, 16)
    theta = q.quantiles_from_bins(bins)
    assert theta.shape == (7, 3, 5) and q.n_actions == 3 and q.layers[-1].out_features == 15
    np.testing.assert_allclose(q.q_values_from_bins(bins), theta.mean(axis=-1), rtol=1e-6)
    np.testing.assert_allclose(
        q.q_values(features_from_bins(bins, 16)), theta.mean(axis=-1), rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(quantile_levels(4), [0.125, 0.375, 0.625, 0.875])


def _reference_quantile_loss(theta_online, theta_next, actions, reward, terminated, gamma, kappa, double_q):
    """Dabney et al. 2018, eq. 10, written out with loops over rows and atoms (NumPy, float64)."""
    b_rows, n = theta_online.shape[0], theta_online.shape[2]
    tau = (np.arange(n) + 0.5) / n
    chooser = double_q if double_q is not None else theta_next.mean(axis=2)
    losses, td = [], []
    for b in range(b_rows):
        best = int(np.argmax(chooser[b]))
        y = np.array(
            [reward[b] + (0.0 if terminated[b] else gamma * theta_next[b, best, j]) for j in range(n)]
        )
        est = theta_online[b, actions[b]]
        row = 0.0
        for i in range(n):
            for j in range(n):
                u = y[j] - est[i]
                huber = 0.5 * u * u if abs(u) <= kappa else kappa * (abs(u) - 0.5 * kappa)
                row += abs(tau[i] - (1.0 if u < 0 else 0.0)) * huber / kappa / n
        losses.append(row)
        td.append(y.mean() - est.mean())
    return np.mean(losses), np.array(td)


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n_quantiles=st.sampled_from([2, 5]),
    kappa=st.sampled_from([0.5, 10.0]),
    double=st.booleans(),
)
def test_the_quantile_loss_is_qr_dqns_quantile_huber_loss(seed, n_quantiles, kappa, double):
    cfg = DQNConfig(hidden=(8, 8), quantiles=n_quantiles, huber_delta=kappa, gamma=0.9, double_dqn=double)
    online, target = _quantile_net(seed, n_quantiles), _quantile_net(seed + 1, n_quantiles)
    batch = _batch(jax.random.key(seed), n=6)
    w = jnp.linspace(-1, 1, 208)
    loss, info = dqn_loss(online, target, batch, w, cfg)
    want_loss, want_td = _reference_quantile_loss(
        np.asarray(online.quantiles_from_bins(batch.bins), np.float64),
        np.asarray(target.quantiles_from_bins(batch.next_bins), np.float64),
        np.asarray(batch.actions),
        np.asarray(linear_reward(w, batch.next_bins, 16), np.float64),
        np.asarray(batch.terminated),
        0.9,
        kappa,
        np.asarray(online.q_values_from_bins(batch.next_bins)) if double else None,
    )
    np.testing.assert_allclose(loss, want_loss, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(info.td_error, want_td, rtol=1e-4, atol=1e-5)


def test_quantile_updates_fit_the_quantiles_of_a_spread_of_returns():
    """One state, one action, terminal transitions whose rewards are 0, 1, 2, 3 equally often: the
    learned quantiles at the levels 1/8, 3/8, 5/8, 7/8 approach 0, 1, 2, 3 (the quantile function of
    that distribution) and their mean its mean, 1.5."""
    cfg = DQNConfig(hidden=(16,), quantiles=4, huber_delta=0.01, learning_rate=3e-2, gamma=0.9)
    online = target = _quantile_net(0, 4, hidden=(16,))
    bins = jnp.zeros((64, 13), jnp.int32)
    next_bins = jnp.tile(jnp.arange(4, dtype=jnp.int32)[:, None], (16, 13))  # sensor 0's bin k ...
    w = jnp.zeros(208).at[jnp.arange(4)].set(jnp.arange(4.0))  # ... pays k; the others nothing
    batch = Batch(
        bins=bins, actions=jnp.zeros(64, jnp.int32), next_bins=next_bins, terminated=jnp.ones(64, bool)
    )
    opt_state = adam_init(online)
    step = jax.jit(lambda o, s: update_step(o, target, s, batch, w, cfg)[:2])
    for _ in range(1500):
        online, opt_state = step(online, opt_state)
    theta = online.quantiles_from_bins(bins[:1])[0, 0]
    np.testing.assert_allclose(theta, [0.0, 1.0, 2.0, 3.0], atol=0.1)
    np.testing.assert_allclose(online.q_values_from_bins(bins[:1])[0, 0], 1.5, atol=0.05)


def test_advantage_learning_needs_expected_values():
    from irldrive.config import from_dict

    with pytest.raises(UserError, match=r"advantage_learning.*quantiles"):
        from_dict(DQNConfig, {"quantiles": 8, "advantage_learning": 0.5}, where="test [dqn]")
