"""`irldrive evaluate`: the final policy and the expert on held-out scenarios, side by side."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.table import Table

from irldrive.eval.evaluate import EVALUATION_FILE, evaluate_run
from irldrive.sim.collision_sight import LOST_SECONDS


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "evaluate",
        help="evaluate an IRL run against the expert (collisions, lane keeping, jerk, Table 1)",
        description="Writes evaluation.json, table1.md and table1.csv into the run directory.",
    )
    p.add_argument("run_dir", type=Path, help="an IRL run directory, e.g. runs/paper")
    p.set_defaults(func=run)


def _f(v: float, pct: bool = False) -> str:
    return f"{100 * v:.1f}%" if pct else f"{v:.3f}"


def run(args: argparse.Namespace) -> int:
    ev = evaluate_run(args.run_dir)
    a, e = ev["agent"], ev["expert"]
    table = Table(title=f"{ev['episodes']} held-out scenarios")
    for col in ("metric", "agent", "expert"):
        table.add_column(col)
    table.add_row("collision rate", _f(a["collision_rate"], True), _f(e["collision_rate"], True))
    sight = lambda r: "{lost_from_view}/{car_collisions}".format(**r["collision_sight"])  # noqa: E731
    table.add_row(f"car collisions after losing the car >= {LOST_SECONDS:g} s", sight(a), sight(e))
    table.add_row("lane keeping (within 0.5 m)", _f(a["lane_keeping"], True), _f(e["lane_keeping"], True))
    table.add_row("mean |lane offset| (m)", _f(a["mean_abs_lane_offset"]), _f(e["mean_abs_lane_offset"]))
    table.add_row("RMS lateral jerk (m/s^3)", _f(a["rms_lateral_jerk"]), _f(e["rms_lateral_jerk"]))
    table.add_row("max lateral jerk (m/s^3)", _f(a["max_lateral_jerk"]), _f(e["max_lateral_jerk"]))
    table.add_row("max Table 1 gap (paper 0.209)", _f(a["max_table1_gap"]), "-")
    Console().print(table)
    print(f"wrote {Path(args.run_dir) / EVALUATION_FILE}, table1.md, table1.csv")
    return 0
