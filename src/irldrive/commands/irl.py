"""`irldrive irl`: run IRL (Algorithm 1 or max-margin) with the DQN step on a demonstrations file."""

from __future__ import annotations

import argparse
from pathlib import Path

from irldrive.commands.common import add_config_arguments, prepare_run_dir
from irldrive.irl.demos import expert_feature_expectations
from irldrive.irl.final_ahead import FinalAgentAhead
from irldrive.irl.loop import run_irl
from irldrive.warm_up import make_room, start_warm_up, stop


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
    config = prepare_run_dir(args.out, args.config, args.set, resume=args.resume, command="irl")
    mu_e = expert_feature_expectations(args.demos, config)
    warm_up = start_warm_up(config)  # compiles the final agent's programs meanwhile, on another core
    # trains the final agent beside the last RL step, on the warm-up's core
    ahead = FinalAgentAhead(config, args.out, on_start=lambda: make_room(warm_up))
    progress = not args.no_progress
    try:
        history = run_irl(
            config, mu_e, args.out, resume=args.resume, progress=progress, on_rl_step=ahead.on_rl_step
        )
        print(f"IRL done: {history.done} iterations, t = {history.ts[-1]:.4f}")
        if config.final.retrain:
            ahead.finish(history, progress=progress)
    finally:
        ahead.stop()
        stop(warm_up)
    print(f"run in {args.out}")
    return 0
