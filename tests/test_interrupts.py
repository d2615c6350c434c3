"""Ctrl-C while things load: the command line ends in one line and exit code 130 even while it still
imports its subcommands (irldrive.cli), and a helper process (irldrive.helper_process) ignores an
interrupt during its start-up instead of printing a traceback from multiprocessing's bootstrap; once
it accepts interrupts, it gets them as KeyboardInterrupt."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from irldrive.helper_process import accept_interrupts, spawn_context, start_helper


def _helper(go, ready, accept: bool) -> None:  # type: ignore[no-untyped-def]
    go.wait()  # the test's first interrupt comes before this returns, however slow the machine
    try:
        if accept:
            accept_interrupts()
        ready.set()  # in the try: the test's second interrupt may land before set() returns
        time.sleep(30)
    except KeyboardInterrupt:
        sys.exit(130)
    sys.exit(3)


def _interrupt_during_start_up(accept: bool) -> tuple[int | None, float]:
    context = spawn_context()
    go, ready = context.Event(), context.Event()
    process = start_helper(_helper, (go, ready, accept), name="test-helper")
    assert process.pid is not None
    os.kill(process.pid, signal.SIGINT)  # while the child is still loading (or waits for go)
    go.set()
    while not ready.wait(timeout=0.1):
        assert process.is_alive(), "the helper died of the interrupt during its start-up"
    os.kill(process.pid, signal.SIGINT)
    process.join(timeout=2)
    alive = process.is_alive()
    if alive:
        process.terminate()
        process.join()
    return process.exitcode, float(alive)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_a_helper_ignores_an_interrupt_while_it_starts_and_takes_one_once_it_accepts_them(capfd) -> None:  # type: ignore[no-untyped-def]
    ours = signal.getsignal(signal.SIGINT)  # SIG_IGN where the suite itself runs in the background
    code, _ = _interrupt_during_start_up(accept=True)
    assert code == 130  # the second interrupt, as KeyboardInterrupt in the helper's own code
    assert "Traceback" not in capfd.readouterr().err
    assert signal.getsignal(signal.SIGINT) == ours  # this process's handler restored


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_a_helper_that_does_not_accept_interrupts_ignores_them(capfd) -> None:  # type: ignore[no-untyped-def]
    code, still_running = _interrupt_during_start_up(accept=False)
    assert still_running  # terminated by the test, as the run's `stop` does
    assert code == -signal.SIGTERM
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_while_the_command_imports_its_subcommands_ends_in_one_line() -> None:
    # -X importtime reports each module once imported. The first one after irldrive.cli is one that
    # main() imports, inside its try (it then loads JAX and matplotlib for a second or more), and the
    # interrupt lands there, as a Ctrl-C would.
    # The handler first, as Python sets it when started from a terminal (a suite run in the background
    # hands its children SIGINT ignored).
    command = (
        "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "from irldrive.cli import main; sys.exit(main(['--version']))"
    )
    child = subprocess.Popen(
        [sys.executable, "-X", "importtime", "-c", command],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert child.stderr is not None
    lines: list[str] = []
    for line in child.stderr:
        lines.append(line)
        if len(lines) > 1 and lines[-2].rstrip().endswith("| irldrive.cli"):
            child.send_signal(signal.SIGINT)
            break
    _, rest = child.communicate(timeout=60)
    messages = [line for line in [*lines, *rest.splitlines()] if not line.startswith("import time:")]
    assert child.returncode == 130
    assert [m.strip() for m in messages] == ["irldrive: interrupted"]
