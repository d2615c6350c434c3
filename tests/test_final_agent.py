"""The final agent (`[final]`): an `irldrive train` run in <run>/final/ on the final policy's reward,
the same network as the command trains; which reward, reading back, refusing another config."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irldrive.cli import main
from irldrive.config import table_overrides, to_dict, write_toml
from irldrive.errors import UserError
from irldrive.experiment import load_experiment
from irldrive.irl import final_agent, loop
from irldrive.irl.core import unit_reward
from irldrive.rewards import LinearReward
from irldrive.rl.checkpoint import save_q_network
from irldrive.rl.dqn import init_train_state
from irldrive.runfiles import final_dir, irl_dir
from tests.small_configs import TINY_DQN

D = 208
_TINY = to_dict(TINY_DQN)
SETS = table_overrides(
    {"final": {"dqn": _TINY}, "dqn": {k: v for k, v in _TINY.items() if k != "total_steps"}}
)


def _history(out: Path, n: int = 3) -> loop.IRLHistory:
    """A finished loop of n iterations in out/irl/, each with its unit reward saved as the loop saves it."""
    rng = np.random.default_rng(0)
    ws = [rng.normal(size=D) for _ in range(n + 1)]
    for i in range(1, n + 1):
        loop.iteration_dir(irl_dir(out), i).mkdir(parents=True)
        np.save(final_agent.final_weights_file(out, i), unit_reward(ws[i - 1]))
    mu_e = np.zeros(D)
    mus = [np.full(D, 0.1 * (n - i)) for i in range(n + 1)]  # mu(n) = mu_E: the closest is the last
    return loop.IRLHistory(
        mu_expert=mu_e, mus=mus, mu_ses=[np.zeros(D)] * (n + 1), ws=ws, ts=[1.0] * (n + 1),
        method_state=None, seconds=[0.0] * (n + 1), collision_rates=[0.0] * (n + 1),
    )  # fmt: skip


def _quiet(_: str) -> None:
    pass


def test_the_final_agent_is_the_irldrive_train_run_on_the_final_weights(tmp_path: Path) -> None:
    config = load_experiment(None, SETS)
    run = tmp_path / "run"
    history = _history(run)
    final_agent.train_final_agent(config, history, run, progress=False, log=_quiet)
    folder = final_dir(run)
    np.testing.assert_array_equal(
        np.load(folder / "weights.npy"), np.load(final_agent.final_weights_file(run, 3))
    )
    assert (run / "q_network.npz").read_bytes() == (folder / "q_network.npz").read_bytes()
    # The command on the same weights and DQN trains the same network, bit for bit.
    preset = tmp_path / "final.toml"
    write_toml(preset, {"dqn": to_dict(config.final.dqn)})
    weights = final_agent.final_weights_file(run, 3)
    by_hand = tmp_path / "by_hand"
    argv = ["train", "--weights", str(weights), "--config", str(preset), "--out", str(by_hand)]
    assert main([*argv, "--eval-episodes", "0"]) == 0
    assert (by_hand / "q_network.npz").read_bytes() == (folder / "q_network.npz").read_bytes()
    assert (by_hand / "metrics.jsonl").read_text().count("\n") == (
        folder / "metrics.jsonl"
    ).read_text().count("\n")
    # A finished final agent is read back: nothing trains again.
    metrics = (folder / "metrics.jsonl").read_bytes()
    final_agent.train_final_agent(config, history, run, progress=False, log=_quiet)
    assert (folder / "metrics.jsonl").read_bytes() == metrics
    ((_, p),) = final_agent.final_agent(config, history, run)
    assert p == 1.0
    # A final/ folder of another DQN is refused, not silently reused.
    other = load_experiment(None, [*SETS, "final.dqn.learning_rate=0.002"])
    with pytest.raises(UserError, match="another config"):
        final_agent.train_final_agent(other, history, run, progress=False, log=_quiet)


@pytest.mark.parametrize(("rule", "expected"), [("last", 3), ("closest", 2)])
def test_the_final_agent_trains_on_the_final_policys_iteration(
    tmp_path: Path, rule: str, expected: int
) -> None:
    config = load_experiment(None, [*SETS, f"irl.final_policy={rule}"])
    history = _history(tmp_path)
    history.mus[2] = history.mu_expert.copy()  # iteration 2 is the closest, 3 the last
    history.mus[3] = np.full(D, 0.5)
    assert final_agent.final_iteration(config, history) == expected
    i, reward = final_agent.own_reward(config, history, tmp_path) or (0, None)
    assert i == expected and isinstance(reward, LinearReward)
    np.testing.assert_array_equal(reward.weights, np.load(final_agent.final_weights_file(tmp_path, expected)))


def test_the_agent_is_the_loops_policy_without_retraining_and_missing_until_trained(tmp_path: Path) -> None:
    config = load_experiment(None, SETS)
    history = _history(tmp_path)
    with pytest.raises(UserError, match="not trained yet"):
        final_agent.final_agent(config, history, tmp_path)
    plain = load_experiment(None, [*SETS, "final.retrain=false"])
    net = init_train_state(plain.dqn, plain.sim).online
    path = loop.iteration_dir(irl_dir(tmp_path), 3) / "rl" / "q_network.npz"
    save_q_network(path, net, config=plain.dqn, params=plain.sim)
    ((_, p),) = final_agent.final_agent(plain, history, tmp_path)
    assert p == 1.0
