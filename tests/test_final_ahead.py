"""The final agent trained ahead in a second process (`irldrive.irl.final_ahead`): the same network as
trained after the loop, and only where it cannot change a result."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from irldrive.experiment import load_experiment
from irldrive.irl import final_agent, final_ahead, loop
from irldrive.irl.core import unit_reward

D = 208
TINY_DQN = {"n_envs": 4, "buffer_size": 100, "learning_starts": 20, "batch_size": 8, "chunk_steps": 40}
SETS = [*(f"dqn.{k}={v}" for k, v in TINY_DQN.items()), *(f"final.dqn.{k}={v}" for k, v in TINY_DQN.items())]
SETS += ["irl.iterations=2", "final.dqn.total_steps=160", "final.dqn.validation_episodes=3"]


def _finished_loop(out: Path) -> loop.IRLHistory:
    """A loop of 2 iterations with its unit rewards saved, as the loop saves them."""
    rng = np.random.default_rng(1)
    ws = [rng.normal(size=D) for _ in range(3)]
    for i in (1, 2):
        loop.iteration_dir(out, i).mkdir(parents=True)
        np.save(loop.iteration_dir(out, i) / "weights.npy", unit_reward(ws[i - 1]))
    return loop.IRLHistory(
        mu_expert=np.zeros(D), mus=[np.full(D, 0.1)] * 3, mu_ses=[np.zeros(D)] * 3, ws=ws, ts=[1.0] * 3,
        method_state=None, seconds=[0.0] * 3, collision_rates=[0.0] * 3,
    )  # fmt: skip


def test_the_final_agent_trained_ahead_is_the_one_trained_after_the_loop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(final_ahead, "spare_cores", lambda threads: True)  # whatever this machine has
    config = load_experiment(None, SETS)
    here, ahead_dir = tmp_path / "here", tmp_path / "ahead"
    history = _finished_loop(here)
    shutil.copytree(here, ahead_dir)
    final_agent.train_final_agent(config, history, here, progress=False, log=lambda s: None)

    started: list[bool] = []
    ahead = final_ahead.FinalAgentAhead(config, ahead_dir, on_start=lambda: started.append(True))
    ahead.on_rl_step(1)  # not the last RL step: nothing starts
    assert not ahead.started and not started
    ahead.on_rl_step(2)
    assert ahead.started and started == [True]
    lines: list[str] = []
    try:
        ahead.finish(history, progress=False, log=lines.append)
    finally:
        ahead.stop()
    assert not any("exit code" in line for line in lines), lines  # the second process did it
    for name in ("q_network.npz", "final/rl/q_network.npz", "final/weights.npy"):
        assert (ahead_dir / name).read_bytes() == (here / name).read_bytes(), name
    records = [(ahead_dir if k else here) / "final" / "rl" / "metrics.jsonl" for k in (0, 1)]
    assert [r.read_text().count("\n") for r in records] == [4, 4]


def test_a_loop_that_ends_before_its_last_step_gets_its_final_agent_here(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The process starts one RL step early and waits; a loop that stops there (t <= epsilon) never
    # starts its session, so `finish` ends the waiting process and trains the agent in this one.
    monkeypatch.setattr(final_ahead, "spare_cores", lambda threads: True)
    calls: list[Path] = []
    monkeypatch.setattr(
        final_ahead, "train_final_agent", lambda config, history, out, **kw: calls.append(out)
    )
    config = load_experiment(None, SETS)
    ahead = final_ahead.FinalAgentAhead(config, tmp_path)
    ahead.on_rl_step(1)
    assert not ahead.started
    ahead.finish(_finished_loop(tmp_path), progress=False, log=lambda s: None)
    assert calls == [tmp_path] and not ahead.started
    assert not (tmp_path / "final").exists()  # the waiting process wrote nothing


@pytest.mark.parametrize(
    ("setting", "enabled"),
    [("", True), ("irl.method=max_margin", True), ("irl.final_policy=closest", False),
     ("final.retrain=false", False)],
)  # fmt: skip
def test_it_runs_only_where_the_final_reward_is_known_before_the_last_step(
    setting: str, enabled: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    # max-margin trains on its last w as projection does; `closest` chooses after the loop
    monkeypatch.setattr(final_ahead, "spare_cores", lambda threads: True)
    config = load_experiment(None, [*SETS, *([setting] if setting else [])])
    assert final_ahead.FinalAgentAhead(config, Path("unused")).enabled == enabled


def test_irldrive_helpers_off_or_no_spare_core_keeps_everything_in_one_process(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from irldrive import warm_up

    config = load_experiment(None, SETS)
    monkeypatch.setattr(final_ahead, "spare_cores", lambda threads: False)
    assert not final_ahead.FinalAgentAhead(config, Path("unused")).enabled
    monkeypatch.setattr(final_ahead, "spare_cores", lambda threads: True)
    monkeypatch.setenv("IRLDRIVE_HELPERS", "off")
    assert not final_ahead.FinalAgentAhead(config, Path("unused")).enabled
    assert warm_up.start_warm_up(config) is None
