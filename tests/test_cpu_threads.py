"""XLA's thread count: the setting, its errors, that the suite itself runs on one core, and that two
processes claim different cores."""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from irldrive.cli import main
from irldrive.cpu_threads import ENV_VAR, claim_cores, limit_xla_threads, requested_threads, xla_threads
from irldrive.errors import UserError


def test_default_and_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert requested_threads() == 1
    assert requested_threads(default=3) == 3
    monkeypatch.setenv(ENV_VAR, "2")
    assert requested_threads() == 2
    monkeypatch.setenv(ENV_VAR, "all")
    assert requested_threads() is None


@pytest.mark.parametrize("value", ["0", "-1", "two", "1.5"])
def test_bad_setting_is_an_error(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv(ENV_VAR, value)
    with pytest.raises(UserError, match=ENV_VAR):
        requested_threads()


def test_bad_setting_fails_the_command_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: os.PathLike[str]
) -> None:
    monkeypatch.setenv(ENV_VAR, "many")
    assert main(["train", "--reward", "handmade", "--out", str(tmp_path), "--steps", "16"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and ENV_VAR in err and "positive integer" in err
    assert not any(os.scandir(tmp_path)), "nothing may be written before the error"


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="no affinity masks on this platform")
def test_the_suite_runs_xla_on_one_core_and_keeps_the_mask() -> None:
    # conftest limited XLA before any computation; a second call changes nothing.
    assert xla_threads() == 1
    mask = os.sched_getaffinity(0)
    assert limit_xla_threads(None) == 1
    assert os.sched_getaffinity(0) == mask


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="no affinity masks on this platform")
def test_two_processes_claim_different_cores(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The lock files of "cores" 7 and 8 in a temporary folder: another process holds 7 while it lives.
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    code = (
        "import sys, tempfile, time; tempfile.tempdir = sys.argv[1]; "
        "from irldrive.cpu_threads import claim_cores; print(claim_cores(1, [7, 8]), flush=True); time.sleep(60)"
    )
    child = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "[7]"
        assert claim_cores(1, [7, 8]) == [8]
        assert claim_cores(1, [7, 8]) == [7]  # none free (this process holds 8): the first
    finally:
        child.kill()
        child.wait()
    assert claim_cores(2, [7, 9]) == [7, 9]  # 7 is free again: a killed process holds nothing
