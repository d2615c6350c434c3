"""The final agent (`[final]`): a fresh DQN trained on the final policy's reward after the loop, with
the trainer replaced by a scripted stand-in; what it trains on, resuming, reading back, refusing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from irldrive.errors import UserError
from irldrive.experiment import load_experiment
from irldrive.irl import final_agent, loop
from irldrive.irl.core import unit_reward
from irldrive.rl.checkpoint import save_q_network
from irldrive.rl.dqn import init_train_state
from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE

D = 208
SETS = ["dqn.n_envs=4", "dqn.buffer_size=100", "dqn.learning_starts=20", "dqn.batch_size=8"]
SETS += ["dqn.chunk_steps=40", "irl.mu_episodes=2", "final.dqn.total_steps=123"]


class FakeTrainer:
    """Records each call; 'trains' by saving a fresh network where `train` would."""

    def __init__(self) -> None:
        self.calls: list[dict[str, Any]] = []

    def train(self, config, w, params, *, init=None, out_dir=None, resume=False, progress=False):  # type: ignore[no-untyped-def]
        self.calls.append({"config": config, "w": np.asarray(w), "resume": resume, "out_dir": Path(out_dir)})
        net = init_train_state(config, params).online
        save_q_network(Path(out_dir) / "q_network.npz", net, config=config, params=params)
        return type("Result", (), {"q_network": net, "seconds": 0.0})()


def _history(config: Any, out: Path, n: int = 3) -> loop.IRLHistory:
    """A finished loop of n iterations, each with its unit reward saved as the loop saves it."""
    rng = np.random.default_rng(0)
    ws = [rng.normal(size=D) for _ in range(n + 1)]
    for i in range(1, n + 1):
        loop.iteration_dir(out, i).mkdir(parents=True)
        np.save(loop.iteration_dir(out, i) / "weights.npy", unit_reward(ws[i - 1]))
    mu_e = np.zeros(D)
    mus = [np.full(D, 0.1 * (n - i)) for i in range(n + 1)]  # mu(n) = mu_E: the closest is the last
    return loop.IRLHistory(
        mu_expert=mu_e, mus=mus, mu_ses=[np.zeros(D)] * (n + 1), ws=ws, ts=[1.0] * (n + 1),
        method_state=None, seconds=[0.0] * (n + 1), collision_rates=[0.0] * (n + 1),
    )  # fmt: skip


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch) -> FakeTrainer:
    trainer = FakeTrainer()
    monkeypatch.setattr(final_agent, "train", trainer.train)
    return trainer


def test_trains_a_fresh_dqn_on_the_final_policys_reward(fake: FakeTrainer, tmp_path: Path) -> None:
    config = load_experiment(None, SETS)
    history = _history(config, tmp_path)
    final_agent.train_final_agent(config, history, tmp_path, progress=False, log=lambda s: None)
    (call,) = fake.calls
    w3 = np.load(loop.iteration_dir(tmp_path, 3) / "weights.npy")
    np.testing.assert_array_equal(call["w"], w3)
    assert call["config"] == config.final.dqn and call["config"].total_steps == 123
    assert not call["resume"] and call["out_dir"] == tmp_path / "final" / "rl"
    np.testing.assert_array_equal(np.load(tmp_path / "final" / "weights.npy"), w3)
    assert (tmp_path / "q_network.npz").read_bytes() == (
        tmp_path / "final" / "rl" / "q_network.npz"
    ).read_bytes()
    # A finished final agent is read back, not trained again.
    final_agent.train_final_agent(config, history, tmp_path, progress=False, log=lambda s: None)
    assert len(fake.calls) == 1
    ((_, p),) = final_agent.final_agent(config, history, tmp_path)
    assert p == 1.0


def test_a_killed_final_session_continues_from_its_checkpoint(fake: FakeTrainer, tmp_path: Path) -> None:
    config = load_experiment(None, SETS)
    history = _history(config, tmp_path)
    ckpt = tmp_path / "final" / "rl" / CHECKPOINT_DIR / CHECKPOINT_FILE
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"a checkpoint")
    final_agent.train_final_agent(config, history, tmp_path, progress=False, log=lambda s: None)
    assert fake.calls[0]["resume"] and ckpt.exists()


def test_a_session_killed_before_its_first_checkpoint_starts_afresh(
    fake: FakeTrainer, tmp_path: Path
) -> None:
    config = load_experiment(None, SETS)
    history = _history(config, tmp_path)
    stale = tmp_path / "final" / "rl" / "metrics.jsonl"
    stale.parent.mkdir(parents=True)
    stale.write_text("{}\n")
    final_agent.train_final_agent(config, history, tmp_path, progress=False, log=lambda s: None)
    assert not fake.calls[0]["resume"] and not stale.exists()


def test_closest_trains_on_the_chosen_iterations_reward(fake: FakeTrainer, tmp_path: Path) -> None:
    config = load_experiment(None, [*SETS, "irl.final_policy=closest"])
    history = _history(config, tmp_path)
    history.mus[2] = history.mu_expert.copy()  # now iteration 2 is the closest
    history.mus[3] = np.full(D, 0.5)
    final_agent.train_final_agent(config, history, tmp_path, progress=False, log=lambda s: None)
    np.testing.assert_array_equal(
        fake.calls[0]["w"], np.load(loop.iteration_dir(tmp_path, 2) / "weights.npy")
    )


def test_the_agent_is_the_loops_policy_without_retraining_and_missing_until_trained(tmp_path: Path) -> None:
    config = load_experiment(None, SETS)
    history = _history(config, tmp_path)
    with pytest.raises(UserError, match="not trained yet"):
        final_agent.final_agent(config, history, tmp_path)
    plain = load_experiment(None, [*SETS, "final.retrain=false"])
    net = init_train_state(plain.dqn, plain.sim).online
    save_q_network(
        loop.iteration_dir(tmp_path, 3) / "rl" / "q_network.npz", net, config=plain.dqn, params=plain.sim
    )
    ((_, p),) = final_agent.final_agent(plain, history, tmp_path)
    assert p == 1.0


def test_no_warm_up_process_without_a_compilation_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    from irldrive import warm_up

    monkeypatch.setenv("IRLDRIVE_JAX_CACHE", "off")
    assert warm_up.start_warm_up(load_experiment(None, SETS)) is None
    warm_up.stop(None)  # nothing to stop
