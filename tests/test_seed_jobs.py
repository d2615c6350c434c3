"""benchmarks/seed_jobs.py: how the seed studies' `--jobs N` shares seeds, spells each job's command
line and pins each job to its own core. (That a seed's figures do not depend on the process that
computes them is what the determinism tests of the learner and the IRL loop show.)"""

from __future__ import annotations

import os
import sys
import textwrap
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
import dqn_seeds  # noqa: E402  (scripts of a folder, not a package)
import paper_seeds  # noqa: E402
from seed_jobs import JOB_CORE_VAR, job_argv, merged_rows, run_jobs, seed_shares  # noqa: E402


def test_seeds_are_shared_round_robin_without_an_empty_job():
    assert seed_shares([0, 1, 2, 3, 4], 2) == [[0, 2, 4], [1, 3]]
    assert seed_shares([7], 3) == [[7]]
    assert seed_shares([1, 2, 3], 1) == [[1, 2, 3]]


@pytest.mark.parametrize(
    ("script", "argv"),
    [
        (
            dqn_seeds,
            [
                "--set",
                "dqn.n_step=3",
                "--set",
                "dqn.gamma=0.98",
                "--weights",
                "w.npy",
                "--eval-episodes",
                "50",
                "--eval-seed",
                "7",
                "--target",
                "0.98",
            ],
        ),
        (
            paper_seeds,
            ["--config", "configs/paper.toml", "--set", "final.dqn.n_step=3", "--out", "runs/x"],
        ),
        (dqn_seeds, []),
    ],
)
def test_a_jobs_command_line_gives_the_studys_options_back(script, argv):
    parser = script.build_parser()
    args = parser.parse_args([*argv, "--seeds", "0-3", "--json", "--jobs", "2"])
    spelled = job_argv(parser, args)
    again = parser.parse_args([*spelled, "--seeds", "0-3", "--json"])
    assert {**vars(again), "jobs": 2} == vars(args)
    assert "--jobs" not in spelled and "--seeds" not in spelled and "--json" not in spelled


STAND_IN = """
import json, os, sys
sys.path.insert(0, {benchmarks!r})
from seed_jobs import pin_to_job_core
pin_to_job_core()
seeds = [int(s) for s in sys.argv[sys.argv.index("--seeds") + 1].split(",")]
if 99 in seeds:
    sys.exit(3)
cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
print(json.dumps({{"seeds": [{{"seed": s, "cores": cores}} for s in seeds], "argv": sys.argv[1:]}}))
"""


def test_each_job_runs_its_share_on_a_core_of_its_own(tmp_path):
    script = tmp_path / "study.py"
    script.write_text(textwrap.dedent(STAND_IN.format(benchmarks=str(BENCHMARKS))))
    parts = run_jobs(script, ["--set", "dqn.gamma=0.9"], [0, 1, 2, 3, 4], 2)
    assert [[r["seed"] for r in p["seeds"]] for p in parts] == [[0, 2, 4], [1, 3]]
    assert [r["seed"] for r in merged_rows(parts)] == [0, 1, 2, 3, 4]
    assert all(p["argv"][:2] == ["--set", "dqn.gamma=0.9"] and "--json" in p["argv"] for p in parts)
    if hasattr(os, "sched_getaffinity"):
        cores = [p["seeds"][0]["cores"] for p in parts]
        assert all(len(c) == 1 for c in cores)
        if len(os.sched_getaffinity(0)) >= 2:
            assert cores[0] != cores[1]
    assert JOB_CORE_VAR not in os.environ  # set for the jobs only
    with pytest.raises(SystemExit) as failed:  # a job that fails ends the study with its status
        run_jobs(script, [], [0, 99], 2)
    assert failed.value.code == 3
