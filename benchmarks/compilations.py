"""Which lines of irldrive make XLA compile, how often and for how long, over one `irldrive` command.

    python benchmarks/compilations.py [--top 30] [--depth 3] -- reproduce --quick --out /tmp/q

Runs the command in this process and wraps JAX's backend compilation: every program XLA compiles
(a persistent-cache hit compiles nothing and is not counted) is charged to the innermost `--depth`
irldrive frames of the Python stack at that moment, and the table lists the costliest call sites
with the number of programs and the seconds spent compiling them. A line with many cheap programs
is code running operation by operation outside `jax.jit` (each operation its own program, compiled
once per process): this is how a fresh machine's `irldrive reproduce` was found compiling 508
programs where 87 were needed. With `IRLDRIVE_JAX_CACHE=<an empty folder>` it shows what a fresh
machine compiles; with the cache filled, what every run still compiles. Pin it to one core
(`taskset -c 0`) so that the final agent's second process, which needs a second one, stays out of
the picture.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
import traceback
from typing import Any

import jax._src.compiler as jax_compiler  # the one function every XLA compilation goes through

from irldrive.cli import main as irldrive_main

_SITES: collections.defaultdict[str, list[float]] = collections.defaultdict(lambda: [0, 0.0])


def _call_site(depth: int) -> str:
    frames = [f for f in traceback.extract_stack() if "/irldrive/" in f.filename]
    if not frames:
        return "(outside irldrive)"
    inner = frames[::-1][:depth]
    return " < ".join(f"{f.filename.rsplit('irldrive/', 1)[-1]}:{f.lineno}" for f in inner)


def _instrument(depth: int) -> None:
    compile_program = jax_compiler.backend_compile_and_load

    def counted(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return compile_program(*args, **kwargs)
        finally:
            site = _SITES[_call_site(depth)]
            site[0] += 1
            site[1] += time.perf_counter() - start

    jax_compiler.backend_compile_and_load = counted


def _table(top: int) -> str:
    rows = sorted(_SITES.items(), key=lambda kv: -kv[1][1])
    n = int(sum(v[0] for v in _SITES.values()))
    seconds = sum(v[1] for v in _SITES.values())
    lines = [f"{n} programs compiled in {seconds:.1f} s, at {len(rows)} call sites; the costliest {top}:"]
    lines.append(f"{'programs':>8} {'seconds':>8}  call site (innermost first)")
    lines += [f"{int(c):8d} {s:8.2f}  {site}" for site, (c, s) in rows[:top]]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--top", type=int, default=30, help="call sites to list (default 30)")
    ap.add_argument("--depth", type=int, default=3, help="irldrive frames per call site (default 3)")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="the irldrive command, after --")
    args = ap.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        ap.error("give the irldrive command after --, e.g. -- reproduce --quick --out /tmp/q")
    _instrument(args.depth)
    status = irldrive_main(command)
    print(_table(args.top), file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
