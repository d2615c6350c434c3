"""Starting the run's helper processes (`irldrive.warm_up`, `irldrive.irl.final_ahead`) so that a
Ctrl-C never reaches one as an exception it cannot handle.

A terminal's Ctrl-C sends SIGINT to every process of its foreground group, the helpers too. A helper
is a fresh interpreter (the "spawn" start method) that loads Python, JAX and irldrive before any of
its own code runs, seconds on a small CPU; an interrupt then prints a traceback from multiprocessing's
bootstrap. So a helper starts with SIGINT ignored (a disposition that survives exec, and with which
Python installs no KeyboardInterrupt handler), and the parent, which sees the Ctrl-C itself, ends its
helpers: it asks, then terminates. A helper with something to save on an interrupt (the final agent's
checkpoint) calls `accept_interrupts` once its own code runs.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.context
import multiprocessing.process
import signal
import threading
from collections.abc import Callable


def spawn_context() -> multiprocessing.context.SpawnContext:
    """The start method of every helper: a fresh interpreter (a forked one would inherit JAX's
    threads, which fork does not copy). Make a helper's events and queues from it."""
    return multiprocessing.get_context("spawn")


def start_helper(
    target: Callable[..., object], args: tuple[object, ...], *, name: str
) -> multiprocessing.process.BaseProcess:
    """Start `target(*args)` in a daemon helper process whose SIGINT is ignored until it calls
    `accept_interrupts`. This process ignores SIGINT too for the milliseconds the start takes (a
    Ctrl-C exactly then is lost; pressed again, it lands)."""
    process = spawn_context().Process(target=target, args=args, name=name, daemon=True)
    if threading.current_thread() is not threading.main_thread():
        process.start()  # only the main thread may set a handler (and only it gets KeyboardInterrupt)
        return process
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        process.start()
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.default_int_handler)
    return process


def accept_interrupts() -> None:
    """In a helper: from now on SIGINT raises KeyboardInterrupt, as in any Python program."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
