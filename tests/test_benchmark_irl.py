"""`irldrive benchmark-irl`: the command end to end on tiny settings (JSON rows, files, resuming,
adding seeds), refused inputs before any training, and the aggregation over seeds; then
`irldrive benchmark-transfer` end to end in the same folder, on its learning runs."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as np
import pytest
from scipy import stats

from irldrive.cli import main
from irldrive.commands.benchmark_irl import METHOD_LABELS, parse_demos, parse_methods, parse_seeds
from irldrive.errors import UserError
from irldrive.groundtruth import benchmark, experts, transfer
from irldrive.groundtruth.benchmark import aggregate, plan
from irldrive.groundtruth.settings import BCSettings, load_config
from irldrive.groundtruth.transfer import AS_LEARNED, LOOP, RETRAINED
from irldrive.irl import dqn_step
from irldrive.irl.methods import method_names
from irldrive.reward_net import RewardNet
from irldrive.rewards import load_reward
from irldrive.rl.network import init_q_network
from irldrive.sim.params import SimParams
from tests.small_configs import BENCHMARK_QUICK_SETTINGS

KEYS = {"method", "demos", "score", "score_ci95", "collision_rate", "feature_gap", "epic", "seconds"}
TRANSFER_KEYS = {
    "method",
    "world",
    "demos",
    "seeds",
    "score",
    "score_ci95",
    "collision_rate",
    "epic",
    "seconds",
}
PNG = b"\x89PNG\r\n\x1a\n"
HARDER_KEYS = {"harder_score", "harder_score_ci95", "harder_collision_rate", "harder_feature_gap"}


def _no_training(*args, **kwargs):  # type: ignore[no-untyped-def]
    raise AssertionError("trained although nothing needed training")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):  # type: ignore[no-untyped-def]
    """One --quick benchmark (5 methods x demos 1,2 and the true-reward reference, 1 seed), with the
    progress bar on."""
    root = tmp_path_factory.mktemp("bench")
    argv = ["benchmark-irl", "--reward", "keep_right", "--quick", "--json"]
    argv += ["--out", str(root / "out"), "--expert-cache", str(root / "experts")]
    return root, argv


def test_quick_benchmark_end_to_end(quick_run, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    root, argv = quick_run
    out = root / "out"
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)  # stdout holds the JSON only, the progress is on stderr
    assert [(r["method"], r["demos"]) for r in rows] == [
        (m, n) for m in ("bc", "projection", "max_margin", "mwal", "adversarial") for n in (1, 2)
    ] + [("true_reward", 0)]
    for row in rows:
        assert set(row) >= KEYS | HARDER_KEYS
        assert row["seeds"] == 1 and row["score_ci95"] is None  # one seed: no interval over seeds
        for prefix in ("", "harder_"):
            assert math.isfinite(row[f"{prefix}score"])
            assert 0.0 <= row[f"{prefix}collision_rate"] <= 1.0
            assert row[f"{prefix}feature_gap"] >= 0.0
        assert row["seconds"] > 0.0
        # EPIC of the learned reward from r*: none for BC, MWAL's mixture and the reference
        if row["method"] in ("projection", "max_margin", "adversarial"):
            assert 0.0 <= row["epic"] <= 1.0
        else:
            assert row["epic"] is None

    results = json.loads((out / "results.json").read_text())
    assert results["rows"] == rows and len(results["runs"]) == 11
    # the reference trains on w* for the IRL loop's RL budget: 2 iterations x 50 x 8 roads (--quick)
    true = next(r for r in results["runs"] if r["method"] == "true_reward")
    assert true["demos"] == 0 and true["env_steps"] == 2 * 50 * 8
    for traffic in ("normal", "harder"):
        ref = results["reference"][traffic]
        assert ref["expert_return"] > ref["random_return"]
    mwal = next(r for r in results["runs"] if r["method"] == "mwal")
    assert mwal["final_policy"] == {
        str(i): 1.0 / mwal["iterations"] for i in range(1, mwal["iterations"] + 1)
    }
    bc = next(r for r in results["runs"] if r["method"] == "bc" and r["demos"] == 2)
    # the run's score is the normalised true return against the reference on the same scenarios
    ref = results["reference"]["normal"]
    expected = (bc["normal"]["return"] - ref["random_return"]) / (ref["expert_return"] - ref["random_return"])
    assert bc["normal"]["score"] == pytest.approx(expected)
    table = (out / "table.md").read_text()
    assert "| max-margin | 2 |" in table and "| DQN on r* | - |" in table and "--quick" in table
    assert "| EPIC |" in table and "EPIC: the EPIC distance" in table
    projection = next(r for r in results["runs"] if r["method"] == "projection")
    assert 0.0 <= projection["epic"] <= 1.0
    assert (out / "score_vs_demos.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # A second call finds every run finished (and the expert cached): nothing is trained again.
    real_bc = benchmark.train_bc
    monkeypatch.setattr(benchmark, "run_irl", _no_training)
    monkeypatch.setattr(benchmark, "train_bc", _no_training)
    monkeypatch.setattr(benchmark, "train", _no_training)
    monkeypatch.setattr(experts, "train", _no_training)
    assert main([*argv, "--no-progress"]) == 0
    assert json.loads(capsys.readouterr().out) == rows

    # More seeds: only the new runs are trained; two seeds give an interval over seeds.
    monkeypatch.setattr(benchmark, "train_bc", real_bc)
    assert main([*argv, "--no-progress", "--methods", "bc", "--seeds", "2"]) == 0
    two = json.loads(capsys.readouterr().out)
    assert [(r["method"], r["demos"], r["seeds"]) for r in two] == [("bc", 1, 2), ("bc", 2, 2)]
    seed0 = {r["demos"]: r for r in rows if r["method"] == "bc"}
    runs = json.loads((out / "results.json").read_text())["runs"]
    for row in two:
        scores = [r["normal"]["score"] for r in runs if r["demos"] == row["demos"]]
        assert scores[0] == seed0[row["demos"]]["score"]
        lo, hi = row["score_ci95"]
        assert lo <= row["score"] <= hi and row["score"] == pytest.approx(np.mean(scores))


def test_other_settings_in_the_same_out_are_refused(quick_run, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    root, argv = quick_run
    if not (root / "out" / "benchmark.json").exists():
        pytest.skip("needs the end-to-end run of this module")
    monkeypatch.setattr(experts, "train", _no_training)
    assert main([*argv, "--set", "irl.iterations=3"]) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and len(err.strip().splitlines()) == 1


def test_train_on_the_reward_network_of_an_adversarial_run(quick_run, capsys) -> None:  # type: ignore[no-untyped-def]
    """`irldrive train --reward-net RUN` trains a fresh DQN on the reward network the adversarial
    method learned, saved in the run folder bit for bit."""
    root, _ = quick_run
    loop = root / "out" / "runs" / "adversarial-d2-s0" / "irl"
    if not loop.exists():
        pytest.skip("needs the end-to-end run of this module")
    out = root / "on_the_reward_net"
    argv = ["train", "--reward-net", str(loop), "--steps", "400", "--out", str(out), "--eval-episodes", "0"]
    # the quick benchmark's DQN and roads: the chunk of its adversarial runs' RL steps, compiled once
    argv += [*(a for s in BENCHMARK_QUICK_SETTINGS for a in ("--set", s)), "--no-progress"]
    assert main(argv) == 0
    learned = sorted((loop / "iterations").glob("*/reward_net.npz"))[-1]
    a, b = (load_reward(f, SimParams()) for f in (learned, out / "reward_net.npz"))
    assert isinstance(a, RewardNet) and isinstance(b, RewardNet)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert learned.as_posix() in (out / "config.toml").read_text() and (out / "q_network.npz").exists()
    assert main(["train", "--reward-net", str(root), "--out", str(root / "x")]) == 2
    assert "--reward-net" in capsys.readouterr().err


def test_quick_transfer_end_to_end_on_the_learning_of_benchmark_irl(quick_run, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # In benchmark-irl's --out, the transfer benchmark reuses its paper expert and its learning runs
    # at 2 demonstrations (when the module's end-to-end test ran first; else it learns them itself).
    root, _ = quick_run
    out = root / "out"
    if (out / "benchmark.json").exists():
        monkeypatch.setattr(dqn_step, "train", _no_training)  # the IRL loops' RL steps
    argv = ["benchmark-transfer", "--reward", "keep_right", "--quick", "--json", "--no-progress"]
    argv += [
        "--worlds",
        "wide:sim.lane_width=4.5",
        "--out",
        str(out),
        "--expert-cache",
        str(root / "experts"),
    ]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["method"], r["policy"]) for r in rows] == [
        ("bc", AS_LEARNED),
        ("projection", RETRAINED),
        ("projection", LOOP),
        ("max_margin", RETRAINED),
        ("max_margin", LOOP),
        ("mwal", LOOP),  # a mixture: no single reward to retrain on
        ("adversarial", RETRAINED),  # a fresh DQN on the learned reward network
        ("adversarial", LOOP),
        ("true_reward", RETRAINED),
    ]
    for row in rows:
        assert set(row) >= TRANSFER_KEYS and row["world"] == "wide" and row["seeds"] == 1
        assert math.isfinite(row["score"]) and row["score_ci95"] is None
        assert 0.0 <= row["collision_rate"] <= 1.0 and row["seconds"] >= 0.0
        assert row["demos"] == (0 if row["method"] == "true_reward" else 2)
        if row["method"] in ("projection", "max_margin", "adversarial"):
            assert 0.0 <= row["epic"] <= 1.0
        else:
            assert row["epic"] is None

    results = json.loads((out / "transfer_results.json").read_text())
    assert results["rows"] == rows and len(results["cells"]) == 9
    ref = results["reference"]["wide"]
    assert ref["world"] == "wide (lane_width=4.5)" and ref["expert_return"] > ref["random_return"]
    assert ref["expert_seconds"] > 0.0
    # The world's own expert, not the paper's: two experts in the cache.
    assert len(list((root / "experts").glob("expert-*/q_network.npz"))) == 2
    # the score is the normalised true return against the world's references
    bc = next(c for c in results["cells"] if c["method"] == "bc")
    expected = (bc["return"] - ref["random_return"]) / (ref["expert_return"] - ref["random_return"])
    assert bc["score"] == pytest.approx(expected)
    # retraining adds its own time to the learning's, and leaves the network, not the checkpoint
    retrained = next(c for c in results["cells"] if c["method"] == "projection" and c["policy"] == RETRAINED)
    loop = next(c for c in results["cells"] if c["method"] == "projection" and c["policy"] == LOOP)
    assert retrained["seconds"] == pytest.approx(loop["seconds"] + retrained["retrain_seconds"])
    rl = out / "worlds" / "wide" / "projection-s0" / "rl"
    assert (rl / "q_network.npz").exists() and not (rl / "checkpoints").exists()
    table = (out / "transfer_table.md").read_text()
    assert "| policy | wide |" in table and "| projection, retrained |" in table
    assert "--worlds wide:sim.lane_width=4.5" in table
    for name in ("transfer_scores.png", "transfer_paths.png"):
        assert (out / name).read_bytes()[:8] == PNG

    # A second call finds every cell finished and every expert cached: nothing is trained again.
    for module, name in ((benchmark, "run_irl"), (benchmark, "train_bc"), (transfer, "train"), (experts, "train")):  # fmt: skip
        monkeypatch.setattr(module, name, _no_training)
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out) == rows

    # Other settings in the same --out are refused in one line.
    assert main([*argv, "--demos", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "other settings" in err and "\n" not in err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--methods", "bc,gail"], "unknown: 'gail'"),
        (["--methods", ","], "--methods"),
        (["--demos", "0,3"], "positive integers, got '0'"),
        (["--demos", "1,x"], "got 'x'"),
        (["--demos", "2.5"], "got '2.5'"),
        (["--demos", "-1"], "got '-1'"),
        (["--seeds", "0"], "--seeds '0'"),
        (["--reward", "no_such_reward"], "expected a shipped reward"),
        (["--reward", "missing.toml"], "no such reward file"),
        (["--set", "irl.no_such_field=1"], "no_such_field"),
        (["--set", "expert.gamma=0.9"], "expert.gamma"),
        (["--set", "final.retrain=true"], "final.retrain must be false"),
    ],
)
def test_bad_input_is_one_line_before_any_training(args, message, tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(experts, "optimal_expert", _no_training)
    monkeypatch.chdir(tmp_path)
    argv = ["benchmark-irl", "--reward", "keep_right", "--quick", "--out", str(tmp_path / "out"), *args]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("irldrive: error:") and "\n" not in err and message in err
    assert not (tmp_path / "out").exists()


def test_a_reward_file_that_does_not_load_is_refused(tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(experts, "optimal_expert", _no_training)
    bad = tmp_path / "bad.toml"
    bad.write_text("[weights]\nsensor_99 = [1.0]\n")
    zero = tmp_path / "zero.npy"
    np.save(zero, np.zeros(208))
    for path, message in ((bad, "sensor_99"), (zero, "every weight is zero")):
        assert main(["benchmark-irl", "--reward", str(path), "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("irldrive: error:") and "\n" not in err and message in err


def test_parsers() -> None:
    assert parse_demos("10, 1,3,1") == (1, 3, 10)
    assert parse_methods("mwal,bc") == ("bc", "mwal")  # table order
    assert parse_seeds("5") == 5
    with pytest.raises(UserError):
        parse_demos("")
    assert plan(("bc", "mwal"), (1, 3), 2)[:3] == [("bc", 1, 0), ("mwal", 1, 0), ("bc", 3, 0)]


def test_every_registered_irl_method_is_a_benchmark_method() -> None:
    assert ("bc", *method_names(), "true_reward") == benchmark.METHODS
    assert parse_methods(",".join(reversed(method_names()))) == method_names()
    assert METHOD_LABELS["max_margin"] == "max-margin" and METHOD_LABELS["mwal"] == "MWAL"


def test_bc_epochs_reach_the_minimum_number_of_updates() -> None:
    bc = BCSettings(epochs=20, min_updates=1000, batch_size=256)
    assert bc.epochs_for(100_000) == 20  # 20 * 100000 / 256 = 7812 updates
    assert bc.epochs_for(300) * 300 / 256 >= 1000 > (bc.epochs_for(300) - 1) * 300 / 256
    assert bc.epochs_for(100) == 1000  # one minibatch of all 100 pairs per epoch


def test_config_keeps_the_experts_defaults_and_rejects_bad_sections(tmp_path) -> None:
    config, bench = load_config(None, ["expert.seed=4", "bc.epochs=3", "irl.iterations=2"])
    assert bench.expert == dataclasses.replace(experts.expert_dqn(), seed=4)
    assert bench.expert_selection == experts.EXPERT_SELECTION
    assert bench.bc.epochs == 3 and config.irl.iterations == 2
    assert not config.final.retrain  # methods are scored by the loop's own final policy
    path = tmp_path / "c.toml"
    path.write_text("[bc]\nepochs = 0\n")
    with pytest.raises(UserError, match=r"c\.toml"):
        load_config(path, [])


def _run(method: str, demos: int, seed: int, score: float) -> dict:  # type: ignore[type-arg]
    part = {"score": score, "collision_rate": 0.1 * seed, "feature_gap": 0.5}
    return {
        "method": method,
        "demos": demos,
        "seed": seed,
        "seconds": 2.0 + seed,
        "normal": part,
        "harder": part,
    }


def test_the_true_reward_reference_runs_once_per_seed() -> None:
    keys = [(k.method, k.demos, k.seed) for k in benchmark.plan(("bc", "true_reward"), (1, 3), 2)]
    assert keys == [
        ("true_reward", 0, 0), ("bc", 1, 0), ("bc", 3, 0),
        ("true_reward", 0, 1), ("bc", 1, 1), ("bc", 3, 1),
    ]  # fmt: skip
    runs = [_run("true_reward", 0, s, v) for s, v in enumerate((0.8, 0.9))] + [_run("bc", 1, 0, 0.5)]
    rows = benchmark.aggregate(runs, ("bc", "true_reward"), (1, 3))
    assert [(r["method"], r["demos"], r["seeds"]) for r in rows] == [("bc", 1, 1), ("true_reward", 0, 2)]
    assert rows[1]["score"] == pytest.approx(0.85)


def test_aggregate_gives_the_student_t_interval_over_seeds() -> None:
    runs = [_run("bc", 1, s, v) for s, v in enumerate((0.5, 0.7, 0.9))] + [_run("mwal", 1, 0, 0.2)]
    rows = aggregate(runs, ("bc", "mwal"), (1, 3))
    assert [(r["method"], r["demos"], r["seeds"]) for r in rows] == [("bc", 1, 3), ("mwal", 1, 1)]
    half = stats.t.ppf(0.975, 2) * 0.2 / math.sqrt(3)  # sample std of 0.5, 0.7, 0.9 is 0.2
    assert rows[0]["score"] == pytest.approx(0.7)
    assert rows[0]["score_ci95"] == pytest.approx([0.7 - half, 0.7 + half])
    assert rows[0]["collision_rate"] == pytest.approx(0.1) and rows[0]["seconds"] == pytest.approx(3.0)
    assert rows[1]["score_ci95"] is None and rows[1]["harder_score"] == pytest.approx(0.2)
    assert rows[0]["epic"] is None  # runs without an EPIC distance (BC's, or stored before it)
    with_epic = [{**r, "epic": e} for r, e in zip(runs[:3], (0.1, 0.2, None), strict=True)]
    assert aggregate(with_epic, ("bc",), (1,))[0]["epic"] == pytest.approx(0.15)


def test_the_first_demonstrations_do_not_depend_on_how_many_are_drawn() -> None:
    params = SimParams(max_steps=60)  # the --quick simulator: its rollout is compiled already
    q = init_q_network(
        jax.random.key(3), n_features=params.n_features, n_actions=3, hidden=(32, 32), n_bins=params.n_bins
    )
    few = benchmark.demonstrations(q, params, episodes=3, seed=5)
    many = benchmark.demonstrations(q, params, episodes=benchmark.DEMO_BLOCK + 2, seed=5)
    assert many.length.shape == (benchmark.DEMO_BLOCK + 2,) and few.length.shape == (3,)
    for a, b in zip(jax.tree.leaves(few), jax.tree.leaves(many), strict=True):
        np.testing.assert_array_equal(a, b[:3])
    other = benchmark.demonstrations(q, params, episodes=3, seed=6)
    assert not np.array_equal(other.ego[:, 0], few.ego[:, 0])


def _ray_worker_of(name: str) -> int | None:
    """The pid of the Ray worker process running the task `name` (its title is ray::<name>), if any."""
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            title = cmdline.read_bytes().split(b"\0")[0].decode(errors="replace").strip()
        except OSError:
            continue
        if title == f"ray::{name}":
            return int(cmdline.parent.name)
    return None


@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason='needs the extra: pip install "irldrive[ray]"'
)
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the Ray worker to kill through /proc")
def test_on_a_ray_cluster_a_killed_worker_changes_nothing(quick_run, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # A local cluster of two worker CPUs; two runs of this module's end-to-end grid go to it, and the
    # worker of the IRL run is killed mid-run: Ray reruns the task, which continues from the run's own
    # files, and the rows are those of the run without Ray (the wall times aside).
    root, argv = quick_run
    if not (root / "out" / "results.json").exists():
        pytest.skip("needs the end-to-end run of this module")
    port = 6400 + os.getpid() % 500
    ray_bin = Path(sys.executable).with_name("ray")
    head = [str(ray_bin), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port)]
    head += ["--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats"]
    # Ray's token authentication: one token for the cluster and this process (the driver).
    monkeypatch.setenv("RAY_AUTH_MODE", "token")
    monkeypatch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(16))
    subprocess.run(head, check=True, capture_output=True, timeout=120)
    killed: list[int] = []

    def kill_one_worker() -> None:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not killed:
            pid = _ray_worker_of("projection-d2-s0")
            if pid is not None and (root / "ray" / "runs" / "projection-d2-s0" / "irl").exists():
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one_worker, daemon=True)
    killer.start()
    try:
        out = root / "ray"
        code = main([*argv[:-4], "--out", str(out), "--expert-cache", str(root / "experts"), "--ray",
                     "--ray-address", f"127.0.0.1:{port}", "--no-progress", "--methods", "bc,projection",
                     "--demos", "2"])  # fmt: skip
    finally:
        subprocess.run([str(ray_bin), "stop", "--force"], capture_output=True, timeout=120)
    killer.join(timeout=1)
    assert code == 0
    assert killed, "the worker of projection-d2-s0 was never seen mid-run"
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert [(r["method"], r["demos"]) for r in runs] == [("bc", 2), ("projection", 2)]
    for run in runs:  # each run's result, as the run without Ray stored it
        name = f"{run['method']}-d2-s0"
        plain = json.loads((root / "out" / "runs" / name / "result.json").read_text())
        assert {k: v for k, v in run.items() if k != "seconds"} == {
            k: v for k, v in plain.items() if k != "seconds"
        }
    log = (out / "benchmark.log").read_text()
    assert "ray: 3 runs on 2 CPUs" in log and "projection-d2-s0: " in log


def test_ray_without_the_extra_is_one_line_before_any_training(tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    monkeypatch.setattr(experts, "optimal_expert", _no_training)
    for command in ("benchmark-irl", "benchmark-transfer"):
        argv = [command, "--reward", "keep_right", "--quick", "--ray", "--out", str(tmp_path / "out")]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert (
            err.startswith("irldrive: error: --ray")
            and "\n" not in err
            and 'pip install "irldrive[ray]"' in err
        )
        assert not (tmp_path / "out").exists()
