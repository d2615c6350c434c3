"""`irldrive train`: train the DQN on a reward and evaluate its greedy policy.

irldrive train --reward handmade --out runs/x [--steps N] [--set dqn.learning_rate=1e-3] [--tensorboard]
irldrive train --weights W.npy --config configs/dqn/final_agent.toml --out runs/x
irldrive train --reward-net runs/irl_adversarial --out runs/y   # a learned reward network
irldrive train --resume --out runs/x          # continue a killed run exactly where it stopped

The DQN is configs/dqn/train.toml with the [dqn] of --config and the --set fields laid over it.
A run folder holds config.toml (its [reward], [dqn] and [sim]), weights.npy (or reward_net.npz), metrics.jsonl,
checkpoints/latest.npz, q_network.npz, figures/learning_curve.png, evaluation.json and
platform.jsonl. `start_run` and `train_run` are the command's two halves, also used by the
experiment's final agent (`irldrive.irl.final_agent`).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from irldrive.config import apply_overrides, from_dict, merge_tables, preset, read_toml, to_dict, write_toml
from irldrive.errors import UserError
from irldrive.io import atomic_write_text
from irldrive.platform_record import record_platform
from irldrive.rewards import StateReward, as_reward, handmade_weights, load_reward, load_weights, save_reward
from irldrive.rl.config import DQNConfig
from irldrive.runfiles import CONFIG_FILE, CURVE_FILE, EVALUATION_FILE, REWARD_NET_FILE, WEIGHTS_FILE
from irldrive.sim.params import SimParams

if TYPE_CHECKING:
    from irldrive.rl.session import TrainResult

TRAIN_PRESET = "dqn/train"
"""The shipped preset every `irldrive train` run starts from (configs/dqn/train.toml)."""


def resolve_configs(data: dict[str, Any], *, where: str) -> tuple[DQNConfig, SimParams]:
    """The [dqn] (laid over configs/dqn/train.toml) and [sim] sections of a config dict as typed
    configs; any other section is an error, since `irldrive train` would not read it."""
    unknown = sorted(set(data) - {"dqn", "sim"})
    if unknown:
        raise UserError(f"{where}: [{unknown[0]}] is not read by irldrive train (it reads [dqn] and [sim])")
    dqn, sim = data.get("dqn", {}), data.get("sim", {})
    if not isinstance(dqn, dict) or not isinstance(sim, dict):
        raise UserError(f"{where}: [dqn] and [sim] must be tables")
    base = to_dict(preset(DQNConfig, TRAIN_PRESET, "dqn"))
    config = from_dict(DQNConfig, merge_tables(base, dqn), where=f"{where} [dqn]")
    return config, from_dict(SimParams, sim, where=f"{where} [sim]")


def start_run(
    out: Path | str,
    config: DQNConfig,
    params: SimParams,
    reward: StateReward | np.ndarray,
    *,
    source: str,
) -> None:
    """Write a fresh run's config.toml and its reward file (weights.npy, or reward_net.npz for a
    reward network) into `out` (nothing trains yet); a folder that holds a run already is refused."""
    out = Path(out)
    if (out / CONFIG_FILE).exists():
        raise UserError(
            f"--out {out}: already holds a training run; pass --resume or choose another directory"
        )
    r = as_reward(reward, params, source=source)
    out.mkdir(parents=True, exist_ok=True)
    file = save_reward(out, r)
    write_toml(
        out / CONFIG_FILE,
        {"reward": {"source": source, "file": file.name}, "dqn": to_dict(config), "sim": params.to_dict()},
    )


def read_run(out: Path | str) -> tuple[DQNConfig, SimParams, StateReward, str]:
    """(config, params, reward, the reward's source) of the run in `out`."""
    path = Path(out) / CONFIG_FILE
    if not path.exists():
        raise UserError(f"--resume: {out} holds no run ({CONFIG_FILE} missing)")
    data = read_toml(path)
    reward = data.pop("reward", {})
    config, params = resolve_configs(data, where=str(path))
    file = str(reward.get("file", WEIGHTS_FILE))
    if file not in (WEIGHTS_FILE, REWARD_NET_FILE):
        raise UserError(f"{path}: [reward] file = {file!r}: expected {WEIGHTS_FILE!r} or {REWARD_NET_FILE!r}")
    return config, params, load_reward(Path(out) / file, params), str(reward.get("source", file))


def reward_net_of(path: Path, params: SimParams) -> tuple[StateReward, str]:
    """The reward network `--reward-net` names: a reward_net.npz file, a folder holding one (an IRL
    iteration's, a training run's), or an IRL run (`irldrive irl --out`, or its irl/ folder) whose
    last RL step trained on one; (reward, its path as the run's source)."""
    candidates = [path] if path.suffix == ".npz" else [path / REWARD_NET_FILE]
    for loop in (path, path / "irl"):
        done = sorted((loop / "iterations").glob("[0-9][0-9]/" + REWARD_NET_FILE))
        candidates += done[-1:]
    for file in candidates:
        if file.is_file():
            return load_reward(file, params), file.as_posix()
    raise UserError(
        f"--reward-net {path}: expected a {REWARD_NET_FILE} file, a folder holding one, or an IRL run "
        "of a method that learns a reward network (irl.method = adversarial)"
    )


def train_run(
    out: Path | str,
    *,
    progress: bool = True,
    tensorboard: bool = False,
    eval_episodes: int = 200,
    eval_seed: int = 12345,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Train the run in `out` (made by `start_run`) as its config.toml says: continued from its
    checkpoint where it has one (a finished run trains nothing and writes the same network), else
    from the start. Writes metrics.jsonl, checkpoints/, q_network.npz, the learning curve and a line
    of platform.jsonl; with eval_episodes > 0 also evaluation.json and the collisions figure."""
    from irldrive.eval.evaluation import evaluate
    from irldrive.eval.figures import write_collisions_figure
    from irldrive.rl.monitor import plot_learning_curve, read_metrics
    from irldrive.rl.session import train
    from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE, COLLISIONS_FIGURE, METRICS_FILE

    out = Path(out)
    config, params, reward, source = read_run(out)
    # A run killed before its first checkpoint starts over (train() drops its partial metrics).
    resume = (out / CHECKPOINT_DIR / CHECKPOINT_FILE).exists()
    record_platform(out, "train")
    log(
        f"training on reward {source}: {config.session_iterations() * config.n_envs:,} env steps "
        f"({config.n_envs} roads{', every car slot filled' if config.dense_training_traffic else ''}), "
        f"about {config.session_updates():,} updates"
    )
    result = train(
        config, reward, params, out_dir=out, resume=resume, progress=progress, tensorboard=tensorboard
    )
    log(f"trained in {result.seconds:.1f} s")
    plot_learning_curve(read_metrics(out / METRICS_FILE), out / CURVE_FILE, title=f"DQN on reward {source}")
    if eval_episodes == 0:
        return result
    evaluation = evaluate(result.q_network, params, episodes=eval_episodes, seed=eval_seed)
    m = evaluation.metrics
    assert evaluation.sight is not None  # one network: its sight is defined
    summary = {
        "episodes": evaluation.episodes,
        "collisions": round(float(evaluation.collisions.sum())),
        "collision_rate": evaluation.collision_rate,
        "mean_length": m["mean_episode_length"],
        "collision_kinds": evaluation.kinds._asdict(),
        "collision_sight": evaluation.sight.summary(),
        "lane_keeping": {
            "share_within": m["lane_keeping"],
            "mean_abs_offset": m["mean_abs_lane_offset"],
            "lane_changes_per_episode": m["lane_changes_per_episode"],
        },
        "rms_lateral_jerk": m["rms_lateral_jerk"],
        "seed": eval_seed,
        "train_seconds": result.seconds,
    }
    atomic_write_text(out / EVALUATION_FILE, json.dumps(summary, indent=2) + "\n")
    crashes = write_collisions_figure(
        evaluation.first_batch, params, out / COLLISIONS_FIGURE, views=evaluation.first_views
    )
    log(f"greedy policy: {evaluation.summary()}")
    log(f"wrote {out / CURVE_FILE}, {out / EVALUATION_FILE}" + (f", {crashes}" if crashes else ""))
    return result


def add_parser(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "train",
        help="train the DQN on a reward (hand-made, a weights file, or a learned reward network)",
        description="Train the Deep Q-Network on a reward r(s'): w·phi(s') of given weights, or a reward "
        "network learned by IRL, and evaluate its greedy policy. "
        "The DQN is configs/dqn/train.toml with --config's [dqn] and the --set fields over it.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--weights", type=Path, default=None, help="reward weights (.npy or .toml)")
    src.add_argument(
        "--reward", choices=("handmade",), default=None, help="a reward that ships with irldrive"
    )
    src.add_argument(
        "--reward-net",
        type=Path,
        default=None,
        metavar="RUN",
        help="a learned reward network: its reward_net.npz, or an IRL run of irl.method = adversarial",
    )
    p.add_argument("--out", required=True, type=Path, help="the run directory to write (runs/x)")
    p.add_argument("--steps", type=int, default=None, help="env steps to train (default: dqn.total_steps)")
    p.add_argument(
        "--config", type=Path, default=None, help="a TOML file with [dqn] and [sim] sections (nothing else)"
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override one field, e.g. dqn.learning_rate=1e-3 or sim.max_cars=1 (repeatable)",
    )
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--tensorboard", action="store_true", help="also write TensorBoard event files")
    p.add_argument(
        "--eval-episodes", type=int, default=200, help="greedy episodes to evaluate (default 200; 0: none)"
    )
    p.add_argument("--eval-seed", type=int, default=12345, help="seed of the evaluation roads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--wait-for-weights",
        action="store_true",
        help="wait until the --weights file exists (the process that started this one writes it), then train",
    )
    p.set_defaults(func=run)


def wait_for_file(path: Path, *, poll_seconds: float = 0.2) -> None:
    """Return once `path` exists (written atomically by another process); a UserError if the
    process that started this one ends first (it was to write the file)."""
    parent = os.getppid()
    while not path.exists():
        if os.getppid() != parent:
            raise UserError(f"--wait-for-weights: the process that was to write {path} has ended")
        time.sleep(poll_seconds)


def _start_from_arguments(args: argparse.Namespace) -> None:
    data = read_toml(args.config) if args.config is not None else {}
    data = apply_overrides(data, list(args.overrides))
    if args.steps is not None:
        data = apply_overrides(data, [f"dqn.total_steps={args.steps}"])
    config, params = resolve_configs(data, where=str(args.config) if args.config else "--set")
    if args.wait_for_weights:  # after the config's checks: a bad flag fails at once
        if args.weights is None:
            raise UserError("--wait-for-weights waits for the --weights file; give one")
        wait_for_file(args.weights)
    reward: StateReward | np.ndarray
    if args.weights is not None:
        reward, source = load_weights(args.weights, params), str(args.weights)
    elif args.reward_net is not None:
        reward, source = reward_net_of(args.reward_net, params)
    else:
        reward, source = handmade_weights(params), "handmade"
    start_run(args.out, config, params, reward, source=source)


def _refuse_flags_on_resume(args: argparse.Namespace) -> None:
    given = [
        flag
        for flag, value in (
            ("--weights", args.weights),
            ("--reward", args.reward),
            ("--reward-net", args.reward_net),
            ("--steps", args.steps),
            ("--config", args.config),
            ("--set", args.overrides or None),
        )
        if value is not None
    ]
    if given:
        raise UserError(f"--resume continues {args.out} with its own config; drop {', '.join(given)}")
    read_run(args.out)  # a missing or broken run: the error before any import of the learner


def run(args: argparse.Namespace) -> int:
    if args.eval_episodes < 0:
        raise UserError(f"--eval-episodes must be >= 0, got {args.eval_episodes}")
    if args.resume:
        _refuse_flags_on_resume(args)
    elif args.weights is None and args.reward is None and args.reward_net is None:
        raise UserError(
            "give the reward: --weights W.npy, --reward handmade or --reward-net RUN (or --resume a run)"
        )
    else:
        _start_from_arguments(args)
    train_run(
        args.out,
        progress=not args.no_progress,
        tensorboard=args.tensorboard,
        eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed,
    )
    return 0
