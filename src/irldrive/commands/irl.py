"""`irldrive irl`: the IRL loop with the DQN step on a demonstrations file, then the final agent
(stages 2 and 3 of `irldrive.stages`), into one run directory."""

from __future__ import annotations

import argparse
from pathlib import Path

from irldrive.commands.common import add_config_arguments, prepare_run_dir


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "irl",
        help="learn a reward from demonstrations (projection, max-margin or MWAL IRL with a DQN)",
        description="Run the IRL loop (--out/irl/), then train the final agent on the final weights "
        "(--out/final/, final.retrain). Resumable with --resume.",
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
    from irldrive.stages import final_agent, final_agent_beside, irl_loop

    config = prepare_run_dir(args.out, args.config, args.set, resume=args.resume, command="irl")
    progress = not args.no_progress
    with final_agent_beside(config, args.out) as beside:
        history = irl_loop(config, args.demos, args.out, resume=args.resume, progress=progress)
        print(f"IRL done: {history.done} iterations, t = {history.ts[-1]:.4f}")
        if beside is not None:
            beside.finish(history)
        final_agent(config, history, args.out, progress=progress)
    print(f"run in {args.out}")
    return 0
