"""Every ``--out`` of ``alice-gym``: checked before any work, never replacing a FIFO or device.

For each sub-command that writes (``solve``, ``plot``, ``imitate``, ``alice run``,
``alice plot``) and each bad path, the command exits 2
with one line naming ``--out``, creates nothing, and has not started its work:
the first step of the work is replaced by a tripwire that fails the test.
A symlink is written through; an error exit leaves no output folder.
"""

from __future__ import annotations

import json
import os
import stat
import sys
from pathlib import Path

import pytest

import alice_gym.alice.plots
import alice_gym.cli.app
import alice_gym.core.reproduce
import alice_gym.suite.imitate
from alice_gym.cli.app import main
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.recipe import Recipe

M = ["--metrics", "relative_displacement"]
#: sub-command -> (argv before --out, kind of output, the step that starts its work)
COMMANDS = {
    "solve": (["solve", "report-run1", *M], "file", (alice_gym.cli.app, "resolve_source")),
    "plot": (["plot", "report-run1", *M], "dir", (alice_gym.cli.app, "resolve_source")),
    "imitate": (["imitate", "report-run1", "--platform", "robots", *M, "--no-video"], "dir",
                (alice_gym.cli.app, "resolve_source")),
    "alice run": (["alice", "run", "report-run1", "--platform", "robots", "--generator", "random",
                   *M, "--exposures", "1", "--quiet"], "dir", (alice_gym.cli.app, "resolve_source")),
    "alice plot": (["alice", "plot", "RUN"], "figure", (alice_gym.alice.plots, "load_run")),
}
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def _device(tmp_path: Path) -> Path:
    """A character device: a private /dev/full node as root (so a bug cannot harm the real one)."""
    if IS_ROOT:
        node = tmp_path / "full"
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 7))
        return node
    return Path("/dev/full")  # not replaceable by a normal user anyway


def _bad_paths(tmp_path: Path, kind: str) -> dict[str, str]:
    """The bad ``--out`` values for an output of ``kind`` (created in ``tmp_path``)."""
    (tmp_path / "a-file").write_text("keep\n")
    (tmp_path / "a-dir").mkdir()
    os.mkfifo(tmp_path / "fifo")
    os.symlink(tmp_path / "fifo", tmp_path / "link-to-fifo")
    suffix = ".png" if kind == "figure" else ".json"
    cases = {
        "empty": "",
        "blank": "  ",
        "parent is a file": str(tmp_path / "a-file" / f"out{suffix}"),
        "fifo": str(tmp_path / "fifo"),
        "symlink to a fifo": str(tmp_path / "link-to-fifo"),
        "device": str(_device(tmp_path)),
    }
    if Path("/proc/self").is_dir():  # unwritable even for root
        cases["unwritable"] = f"/proc/alice-gym-test/out{suffix}"
    if not IS_ROOT:
        ro = tmp_path / "read-only"
        ro.mkdir()
        ro.chmod(0o500)
        cases["read-only folder"] = str(ro / f"out{suffix}")
    if kind == "dir":
        cases["existing file"] = str(tmp_path / "a-file")
        os.symlink(tmp_path / "nowhere" / "x", tmp_path / "dangling")
        cases["dangling symlink"] = str(tmp_path / "dangling")
    else:
        cases["existing directory"] = str(tmp_path / "a-dir")
        os.symlink(tmp_path / "a-dir", tmp_path / "link-to-dir")
        cases["symlink to a directory"] = str(tmp_path / "link-to-dir")
    if kind == "figure":
        cases["suffix matplotlib cannot write"] = str(tmp_path / "g.txt")
        cases["no suffix"] = str(tmp_path / "growth")
    return cases


def _tree(root: Path) -> dict[str, tuple[int, int]]:
    """Every entry under ``root`` (hidden ones too) with its file type and size."""
    found = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            found[str(p.relative_to(root))] = (stat.S_IFMT(st.st_mode),
                                               st.st_size if stat.S_ISREG(st.st_mode) else 0)
    return found


def _fake_run_folder(folder: Path) -> Path:
    """A minimal run folder of ``alice-gym alice run`` (record.csv and config.json)."""
    folder.mkdir()
    (folder / "record.csv").write_text(
        "exposure,library_size,mean_metric,final_metric\n0,1,0.5,0.4\n1,2,0.3,0.2\n")
    (folder / "config.json").write_text(json.dumps(
        {"generator": "random", "history": True, "seed": 0, "scenario": "report-run1",
         "platform": "robots", "metrics": "relative_displacement"}))
    return folder


_COMMON = ["empty", "blank", "parent is a file", "fifo", "symlink to a fifo", "device",
           "unwritable", "read-only folder"]
CASES = {
    "file": [*_COMMON, "existing directory", "symlink to a directory"],
    "dir": [*_COMMON, "existing file", "dangling symlink"],
    "figure": [*_COMMON, "existing directory", "symlink to a directory",
               "suffix matplotlib cannot write", "no suffix"],
}
ALL_CASES = [(command, case) for command, (_, kind, _) in COMMANDS.items() for case in CASES[kind]]


