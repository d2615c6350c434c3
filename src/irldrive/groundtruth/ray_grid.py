"""A benchmark's runs as Ray tasks (`--ray`): one CPU each, phase after phase, on any Ray cluster.

Each run of a benchmark already has its own folder and writes its result.json last, so it is a
natural unit of work for Ray (https://docs.ray.io): a task is one module-level function of this
package called with picklable arguments (the benchmark's settings and the run's key), and shares
its results through the output folder, which every node must see at the same path (one machine, or
a shared file system). Phases run in order, because later tasks read what earlier ones wrote:

    benchmark-irl        the expert, then every run
    benchmark-transfer   the experts (paper's and each world's), then each IRL method's learning
                         per seed (shared by that seed's cells in every world), then every cell

A task whose worker dies is retried by Ray (`MAX_RETRIES`) and continues from the run's own
checkpoint (a DQN session's, an IRL loop's iterations); a finished run is read back, so a second
call with the same settings skips it, and a run computes what it computes without Ray: each worker
runs XLA on one core (`irldrive.cpu_threads`), so results are the same bit for bit on one
processor model.

The cluster: `address` (`--ray-address`), else $RAY_ADDRESS, else a local Ray instance started for
the call with every core of this machine. Ray is the optional extra `irldrive[ray]`.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from irldrive.errors import UserError

INSTALL_HINT = 'pip install "irldrive[ray]"'
MAX_RETRIES = 3
"""Times Ray reruns a task whose worker process died (a killed or lost node), each from the run's
checkpoint. An exception raised by the run itself is not retried: it would raise again."""
FORWARDED_ENV = ("IRLDRIVE_CPU_THREADS", "IRLDRIVE_JAX_CACHE")
"""Settings of this process that the workers get too (where set): XLA's threads, the compile cache."""


class Task(NamedTuple):
    """One run: its name (in the bar, the log and the worker's process title) and the call."""

    name: str
    fn: Callable[..., Any]
    """A module-level function (Ray pickles it by reference)."""
    args: tuple[Any, ...]


def import_ray() -> Any:
    """The `ray` module, or a one-line UserError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise UserError(f"--ray: Ray is not installed; install it with {INSTALL_HINT}") from None
    return ray


def _in_worker(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    """What a Ray task runs: XLA on one core and the compilation cache, as the command sets them,
    then the run."""
    from irldrive.cpu_threads import limit_xla_threads, requested_threads
    from irldrive.jaxcache import enable_compilation_cache

    limit_xla_threads(requested_threads())
    enable_compilation_cache()
    return fn(*args)


def connect(address: str | None) -> Any:
    """ray.init on `address`, $RAY_ADDRESS, or a new local instance; returns the module."""
    ray = import_ray()
    target = address or os.environ.get("RAY_ADDRESS") or None
    env = {k: os.environ[k] for k in FORWARDED_ENV if os.environ.get(k)}
    try:
        with warnings.catch_warnings():
            # ray.init starts its processes by fork-and-exec, which JAX's fork hook warns of; exec
            # replaces the child at once, so nothing of JAX's threads runs in it.
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
            ray.init(
                address=target,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
                runtime_env={"env_vars": env} if env else None,
            )
    except (ConnectionError, ValueError, RuntimeError) as e:
        raise UserError(
            f"--ray: cannot reach the Ray cluster at {target or 'a new local instance'}: {e}"
        ) from None
    return ray


def run_phases(
    phases: Sequence[tuple[str, Sequence[Task]]],
    *,
    address: str | None,
    log: Callable[[str], None],
    console: Console,
    show: bool,
) -> list[list[Any]]:
    """Every phase's tasks on the cluster, one CPU each, phase after phase; per phase the tasks'
    results in the tasks' order. One bar for the grid (done, running, failed, time left); a task that
    fails after its retries is logged and the others go on, then a UserError names the failures."""
    ray = connect(address)
    remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(_in_worker)
    total = sum(len(tasks) for _, tasks in phases)
    cpus = int(ray.cluster_resources().get("CPU", 1))
    log(f"ray: {total} runs on {cpus} CPUs of {ray.get_runtime_context().gcs_address}")
    progress = Progress(
        TextColumn("[bold]ray[/bold] {task.description}"),
        BarColumn(),
        TextColumn(
            "{task.completed}/{task.total} done, {task.fields[running]} running, {task.fields[failed]} failed"
        ),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
        console=console,
        disable=not show,
    )
    results: list[list[Any]] = []
    failed: list[str] = []
    try:
        with progress:
            bar = progress.add_task("", total=total, running=0, failed=0)
            for phase, tasks in phases:
                refs = [remote.options(name=t.name).remote(t.fn, t.args) for t in tasks]
                names = {ref: t.name for ref, t in zip(refs, tasks, strict=True)}
                out: dict[Any, Any] = {}
                pending = list(refs)
                while pending:
                    progress.update(bar, description=phase, running=min(len(pending), cpus))
                    ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                    for ref in ready:
                        try:
                            out[ref] = ray.get(ref)
                        except Exception as e:  # the run's own error, or its worker lost after every retry
                            failed.append(names[ref])
                            log(
                                f"{names[ref]}: failed: {type(e).__name__}: {str(e).strip().splitlines()[-1]}"
                            )
                            out[ref] = None
                        progress.update(bar, advance=1, failed=len(failed))
                results.append([out[ref] for ref in refs])
                if failed:  # later phases read what this one wrote
                    break
    finally:
        ray.shutdown()
    if failed:
        more = f" and {len(failed) - 3} more" if len(failed) > 3 else ""
        raise UserError(f"--ray: {len(failed)} run(s) failed ({', '.join(failed[:3])}{more}); see the log")
    return results
