"""The paper's pipeline end to end on tiny settings, and bad input refused before any training."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from irldrive.cli import main
from irldrive.cpu_threads import xla_threads
from irldrive.data.trajectories import Trajectories
from irldrive.experiment import ExperimentConfig, load_experiment
from irldrive.platform_record import read_platforms

ROOT = Path(__file__).resolve().parents[1]


def test_paper_config_spells_out_the_defaults() -> None:
    assert load_experiment(ROOT / "configs" / "paper.toml") == ExperimentConfig()


def test_typed_sensors_config_is_the_paper_config_with_rays_that_see_cars_or_walls() -> None:
    import dataclasses

    typed = load_experiment(ROOT / "configs" / "typed_sensors.toml")
    paper = ExperimentConfig()
    assert typed.sim.n_features == 416
    assert typed.sim.sensor_angles_deg == paper.sim.sensor_angles_deg * 2
    assert typed.sim.sensor_targets == ("cars",) * 13 + ("walls",) * 13
    plain_sim = dataclasses.replace(
        typed.sim, n_sensors=13, sensor_angles_deg=paper.sim.sensor_angles_deg, sensor_targets=()
    )
    assert dataclasses.replace(typed, name=paper.name, sim=plain_sim) == paper


def test_overriding_one_field_keeps_the_experiments_other_defaults(tmp_path: Path) -> None:
    # The experiment's [dqn] differs from DQNConfig's defaults (4 updates, 5-step targets): setting
    # one field, from --set or from a partial [dqn] table, must not reset the others to DQNConfig's.
    default = ExperimentConfig().dqn
    from_set = load_experiment(None, ["dqn.learning_rate=0.001"]).dqn
    partial = tmp_path / "partial.toml"
    partial.write_text("[dqn]\nlearning_rate = 0.001\n")
    from_file = load_experiment(partial).dqn
    for config in (from_set, from_file):
        assert config.learning_rate == 0.001
        assert (config.gradient_steps, config.n_step) == (default.gradient_steps, default.n_step) == (4, 5)


def test_reproduce_quick_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "quick"
    assert main(["reproduce", "--quick", "--out", str(out), "--no-progress"]) == 0
    for name in ("config.toml", "demos.npz", "irl_state.npz", "metrics.jsonl", "evaluation.json", "report.md",
                 "table1.md", "table1.csv", "q_network.npz"):  # fmt: skip
        assert (out / name).exists(), name
    for fig in ("weights", "scenarios", "margin", "learning_curves"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000
    for i in (1, 2):
        w = np.load(out / "iterations" / f"{i:02d}" / "weights.npy")
        assert w.shape == (208,) and np.linalg.norm(w) == pytest.approx(1.0, rel=1e-5)
    ev = json.loads((out / "evaluation.json").read_text())
    for key in ("collision_rate", "max_table1_gap", "lane_keeping", "rms_lateral_jerk"):
        assert set(ev[key]) == {"agent", "expert"}
    assert ev["expert"]["collision_rate"] == 0.0
    sight = ev["agent"]["collision_sight"]
    assert (
        set(sight) == {"car_collisions", "lost_from_view"}
        and sight["lost_from_view"] <= sight["car_collisions"]
    )
    speeds = ev["agent"]["struck_car_speed"]  # medians of the cars struck (None where none was)
    assert set(speeds) == {"ahead", "beside"} and ev["expert"]["struck_car_speed"] == {
        "ahead": None,
        "beside": None,
    }
    assert all(v is None or 8.0 - 0.01 <= v <= 12.0 + 0.01 for v in speeds.values())
    assert (speeds["ahead"] is None and speeds["beside"] is None) == (sight["car_collisions"] == 0)
    if sight["car_collisions"]:  # the report says how fast the cars struck drove
        assert "The cars struck " in (out / "report.md").read_text()
    assert np.asarray(ev["table1_gaps"]).shape == (8, 7)
    report = (out / "report.md").read_text()
    assert "Table 1" in report and "figures/scenarios.png" in report
    # where it computed: one line per start or resume, and the report's sentence
    (platform,) = read_platforms(out)
    assert platform["command"] == "reproduce" and platform["xla_threads"] == xla_threads()
    assert f"Computed on {platform['processor']} " in report
    # it names the final agent's settings where they differ from irldrive train's (--quick: the IRL step's)
    assert "`irldrive train`'s DQN with " in report and "gradient_steps = 4" in report
    # The final agent: a DQN trained on the final weights, evaluated with the loop's policy beside it.
    final = out / "final"
    np.testing.assert_array_equal(
        np.load(final / "weights.npy"), np.load(out / "iterations" / "02" / "weights.npy")
    )
    assert (out / "q_network.npz").read_bytes() == (final / "rl" / "q_network.npz").read_bytes()
    assert ev["final_policy"]["retrained"] and ev["final_policy"]["retrain_env_steps"] == 1600
    assert set(ev["loop_agent"]) >= {"collision_rate", "max_table1_gap", "lane_keeping"}
    # Each policy's value by the agent's own reward w(2), from the same mu as the gaps.
    w2 = np.load(out / "iterations" / "02" / "weights.npy").astype(np.float64)
    assert ev["own_reward_iteration"] == 2
    assert ev["agent"]["value_under_own_reward"] == pytest.approx(w2 @ np.asarray(ev["mu_agent"]))
    assert ev["expert"]["value_under_own_reward"] == pytest.approx(w2 @ np.asarray(ev["mu_expert"]))
    assert set(ev["value_under_own_reward"]) == {"agent", "expert"}
    assert "value_under_own_reward" in ev["loop_agent"] and "value by the agent's own reward" in report
    assert ev["agent"]["value_gap_to_expert_stderr"] > 0 and "value_gap_to_expert_stderr" not in ev["expert"]
    assert "the loop's policy" in report and "figures/final_learning_curve.png" in report
    assert (out / "figures" / "final_learning_curve.png").stat().st_size > 10_000
    # The wall time, per stage, ends the output (the final agent after the loop, or beside it in a
    # second process where there is a core to spare: irldrive.irl.final_ahead).
    time_line = capsys.readouterr().out.strip().splitlines()[-2]
    one_process = r"final agent \d+ s, evaluation \d+ s, report \d+ s\)"
    beside = (
        r"expert and loop evaluation \d+ s, waiting for the final agent \d+ s, agent evaluation \d+ s, "
        r"report \d+ s\); the final agent trained \d+ s beside them"
    )
    assert re.fullmatch(
        rf"time: \d+m\d\ds \(demonstrations \d+ s, IRL \d+ s, ({one_process}|{beside})", time_line
    ), time_line
    # Running it again continues the finished run: no new training, same numbers.
    assert main(["reproduce", "--quick", "--out", str(out), "--no-progress"]) == 0
    assert json.loads((out / "evaluation.json").read_text())["agent"] == ev["agent"]
    assert read_platforms(out) == [platform, platform]
    # A different configuration is refused rather than mixed into the run.
    assert main(["reproduce", "--quick", "--out", str(out), "--set", "irl.iterations=3"]) == 2
    assert "differs" in capsys.readouterr().err
    # More held-out scenarios on request (the first 16 are the same roads), and a bad count is one line.
    assert main(["evaluate", str(out), "--episodes", "40"]) == 0
    assert json.loads((out / "evaluation.json").read_text())["episodes"] == 40
    assert [line["command"] for line in read_platforms(out)] == ["reproduce", "reproduce", "evaluate"]
    table = capsys.readouterr().out
    assert "40 held-out scenarios" in table and "cars struck ahead / beside" in table
    assert main(["evaluate", str(out), "--episodes", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--episodes" in err


@pytest.mark.parametrize("setting", ["irl.final_policy=mixture", "irl.method=mwal"])
def test_retraining_a_mixture_is_refused_in_one_line(
    setting: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["reproduce", "--set", setting, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "final.retrain" in err
    assert not (tmp_path / "r" / "demos.npz").exists()
    # ... and runs with the loop's own final policy as the agent
    config = load_experiment(None, [setting, "final.retrain=false"])
    assert not config.final.retrain


def test_a_config_typo_is_one_line_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[irl]\niteratons = 3\n")
    assert main(["reproduce", "--config", str(cfg), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "iteratons" in err and str(cfg) in err
    assert not (tmp_path / "r" / "demos.npz").exists()


def test_irl_refuses_missing_or_mismatched_demonstrations(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["irl", "--demos", str(tmp_path / "none.npz"), "--out", str(tmp_path / "a")]) == 2
    assert "no such demonstrations file" in capsys.readouterr().err
    demos = tmp_path / "demos.npz"
    assert main(["demos", "--episodes", "2", "--seed", "0", "--out", str(demos)]) == 0
    assert Trajectories.load(demos).n_episodes == 2
    capsys.readouterr()
    code = main(["irl", "--demos", str(demos), "--out", str(tmp_path / "b"), "--set", "sim.max_cars=1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "max_cars" in err and err.count("\n") == 0
    assert not (tmp_path / "b" / "irl_state.npz").exists()
