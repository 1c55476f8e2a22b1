"""The output-folder policy (refusal, overwrite, resume, lock, inputs) and interruption."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from alice_gym.core.errors import ConfigurationError
from alice_gym.core.outputs import (
    LOCK_NAME,
    Interrupted,
    OutputFolder,
    check_output_not_input,
    interruptible,
)

ROOT = Path(__file__).resolve().parents[2]

#: a child that takes the lock on argv[1], prints "locked", then waits for stdin to close
_HOLDER = textwrap.dedent("""
    import sys
    from alice_gym.core.outputs import OutputFolder
    with OutputFolder(sys.argv[1], resume=True):
        print("locked", flush=True)
        sys.stdin.read()
""")


def _holder(folder: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(folder)], cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
    return proc


def _fill(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "old.txt").write_text("old")
    (folder / "sub").mkdir()
    (folder / "sub" / "deep.txt").write_text("deep")


# --------------------------------------------------------------------------- refusal and flags


def test_overwrite_and_resume_together_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="--overwrite and --resume") as info:
        OutputFolder(tmp_path / "out", overwrite=True, resume=True)
    assert "\n" not in str(info.value) and info.value.argument == "--out"


def test_a_missing_folder_is_created_and_locked(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b"
    folder = OutputFolder(out)
    assert not folder.held and not out.exists()  # nothing happens before the block
    with folder:
        assert folder.held
        assert folder.path == out.resolve() and out.is_dir() and not folder.resuming
        assert (out / LOCK_NAME).read_text().strip() == str(os.getpid())
        (out / "result.txt").write_text("x")
    assert not folder.held and (out / "result.txt").read_text() == "x"
    assert not (out / LOCK_NAME).exists()  # the lock file goes with the lock


def test_a_non_empty_folder_is_refused_without_a_flag(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _fill(out)
    with pytest.raises(ConfigurationError) as info:
        with OutputFolder(out):
            pass
    text = str(info.value)
    assert str(out) in text and "--overwrite" in text and "--resume" in text
    assert "\n" not in text
    assert sorted(p.name for p in out.iterdir()) == ["old.txt", "sub"]  # nothing written


def test_only_the_lock_file_does_not_count(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).write_text("12345\n")  # left by a killed run
    with OutputFolder(out) as folder:
        assert not folder.resuming


def test_overwrite_empties_the_folder_whole(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _fill(out)
    with OutputFolder(out, overwrite=True) as folder:
        assert not folder.resuming
        assert [p.name for p in out.iterdir()] == [LOCK_NAME]


def test_resume_on_a_missing_or_empty_folder_starts_fresh(tmp_path: Path) -> None:
    with OutputFolder(tmp_path / "new", resume=True) as folder:
        assert not folder.resuming
    (tmp_path / "empty").mkdir()
    with OutputFolder(tmp_path / "empty", resume=True, marker="config.json") as folder:
        assert not folder.resuming


def test_resume_on_a_folder_with_contents_continues_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _fill(out)
    with OutputFolder(out, resume=True) as folder:
        assert folder.resuming
    assert (out / "old.txt").read_text() == "old"  # progress is never deleted


def test_resume_needs_the_marker(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _fill(out)
    with pytest.raises(ConfigurationError, match="not a run folder of this command"):
        with OutputFolder(out, resume=True, marker="config.json"):
            pass
    (out / "config.json").write_text("{}")
    with OutputFolder(out, resume=True, marker="config.json") as folder:
        assert folder.resuming


def test_an_error_inside_leaves_no_folder_it_created(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with OutputFolder(out):
            raise RuntimeError("boom")
    assert not out.exists()


def test_an_error_inside_keeps_progress(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with OutputFolder(out):
            (out / "part.csv").write_text("1")
            raise RuntimeError("boom")
    assert (out / "part.csv").read_text() == "1"


def test_a_file_is_not_a_folder(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigurationError, match="expected a directory"):
        OutputFolder(tmp_path / "file")


def test_relative_and_absolute_paths_are_the_same_folder(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    folder = OutputFolder("runs/../runs/one")
    assert folder.path == (tmp_path / "runs" / "one").resolve()
    monkeypatch.chdir("/")
    with folder:  # resolved once, at construction: the later cwd does not matter
        (folder.path / "x").write_text("x")
    assert (tmp_path / "runs" / "one" / "x").is_file()
    _fill(tmp_path / "abs")
    for path in ("abs", str(tmp_path / "abs")):
        monkeypatch.chdir(tmp_path)
        with pytest.raises(ConfigurationError, match="is not empty"):
            with OutputFolder(path):
                pass


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(names=st.sets(st.sampled_from(["a.txt", "b", ".hidden", "config.json", "cells"]),
                     max_size=4),
       flag=st.sampled_from(["none", "overwrite", "resume"]))
def test_the_rules_as_a_property(tmp_path: Path, names: set[str], flag: str) -> None:
    out = tmp_path / f"p{len(list(tmp_path.iterdir()))}"
    out.mkdir()
    for name in names:
        (out / name).write_text(name)
    kwargs = {"overwrite": flag == "overwrite", "resume": flag == "resume"}
    if names and flag == "none":
        with pytest.raises(ConfigurationError, match="is not empty"):
            with OutputFolder(out, **kwargs):
                pass
        assert {p.name for p in out.iterdir()} == names
        return
    with OutputFolder(out, **kwargs) as folder:
        assert folder.resuming == (flag == "resume" and bool(names))
    left = {p.name for p in out.iterdir()}
    assert left == (set() if flag == "overwrite" else names)


# --------------------------------------------------------------------------- inputs


def test_an_output_folder_that_is_an_input_is_refused(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    with pytest.raises(ConfigurationError) as info:
        with OutputFolder(data, inputs=[data], argument="--out-dir"):
            pass
    assert str(data) in str(info.value) and info.value.argument == "--out-dir"


def test_an_output_folder_holding_an_input_file_is_refused(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("runs").mkdir()
    Path("runs/model.zip").write_bytes(b"PK")
    with pytest.raises(ConfigurationError, match="holds the input 'runs/model.zip'"):
        with OutputFolder(str(tmp_path / "runs"), overwrite=True, inputs=["runs/model.zip"]):
            pass
    assert Path("runs/model.zip").read_bytes() == b"PK"  # overwrite did not run


def test_an_unrelated_input_is_fine(tmp_path: Path) -> None:
    (tmp_path / "in.csv").write_text("x")
    with OutputFolder(tmp_path / "out", inputs=[tmp_path / "in.csv"]):
        pass


def test_a_single_output_file_that_is_an_input_is_refused(tmp_path: Path, monkeypatch) -> None:
    model = tmp_path / "m" / "model.zip"
    model.parent.mkdir()
    model.write_bytes(b"PK")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigurationError, match="--markdown") as info:
        check_output_not_input("m/./model.zip", [str(model)], argument="--markdown")
    assert "model.zip" in str(info.value)
    (tmp_path / "link.zip").symlink_to(model)
    with pytest.raises(ConfigurationError):
        check_output_not_input("link.zip", ["m/model.zip"])
    check_output_not_input("m/report.md", ["m/model.zip"])  # no error


# --------------------------------------------------------------------------- the lock


def test_a_second_writer_in_this_process_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with OutputFolder(out):
        with pytest.raises(ConfigurationError, match=rf"another run is writing to .*pid {os.getpid()}"):
            with OutputFolder(out, resume=True):
                pass
        assert (out / LOCK_NAME).exists()  # the refused writer left the lock alone


def test_two_processes_one_wins(tmp_path: Path) -> None:
    out = tmp_path / "out"
    holder = _holder(out)
    try:
        loser = subprocess.run([sys.executable, "-c", _HOLDER, str(out)], cwd=ROOT,
                               input="", capture_output=True, text=True)
        assert loser.returncode != 0 and "locked" not in loser.stdout
        assert f"another run is writing to {str(out.resolve())!r} (pid {holder.pid})" in loser.stderr
    finally:
        assert holder.stdin is not None
        holder.stdin.close()
        assert holder.wait() == 0
    with OutputFolder(out, resume=True):  # free once the winner is done
        pass


def test_a_lock_left_by_a_sigkilled_process_does_not_block(tmp_path: Path) -> None:
    out = tmp_path / "out"
    holder = _holder(out)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    assert (out / LOCK_NAME).read_text().strip() == str(holder.pid)  # the file stays ...
    with OutputFolder(out) as folder:  # ... but not the lock; only the lock file: not resuming
        assert not folder.resuming
        assert (out / LOCK_NAME).read_text().strip() == str(os.getpid())


# --------------------------------------------------------------------------- interruption


def test_interrupted_exit_codes() -> None:
    assert Interrupted(signal.SIGINT, "h").exit_code == 130
    assert Interrupted(signal.SIGTERM, "h").exit_code == 143
    assert Interrupted(signal.SIGTERM, "resume with: x --resume").hint == "resume with: x --resume"


def test_sigterm_raises_interrupted_and_handlers_are_restored() -> None:
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with pytest.raises(Interrupted) as info:
        with interruptible("resume with: go --resume"):
            os.kill(os.getpid(), signal.SIGTERM)
            signal.pause()  # the handler raises before this returns
    assert info.value.signum == signal.SIGTERM and info.value.exit_code == 143
    assert info.value.hint == "resume with: go --resume"
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_keyboard_interrupt_becomes_interrupted() -> None:
    with pytest.raises(Interrupted) as info:
        with interruptible("again"):
            raise KeyboardInterrupt
    assert info.value.exit_code == 130 and info.value.hint == "again"


def test_outside_the_main_thread_nothing_is_installed() -> None:
    seen: list[object] = []

    def work() -> None:
        before = signal.getsignal(signal.SIGTERM)
        with interruptible("x"):
            seen.append(signal.getsignal(signal.SIGTERM) is before)

    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    assert seen == [True]


def test_the_command_line_prints_one_line_and_exits_130(tmp_path: Path) -> None:
    script = textwrap.dedent("""
        import sys
        from alice_gym.cli import app
        from alice_gym.core.outputs import interruptible

        def slow(args):
            with interruptible("resume with: alice-gym slow --resume"):
                print("started", flush=True)
                sys.stdin.read()
            return 0

        parser = app.build_parser
        def build():
            p = parser()
            sub = next(a for a in p._actions if a.dest == "command")
            sub.add_parser("slow").set_defaults(func=slow)
            return p
        app.build_parser = build
        sys.exit(app.main(["slow"]))
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "started"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate()
    assert proc.returncode == 130
    assert err.splitlines() == ["alice-gym: interrupted: resume with: alice-gym slow --resume"]


def test_an_interruption_inside_a_step_is_not_taken_for_a_fault(monkeypatch):
    """A signal that lands inside ``env.step`` ends the run: the step's guard against diverged
    physics (``except Exception``) must not swallow :class:`Interrupted`."""
    import signal

    import gymnasium as gym

    import alice_gym  # noqa: F401
    from alice_gym.core.outputs import Interrupted

    env = gym.make("Jabberwocky-Robots-v0").unwrapped
    env.reset(seed=0)

    def interrupted(*_args, **_kwargs):
        raise Interrupted(signal.SIGINT, "resume with: ...")

    monkeypatch.setattr(env.embodiment, "step", interrupted)
    with pytest.raises(Interrupted):
        env.step(env.action_space.sample())
    env.close()
