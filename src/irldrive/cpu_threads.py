"""How many cores XLA's CPU backend splits a kernel over: one, by default, for the `irldrive` command.

irldrive's kernels are small (a 60k-parameter Adam step, 32- and 64-row matmuls, 16 roads), and
splitting them over cores costs more than it gains; one thread also makes a run's numbers independent
of the machine's core count (a split changes the order of floating-point sums). JAX has no option
for it, and XLA sizes its thread pool by the process's affinity mask when it creates its CPU client
(jax-ml/jax#1539), so `limit_xla_threads` narrows the mask, creates the client, and restores the
mask: Python, NumPy and the window keep every core. IRLDRIVE_CPU_THREADS = N or "all" overrides the
default of 1.

Which core: XLA's pool threads keep the narrowed mask for the process's life, so two irldrive
processes that narrowed to the same core would share it (the final agent beside the IRL loop, a
benchmark's Ray workers, test workers). Each process therefore claims cores no other irldrive
process on the machine holds, by an exclusive `flock` on one file per core in the temporary folder,
held until the process ends (a killed one releases them too); where too few are free it takes the
first ones of its mask.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import jax

from irldrive.errors import UserError

ENV_VAR = "IRLDRIVE_CPU_THREADS"

_chosen: int | None = None
_claims: list[int] = []
"""File descriptors of the core locks this process holds (open while it lives)."""


def requested_threads(default: int = 1) -> int | None:
    """The thread count asked for: $IRLDRIVE_CPU_THREADS, else `default`; None means every core."""
    setting = os.environ.get(ENV_VAR, "").strip()
    if not setting:
        return default
    if setting.lower() == "all":
        return None
    if not setting.isdigit() or int(setting) < 1:
        raise UserError(f"{ENV_VAR}={setting!r}: expected a positive integer or 'all'")
    return int(setting)


def limit_xla_threads(threads: int | None, *, offset: int = 0) -> int:
    """Create JAX's CPU client with `threads` cores (None: all): cores of the mask that no other
    irldrive process holds (`claim_cores`), searched from the `offset`-th on.

    Must run before the first JAX computation; later calls (and platforms without affinity masks)
    leave the client as it is. Returns the number of cores XLA was given.
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    if not hasattr(os, "sched_setaffinity"):  # macOS, Windows: XLA uses every core
        _chosen = os.cpu_count() or 1
        return _chosen
    mask = sorted(os.sched_getaffinity(0))
    n = len(mask) if threads is None else min(threads, len(mask))
    keep = set(mask) if n == len(mask) else set(claim_cores(n, mask[offset:] + mask[:offset]))
    os.sched_setaffinity(0, keep)
    try:
        jax.devices("cpu")  # creates the client: its thread pool is sized by the mask now
    finally:
        os.sched_setaffinity(0, set(mask))
    _chosen = n
    return n


def claim_cores(n: int, cores: list[int]) -> list[int]:
    """n of `cores` (in that order of preference) that no other irldrive process on this machine has
    claimed, now claimed by this one (a lock file per core in the temporary folder, held while the
    process lives); where fewer are free, the first of `cores` make up the rest."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): the first ones
        return cores[:n]
    folder = Path(tempfile.gettempdir())
    got: list[int] = []
    for core in cores:
        if len(got) == n:
            break
        try:
            fd = os.open(folder / f"irldrive-core-{core}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # held by another process
            os.close(fd)
            continue
        _claims.append(fd)
        got.append(core)
    return got + [c for c in cores if c not in got][: n - len(got)]


def xla_threads() -> int | None:
    """The cores given to XLA by `limit_xla_threads`, None if it has not run."""
    return _chosen
