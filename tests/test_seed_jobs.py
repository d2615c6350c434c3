"""benchmarks/seed_jobs.py: a seed study over processes gives the figures of the study in one process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
from seed_jobs import seed_shares  # noqa: E402  (a script folder, not a package)

# tests.small_configs.TINY_DQN: the programs other tests compile into the suite's cache
TINY = [arg for field in ("hidden=[32, 32]", "n_envs=8", "total_steps=800", "learning_starts=200",
        "buffer_size=4096", "batch_size=32", "chunk_steps=400", "target_update_interval=50", "tau=1.0",
        "learning_rate=1e-3", "checkpoint_every=1") for arg in ("--set", f"dqn.{field}")]  # fmt: skip
TINY += ["--eval-episodes", "8"]


def test_seeds_are_shared_round_robin_without_an_empty_job():
    assert seed_shares([0, 1, 2, 3, 4], 2) == [[0, 2, 4], [1, 3]]
    assert seed_shares([7], 3) == [[7]]
    assert seed_shares([1, 2, 3], 1) == [[1, 2, 3]]


def _study(*args: str) -> dict:
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / "dqn_seeds.py"), "--seeds", "0-1", "--json", *TINY, *args],
        capture_output=True,
        text=True,
        check=True,
    )
    assert done.stderr.count("seed ") >= 2  # each seed's line, beside the JSON summary
    return json.loads(done.stdout)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no affinity masks here")
def test_two_jobs_give_the_one_process_figures_seed_for_seed():
    one, two = _study(), _study("--jobs", "2")
    strip = lambda summary: [{k: v for k, v in r.items() if k != "seconds"} for r in summary["seeds"]]  # noqa: E731
    assert [r["seed"] for r in two["seeds"]] == [0, 1]
    assert strip(two) == strip(one)
    assert {k: v for k, v in two.items() if k != "seeds"} == {k: v for k, v in one.items() if k != "seeds"}
