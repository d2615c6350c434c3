"""How a DQN setting fares over training seeds: one `irldrive train` per seed, the collision-free share
of its greedy policy on the same seeded evaluation roads, and the spread.

    python benchmarks/dqn_seeds.py [--seeds 0-9] [--set dqn.batch_size=256 ...] [--weights W.npy] [--json] [--jobs 2]

One training run is a draw: on the hand-made reward at the defaults the collision-free share of
1,000 episodes moves by several points from one `dqn.seed` to the next, more than most settings
change it. So a setting is judged here by the mean and spread over seeds, and by how many seeds reach
a target share (`--target`, 99% by default, issue 4's bar), never by one run. Every seed trains
`irldrive.rl.train` (as the `irldrive train` command, without its files) and evaluates on the roads of
`--eval-seed` (the command's default, 12345), so the figures match `irldrive train --set dqn.seed=S
--eval-episodes N`. Seeds run one after another in this process (one compilation); `--jobs 2`
runs two processes side by side, one per core, on every other seed (`seed_jobs.py`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from irldrive.commands.train import resolve_configs
from irldrive.config import apply_overrides
from irldrive.errors import UserError
from irldrive.rewards import handmade_weights, load_weights
from seed_jobs import add_study_options, job_argv, merged_rows, run_jobs, start_study


def parse_seeds(text: str) -> list[int]:
    """'0-4' -> [0, 1, 2, 3, 4]; '1,3,7' -> [1, 3, 7]; ranges and lists combine ('0-2,9')."""
    seeds: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise SystemExit(f"--seeds: expected e.g. 0-9 or 1,3,7, got {text!r}")
        seeds.extend(range(int(lo), int(hi or lo) + 1))
    return seeds


def build_parser() -> argparse.ArgumentParser:
    """The script's options (`seed_jobs.job_argv` spells them again for each job)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-4", help="training seeds (dqn.seed), e.g. 0-9 or 1,3,7")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    ap.add_argument(
        "--weights", type=Path, default=None, help="reward weights (default: the hand-made reward)"
    )
    ap.add_argument("--eval-episodes", type=int, default=1000)
    ap.add_argument("--eval-seed", type=int, default=12345)
    ap.add_argument("--target", type=float, default=0.99, help="collision-free share a seed should reach")
    add_study_options(ap)
    return ap


def main() -> None:
    args = build_parser().parse_args()
    start_study(args)  # as the irldrive command: XLA on one core, the compilation cache
    try:
        _study(args)
    except UserError as e:  # a bad --set or --weights: one line, as the irldrive command
        raise SystemExit(f"error: {e}") from None


def _study(args: argparse.Namespace) -> None:
    from irldrive.eval.evaluation import evaluate
    from irldrive.rl.session import train

    seeds = parse_seeds(args.seeds)
    data = apply_overrides({}, list(args.overrides))
    config, params = resolve_configs(data, where="--set")
    weights = handmade_weights(params) if args.weights is None else load_weights(args.weights, params)
    if args.jobs > 1:
        parts = run_jobs(Path(__file__), job_argv(build_parser(), args), seeds, args.jobs)
        _summarise(args, merged_rows(parts))
        return
    rows = []
    for seed in seeds:
        t = time.perf_counter()
        result = train(dataclasses.replace(config, seed=seed), weights, params)
        ev = evaluate(result.q_network, params, episodes=args.eval_episodes, seed=args.eval_seed)
        rows.append(
            {
                "seed": seed,
                "collision_free": 1.0 - ev.collision_rate,
                "collisions": round(float(ev.collisions.sum())),
                "car_ahead": ev.kinds.car_ahead,
                "car_beside": ev.kinds.car_beside,
                "wall": ev.kinds.wall,
                "lane_keeping": ev.metrics["lane_keeping"],
                "seconds": time.perf_counter() - t,
            }
        )
        r = rows[-1]  # the seed's line: on stdout, or on stderr beside --json's summary
        print(
            f"seed {seed}: {100 * r['collision_free']:.1f}% collision-free ({r['collisions']} crashes: "
            f"{r['car_ahead']} ahead, {r['car_beside']} beside, {r['wall']} wall), "
            f"{100 * r['lane_keeping']:.1f}% of the time within 0.5 m of a lane centre, in {r['seconds']:.0f} s",
            file=sys.stderr if args.json else sys.stdout,
            flush=True,
        )
    _summarise(args, rows)


def _summarise(args: argparse.Namespace, rows: list[dict[str, Any]]) -> None:
    """Print the study's summary line, or with --json every figure as one JSON object."""
    seeds = [r["seed"] for r in rows]
    shares = [r["collision_free"] for r in rows]
    summary = {
        "overrides": list(args.overrides),
        "weights": "handmade" if args.weights is None else str(args.weights),
        "eval_episodes": args.eval_episodes,
        "seeds": rows,
        "mean": statistics.mean(shares),
        "sd": statistics.stdev(shares) if len(shares) > 1 else 0.0,
        "min": min(shares),
        "max": max(shares),
        "reaching_target": sum(s >= args.target for s in shares),
        "target": args.target,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    print(
        f"{len(seeds)} seeds, reward {summary['weights']}, {' '.join(args.overrides) or 'default config'}: "
        f"mean {100 * summary['mean']:.2f}% "
        f"(sd {100 * summary['sd']:.2f}, min {100 * summary['min']:.1f}, max {100 * summary['max']:.1f}); "
        f"{summary['reaching_target']} of {len(seeds)} reach {100 * args.target:g}%"
    )


if __name__ == "__main__":
    main()
