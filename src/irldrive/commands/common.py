"""Arguments and run-directory handling shared by the experiment commands."""

from __future__ import annotations

import argparse
from pathlib import Path

from irldrive.config import read_toml, write_toml
from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig, experiment_to_dict, load_experiment
from irldrive.platform_record import record_platform
from irldrive.runfiles import CONFIG_FILE


def add_config_arguments(p: argparse.ArgumentParser) -> None:
    """--config FILE and repeatable --set section.field=value."""
    p.add_argument(
        "--config", type=Path, default=None, help="experiment config (TOML), e.g. configs/paper.toml"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override one config field (repeatable), e.g. --set irl.iterations=3",
    )


def add_ray_arguments(p: argparse.ArgumentParser) -> None:
    """--ray and --ray-address, for the commands whose runs can go to a Ray cluster."""
    p.add_argument(
        "--ray",
        action="store_true",
        help='run every run as a Ray task, one CPU each (needs the extra: pip install "irldrive[ray]")',
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="the Ray cluster for --ray (default: $RAY_ADDRESS, else a local instance on this machine)",
    )


def prepare_run_dir(
    out: Path, config_path: Path | None, overrides: list[str], *, resume: bool, command: str
) -> ExperimentConfig:
    """Resolve the config and write out/config.toml; on --resume the run's own config is used and a
    different --config/--set is refused rather than silently mixed in. Either way `command` (the
    irldrive command, e.g. "reproduce") and this machine go into out/platform.jsonl."""
    stored = out / CONFIG_FILE
    if resume:
        if not stored.exists():
            raise UserError(f"--resume: {stored} is missing; nothing to resume in {out}")
        config = load_experiment(stored)
        if config_path is not None or overrides:
            asked = load_experiment(config_path, overrides)
            if asked != config:
                raise UserError(f"--resume: the given config differs from the run's own {stored}")
    else:
        config = load_experiment(config_path, overrides)
        if stored.exists() and read_toml(stored) != experiment_to_dict(config):
            raise UserError(f"{out} already holds a run with another config; use --resume or another --out")
        write_toml(stored, experiment_to_dict(config))
    record_platform(out, command)
    return config
