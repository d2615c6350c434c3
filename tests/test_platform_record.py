"""platform.jsonl: what a run records of the machine it computed on, and what the report says of it."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import pytest

from irldrive import platform_record
from irldrive.cli import main
from irldrive.errors import UserError
from irldrive.platform_record import (
    PLATFORM_FILE,
    describe_platform,
    platform_summary,
    read_platforms,
    record_platform,
)
from tests.small_configs import TINY_DQN_SETTINGS

CPUINFO = """processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Example CPU @ 2.60GHz
flags\t\t: fpu sse4_2 avx avx2 fma
"""


def test_the_processor_and_its_vector_extensions_come_from_cpuinfo(tmp_path, monkeypatch):
    info = tmp_path / "cpuinfo"
    info.write_text(CPUINFO)
    monkeypatch.setattr(platform_record, "_CPUINFO", info)
    assert platform_record.processor_name() == "Example CPU @ 2.60GHz"
    assert platform_record.vector_extensions() == ["avx2", "avx", "sse4_2"]  # widest first, no avx512f
    monkeypatch.setattr(platform_record, "_CPUINFO", tmp_path / "missing")
    assert platform_record.processor_name()  # platform's own answer, never empty
    assert platform_record.vector_extensions() == []


def test_each_record_appends_one_line_without_time_or_host(tmp_path, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_max_isa=AVX2")
    record_platform(tmp_path, "irl")
    record_platform(tmp_path, "irl")
    first, second = read_platforms(tmp_path)
    assert first == second == describe_platform("irl")  # two runs on one machine: identical files
    assert first["jax"] == jax.__version__ and first["xla_flags"] == "--xla_cpu_max_isa=AVX2"
    assert set(first) == {"command", "processor", "machine", "system", "vector_extensions", "python", "jax",
                          "jaxlib", "xla_threads", "xla_flags"}  # fmt: skip


def test_the_summary_names_one_platform_or_says_the_run_was_computed_in_parts(tmp_path):
    assert platform_summary(read_platforms(tmp_path)) is None  # a run from before platform.jsonl
    here = describe_platform("irl")
    resumed = {**here, "command": "irl"}
    one = platform_summary([here, resumed])  # a resume on the same machine is the same platform
    assert one is not None and one.startswith(f"Computed on {here['processor']} (") and "JAX" in one
    other = {**here, "processor": "Another CPU", "command": "irl"}
    parts = platform_summary([here, other])
    assert parts is not None and "in parts on 2 platforms" in parts and "Another CPU" in parts
    threads = platform_summary([{**here, "xla_threads": None}])
    assert threads is not None and "XLA on every core" in threads


def test_a_damaged_platform_file_is_a_user_error_naming_it(tmp_path):
    (tmp_path / PLATFORM_FILE).write_text('{"command": "irl"}\nnot json\n')
    with pytest.raises(UserError, match=PLATFORM_FILE):
        read_platforms(tmp_path)
    (tmp_path / PLATFORM_FILE).write_text("[1, 2]\n")
    with pytest.raises(UserError, match="one JSON object per line"):
        read_platforms(tmp_path)


def test_train_records_its_platform_at_the_start_and_on_resume(tmp_path: Path):
    out = tmp_path / "run"
    args = ["train", "--reward", "handmade", "--out", str(out), "--steps", "800", "--eval-episodes", "2"]
    for setting in [*TINY_DQN_SETTINGS, "dqn.validation_episodes=0"]:  # the suite's tiny compiled chunk
        args += ["--set", setting]
    assert main(args) == 0
    assert [line["command"] for line in read_platforms(out)] == ["train"]
    assert main(["train", "--resume", "--out", str(out), "--eval-episodes", "2"]) == 0
    lines = read_platforms(out)
    assert [line["command"] for line in lines] == ["train", "train"] and lines[0] == lines[1]
    assert json.loads((out / "evaluation.json").read_text())["episodes"] == 2
