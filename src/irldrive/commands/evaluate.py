"""`irldrive evaluate`: the final agent (and the loop's own final policy, when the agent was retrained)
and the expert on held-out scenarios, side by side."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from irldrive.eval.collisions import LOST_SECONDS
from irldrive.eval.evaluate import evaluate_run
from irldrive.platform_record import record_platform
from irldrive.runfiles import EVALUATION_FILE


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "evaluate",
        help="evaluate an IRL run against the expert (collisions, lane keeping, jerk, Table 1)",
        description="Writes evaluation.json, table1.md and table1.csv into the run directory.",
    )
    p.add_argument("run_dir", type=Path, help="an IRL run directory, e.g. runs/paper")
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="held-out scenarios to drive (default: the run's eval.episodes, 200 for the paper's "
        "config); more narrow the collision rate's interval",
    )
    p.set_defaults(func=run)


def _f(v: float, pct: bool = False) -> str:
    return f"{100 * v:.1f}%" if pct else f"{v:.3f}"


def _struck_speed_cell(r: dict[str, Any]) -> str:
    speeds = r["struck_car_speed"] or {}
    return " / ".join("-" if speeds.get(w) is None else f"{speeds[w]:.1f}" for w in ("ahead", "beside"))


def run(args: argparse.Namespace) -> int:
    ev = evaluate_run(args.run_dir, episodes=args.episodes)
    record_platform(args.run_dir, "evaluate")  # greedy rollouts, too, are computed on this machine
    columns = {"agent": ev["agent"]}
    if ev["loop_agent"] is not None:  # final.retrain: the loop's own final policy beside the agent
        columns["the loop's policy"] = ev["loop_agent"]
    columns["expert"] = ev["expert"]
    table = Table(title=f"{ev['episodes']} held-out scenarios")
    for col in ("metric", *columns):
        table.add_column(col)

    def row(label: str, cell: Callable[[dict[str, Any]], str]) -> None:
        table.add_row(label, *(cell(r) for r in columns.values()))

    row("collision rate", lambda r: _f(r["collision_rate"], True))
    row(
        f"car collisions after losing the car >= {LOST_SECONDS:g} s",
        lambda r: "{lost_from_view}/{car_collisions}".format(**r["collision_sight"]),
    )
    if ev["agent"]["struck_car_speed"] is not None:  # not for a mixture (medians do not mix)
        row("cars struck ahead / beside: median speed (m/s)", _struck_speed_cell)
    row("lane keeping (within 0.5 m)", lambda r: _f(r["lane_keeping"], True))
    row("mean |lane offset| (m)", lambda r: _f(r["mean_abs_lane_offset"]))
    row("RMS lateral jerk (m/s^3)", lambda r: _f(r["rms_lateral_jerk"]))
    row("max lateral jerk (m/s^3)", lambda r: _f(r["max_lateral_jerk"]))
    row(
        f"max Table 1 gap (paper {ev['paper_max_table1_gap']:.3f})",
        lambda r: "-" if r is ev["expert"] else _f(r["max_table1_gap"]),
    )
    if ev["own_reward_iteration"] is not None:  # a single policy: the reward it was trained on
        row(  # with the standard error of each policy's difference from the expert's value
            f"value by its reward w({ev['own_reward_iteration']})·mu (s.e. vs expert)",
            lambda r: (
                _f(r["value_under_own_reward"])
                + (
                    ""
                    if r.get("value_gap_to_expert_stderr") is None
                    else f" ({_f(r['value_gap_to_expert_stderr'])})"
                )
            ),
        )
    Console().print(table)
    print(f"wrote {Path(args.run_dir) / EVALUATION_FILE}, table1.md, table1.csv")
    return 0
