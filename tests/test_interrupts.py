"""Ctrl-C while things load: the command line ends in one line and exit code 130 even while it still
imports its subcommands (irldrive.cli)."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest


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
