"""`irldrive irl`: the IRL loop (any registered method) with the DQN step on a demonstrations file,
then the final agent."""

from __future__ import annotations

import argparse
from pathlib import Path

from irldrive.commands.common import add_config_arguments, prepare_run_dir
from irldrive.irl.demos import expert_feature_expectations
from irldrive.irl.final_agent import train_final_agent
from irldrive.irl.loop import run_irl
from irldrive.irl.methods import method_names


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "irl",
        help=f"learn a reward from demonstrations (IRL with a DQN: {', '.join(method_names())})",
        description="Run the IRL loop (irl.method), then train the final agent on the final weights "
        "(final.retrain); writes runs/<name>/ (see the README). Resumable with --resume.",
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
    config = prepare_run_dir(args.out, args.config, args.set, resume=args.resume, command="irl")
    mu_e = expert_feature_expectations(args.demos, config)
    progress = not args.no_progress
    history = run_irl(config, mu_e, args.out, resume=args.resume, progress=progress)
    print(f"IRL done: {history.done} iterations, t = {history.ts[-1]:.4f}")
    if config.final.retrain:
        train_final_agent(config, history, args.out, progress=progress)
    print(f"run in {args.out}")
    return 0
