"""`irldrive train` and `irldrive play` from the command line (in process, small budgets)."""

import json

import jax
import numpy as np
import pytest

from irldrive.cli import main
from irldrive.rl.monitor import read_metrics
from irldrive.sim.params import SimParams
from tests.small_configs import TINY_DQN_SETTINGS


def _train(*args):
    argv = ["train", *args]
    for s in TINY_DQN_SETTINGS:  # test_rl_train's small DQN: its compiled chunk
        argv += ["--set", s]
    return main(argv)


def test_train_writes_the_run_and_resume_of_a_finished_run_changes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert _train("--reward", "handmade", "--steps", "800", "--out", str(out), "--eval-episodes", "20") == 0
    printed = capsys.readouterr().out
    assert "greedy policy:" in printed and "episodes without a collision" in printed
    for name in ("config.toml", "weights.npy", "metrics.jsonl", "q_network.npz", "evaluation.json"):
        assert (out / name).exists(), name
    assert (out / "checkpoints" / "latest.npz").exists()
    assert (out / "figures" / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    records = read_metrics(out / "metrics.jsonl")
    assert [r["env_steps"] for r in records] == [400, 800]
    assert set(records[0]) >= {
        "episode_return",
        "episode_length",
        "collisions",
        "loss",
        "epsilon",
        "steps_per_second",
    }
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["episodes"] == 20 and 0.0 <= evaluation["collision_rate"] <= 1.0
    assert sum(evaluation["collision_kinds"].values()) == evaluation["collisions"]
    assert 0.0 <= evaluation["lane_keeping"]["share_within"] <= 1.0 and evaluation["rms_lateral_jerk"] >= 0.0
    kinds, sight = evaluation["collision_kinds"], evaluation["collision_sight"]
    # a collision touching a wall and a car counts as a wall in the kinds, as a car in the sight
    assert kinds["car_ahead"] + kinds["car_beside"] + kinds["car_unseen"] <= sight["car_collisions"]
    assert sight["car_collisions"] <= evaluation["collisions"]
    assert 0 <= sight["lost_from_view"] <= sight["car_collisions"]
    for where in ("ahead", "beside"):  # the struck cars' speeds, of the simulator's range
        speed = sight[f"median_speed_struck_{where}"]
        assert speed is None or SimParams().car_speed_min - 0.01 <= speed <= SimParams().car_speed_max + 0.01

    with np.load(out / "q_network.npz") as f:
        before = f["leaf_0000"].copy()
    assert main(["train", "--resume", "--out", str(out), "--eval-episodes", "20"]) == 0
    assert len(read_metrics(out / "metrics.jsonl")) == 2
    with np.load(out / "q_network.npz") as f:
        np.testing.assert_array_equal(f["leaf_0000"], before)


@pytest.mark.parametrize(
    "weights, message",
    [(np.zeros(207, np.float32), "expected 208 weights"), (np.full(208, np.nan, np.float32), "NaN")],
)
def test_bad_weights_file_is_a_one_line_error(tmp_path, capsys, weights, message):
    path = tmp_path / "w.npy"
    np.save(path, weights)
    assert _train("--weights", str(path), "--out", str(tmp_path / "run")) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("irldrive: error:") and message in err and len(err.splitlines()) == 1


def test_flag_errors_are_one_line(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "r")]) == 2
    assert "--reward handmade" in capsys.readouterr().err
    assert _train("--reward", "handmade", "--out", str(tmp_path / "r"), "--set", "dqn.gama=0.9") == 2
    assert "unknown key 'gama'" in capsys.readouterr().err
    bad_metric = ("--set", "dqn.validation_metric=crashes")
    assert _train("--reward", "handmade", "--out", str(tmp_path / "r"), *bad_metric) == 2
    err = capsys.readouterr().err.strip()
    assert "validation_metric" in err and "'collisions'" in err and len(err.splitlines()) == 1
    assert main(["train", "--resume", "--out", str(tmp_path / "nothing")]) == 2
    assert "holds no run" in capsys.readouterr().err
    assert main(["play", str(tmp_path / "nothing")]) == 2
    assert "not a trained run" in capsys.readouterr().err


def test_play_session_drives_greedily_headless(tmp_path):
    """PlaySession ticks under SDL's dummy driver: the greedy policy steps and the frame is drawn."""
    from irldrive.commands.play import PlaySession
    from irldrive.eval.rollouts import load_run_network
    from irldrive.render.viewer import Viewer
    from irldrive.rl.checkpoint import save_q_network
    from irldrive.rl.config import DQNConfig
    from irldrive.rl.network import init_q_network
    from irldrive.sim.params import SimParams

    params = SimParams()
    q = init_q_network(jax.random.key(0), n_features=208, n_actions=3, hidden=(32, 32), n_bins=16)
    save_q_network(tmp_path / "q_network.npz", q, config=DQNConfig(hidden=(32, 32)), params=params)
    q2, params2 = load_run_network(tmp_path)
    viewer = Viewer(params2, mode="rgb_array")
    try:
        session = PlaySession(viewer, q2, params2, seed=0)
        for _ in range(5):
            assert session.tick()
        assert int(session.state.t) > 0  # it drove (a random network may crash early)
        assert session.last_action in (0, 1, 2)
    finally:
        viewer.close()


def test_train_on_a_shipped_preset_and_refuse_sections_it_does_not_read(tmp_path, capsys):
    from irldrive.config import read_toml, shipped_config

    out = tmp_path / "final_preset"
    preset = shipped_config("dqn/final_agent")
    assert _train("--reward", "handmade", "--config", str(preset), "--steps", "800", "--out", str(out),
                  "--eval-episodes", "0") == 0  # fmt: skip
    stored = read_toml(out / "config.toml")["dqn"]
    assert stored["learning_rate"] == 1e-3 and stored["total_steps"] == 800  # the --set fields on top
    assert stored["hidden"] == [32, 32] and not (out / "evaluation.json").exists()
    capsys.readouterr()
    # An experiment's config is not a training config: its [irl] would be ignored, so it is refused.
    code = _train(
        "--reward", "handmade", "--config", str(shipped_config("paper")), "--out", str(tmp_path / "p")
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "[demos] is not read by irldrive train" in err
    assert not (tmp_path / "p").exists()
