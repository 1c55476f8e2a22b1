"""``alice-gym alice run``: progress that survives SIGKILL, SIGINT and a second writer."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from alice_gym.cli.app import main

BASE = ["alice", "run", "report-run1", "--platform", "robots", "--generator", "random",
        "--metrics", "relative_displacement", "--random-starts", "--seed", "4", "--quiet"]
RUN = [*BASE, "--exposures", "10"]
LONG = [*BASE, "--exposures", "60"]  # (long enough to be interrupted mid-run)
ONE = [*BASE, "--exposures", "1"]


def _spawn(args: list[str]) -> subprocess.Popen[str]:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    code = "import sys; from alice_gym.cli.app import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    return [{k: v for k, v in r.items() if k != "wall_time"}
            for r in csv.DictReader(path.open())]


def _wait_for_rows(proc: subprocess.Popen[str], record: Path, n: int) -> None:
    deadline = time.monotonic() + 120
    while len(_rows(record)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run made no progress"
        time.sleep(0.05)


def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path):
    whole = tmp_path / "whole"
    assert main([*RUN, "--out", str(whole)]) == 0
    out = tmp_path / "killed"
    proc = _spawn([*RUN, "--out", str(out)])
    _wait_for_rows(proc, out / "record.csv", 3)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 3 <= len(_rows(out / "record.csv")) < 10
    assert not (out / "library.json").exists()
    assert main([*RUN, "--out", str(out)]) == 2  # a non-empty folder: refused without --resume
    assert main([*BASE, "--exposures", "1", "--out", str(out), "--resume"]) == 2  # below done
    assert main([*RUN, "--out", str(out), "--resume"]) == 0
    assert _rows(out / "record.csv") == _rows(whole / "record.csv")
    assert (out / "library.json").read_text() == (whole / "library.json").read_text()
    assert not (out / "checkpoint").exists()
    assert main([*RUN, "--out", str(out), "--resume"]) == 0  # complete: nothing to do


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_prints_one_line_and_keeps_progress(tmp_path, signum, code):
    out = tmp_path / "run"
    proc = _spawn([*LONG, "--out", str(out)])
    _wait_for_rows(proc, out / "record.csv", 2)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "--resume" in err
    done = len(_rows(out / "record.csv"))
    assert 2 <= done < 60
    assert main([*BASE, "--exposures", str(done + 2), "--out", str(out), "--resume"]) == 0
    assert len(_rows(out / "record.csv")) == done + 2


def test_a_second_writer_exits_2_and_mixes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    proc = _spawn([*RUN, "--out", str(out)])
    _wait_for_rows(proc, out / "record.csv", 1)
    assert main([*RUN, "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "another run is writing" in err and len(err.strip().splitlines()) == 1
    assert proc.wait(timeout=120) == 0
    assert len(_rows(out / "record.csv")) == 10


def test_overwrite_replaces_the_folder_whole(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "growth.png").write_bytes(b"stale")
    args = [*ONE, "--out", str(out)]
    assert main(args) == 2
    assert main([*args, "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "config.json", "library.json", "record.csv"]


def test_output_may_not_be_an_input(tmp_path, capsys):
    out = tmp_path / "run"
    assert main([*ONE, "--out", str(out)]) == 0
    again = [*ONE, "--library", str(out / "library.json"), "--out", str(out), "--overwrite"]
    assert main(again) == 2
    assert "library.json" in capsys.readouterr().err
    assert (out / "library.json").exists()


STREAM = ["alice", "stream", "--scenarios", "move-one:seed=5..9", "--platform", "robots",
          "--generator", "random", "--exposures", "2", "--compare", "--quiet"]  # fmt: skip


def _stream_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    return [{k: v for k, v in r.items() if k != "wall_time"}
            for r in csv.DictReader(path.open())]


def test_stream_sigkill_then_resume_equals_an_uninterrupted_stream(tmp_path):
    whole = tmp_path / "whole"
    assert main([*STREAM, "--out", str(whole)]) == 0
    out = tmp_path / "killed"
    proc = _spawn([*STREAM, "--out", str(out)])
    deadline = time.monotonic() + 120
    while len(_stream_rows(out / "stream.csv")) < 7:  # into the second condition
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 7 <= len(_stream_rows(out / "stream.csv")) < 20
    assert main([*STREAM, "--out", str(out), "--resume"]) == 0
    assert _stream_rows(out / "stream.csv") == _stream_rows(whole / "stream.csv")
    for name in ("library-carried.json", "library-carried-no-history.json"):
        assert (out / name).read_text() == (whole / name).read_text()
    assert main([*STREAM, "--out", str(out), "--resume"]) == 0  # complete: nothing to do


def test_resume_refuses_other_exposures_for_a_stream_and_more_for_a_complete_run(tmp_path,
                                                                                  capsys):
    out = tmp_path / "stream"
    short = [*STREAM[:-2], "--quiet"]  # (without --compare: one condition)
    assert main([*short, "--out", str(out)]) == 0
    changed = [a if a != "2" else "3" for a in short]  # --exposures 3
    assert main([*changed, "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "exposures" in err and len(err.strip().splitlines()) == 1
    run_out = tmp_path / "run"
    assert main([*ONE, "--out", str(run_out)]) == 0
    assert main([*BASE, "--exposures", "3", "--out", str(run_out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "complete with 1 exposures" in err and "--library" in err
