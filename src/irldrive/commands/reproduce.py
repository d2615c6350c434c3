"""`irldrive reproduce`: the paper's experiment end to end (what `make reproduce` runs).

Runs every stage of `irldrive.stages` into one run directory: the demonstrations, the IRL loop, the
final agent, the evaluation and the report. Running it again continues the same run (a finished run
is only evaluated and reported again); a different configuration needs another --out. `--quick`
lays configs/quick.toml over the config: every stage in well under a minute (the test suite runs it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from irldrive.commands.common import add_config_arguments, prepare_run_dir
from irldrive.config import read_toml, shipped_config, table_overrides
from irldrive.experiment import ExperimentConfig
from irldrive.runfiles import CONFIG_FILE


def quick_overrides() -> list[str]:
    """--quick: configs/quick.toml as `section.field=value` overrides."""
    return table_overrides(read_toml(shipped_config("quick")))


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "reproduce",
        help="the paper's experiment end to end: demonstrations, IRL, final agent, evaluation, report",
        description="Demonstrations -> IRL -> final agent -> evaluation -> report into --out (default "
        "runs/paper, or runs/quick with --quick). Without --config the built-in defaults are the paper's "
        "configuration (configs/paper.toml spells them out). Re-running continues the same run.",
    )
    add_config_arguments(p)
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/paper, runs/quick)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="tiny settings (configs/quick.toml): every stage in well under a minute",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def reproduce(
    out: Path | str, config_path: Path | str | None, overrides: list[str], *, progress: bool = True
) -> tuple[ExperimentConfig, Path]:
    """Run every stage into `out`; returns the config and the report's path."""
    from irldrive.stages import run_experiment

    out = Path(out)
    resume = (out / CONFIG_FILE).exists()  # re-running continues the run (refusing another config)
    config = prepare_run_dir(
        out, None if config_path is None else Path(config_path), overrides, resume=resume, command="reproduce"
    )
    _, report = run_experiment(config, out, resume=resume, progress=progress)
    return config, report


def run(args: argparse.Namespace) -> int:
    overrides = [*quick_overrides(), *args.set] if args.quick else list(args.set)
    out = args.out if args.out is not None else Path("runs/quick" if args.quick else "runs/paper")
    _, report = reproduce(out, args.config, overrides, progress=not args.no_progress)
    print(f"report: {report}")
    return 0
