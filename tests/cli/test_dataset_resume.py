"""``alice-gym dataset create``: the README's command with a relative ``--out``, batches that
survive SIGKILL and SIGINT and resume to the uninterrupted dataset, a file-size limit that costs
one line and leaves no hidden folder, and the output-folder rules."""

from __future__ import annotations

import os
import re
import resource
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("h5py")

from alice_gym.cli.app import main  # noqa: E402
from alice_gym.suite.datasets import PROGRESS_FILE, load_dataset  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-c", "import sys; from alice_gym.cli import main; sys.exit(main())"]
DATASET_ID = "ns/run-v0"
#: six manipulator episodes, one per progress file: about half a second each, so that a kill
#: sent when the first batch is written lands while most of the run is still to do
RUN = ["dataset", "create", "--scenario", "report-run1", "--platform", "manipulator",
       "--control", "commands", "--episodes", "6", "--seed", "3", "--id", DATASET_ID,
       "--batch", "1", "--quiet"]
EPISODES = 6


def _env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _assert_same(a: Any, b: Any) -> None:
    """Two episode fields equal exactly (dicts of arrays, arrays, lists)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b)
        for key in a:
            _assert_same(a[key], b[key])
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _assert_same_dataset(root: Path, reference: Path) -> None:
    mine, theirs = load_dataset(DATASET_ID, root), load_dataset(DATASET_ID, reference)
    assert mine.total_episodes == theirs.total_episodes == EPISODES
    assert mine.storage.metadata == theirs.storage.metadata
    for i in range(EPISODES):
        for field in ("observations", "actions", "rewards", "terminations", "truncations",
                      "infos"):
            _assert_same(getattr(mine[i], field), getattr(theirs[i], field))


def _hidden(root: Path) -> list[str]:
    return [str(p) for p in root.rglob(".*")]


def _start_and_stop(root: Path, signum: int) -> subprocess.CompletedProcess[str]:
    """Start the run, send ``signum`` once its first batch is written, and wait."""
    proc = subprocess.Popen([*CLI, *RUN, "--out", str(root)], cwd=ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    episodes = root / DATASET_ID / "episodes"
    while proc.poll() is None and not (episodes.is_dir() and any(episodes.glob("*.json"))):
        time.sleep(0.02)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("reference")
    assert main([*RUN, "--out", str(root)]) == 0
    assert not (root / DATASET_ID / PROGRESS_FILE).exists()
    assert sorted(os.listdir(root / DATASET_ID)) == ["data"]  # the progress is removed
    return root


def test_the_readme_command_with_a_relative_out(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = shlex.split("alice-gym dataset create --scenario report-run1 --platform robots "
                       "--control commands --episodes 2 --id alice-gym/robots-run1-v0 "
                       "--out datasets")
    assert main(argv[1:]) == 0
    assert "wrote datasets/alice-gym/robots-run1-v0: 2 episodes" in capsys.readouterr().out
    assert load_dataset("alice-gym/robots-run1-v0", tmp_path / "datasets").total_episodes == 2
    assert sorted(os.listdir(tmp_path / "datasets" / "alice-gym")) == [
        "namespace_metadata.json", "robots-run1-v0"]
    assert not _hidden(tmp_path / "datasets")


def test_sigkill_then_resume_gives_the_uninterrupted_dataset(reference, tmp_path, capsys):
    root = tmp_path / "datasets"
    killed = _start_and_stop(root, signal.SIGKILL)
    assert killed.returncode == -signal.SIGKILL
    written = len(list((root / DATASET_ID / "episodes").glob("*.json")))
    assert 1 <= written < EPISODES and not (root / DATASET_ID / "data").exists()
    assert main([*RUN, "--out", str(root)]) == 2  # neither flag: refused, nothing touched
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "argument '--id'" in err and "--resume" in err
    assert main([*RUN, "--out", str(root), "--resume"]) == 0
    _assert_same_dataset(root, reference)
    assert sorted(os.listdir(root / DATASET_ID)) == ["data"] and not _hidden(root)


def test_sigint_is_one_line_exit_130_and_its_hint_resumes(reference, tmp_path):
    root = tmp_path / "datasets"
    stopped = _start_and_stop(root, signal.SIGINT)
    assert stopped.returncode == 130 and "Traceback" not in stopped.stderr
    lines = stopped.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("alice-gym: interrupted: the batches written")
    hint = lines[0].split("resume with: ", 1)[1]
    assert hint.startswith("alice-gym dataset create ") and hint.endswith(" --resume")
    assert 1 <= len(list((root / DATASET_ID / "episodes").glob("*.json"))) < EPISODES
    resumed = subprocess.run([*CLI, *shlex.split(hint)[1:]], cwd=ROOT, env=_env(),
                             capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    _assert_same_dataset(root, reference)


def test_a_resume_with_other_options_names_the_option(tmp_path, capsys):
    root = tmp_path / "datasets"
    killed = _start_and_stop(root, signal.SIGKILL)
    assert killed.returncode == -signal.SIGKILL
    other = [*RUN, "--out", str(root), "--resume"]
    other[other.index("--seed") + 1] = "4"
    assert main(other) == 2
    err = capsys.readouterr().err
    assert "argument '--seed': differs from the run in" in err and "seed=3, now 4" in err
    # --overwrite starts again from nothing (another seed is then fine)
    assert main([*other[:-1], "--overwrite", "--episodes", "1"]) == 0
    assert load_dataset(DATASET_ID, root).total_episodes == 1
    assert main([*other[:-1], "--episodes", "1", "--resume"]) == 2  # complete: nothing to do
    assert "is complete: nothing to resume" in capsys.readouterr().err


def _limited(limit: int) -> Any:
    def set_limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return set_limit


def test_a_file_size_limit_is_one_line_and_leaves_nothing(tmp_path):
    root = tmp_path / "datasets"
    limited = subprocess.run([*CLI, *RUN, "--out", str(root)], cwd=ROOT, env=_env(),
                             capture_output=True, text=True, preexec_fn=_limited(50 * 1024))
    assert limited.returncode == 2, limited.stderr
    lines = limited.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in limited.stderr
    assert re.fullmatch(r"alice-gym: error: .*/ns/run-v0/\S+: File too large.*", lines[0])
    assert not root.exists() or not any(root.rglob("*"))  # no staging or progress left


def test_a_failed_minari_write_names_its_file_and_keeps_the_batches(reference, tmp_path):
    # a limit above every progress file but below the Minari files: the child process fails
    data = reference / DATASET_ID / "data"
    limit = min(p.stat().st_size for p in data.iterdir()) - 1024
    root = tmp_path / "datasets"
    limited = subprocess.run([*CLI, *RUN, "--out", str(root)], cwd=ROOT, env=_env(),
                             capture_output=True, text=True, preexec_fn=_limited(limit))
    assert limited.returncode == 2, limited.stderr
    lines = limited.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in limited.stderr, limited.stderr
    name = re.escape(str(root / DATASET_ID / "data"))
    assert re.fullmatch(rf"alice-gym: error: {name}/\S+: File too large; the episodes are kept "
                        r"in .*run again with --resume", lines[0])
    assert not _hidden(root) and not (root / DATASET_ID / "data").exists()
    assert main([*RUN, "--out", str(root), "--resume"]) == 0  # no limit now: the same dataset
    _assert_same_dataset(root, reference)
