"""``alice-gym benchmark`` killed mid-run (SIGKILL, SIGINT) and resumed: the same tables."""

from __future__ import annotations

import csv
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from alice_gym.suite.leaderboard import TIMING_COLUMNS

ROOT = Path(__file__).resolve().parents[2]
#: a tiny grid whose first jobs are quick and whose last ones take seconds, so that a kill
#: sent when the first job file appears lands while the run still has work to do
GRID = ["--families", "debug,place-setting", "--bodies", "manipulator", "--variants", "Demo",
        "--controls", "low", "--mechanisms", "analytic,random", "--episodes", "1",
        "--backend", "serial", "--quiet"]
JOBS = 4
#: the ``alice-gym`` console script, run with this interpreter
CLI = [sys.executable, "-c", "import sys; from alice_gym.cli import main; sys.exit(main())"]


def _command(out: Path, *extra: str) -> list[str]:
    return [*CLI, "benchmark", *GRID, "--out", str(out), *extra]


def _env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _start_and_stop(out: Path, signum: int) -> subprocess.CompletedProcess[str]:
    """Start the board, send ``signum`` once its first job file is written, and wait."""
    proc = subprocess.Popen(_command(out), cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    cells = out / "cells"
    while proc.poll() is None and not (cells.is_dir() and any(cells.glob("*.json"))):
        time.sleep(0.02)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _untimed_table(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS}
                for row in csv.DictReader(handle)]


def _untimed_markdown(out: Path) -> str:
    return (out / "leaderboard.md").read_text().split("## Cost")[0]  # the cost table is timed


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "board"
    subprocess.run(_command(out), cwd=ROOT, env=_env(), check=True, capture_output=True)
    return out


def test_sigkill_then_resume_gives_the_uninterrupted_tables(reference, tmp_path):
    out = tmp_path / "board"
    killed = _start_and_stop(out, signal.SIGKILL)
    assert killed.returncode == -signal.SIGKILL
    written = len(list((out / "cells").glob("*.json")))
    assert 1 <= written < JOBS and not (out / "results.csv").exists()
    refused = subprocess.run(_command(out), cwd=ROOT, env=_env(), capture_output=True, text=True)
    assert refused.returncode == 2 and "--resume" in refused.stderr  # the lock left: no matter
    resumed = subprocess.run(_command(out, "--resume"), cwd=ROOT, env=_env(),
                             capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert _untimed_table(out) == _untimed_table(reference)
    assert _untimed_markdown(out) == _untimed_markdown(reference)
    assert len(list((out / "cells").glob("*.json"))) == JOBS


def test_sigint_is_one_line_exit_130_and_its_hint_resumes(reference, tmp_path):
    out = tmp_path / "board"
    stopped = _start_and_stop(out, signal.SIGINT)
    assert stopped.returncode == 130
    lines = stopped.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in stopped.stderr
    assert lines[0].startswith("alice-gym: interrupted: the jobs finished are kept in ")
    hint = lines[0].split("resume with: ", 1)[1]
    assert hint.endswith(" --resume") and hint.startswith("alice-gym benchmark ")
    assert 1 <= len(list((out / "cells").glob("*.json"))) < JOBS
    argv = shlex.split(hint)
    resumed = subprocess.run([*CLI, *argv[1:]], cwd=ROOT,
                             env=_env(), capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert _untimed_table(out) == _untimed_table(reference)
