"""Spread a seed study over processes, one per core: the `--jobs N` of dqn_seeds.py and paper_seeds.py.

Each process runs the same script on every N-th seed (`--seeds` of its share, `--json`), pinned to one
core of this process's affinity mask (as `taskset -c k` would), so N jobs on N cores take about 1/N
of the time of one and give the same figures seed for seed (XLA runs on one core either way). Their
per-seed lines (stderr) pass through as they come; their JSON summaries come back to the caller.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from irldrive.cpu_threads import limit_xla_threads
from irldrive.jaxcache import enable_compilation_cache


def seed_shares(seeds: list[int], jobs: int) -> list[list[int]]:
    """The seeds of each job, round-robin (so jobs of seeds of similar cost finish together); no empty share."""
    return [share for share in (seeds[k::jobs] for k in range(jobs)) if share]


JOB_CORE_VAR = "IRLDRIVE_SEED_JOB_CORE"
"""The core a job runs on, set by `run_jobs` for the job and read by `pin_to_job_core` in it."""


def add_study_options(ap: argparse.ArgumentParser) -> None:
    """--json and --jobs, the options every seed study shares."""
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--jobs", type=int, default=1, help="processes side by side, one per core (default 1)")


def start_study(args: argparse.Namespace) -> None:
    """Set this process up as the irldrive command is (XLA on one core, its compilation cache), on
    its job's core in a job of --jobs; a --jobs below 1 is a one-line error. Before JAX starts."""
    pin_to_job_core()
    if args.jobs < 1:
        raise SystemExit(f"--jobs: expected a positive integer, got {args.jobs}")
    limit_xla_threads(1)
    enable_compilation_cache()


def pin_to_job_core() -> None:
    """In a job of `run_jobs`: keep this process to its core (call before JAX starts); else nothing.
    (The job pins itself, rather than the parent between fork and exec, which JAX's threads forbid.)"""
    core = os.environ.get(JOB_CORE_VAR)
    if core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {int(core)})


def job_argv(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[str]:
    """The command line that gives a job `args` again, but for --seeds, --json and --jobs (which
    `run_jobs` sets): every option whose value is not its default, as `parser` spells it."""
    argv: list[str] = []
    for action in parser._actions:  # argparse keeps no public list of its options
        if not action.option_strings or action.dest in ("help", "seeds", "json", "jobs"):
            continue
        value = getattr(args, action.dest)
        if value == action.default:
            continue
        flag = action.option_strings[0]
        if isinstance(action, argparse._AppendAction):
            for item in value:
                argv += [flag, str(item)]
        elif isinstance(action, argparse._StoreTrueAction):
            argv.append(flag)
        else:
            argv += [flag, str(value)]
    return argv


def run_jobs(script: Path, argv: list[str], seeds: list[int], jobs: int) -> list[dict[str, Any]]:
    """Run `python script *argv --seeds <share> --json` for each share of `seeds` over `jobs`
    processes side by side; returns their JSON summaries in the order of the shares. A job that fails
    ends the study (SystemExit with its exit status) once the others have finished."""
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_setaffinity") else []
    procs = []
    for k, share in enumerate(seed_shares(seeds, jobs)):
        core = cores[k % len(cores)] if cores else None
        cmd = [sys.executable, str(script), *argv, "--seeds", ",".join(map(str, share)), "--json"]
        env = {**os.environ, **({} if core is None else {JOB_CORE_VAR: str(core)})}
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env))
    outputs = [p.communicate()[0] for p in procs]
    for p in procs:
        if p.returncode != 0:
            raise SystemExit(p.returncode)
    return [json.loads(out) for out in outputs]


def merged_rows(parts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The per-seed rows ("seeds") of the jobs' summaries, in the order of their seeds."""
    return sorted((row for part in parts for row in part["seeds"]), key=lambda r: r["seed"])
