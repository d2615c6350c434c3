"""`irldrive benchmark-transfer`: refused inputs before any training (the command end to end is in
test_benchmark_irl.py, where it reuses that module's learning runs)."""

from __future__ import annotations

import numpy as np
import pytest

from irldrive.cli import main
from irldrive.groundtruth import experts


def _no_training(*args, **kwargs):  # type: ignore[no-untyped-def]
    raise AssertionError("trained although nothing needed training")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--worlds", "moon"], "world 'moon': unknown"),
        (["--worlds", "mine:sim.no_such_field=1"], "no_such_field"),
        (["--worlds", "mine:sim.n_bins=8"], "changes the feature space"),
        (["--worlds", "fast,fast"], "named twice"),
        (["--demos", "1,2"], "expected one positive integer"),
        (["--seeds", "0"], "--seeds '0'"),
        (["--methods", "gail"], "unknown: 'gail'"),
    ],
)
def test_bad_input_is_one_line_before_any_training(args, message, tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(experts, "optimal_expert", _no_training)
    argv = ["benchmark-transfer", "--reward", "keep_right", "--quick", "--out", str(tmp_path / "out"), *args]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("irldrive: error:") and "\n" not in err and message in err
    assert not (tmp_path / "out").exists()


def test_a_reward_file_of_the_wrong_length_is_refused(tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(experts, "optimal_expert", _no_training)
    short = tmp_path / "short.npy"
    np.save(short, np.ones(100))
    assert main(["benchmark-transfer", "--reward", str(short), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("irldrive: error:") and "\n" not in err and "208" in err
    assert not (tmp_path / "out").exists()
