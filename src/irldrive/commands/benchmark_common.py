"""What the two benchmark commands (`benchmark-irl`, `benchmark-transfer`) share: their common
options, the progress bar of a grid run in this process, and how table cells print numbers."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from irldrive.commands.common import add_config_arguments, add_ray_arguments
from irldrive.groundtruth.benchmark import METHODS
from irldrive.groundtruth.catalog import reward_names


def add_reward_argument(p: argparse.ArgumentParser) -> None:
    """--reward NAME|FILE (required)."""
    p.add_argument(
        "--reward",
        required=True,
        help=f"a shipped reward ({', '.join(reward_names())}) or a reward file (.toml or .npy of weights)",
    )


def add_grid_arguments(p: argparse.ArgumentParser, *, out: Path, json_help: str) -> None:
    """--methods, --config/--set, --out (default `out`), --expert-cache, --json, --quick,
    --no-progress, --ray/--ray-address."""
    p.add_argument("--methods", default=",".join(METHODS), help=f"methods (default {','.join(METHODS)})")
    add_config_arguments(p)
    p.add_argument("--out", type=Path, default=out, help=f"output folder (default {out})")
    p.add_argument(
        "--expert-cache",
        type=Path,
        default=Path("runs") / "experts",
        help="folder of the cached experts (default runs/experts)",
    )
    p.add_argument("--json", action="store_true", help=json_help)
    p.add_argument("--quick", action="store_true", help="tiny budgets (for tests; the scores mean little)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_ray_arguments(p)


def grid_progress(label: str, unit: str, *, console: Console, show: bool) -> Progress:
    """The bar of a grid run in this process: `label` and the current run, done/total `unit`, the
    elapsed and the remaining time."""
    return Progress(
        TextColumn(f"[bold]{label}[/bold] {{task.description}}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(unit),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
        console=console,
        disable=not show,
    )


def markdown_grid(header: list[str] | tuple[str, ...], lines: list[list[str]]) -> list[str]:
    """A Markdown table's lines: the header, its rule (the first column left-aligned, the others
    right), and one line per row of cells."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    return out + ["| " + " | ".join(line) + " |" for line in lines]


def score_text(row: dict[str, Any], prefix: str = "") -> str:
    """ "0.91 ± 0.05": a row's mean score and the half-width of its interval over seeds ("0.91" for
    one seed, "-" for none). The Student-t interval is symmetric, so mean ± half-width says it all."""
    value, ci = row[f"{prefix}score"], row[f"{prefix}score_ci95"]
    if value is None:
        return "-"
    return f"{value:.2f}" if ci is None else f"{value:.2f} ± {(ci[1] - ci[0]) / 2:.2f}"


def pct(value: float | None) -> str:
    """A share as "12.5%" ("-" for None)."""
    return "-" if value is None else f"{100 * value:.1f}%"


def num(value: float | None, digits: int = 3) -> str:
    """A number with `digits` decimals ("-" for None)."""
    return "-" if value is None else f"{value:.{digits}f}"
