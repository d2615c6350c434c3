"""The paper's pipeline end to end on tiny settings (every stage a run in its own folder), the shipped
configs, and bad input refused before any work."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from irldrive.cli import main
from irldrive.commands.reproduce import quick_overrides
from irldrive.config import SHIPPED_CONFIGS, preset, read_toml, shipped_config
from irldrive.cpu_threads import xla_threads
from irldrive.data.trajectories import Trajectories
from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig, load_experiment
from irldrive.groundtruth.settings import BenchmarkConfig, load_config
from irldrive.platform_record import read_platforms
from irldrive.rl.config import DQNConfig
from irldrive.stages import FinalAgentBeside, run_experiment

ROOT = Path(__file__).resolve().parents[1]
PRESETS = ("dqn/train", "dqn/irl_step", "dqn/final_agent", "dqn/expert")


def test_paper_config_spells_out_the_defaults() -> None:
    assert load_experiment(ROOT / "configs" / "paper.toml") == ExperimentConfig()
    assert (ROOT / "configs" / "paper.toml").read_bytes() == shipped_config("paper").read_bytes()


def test_typed_sensors_config_is_the_paper_config_with_rays_that_see_cars_or_walls() -> None:
    typed = load_experiment(shipped_config("typed_sensors"))
    paper = ExperimentConfig()
    assert typed.sim.n_features == 416
    assert typed.sim.sensor_angles_deg == paper.sim.sensor_angles_deg * 2
    assert typed.sim.sensor_targets == ("cars",) * 13 + ("walls",) * 13
    plain_sim = dataclasses.replace(
        typed.sim, n_sensors=13, sensor_angles_deg=paper.sim.sensor_angles_deg, sensor_targets=()
    )
    assert dataclasses.replace(typed, name=paper.name, sim=plain_sim) == paper


@pytest.mark.parametrize("name", PRESETS)
def test_every_dqn_preset_loads_and_spells_out_every_field(name: str) -> None:
    table = read_toml(shipped_config(name))["dqn"]
    fields = [f.name for f in dataclasses.fields(DQNConfig)]
    # The IRL step's session length is irl.rl_iterations, so its preset has no total_steps.
    expected = [f for f in fields if f != "total_steps"] if name == "dqn/irl_step" else fields
    assert list(table) == expected  # every field, in DQNConfig's order: nothing left to a Python default
    config = preset(DQNConfig, name, "dqn")
    assert all(getattr(config, k) == (tuple(v) if isinstance(v, list) else v) for k, v in table.items())


def test_the_presets_are_the_defaults_of_each_entry_point() -> None:
    assert preset(DQNConfig, "dqn/train", "dqn") == DQNConfig()  # irldrive train's, and the Python API's
    experiment = ExperimentConfig()
    irl_step = preset(DQNConfig, "dqn/irl_step", "dqn")
    assert experiment.dqn == irl_step
    assert experiment.final.dqn == preset(DQNConfig, "dqn/final_agent", "dqn")
    assert BenchmarkConfig().expert == preset(DQNConfig, "dqn/expert", "dqn")
    assert (irl_step.gradient_steps, irl_step.target_update_interval, irl_step.tau) == (4, 250, 1.0)
    assert experiment.final.dqn.learning_rate == 2 * DQNConfig().learning_rate


def test_the_shipped_configs_are_package_data() -> None:
    # What setuptools puts into the wheel: every shipped config must match a package-data pattern.
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["irldrive"]
    package = SHIPPED_CONFIGS.parent
    shipped = sorted(SHIPPED_CONFIGS.rglob("*.toml"))
    assert len(shipped) >= 7
    for path in shipped:
        assert any(path.relative_to(package).match(p) for p in patterns), path
    assert (ROOT / "configs").resolve() == SHIPPED_CONFIGS  # the repository's configs/ is that folder


def test_an_unknown_shipped_config_names_the_known_ones() -> None:
    with pytest.raises(UserError, match=r"dqn/irl_step"):
        shipped_config("dqn/irl-step")


def test_overriding_one_field_keeps_the_experiments_other_defaults(tmp_path: Path) -> None:
    # The experiment's [dqn] is the IRL step's preset, not DQNConfig's defaults: setting one field,
    # from --set or from a partial [dqn] table, must not reset the others.
    default = ExperimentConfig().dqn
    from_set = load_experiment(None, ["dqn.learning_rate=0.001"]).dqn
    partial = tmp_path / "partial.toml"
    partial.write_text("[dqn]\nlearning_rate = 0.001\n")
    from_file = load_experiment(partial).dqn
    for config in (from_set, from_file):
        assert config == dataclasses.replace(default, learning_rate=0.001)


def test_the_irl_steps_budget_is_refused_as_dqn_total_steps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "budget.toml"
    cfg.write_text("[dqn]\ntotal_steps = 48000\n")
    for argv in (["--config", str(cfg)], ["--set", "dqn.total_steps=48000"]):
        assert main(["reproduce", *argv, "--out", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "total_steps" in err and "irl.rl_iterations" in err
    assert not (tmp_path / "r" / "demos").exists()
    with pytest.raises(UserError, match=r"irl\.rl_iterations"):
        load_config(None, ["dqn.total_steps=100"])  # benchmark-irl: the same
    # The final agent's budget is its own session's, and is read.
    assert load_experiment(None, ["final.dqn.total_steps=1000"]).final.dqn.total_steps == 1000


def test_an_unknown_irl_method_is_one_line_naming_the_known_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["reproduce", "--set", "irl.method=projektion", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "projektion" in err and "projection" in err and "max_margin" in err


def test_quick_trains_the_final_agent_with_the_irl_steps_dqn() -> None:
    # One compiled training chunk for both: the final agent's DQN is the IRL step's but for its budget.
    quick = load_experiment(None, quick_overrides())
    assert quick.name == "quick" and quick.irl.iterations == 2
    assert quick.final.dqn == dataclasses.replace(quick.dqn, total_steps=quick.final.dqn.total_steps)


def test_reproduce_quick_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "quick"
    assert main(["reproduce", "--quick", "--out", str(out), "--no-progress"]) == 0
    for name in ("config.toml", "evaluation.json", "report.md", "table1.md", "table1.csv", "q_network.npz"):
        assert (out / name).exists(), name
    # Each stage is a run in its own folder.
    assert Trajectories.load(out / "demos" / "demos.npz").n_episodes == 8
    for name in ("irl_state.npz", "metrics.jsonl", "q_network.npz"):
        assert (out / "irl" / name).exists(), name
    for fig in ("weights", "scenarios", "margin", "learning_curves"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000
    for i in (1, 2):
        w = np.load(out / "irl" / "iterations" / f"{i:02d}" / "weights.npy")
        assert w.shape == (208,) and np.linalg.norm(w) == pytest.approx(1.0, rel=1e-5)
    stored = read_toml(out / "config.toml")
    assert "total_steps" not in stored["dqn"] and stored["final"]["dqn"]["total_steps"] == 1600
    ev = json.loads((out / "evaluation.json").read_text())
    for key in ("collision_rate", "max_table1_gap", "lane_keeping", "rms_lateral_jerk"):
        assert set(ev[key]) == {"agent", "expert"}
    assert ev["expert"]["collision_rate"] == 0.0
    assert np.asarray(ev["table1_gaps"]).shape == (8, 7)
    report = (out / "report.md").read_text()
    assert "Table 1" in report and "figures/scenarios.png" in report
    # where it computed: one line per start or resume, and the report's sentence
    (platform,) = read_platforms(out)
    assert platform["command"] == "reproduce" and platform["xla_threads"] == xla_threads() == 1
    assert f"Computed on {platform['processor']} " in report
    # it names the final agent's settings where they differ from irldrive train's (--quick: the IRL step's)
    assert "`irldrive train`'s DQN with " in report and "gradient_steps = 4" in report

    # The final agent: an `irldrive train` run on the final weights, evaluated with the loop's policy beside it.
    final = out / "final"
    train_config = read_toml(final / "config.toml")
    assert train_config["reward"]["source"] == "irl/iterations/02/weights.npy"
    assert train_config["dqn"] == stored["final"]["dqn"] and train_config["sim"] == stored["sim"]
    np.testing.assert_array_equal(
        np.load(final / "weights.npy"), np.load(out / "irl" / "iterations" / "02" / "weights.npy")
    )
    assert (out / "q_network.npz").read_bytes() == (final / "q_network.npz").read_bytes()
    assert [line["command"] for line in read_platforms(final)] == ["train"]
    assert ev["final_policy"]["retrained"] and ev["final_policy"]["retrain_env_steps"] == 1600
    assert set(ev["loop_agent"]) >= {"collision_rate", "max_table1_gap", "lane_keeping"}
    w2 = np.load(out / "irl" / "iterations" / "02" / "weights.npy").astype(np.float64)
    assert ev["own_reward_iteration"] == 2
    assert ev["agent"]["value_under_own_reward"] == pytest.approx(w2 @ np.asarray(ev["mu_agent"]))
    assert "the loop's policy" in report and "figures/final_learning_curve.png" in report
    # The wall time, per stage, ends the output.
    printed = capsys.readouterr().out
    time_line = printed.strip().splitlines()[-2]
    assert re.fullmatch(
        r"time: \d+m\d\ds \(demonstrations \d+ s, IRL \d+ s, loop evaluation \d+ s, final agent \d+ s, evaluation \d+ s, "
        r"report \d+ s\)",
        time_line,
    ), time_line

    # Running it again continues the finished run: no new training, the same numbers.
    metrics = (final / "metrics.jsonl").read_bytes()
    assert main(["reproduce", "--quick", "--out", str(out), "--no-progress"]) == 0
    assert json.loads((out / "evaluation.json").read_text())["agent"] == ev["agent"]
    assert (final / "metrics.jsonl").read_bytes() == metrics
    assert read_platforms(out) == [platform, platform]
    # A stage lost (the final agent killed before its first checkpoint, say) is run again: the same
    # network, bit for bit, and the same evaluation, whether trained beside the loop in a second
    # process (with two cores, the first call above) or after it in this one.
    beside = "training in a second process" in printed
    assert beside == (len(os.sched_getaffinity(0)) >= 2 if hasattr(os, "sched_getaffinity") else beside)
    network = (final / "q_network.npz").read_bytes()
    for path in (final / "q_network.npz", final / "checkpoints" / "latest.npz", out / "evaluation.json"):
        path.unlink()
    config = load_experiment(out / "config.toml")
    run_experiment(config, out, resume=True, progress=False, log=lambda _: None, final_beside=False)
    assert (final / "q_network.npz").read_bytes() == network
    assert json.loads((out / "evaluation.json").read_text())["agent"] == ev["agent"]
    capsys.readouterr()
    # A different configuration is refused rather than mixed into the run.
    assert main(["reproduce", "--quick", "--out", str(out), "--set", "irl.iterations=3"]) == 2
    assert "differs" in capsys.readouterr().err
    # More held-out scenarios on request (the first 16 are the same roads), and a bad count is one line.
    assert main(["evaluate", str(out), "--episodes", "40"]) == 0
    assert json.loads((out / "evaluation.json").read_text())["episodes"] == 40
    assert [line["command"] for line in read_platforms(out)][-1] == "evaluate"
    assert "40 held-out scenarios" in capsys.readouterr().out
    assert main(["evaluate", str(out), "--episodes", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--episodes" in err


@pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2, reason="one core"
)
def test_a_final_agent_process_whose_weights_never_come_is_stopped(tmp_path: Path) -> None:
    # A loop that stops on epsilon before its last RL step never writes w(N).
    config = load_experiment(None, quick_overrides())
    beside = FinalAgentBeside.start(config, tmp_path)
    assert beside is not None
    beside.finish(SimpleNamespace(done=config.irl.iterations - 1), log=lambda _: None)  # type: ignore[arg-type]
    assert beside.process.poll() is not None and not (tmp_path / "final").exists()
    assert FinalAgentBeside.start(load_experiment(None, ["irl.final_policy=closest"]), tmp_path) is None


@pytest.mark.parametrize("setting", ["irl.final_policy=mixture", "irl.method=mwal"])
def test_retraining_a_mixture_is_refused_in_one_line(
    setting: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["reproduce", "--set", setting, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "final.retrain" in err
    assert not (tmp_path / "r" / "demos").exists()
    # ... and runs with the loop's own final policy as the agent
    config = load_experiment(None, [setting, "final.retrain=false"])
    assert not config.final.retrain


def test_a_config_key_that_does_not_exist_is_one_line_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[irl]\niteratons = 3\n")
    assert main(["reproduce", "--config", str(cfg), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "iteratons" in err and str(cfg) in err
    assert not (tmp_path / "r" / "demos").exists()
    assert main(["reproduce", "--set", "final.dqn.learning_rat=0.1", "--out", str(tmp_path / "r")]) == 2
    assert "learning_rat" in capsys.readouterr().err


def test_irl_refuses_missing_or_mismatched_demonstrations(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["irl", "--demos", str(tmp_path / "none.npz"), "--out", str(tmp_path / "a")]) == 2
    assert "no such demonstrations file" in capsys.readouterr().err
    demos = tmp_path / "demos.npz"
    quick = ["--config", "configs/quick.toml"]  # its 60-step roads: a fifth of the paper's rollout
    assert main(["demos", "--episodes", "2", *quick, "--out", str(demos)]) == 0
    assert Trajectories.load(demos).n_episodes == 2
    capsys.readouterr()
    code = main(
        ["irl", "--demos", str(demos), *quick, "--out", str(tmp_path / "b"), "--set", "sim.max_cars=1"]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "max_cars" in err and err.count("\n") == 0
    assert not (tmp_path / "b" / "irl").exists()


def test_irl_with_the_adversarial_method_trains_the_final_agent_on_its_reward_network(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    demos = tmp_path / "demos.npz"
    assert main(["demos", "--episodes", "2", "--config", "configs/quick.toml", "--out", str(demos)]) == 0
    out = tmp_path / "adv"
    argv = ["irl", "--demos", str(demos), "--config", "configs/quick.toml", "--out", str(out)]
    assert main([*argv, "--set", "irl.method=adversarial", "--set", "irl.iterations=2"]) == 0
    final = out / "final"
    assert (final / "reward_net.npz").read_bytes() == (
        out / "irl" / "iterations" / "02" / "reward_net.npz"
    ).read_bytes()
    assert 'file = "reward_net.npz"' in (final / "config.toml").read_text()
    assert (out / "q_network.npz").exists()


def test_the_benchmarks_quick_expert_shares_the_irl_steps_dqn() -> None:
    config, bench = load_config(None, [], quick=True)
    assert bench.expert == dataclasses.replace(config.dqn, total_steps=bench.expert.total_steps)
    assert bench.expert.total_steps == 1600 and config.irl.rl_iterations == 50
    # ... and `reproduce --quick` drives the same DQN on the same roads (one chunk for the suite)
    quick = load_experiment(None, quick_overrides())
    assert (
        quick.dqn == config.dqn
        and quick.sim == config.sim
        and quick.irl.adversarial == config.irl.adversarial
    )
