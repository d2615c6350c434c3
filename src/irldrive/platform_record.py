"""Where a run computed: the processor, the library versions and XLA's cores, kept in the run.

A run's numbers are bit-identical from one run to the next on one machine, but not across processor
models: XLA compiles for the processor it runs on, another model orders floating-point sums
differently in their last bits, and a DQN's training turns that into other networks
(docs/paper_run.md). So every command that computes into a run directory (`irldrive irl`,
`reproduce`, `train` and `evaluate`, fresh or resumed) appends one line to `<run>/platform.jsonl`,
and `irldrive report` says where the run was computed and whether on more than one platform. No
time or host name goes into the line: two runs on one machine leave byte-identical files.
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path
from typing import Any

import jax
import jaxlib

from irldrive.cpu_threads import xla_threads
from irldrive.errors import UserError
from irldrive.runfiles import PLATFORM_FILE

_CPUINFO = Path("/proc/cpuinfo")
_ISA_FLAGS = ("avx512f", "avx2", "avx", "sse4_2")  # the widest is what XLA's codegen targets


def _first_processor() -> dict[str, str]:
    """The fields of the first processor in /proc/cpuinfo ({} where there is none: not Linux)."""
    try:
        text = _CPUINFO.read_text(errors="replace")
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            break  # the blank line after the first processor's block
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


def processor_name(cpuinfo: dict[str, str] | None = None) -> str:
    """The processor's model name (Linux: /proc/cpuinfo), else what `platform` knows of it."""
    fields = _first_processor() if cpuinfo is None else cpuinfo
    for key in ("model name", "Model", "Hardware"):
        if fields.get(key):
            return fields[key]
    return platform.processor() or platform.machine() or "unknown"


def vector_extensions(cpuinfo: dict[str, str] | None = None) -> list[str]:
    """Which of AVX-512, AVX2, AVX and SSE4.2 the processor reports (x86 Linux; else [])."""
    flags = set((_first_processor() if cpuinfo is None else cpuinfo).get("flags", "").split())
    return [f for f in _ISA_FLAGS if f in flags]


def describe_platform(command: str) -> dict[str, Any]:
    """One line of platform.jsonl: the command and everything a run's numbers depend on besides its
    config and code."""
    cpuinfo = _first_processor()  # read once for both fields
    return {
        "command": command,
        "processor": processor_name(cpuinfo),
        "machine": platform.machine(),
        "system": platform.system(),
        "vector_extensions": vector_extensions(cpuinfo),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "xla_threads": xla_threads(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def record_platform(run_dir: Path, command: str) -> None:
    """Append this process's platform (`describe_platform`) to run_dir/platform.jsonl."""
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / PLATFORM_FILE, "a", encoding="utf-8") as f:
        f.write(json.dumps(describe_platform(command), sort_keys=True) + "\n")


def read_platforms(run_dir: Path) -> list[dict[str, Any]]:
    """The lines of run_dir/platform.jsonl ([] for a run written before it existed)."""
    path = run_dir / PLATFORM_FILE
    if not path.exists():
        return []
    try:
        lines = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    except json.JSONDecodeError as e:
        raise UserError(f"{path}: not a JSON line per command ({e})") from None
    if not all(isinstance(line, dict) for line in lines):
        raise UserError(f"{path}: expected one JSON object per line")
    return lines


def _essentials(entry: dict[str, Any]) -> tuple[Any, ...]:
    """What makes two platforms compute differently (the command aside)."""
    return tuple(entry.get(k) for k in ("processor", "machine", "jax", "jaxlib", "xla_threads", "xla_flags"))


def platform_summary(entries: list[dict[str, Any]]) -> str | None:
    """One sentence for the report: where the run computed; None without platform.jsonl."""
    if not entries:
        return None
    distinct: dict[tuple[Any, ...], dict[str, Any]] = {}
    for entry in entries:
        distinct.setdefault(_essentials(entry), entry)
    described = "; ".join(_describe(d) for d in distinct.values())
    if len(distinct) == 1:
        return f"Computed on {described}."
    return (
        f"Computed in parts on {len(distinct)} platforms ({described}): its numbers are not those of a "
        "run computed on any one of them."
    )


def _describe(entry: dict[str, Any]) -> str:
    threads = entry.get("xla_threads")
    cores = "every core" if threads is None else f"{threads} core{'s' if threads != 1 else ''}"
    flags = f", XLA_FLAGS={entry['xla_flags']}" if entry.get("xla_flags") else ""
    return (
        f"{entry.get('processor', 'unknown')} ({entry.get('machine', '?')}), JAX {entry.get('jax', '?')} / "
        f"jaxlib {entry.get('jaxlib', '?')}, XLA on {cores}{flags}"
    )
