"""How a setting of the paper run fares over seeds: one `irldrive reproduce` (without its figures and
report) per seed, the final agent's collisions and largest Table 1 gap on the held-out scenarios, and
the spread.

    python benchmarks/paper_seeds.py [--seeds 0-4] [--config C.toml] [--set irl.iterations=10 ...]
                                     [--out DIR] [--json] [--jobs 2]

One paper run is a draw: at the defaults the final agent's collision rate on the 200 held-out
scenarios moves between about 2% and 6% from one seed to the next (seeds 0-4: 4.5%, 2.0%, 3.0%,
4.0%, 5.5%), and its largest Table 1 gap between 0.18 and 0.59, more than most settings change
them. So a setting of the paper run is judged here over seeds (`--set dqn.seed=S --set irl.seed=S --set
final.dqn.seed=S` for each S of `--seeds`), by the mean collision rate, how many seeds are collision-free (issue 5's bar)
and how many match the expert's feature expectations within the paper's largest Table 1 gap (0.209).
Each seed's run directory is `--out`/s<S> (a temporary folder without `--out`), so its figures and
report can be made afterwards with `irldrive report`; a directory left by a killed study continues.
Seeds run one after another in this process (one compilation); `--jobs 2` runs two processes side
by side, one per core, on every other seed (`seed_jobs.py`), with the same figures seed for seed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from dqn_seeds import parse_seeds  # the sibling script's --seeds grammar (its folder is on sys.path)
from irldrive.errors import UserError
from seed_jobs import add_study_options, job_argv, merged_rows, run_jobs, start_study


def build_parser() -> argparse.ArgumentParser:
    """The script's options (`seed_jobs.job_argv` spells them again for each job)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-4", help="seeds S (dqn.seed = irl.seed = S), e.g. 0-4 or 1,3")
    ap.add_argument("--config", type=Path, default=None, help="experiment config (default: the paper's)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    ap.add_argument("--out", type=Path, default=None, help="keep each seed's run in OUT/s<S>")
    add_study_options(ap)
    return ap


def main() -> None:
    args = build_parser().parse_args()
    start_study(args)  # as the irldrive command: XLA on one core, the compilation cache
    try:
        if args.out is None:
            with tempfile.TemporaryDirectory() as tmp:
                _study(args, Path(tmp))
        else:
            _study(args, args.out)
    except UserError as e:  # a bad --config or --set: one line, as the irldrive command
        raise SystemExit(f"error: {e}") from None


def run_seed(out: Path, config_path: Path | None, overrides: list[str]) -> dict[str, Any]:
    """Demonstrations, IRL, the final agent and evaluation into `out` (continued if `out` holds a run of the same
    config); returns evaluate's figures."""
    from irldrive.commands.common import prepare_run_dir
    from irldrive.eval.evaluate import evaluate_run
    from irldrive.stages import demonstrations, final_agent, irl_loop

    resume = (out / "config.toml").exists()
    config = prepare_run_dir(out, config_path, overrides, resume=resume, command="paper_seeds")

    def quiet(_: str) -> None:
        pass

    demos = demonstrations(config, out, log=quiet)
    history = irl_loop(config, demos, out, resume=resume, progress=False, log=quiet)
    final_agent(config, history, out, progress=False, log=quiet)
    return evaluate_run(out)


def _study(args: argparse.Namespace, root: Path) -> None:
    seeds = parse_seeds(args.seeds)
    if args.jobs > 1:
        argv = job_argv(build_parser(), argparse.Namespace(**{**vars(args), "out": root}))
        parts = run_jobs(Path(__file__), argv, seeds, args.jobs)
        rows = merged_rows(parts)
        _summarise(args, rows, episodes=parts[0]["episodes"], paper_gap=parts[0]["paper_max_table1_gap"])
        return
    rows, ev = _run_seeds(args, root, seeds)
    _summarise(args, rows, episodes=ev["episodes"], paper_gap=ev["paper_max_table1_gap"])


def _run_seeds(
    args: argparse.Namespace, root: Path, seeds: list[int]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Each seed's run in this process, its line printed as it ends (to stderr under --json);
    returns the rows and the last seed's evaluation."""
    rows: list[dict[str, Any]] = []
    ev: dict[str, Any] = {}
    for seed in seeds:
        t = time.perf_counter()
        overrides = [*args.overrides, f"dqn.seed={seed}", f"irl.seed={seed}", f"final.dqn.seed={seed}"]
        ev = run_seed(root / f"s{seed}", args.config, overrides)
        agent, loop = ev["agent"], ev["loop_agent"]
        rows.append(
            {
                "seed": seed,
                "collision_rate": agent["collision_rate"],
                "collisions_by_kind": agent["collisions_by_kind"],
                "max_table1_gap": agent["max_table1_gap"],
                "t_final": ev["t_final"],
                "lane_keeping": agent["lane_keeping"],
                "time_per_lane": agent["time_per_lane"],
                "seconds": time.perf_counter() - t,
                # final.retrain: the loop's own final policy, evaluated beside the agent
                "loop_collision_rate": None if loop is None else loop["collision_rate"],
                "loop_max_table1_gap": None if loop is None else loop["max_table1_gap"],
                # the agent's value by its own reward minus the expert's, and that difference's
                # standard error (None for a mixture: irldrive.eval.evaluate)
                "value_over_expert": (
                    agent["value_under_own_reward"] - ev["expert"]["value_under_own_reward"]
                    if "value_under_own_reward" in agent
                    else None
                ),
                "value_over_expert_stderr": agent.get("value_gap_to_expert_stderr"),
            }
        )
        # the seed's line: on stdout, or on stderr beside --json's summary
        r, k = rows[-1], agent["collisions_by_kind"]
        print(
            f"seed {seed}: collisions {100 * r['collision_rate']:.1f}% ({k['wall']} wall, "
            f"{k['car_ahead']} ahead, {k['car_beside']} beside), largest Table 1 gap "
            f"{r['max_table1_gap']:.3f}, t = {r['t_final']:.3f}, right lane "
            f"{100 * r['time_per_lane'][0]:.0f}% of the time, in {r['seconds']:.0f} s"
            + (
                ""
                if r["value_over_expert"] is None
                else f"; its value by its own reward {r['value_over_expert']:+.3f} against the expert's"
                + (
                    ""
                    if r["value_over_expert_stderr"] is None
                    else f" (standard error {r['value_over_expert_stderr']:.3f})"
                )
            )
            + (
                ""
                if loop is None
                else f"; the loop's own policy: collisions {100 * loop['collision_rate']:.1f}%, "
                f"largest gap {loop['max_table1_gap']:.3f}"
            ),
            file=sys.stderr if args.json else sys.stdout,
            flush=True,
        )
    return rows, ev


def _summarise(
    args: argparse.Namespace, rows: list[dict[str, Any]], *, episodes: int, paper_gap: float
) -> None:
    """Print the study's summary line, or with --json every figure as one JSON object."""
    rates = [r["collision_rate"] for r in rows]
    gaps = [r["max_table1_gap"] for r in rows]
    summary = {
        "config": None if args.config is None else str(args.config),
        "overrides": list(args.overrides),
        "episodes": episodes,
        "seeds": rows,
        "mean_collision_rate": statistics.mean(rates),
        "sd_collision_rate": statistics.stdev(rates) if len(rates) > 1 else 0.0,
        "collision_free_seeds": sum(r == 0.0 for r in rates),
        "mean_max_table1_gap": statistics.mean(gaps),
        "seeds_within_paper_gap": sum(g <= paper_gap for g in gaps),
        "paper_max_table1_gap": paper_gap,
        "mean_loop_collision_rate": (
            None
            if any(r["loop_collision_rate"] is None for r in rows)
            else statistics.mean(r["loop_collision_rate"] for r in rows)
        ),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    n = len(rows)
    print(
        f"{n} seeds, {args.config or 'the paper config'} {' '.join(args.overrides)}: collisions mean "
        f"{100 * summary['mean_collision_rate']:.1f}% (sd {100 * summary['sd_collision_rate']:.1f}, "
        f"{min(rates):.1%} - {max(rates):.1%}), {summary['collision_free_seeds']} of {n} collision-free; "
        f"largest Table 1 gap mean {summary['mean_max_table1_gap']:.3f}, {summary['seeds_within_paper_gap']} "
        f"of {n} within the paper's {paper_gap:.3f}"
        + (
            ""
            if summary["mean_loop_collision_rate"] is None
            else f"; the loop's own policies collided in {100 * summary['mean_loop_collision_rate']:.1f}% on average"
        )
    )


if __name__ == "__main__":
    main()
