"""The ``alice-gym`` command line: sub-commands, and bad input (exit 2, one line, no output)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from alice_gym.cli.app import main
from alice_gym.core.recipe import Recipe

GOOD_CSV = """time,object,x,y,theta
0.0,red,0.10,0.40,0.0
0.0,green,0.25,0.40,0.0
0.1,red,0.10,0.35,0.0
0.1,green,0.25,0.40,0.0
0.2,red,0.10,0.30,0.0
0.2,green,0.25,0.40,0.0
"""


def _run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_subgoals_prints_critical_frames(capsys):
    code, out, _ = _run(["subgoals", "report-run1", "--granularity", "end"], capsys)
    assert code == 0
    lines = [ln for ln in out.splitlines() if not ln.startswith("#")]
    assert len(lines) == 2 and lines[0].split("\t")[0] == "0"
    code, out, _ = _run(["subgoals", "report-run2", "--json"], capsys)
    assert json.loads(out)["frames"][0] == 0


def test_solve_writes_a_recipe(tmp_path, capsys):
    out_file = tmp_path / "recipe.json"
    spec = "red=absolute_displacement,green=relative_displacement,blue=relative_position"
    code, out, _ = _run(["solve", "report-run2", "--metrics", spec, "--on-blocked", "plan",
                         "--out", str(out_file)], capsys)
    assert code == 0 and "wrote" in out
    recipe = Recipe.from_json(out_file)
    assert recipe.metrics == spec and recipe.on_blocked == "plan"


def test_solve_a_demonstration_file_with_a_start_file(tmp_path, capsys):
    demo = tmp_path / "demo.csv"
    demo.write_text(GOOD_CSV)
    start = tmp_path / "start.csv"
    start.write_text("# units: cm deg\nobject,x,y,theta\ngreen,30,20,0\nred,10,20,90\n")
    out_file = tmp_path / "r.json"
    code, _, _ = _run(["solve", str(demo), "--start", str(start), "--metrics",
                       "relative_displacement", "--out", str(out_file)], capsys)
    assert code == 0
    recipe = Recipe.from_json(out_file)
    assert recipe.start[0, 0] == pytest.approx(0.10) and recipe.start[1, 0] == pytest.approx(0.30)
    assert recipe.achieved[-1, 0, 1] == pytest.approx(0.20 - 0.10, abs=1e-3)


def test_plot_writes_figures(tmp_path, capsys):
    code, out, _ = _run(["plot", "report-run1", "--metrics", "relative_displacement+rotation",
                         "--out", str(tmp_path)], capsys)
    assert code == 0
    for name in ("demonstration.png", "start.png", "recipe-relative-displacement-rotation.png"):
        assert (tmp_path / name).stat().st_size > 1000


BAD_INPUTS = [
    ("empty.csv", ""),
    ("header.csv", "t,obj,x,y,theta\n0,red,0.1,0.1,0\n"),
    ("nonnumeric.csv", "time,object,x,y,theta\n0,red,abc,0.1,0\n0.1,red,0.1,0.1,0\n"),
    ("nan.csv", "time,object,x,y,theta\n0,red,nan,0.1,0\n0.1,red,0.1,0.1,0\n"),
    ("backwards.csv", "time,object,x,y,theta\n0.2,red,0.1,0.1,0\n0.1,red,0.1,0.1,0\n"),
    ("missing.csv", "time,object,x,y,theta\n0,red,0.1,0.1,0\n0,green,0.3,0.1,0\n"
                    "0.1,red,0.1,0.1,0\n"),
    ("units.csv", "# units: furlong deg\ntime,object,x,y,theta\n0,red,0.1,0.1,0\n"
                  "0.1,red,0.1,0.1,0\n"),
    ("outside.csv", "time,object,x,y,theta\n0,red,0.9,0.1,0\n0.1,red,0.1,0.1,0\n"),
    ("overlap.csv", "time,object,x,y,theta\n0,red,0.1,0.1,0\n0,green,0.11,0.1,0\n"
                    "0.1,red,0.1,0.1,0\n0.1,green,0.3,0.3,0\n"),
]


@pytest.mark.parametrize("name, text", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_demonstration_exits_2_with_one_line_and_no_output(tmp_path, capsys, name, text):
    demo = tmp_path / name
    demo.write_text(text)
    out_file = tmp_path / "recipe.json"
    code, out, err = _run(["solve", str(demo), "--metrics", "relative_displacement",
                           "--out", str(out_file)], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("alice-gym: error:")
    assert name in lines[0]  # names the file
    assert not out_file.exists()


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["solve", "report-run1", "--metrics", "warp_drive", "--out", "X"], "absolute_displacement"),
        (["solve", "no-such-file.csv", "--metrics", "relative_displacement", "--out", "X"],
         "report-run1"),
        (["solve", "report-run1", "--metrics", "purple=relative_displacement", "--out", "X"],
         "'red'"),
    ],
)
def test_bad_arguments_exit_2(tmp_path, capsys, argv, expected):
    argv = [str(tmp_path / a) if a == "X" else a for a in argv]
    code, _, err = _run(argv, capsys)
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "X").exists()


def test_console_script_is_installed(tmp_path):
    exe = Path(sys.executable).with_name("alice-gym")
    assert exe.exists()
    res = subprocess.run([str(exe), "subgoals", "nope.csv"], capture_output=True, text=True,
                         cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.count("\n") == 1
