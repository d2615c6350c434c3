"""The outer loop's control flow with the RL step and the rollouts replaced by scripted stand-ins:
termination on epsilon, the iteration limit, warm starts, resume after a kill, the final choice."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from irldrive.errors import UserError
from irldrive.experiment import load_experiment
from irldrive.irl import loop
from irldrive.irl.updates import projection_update

D = 208
MU_E = np.zeros(D)
MU_E[:4] = [0.4, 0.3, 0.2, 0.1]


class FakeRL:
    """Each 'trained' policy has a scripted mu: mu(i) = f mu_E + (1 - f) e_(10+i) / 2 with f = i/4, so
    the mus are not collinear and mu(4) = mu_E."""

    def __init__(self, kill_at: int | None = None) -> None:
        self.calls: list[dict[str, Any]] = []
        self.kill_at = kill_at

    def train(self, config, w, params, *, init=None, out_dir=None, resume=False, progress=False):  # type: ignore[no-untyped-def]
        i = len(self.calls) + 1
        if self.kill_at == i:
            raise KeyboardInterrupt
        self.calls.append({"w": np.asarray(w), "init": init, "resume": resume})
        net = loop.init_train_state(config, params).online
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        loop.save_q_network(Path(out_dir) / "q_network.npz", net, config=config, params=params)
        (Path(out_dir) / "learner.txt").write_text(f"learner-{i}")
        return _Result(state=f"learner-{i}", q_network=i)

    def load_learner(self, out, i, dqn, config):  # type: ignore[no-untyped-def]
        return (loop.iteration_dir(out, i) / "rl" / "learner.txt").read_text()

    def estimate_mu(self, q, config, iteration):  # type: ignore[no-untyped-def]
        frac = min(1.0, iteration / 4) if isinstance(q, int) else 0.0
        mu = frac * MU_E + (1 - frac) * np.eye(D)[10 + (q if isinstance(q, int) else 0)] * 0.5
        return mu, np.zeros(D), 0.0


@dataclasses.dataclass
class _Result:
    state: Any
    q_network: Any


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch) -> FakeRL:
    rl = FakeRL()
    monkeypatch.setattr(loop, "train", rl.train)
    monkeypatch.setattr(loop, "estimate_mu", rl.estimate_mu)
    monkeypatch.setattr(loop, "load_learner", rl.load_learner)
    return rl


def _config(**irl: Any):  # type: ignore[no-untyped-def]
    sets = [f"irl.{k}={json.dumps(v)}" for k, v in irl.items()] + ["dqn.n_envs=4", "dqn.buffer_size=100"]
    sets += ["dqn.learning_starts=20", "dqn.batch_size=8", "dqn.chunk_steps=40", "irl.mu_episodes=2"]
    return load_experiment(None, [*sets, "final.retrain=false"])  # the loop alone (test_final_agent)


def test_runs_the_iteration_limit_with_projection_updates(fake: FakeRL, tmp_path: Path) -> None:
    h = loop.run_irl(_config(iterations=3, epsilon=0.0), MU_E, tmp_path, progress=False, log=lambda s: None)
    assert h.done == 3 and len(fake.calls) == 3
    # w(1) = mu_E - mu(0), and the RL step trains on its unit direction.
    np.testing.assert_allclose(h.ws[0], MU_E - h.mus[0])
    np.testing.assert_allclose(fake.calls[0]["w"], h.ws[0] / np.linalg.norm(h.ws[0]), rtol=1e-5)
    # Later updates are the projection's, and t is non-increasing.
    expected = projection_update(mu_expert=MU_E, mus=h.mus[:2], mu_bar=h.mus[0])
    np.testing.assert_allclose(h.ws[1], expected.w)
    assert all(a >= b - 1e-12 for a, b in zip(h.ts, h.ts[1:], strict=False))
    # Warm starts: step 1 from scratch, step i from step i-1's learner.
    assert fake.calls[0]["init"] is None and fake.calls[1]["init"] == "learner-1"
    for i in range(1, 4):
        assert (tmp_path / "iterations" / f"{i:02d}" / "weights.npy").exists()
    records = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in records] == [0, 1, 2, 3]
    assert (tmp_path / "q_network.npz").exists()


def test_terminates_once_t_is_within_epsilon(fake: FakeRL, tmp_path: Path) -> None:
    # mu(4) = mu_E exactly, so t drops to 0 after iteration 4 of at most 10.
    h = loop.run_irl(_config(iterations=10, epsilon=1e-9), MU_E, tmp_path, progress=False, log=lambda s: None)
    assert h.done == 4 and h.ts[-1] <= 1e-9 and len(fake.calls) == 4


def test_resume_after_a_kill_continues_where_it_stopped(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    killed = FakeRL(kill_at=3)
    monkeypatch.setattr(loop, "train", killed.train)
    monkeypatch.setattr(loop, "estimate_mu", killed.estimate_mu)
    monkeypatch.setattr(loop, "load_learner", killed.load_learner)
    config = _config(iterations=4, epsilon=0.0)
    with pytest.raises(KeyboardInterrupt):
        loop.run_irl(config, MU_E, tmp_path, progress=False, log=lambda s: None)
    assert loop.IRLHistory.load(tmp_path / loop.STATE_FILE).done == 2
    with pytest.raises(UserError, match="--resume"):
        loop.run_irl(config, MU_E, tmp_path, progress=False, log=lambda s: None)
    fresh = FakeRL()
    fresh.calls = [{}, {}]  # the scripted mu sequence continues at iteration 3
    monkeypatch.setattr(loop, "train", fresh.train)
    h = loop.run_irl(config, MU_E, tmp_path, resume=True, progress=False, log=lambda s: None)
    assert h.done == 4 and len(fresh.calls) == 4
    reference = FakeRL()
    monkeypatch.setattr(loop, "train", reference.train)
    h_ref = loop.run_irl(config, MU_E, tmp_path / "ref", progress=False, log=lambda s: None)
    np.testing.assert_allclose(np.stack(h.ws), np.stack(h_ref.ws))
    # A resumed run's warm start comes from the checkpoint of the previous iteration's learner.
    assert fresh.calls[2]["init"] == "learner-2" and fresh.calls[3]["init"] == "learner-3"


def test_resume_refuses_other_demonstrations(fake: FakeRL, tmp_path: Path) -> None:
    config = _config(iterations=1, epsilon=0.0)
    loop.run_irl(config, MU_E, tmp_path, progress=False, log=lambda s: None)
    with pytest.raises(UserError, match="other demonstrations"):
        loop.run_irl(config, MU_E + 0.01, tmp_path, resume=True, progress=False, log=lambda s: None)


@pytest.mark.parametrize(("rule", "expected"), [("last", {3: 1.0}), ("closest", {3: 1.0})])
def test_final_choice(fake: FakeRL, tmp_path: Path, rule: str, expected: dict[int, float]) -> None:
    config = _config(iterations=3, epsilon=0.0, final_policy=rule)
    h = loop.run_irl(config, MU_E, tmp_path, progress=False, log=lambda s: None)
    assert loop.final_choice(config, h) == expected


def test_mixture_choice_is_a_distribution_over_trained_policies(fake: FakeRL, tmp_path: Path) -> None:
    config = _config(iterations=2, epsilon=0.0, final_policy="mixture")
    h = loop.run_irl(config, MU_E, tmp_path, progress=False, log=lambda s: None)
    choice = loop.final_choice(config, h)
    assert set(choice) <= {1, 2} and sum(choice.values()) == pytest.approx(1.0)


@pytest.mark.parametrize("method", ["max_margin", "mwal"])
def test_other_methods_run_in_the_same_loop(fake: FakeRL, tmp_path: Path, method: str) -> None:
    config = _config(iterations=3, epsilon=0.0, method=method)
    h = loop.run_irl(config, MU_E, tmp_path, progress=False, log=lambda s: None)
    assert h.done == 3 and len(fake.calls) == 3
    assert all(np.isfinite(w).all() and np.linalg.norm(w) > 0 for w in h.ws)
    if method == "mwal":
        assert loop.final_choice(config, h) == pytest.approx({1: 1 / 3, 2: 1 / 3, 3: 1 / 3})
    else:
        assert all(a >= b - 1e-9 for a, b in zip(h.ts, h.ts[1:], strict=False))  # the hull only grows
