"""`irldrive irl`: run IRL (Algorithm 1 or max-margin) with the DQN step on a demonstrations file."""

from __future__ import annotations

import argparse
from pathlib import Path

from irldrive.commands.common import add_config_arguments, prepare_run_dir
from irldrive.irl.demos import expert_feature_expectations
from irldrive.irl.final_agent import train_final_agent
from irldrive.irl.loop import run_irl
from irldrive.warm_up import start_warm_up, stop


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "irl",
        help="learn a reward from demonstrations (projection or max-margin IRL with a DQN)",
        description="Run the IRL loop, then train the final agent on the final weights (final.retrain); "
        "writes runs/<name>/ (see the README). Resumable with --resume.",
    )
    p.add_argument(
        "--demos", type=Path, required=True, help="demonstrations file (.npz from `irldrive demos`)"
    )
    add_config_arguments(p)
    p.add_argument("--out", type=Path, required=True, help="run directory, e.g. runs/paper")
    p.add_argument("--resume", action="store_true", help="continue a killed run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    config = prepare_run_dir(args.out, args.config, args.set, resume=args.resume)
    mu_e = expert_feature_expectations(args.demos, config)
    warm_up = start_warm_up(config)  # compiles the final agent's programs meanwhile, on another core
    try:
        history = run_irl(config, mu_e, args.out, resume=args.resume, progress=not args.no_progress)
        print(f"IRL done: {history.done} iterations, t = {history.ts[-1]:.4f}")
        if config.final.retrain:
            train_final_agent(config, history, args.out, progress=not args.no_progress)
    finally:
        stop(warm_up)
    print(f"run in {args.out}")
    return 0