@pytest.mark.parametrize("command, case", ALL_CASES, ids=[f"{c}: {k}" for c, k in ALL_CASES])
def test_bad_out_exits_2_before_any_work(tmp_path, capsys, monkeypatch, command, case):
    argv, kind, (module, step) = COMMANDS[command]
    cases = _bad_paths(tmp_path, kind)
    if case not in cases:
        pytest.skip(f"{case!r} cannot be arranged here")
    argv = [str(_fake_run_folder(tmp_path / "run")) if a == "RUN" else a for a in argv]

    def tripwire(*args, **kwargs):
        raise AssertionError(f"{command}: work started before --out was checked")

    monkeypatch.setattr(module, step, tripwire)
    before = _tree(tmp_path)
    code = main([*argv, "--out", cases[case]])
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("alice-gym: error: argument '--out'"), err
    assert out == ""
    assert _tree(tmp_path) == before  # nothing created, nothing replaced
    assert stat.S_ISFIFO(os.stat(tmp_path / "fifo").st_mode)
    if case == "device":
        assert stat.S_ISCHR(os.stat(cases[case]).st_mode)


def test_console_script_refuses_a_device(tmp_path):
    """Through the installed script: one line on stderr, exit 2, the device node intact."""
    import subprocess

    device = _device(tmp_path)
    exe = Path(sys.executable).with_name("alice-gym")
    res = subprocess.run([str(exe), "solve", "report-run1", *M, "--out", str(device)],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "device" in res.stderr and "Traceback" not in res.stderr
    assert stat.S_ISCHR(os.stat(device).st_mode)


def test_file_outputs_write_through_a_symlink(tmp_path, capsys):
    """solve and alice plot replace the file a symlink names, never the symlink itself."""
    for name, argv in (("recipe.json", ["solve", "report-run1", *M]),
                       ("growth.png", ["alice", "plot", str(_fake_run_folder(tmp_path / "run"))])):
        target = tmp_path / f"real-{name}"
        target.write_text("old\n")
        link = tmp_path / f"link-{name}"
        os.symlink(target, link)
        assert main([*argv, "--out", str(link)]) == 0, capsys.readouterr().err
        assert link.is_symlink() and os.readlink(link) == str(target)
        assert target.stat().st_size > 100 and target.read_bytes() != b"old\n"
    recipe = Recipe.from_json(tmp_path / "real-recipe.json")
    assert recipe.objects == ("red", "green", "blue") and "relative_displacement" in recipe.metrics


def test_dir_output_through_a_symlink_and_beside_other_files(tmp_path, capsys):
    real = tmp_path / "real"
    real.mkdir()
    (real / "notes.txt").write_text("mine\n")
    os.symlink(real, tmp_path / "link")
    assert main(["plot", "report-run1", *M, "--out", str(tmp_path / "link")]) == 0
    printed = capsys.readouterr().out.split()
    assert (tmp_path / "link").is_symlink()
    assert (real / "notes.txt").read_text() == "mine\n"  # other files are left alone
    assert {Path(p).name for p in printed} == {
        "demonstration.png", "start.png", "recipe-relative-displacement.json",
        "recipe-relative-displacement.png"}
    assert all(Path(p).parent == tmp_path / "link" for p in printed)  # not the staging folder
    assert sorted(p.name for p in real.iterdir()) == sorted(
        ["notes.txt", *(Path(p).name for p in printed)])
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_plot_with_a_misspelt_spec_writes_nothing(tmp_path, capsys):
    out = tmp_path / "figs"
    code = main(["plot", "report-run1", "--metrics", "rotation", "--metrics", "rotaton",
                 "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "rotaton" in err and "--metrics" in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_plot_failing_after_some_figures_leaves_no_output(tmp_path, capsys, monkeypatch):
    """An error after the first figures were drawn: the output folder never appears."""
    real_solve = alice_gym.core.reproduce.solve
    calls = []

    def solve_then_fail(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise ConfigurationError("injected failure", argument="--metrics")
        return real_solve(*args, **kwargs)

    monkeypatch.setattr(alice_gym.core.reproduce, "solve", solve_then_fail)
    out = tmp_path / "figs"
    code = main(["plot", "report-run1", "--metrics", "rotation", "--metrics",
                 "relative_displacement", "--out", str(out)])
    assert code == 2 and "injected failure" in capsys.readouterr().err
    assert len(calls) == 2  # the first spec's figures had been written (to the staging folder)
    assert list(tmp_path.iterdir()) == []


def test_plot_into_an_existing_folder_keeps_it_on_error(tmp_path, capsys):
    out = tmp_path / "figs"
    out.mkdir()
    (out / "old.png").write_bytes(b"old")
    assert main(["plot", "report-run1", "--metrics", "rotaton", "--out", str(out)]) == 2
    assert [p.name for p in out.iterdir()] == ["old.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs"]


def test_alice_run_failing_while_writing_leaves_a_resumable_run(tmp_path, capsys, monkeypatch):
    """alice run writes its progress as it goes: a failure while saving leaves a run folder
    that says it is not complete, and --resume finishes it."""
    import json

    from alice_gym.alice.library import CorrespondenceLibrary

    real_save = CorrespondenceLibrary.save

    def broken_save(self, path):
        Path(path).write_text("partial")
        raise ConfigurationError("injected failure", path=path)

    monkeypatch.setattr(CorrespondenceLibrary, "save", broken_save)
    argv, _, _ = COMMANDS["alice run"]
    out = tmp_path / "run"
    args = [*argv, "--granularity", "end", "--max-steps", "2", "--out", str(out)]
    assert main(args) == 2 and "injected failure" in capsys.readouterr().err
    assert json.loads((out / "config.json").read_text())["status"] == "running"
    assert not (out / "library.json").exists()
    monkeypatch.setattr(CorrespondenceLibrary, "save", real_save)
    assert main(args) == 2 and "--resume" in capsys.readouterr().err  # not silently replaced
    assert main([*args, "--resume"]) == 0
    assert json.loads((out / "config.json").read_text())["status"] == "complete"
    CorrespondenceLibrary.load(out / "library.json")


def test_imitate_failing_while_writing_leaves_no_output(tmp_path, capsys, monkeypatch):
    import alice_gym.core.viz

    def broken_save(fig, path, **kwargs):
        raise ConfigurationError("injected failure", path=path)

    monkeypatch.setattr(alice_gym.core.viz, "save_figure", broken_save)
    argv, _, _ = COMMANDS["imitate"]
    out = tmp_path / "imitation"
    code = main([*argv, "--env-kwargs", '{"max_episode_steps": 10}', "--out", str(out)])
    assert code == 2 and "injected failure" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # commands.json and imitation.csv were staged only


def test_imitate_api_checks_out_before_building_the_environment(tmp_path, monkeypatch):
    (tmp_path / "a-file").write_text("x")

    def tripwire(*args, **kwargs):
        raise AssertionError("environment built before out was checked")

    monkeypatch.setattr(alice_gym.suite.imitate, "make_env", tripwire)
    with pytest.raises(ConfigurationError, match="argument 'out'.*expected a directory"):
        alice_gym.suite.imitate.imitate("report-run1", "robots", "relative_displacement",
                                  tmp_path / "a-file")


def test_long_names_are_checked_first_and_staged_within_the_name_limit(tmp_path, capsys):
    """A name the file system refuses is an --out error before any work (not an OSError
    after it); a long name it accepts gets temporary and staging names that fit too."""
    from alice_gym.core.errors import ConfigurationError
    from alice_gym.core.io import atomic_write_text, check_output_path, staged_output_dir

    with pytest.raises(ConfigurationError, match="longer than the file system allows") as info:
        check_output_path(tmp_path / ("x" * 300), argument="--out", kind="dir")
    assert info.value.argument == "--out" and len(str(info.value)) < 300
    long = tmp_path / ("y" * 250 + ".json")  # fits; ".NAME.XXXXXXXX.tmp" would not
    atomic_write_text(long, "{}\n")
    assert long.read_text() == "{}\n"
    folder = tmp_path / ("z" * 250)
    with staged_output_dir(folder) as scratch:
        (scratch / "a.txt").write_text("a")
    assert (folder / "a.txt").read_text() == "a"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([long.name, folder.name])
    for argv in (["plot", "report-run1", "--metrics", "rotation", "--out", str(folder) + "x" * 10],
                 ["solve", "report-run1", "--metrics", "rotation", "--out", str(long) + "/"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "argument '--out'" in err, err


def test_a_trailing_slash_never_overwrites_the_file_before_it(tmp_path, capsys):
    from alice_gym.core.errors import ConfigurationError
    from alice_gym.core.io import check_output_path

    victim = tmp_path / "notes.json"
    victim.write_text("keep")
    for shown in (f"{victim}/", f"{victim}/.", f"{tmp_path}/"):
        with pytest.raises(ConfigurationError, match="names a folder; expected a file name"):
            check_output_path(shown, argument="--out")
    assert main(["solve", "report-run1", "--metrics", "rotation", "--out", f"{victim}/"]) == 2
    assert victim.read_text() == "keep"
    assert "names a folder" in capsys.readouterr().err


def test_a_report_never_replaces_the_model_it_reports_on(tmp_path, capsys):
    import shutil

    from agents import evaluate as agents_evaluate

    shipped = Path(agents_evaluate.__file__).parent / "trained" / "robots-commands" / "model.zip"
    model = tmp_path / "M" / "model.zip"
    model.parent.mkdir()
    shutil.copy(shipped, model)
    before = model.read_bytes()
    assert agents_evaluate.main([str(model), "--episodes", "1", "--out", str(model)]) == 2
    assert "is the input" in capsys.readouterr().err
    for option in ("--out", "--markdown"):
        assert main(["evaluate", f"sb3:{model}", "--env", "Jabberwocky-Robots-v0", "--control",
                     "commands", "--episodes", "1", option, str(model)]) == 2
        err = capsys.readouterr().err
        assert option in err and ("is the input" in err or "suffix" in err)
    assert model.read_bytes() == before
