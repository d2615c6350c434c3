"""`irldrive train`: train the DQN on a reward w·phi and evaluate its greedy policy.

irldrive train --reward handmade --out runs/x [--steps N] [--set dqn.learning_rate=1e-3] [--tensorboard]
irldrive train --weights W.npy --out runs/x
irldrive train --resume --out runs/x          # continue a killed run exactly where it stopped

Writes runs/x/config.toml (the resolved [dqn] and [sim] sections), weights.npy, metrics.jsonl,
checkpoints/latest.npz, q_network.npz, figures/learning_curve.png, evaluation.json and platform.jsonl
(the machine, one line per start or resume: `irldrive.platform_record`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from irldrive.config import apply_overrides, from_dict, read_toml, to_dict, write_toml
from irldrive.errors import UserError
from irldrive.eval.figures import COLLISIONS_FIGURE, write_collisions_figure
from irldrive.io import atomic_save_npy, atomic_write_text
from irldrive.platform_record import record_platform
from irldrive.rewards import handmade_weights, load_weights
from irldrive.rl.config import DQNConfig
from irldrive.sim.params import SimParams

CONFIG_FILE = "config.toml"
WEIGHTS_FILE = "weights.npy"
CURVE_FILE = "figures/learning_curve.png"
EVALUATION_FILE = "evaluation.json"


def resolve_configs(data: dict[str, Any], *, where: str) -> tuple[DQNConfig, SimParams]:
    """The [dqn] and [sim] sections of a config dict as typed configs (other sections are ignored)."""
    dqn = data.get("dqn", {})
    sim = data.get("sim", {})
    if not isinstance(dqn, dict) or not isinstance(sim, dict):
        raise UserError(f"{where}: [dqn] and [sim] must be tables")
    config = from_dict(DQNConfig, dqn, where=f"{where} [dqn]")
    try:
        params = SimParams.from_dict(sim, where=f"{where} [sim]")
    except (TypeError, ValueError) as e:
        raise UserError(f"{where} [sim]: {e}") from None
    return config, params


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the DQN on a reward w·phi (hand-made or a weights file)",
        description="Train the Deep Q-Network on the reward r = w·phi(s') and evaluate its greedy policy.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--weights", type=Path, default=None, help="reward weights (.npy or .toml)")
    src.add_argument(
        "--reward", choices=("handmade",), default=None, help="a reward that ships with irldrive"
    )
    p.add_argument("--out", required=True, type=Path, help="the run directory to write (runs/x)")
    p.add_argument("--steps", type=int, default=None, help="env steps to train (default: dqn.total_steps)")
    p.add_argument("--config", type=Path, default=None, help="a TOML file with [dqn] and [sim] sections")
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
    p.add_argument("--eval-episodes", type=int, default=200, help="greedy episodes to evaluate (default 200)")
    p.add_argument("--eval-seed", type=int, default=12345, help="seed of the evaluation roads")
    p.set_defaults(func=run)


def _fresh_run(args: argparse.Namespace) -> tuple[DQNConfig, SimParams, np.ndarray, str]:
    out: Path = args.out
    if (out / CONFIG_FILE).exists():
        raise UserError(
            f"--out {out}: already holds a training run; pass --resume or choose another directory"
        )
    base = read_toml(args.config) if args.config is not None else {}
    data = apply_overrides(base, list(args.overrides))
    if args.steps is not None:
        data = apply_overrides(data, [f"dqn.total_steps={args.steps}"])
    config, params = resolve_configs(data, where=str(args.config) if args.config else "--set")
    if args.weights is not None:
        weights, source = load_weights(args.weights, params), str(args.weights)
    else:
        weights, source = handmade_weights(params), "handmade"
    out.mkdir(parents=True, exist_ok=True)
    atomic_save_npy(out / WEIGHTS_FILE, weights)
    write_toml(
        out / CONFIG_FILE,
        {"reward": {"source": source, "file": WEIGHTS_FILE}, "dqn": to_dict(config), "sim": params.to_dict()},
    )
    return config, params, weights, source


def _resumed_run(args: argparse.Namespace) -> tuple[DQNConfig, SimParams, np.ndarray, str]:
    given = [
        flag
        for flag, value in (
            ("--weights", args.weights),
            ("--reward", args.reward),
            ("--steps", args.steps),
            ("--config", args.config),
            ("--set", args.overrides or None),
        )
        if value is not None
    ]
    if given:
        raise UserError(f"--resume continues {args.out} with its own config; drop {', '.join(given)}")
    path = args.out / CONFIG_FILE
    if not path.exists():
        raise UserError(f"--resume: {args.out} holds no run ({CONFIG_FILE} missing)")
    data = read_toml(path)
    config, params = resolve_configs(data, where=str(path))
    weights = load_weights(args.out / WEIGHTS_FILE, params)
    return config, params, weights, str(data.get("reward", {}).get("source", WEIGHTS_FILE))


def run(args: argparse.Namespace) -> int:
    if args.eval_episodes < 1:
        raise UserError(f"--eval-episodes must be >= 1, got {args.eval_episodes}")
    if not args.resume and args.weights is None and args.reward is None:
        raise UserError("give the reward: --weights W.npy or --reward handmade (or --resume a run)")
    config, params, weights, source = _resumed_run(args) if args.resume else _fresh_run(args)

    from irldrive.eval.evaluation import evaluate
    from irldrive.rl.monitor import METRICS_FILE, plot_learning_curve, read_metrics
    from irldrive.rl.session import train

    out: Path = args.out
    from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE

    # A run killed before its first checkpoint starts over (train() drops its partial metrics).
    resume = args.resume and (out / CHECKPOINT_DIR / CHECKPOINT_FILE).exists()
    record_platform(out, "train")
    print(
        f"training on reward {source}: {config.session_iterations() * config.n_envs:,} env steps "
        f"({config.n_envs} roads{', every car slot filled' if config.dense_training_traffic else ''}), "
        f"about {config.session_updates():,} updates"
    )
    result = train(
        config, weights, params, out_dir=out, resume=resume, progress=True, tensorboard=args.tensorboard
    )
    records = read_metrics(out / METRICS_FILE)
    plot_learning_curve(records, out / CURVE_FILE, title=f"DQN on reward {source}")
    evaluation = evaluate(result.q_network, params, episodes=args.eval_episodes, seed=args.eval_seed)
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
        "seed": args.eval_seed,
        "train_seconds": result.seconds,
    }
    atomic_write_text(out / EVALUATION_FILE, json.dumps(summary, indent=2) + "\n")
    crashes = write_collisions_figure(
        evaluation.first_batch, params, out / COLLISIONS_FIGURE, views=evaluation.first_views
    )
    print(f"trained in {result.seconds:.1f} s")
    print(f"greedy policy: {evaluation.summary()}")
    print(f"wrote {out / CURVE_FILE}, {out / EVALUATION_FILE}" + (f", {crashes}" if crashes else ""))
    return 0
