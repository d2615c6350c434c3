"""The `irldrive` command. Each subcommand lives in `irldrive.commands.<name>` and exposes
`add_parser(subparsers)`; this module only wires them and turns user errors into one line.

It imports nothing heavy itself: the subcommands' modules (JAX, matplotlib: seconds on a small CPU)
are imported inside `main`, so that a Ctrl-C while they load ends as any other interrupt does, in
one line and exit code 130, not with a traceback."""

from __future__ import annotations

import argparse
import importlib
import sys

from irldrive import __version__
from irldrive.errors import UserError

# Subcommand modules, in the order `irldrive --help` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "reproduce",
    "demos",
    "record",
    "train",
    "play",
    "irl",
    "evaluate",
    "report",
    "render",
    "drive",
    "benchmark_irl",
    "benchmark_transfer",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="irldrive",
        description="Learn to drive from demonstrations: highway simulator, experts, DQN and IRL.",
    )
    parser.add_argument("--version", action="version", version=f"irldrive {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"irldrive.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        from irldrive.cpu_threads import limit_xla_threads, requested_threads
        from irldrive.jaxcache import enable_compilation_cache

        limit_xla_threads(requested_threads())
        enable_compilation_cache()
        return int(args.func(args) or 0)
    except UserError as e:
        print(f"irldrive: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("irldrive: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
