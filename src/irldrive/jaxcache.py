"""JAX's persistent compilation cache for the command line: the simulator, the expert and the DQN's
training chunk take tens of seconds to compile on a small CPU, and the same programs recur in every
run, so the `irldrive` command keeps compiled programs on disk (keyed by program and JAX version).

Location: $IRLDRIVE_JAX_CACHE, else $XDG_CACHE_HOME/irldrive/jax, else ~/.cache/irldrive/jax, in a
folder per XLA thread count (`irldrive.cpu_threads`): a program compiled for two threads is split in
two and sums in another order, so a run must not pick it up when it runs on one.
IRLDRIVE_JAX_CACHE=off turns it off.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

from irldrive.cpu_threads import xla_threads


def cache_dir() -> Path | None:
    """Where compiled programs are kept, None when turned off."""
    setting = os.environ.get("IRLDRIVE_JAX_CACHE", "")
    if setting.lower() in ("off", "0", "no", "false"):
        return None
    if setting:
        root = Path(setting)
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")) / "irldrive" / "jax"
    threads = xla_threads()
    return root / ("threads-default" if threads is None else f"threads-{threads}")


def enable_compilation_cache(path: Path | None = None) -> Path | None:
    """Turn the persistent cache on, for every program; returns it. Small programs too: a run still
    executes some operations one by one (each its own program, compiled once per process in a
    tenth of a second or so), and reading them back is faster than compiling them again."""
    where = path if path is not None else cache_dir()
    if where is None:
        return None
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache rather than fail
    jax.config.update("jax_compilation_cache_dir", str(where))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return where
