"""Bad input to every ``alice-gym`` sub-command: exit 2, one line, nothing written.

One table per sub-command: usage errors, empty paths named as the
argument they are, out-of-range and non-finite numbers, conflicting
``--env-kwargs`` / ``--generator-kwargs``.  Rows marked ``early`` must fail
before any environment is built (``make_env`` is a tripwire there).  Plus the
API side of the same rules and the grid of very large tables.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

import alice_gym.core.reproduce
import alice_gym.suite.imitate
from alice_gym.cli.app import main
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.viz import MAX_GRID_INTERVALS, grid_step, new_axes

M = ["--metrics", "relative_displacement"]
SOLVE = ["solve", "report-run1", *M]
PLOT = ["plot", "report-run1"]
IMITATE = ["imitate", "report-run1", "--platform", "robots", *M, "--no-video"]
RUN = ["alice", "run", "report-run1", "--platform", "robots", "--generator", "random", *M,
       "--exposures", "1", "--quiet"]
STREAM = ["alice", "stream", "--scenarios", "move-one:seed=1", "--platform", "robots",
          "--generator", "random", "--exposures", "1", "--quiet"]
LONG = "red=relative_displacement+mirror_rotation,green=relative_displacement+mirror_rotation,blue="
EARLY, LATE = True, False

#: sub-command -> rows of (argv, a text the one error line must hold, fails before any env?)
#: ``OUT`` is replaced by a fresh path in the test's folder.
TABLES: dict[str, list[tuple[list[str], str, bool]]] = {
    "subgoals": [
        (["subgoals", ""], "argument 'DEMO': is an empty path", EARLY),
        (["subgoals", " "], "argument 'DEMO': is an empty path", EARLY),
        (["subgoals", "no-such.csv"], "'report-run1' or 'report-run2'", EARLY),
        (["subgoals"], "the following arguments are required: demo", EARLY),
        (["subgoals", "report-run1", "--granularity", "finest"], "--granularity", EARLY),
        (["subgoals", "report-run1", "--direction-threshold", "-1"], "'--direction-threshold'",
         EARLY),
        (["subgoals", "report-run1", "--direction-threshold", "nan"],
         "argument --direction-threshold: expected a finite number, got 'nan'", EARLY),
        (["subgoals", "report-run1", "--rotation-threshold", "0"], "'--rotation-threshold'", EARLY),
        (["subgoals", "report-run1", "--rotation-threshold", "ten"], "expected a number, got 'ten'",
         EARLY),
        # numbers of options are read as in files: no underscores, no non-ASCII digits
        (["subgoals", "report-run1", "--direction-threshold", "1_0"], "got '1_0'", EARLY),
        (["subgoals", "report-run1", "--rotation-threshold", "٣"], "got '٣'", EARLY),
        (["subgoals", "report-run1", "--rotation-threshold", "1e999"], "too large", EARLY),
        (["subgoals", "report-run1", "--bogus"], "unrecognized arguments: --bogus", EARLY),
    ],
    "solve": [
        (["solve", "", *M, "--out", "OUT"], "argument 'DEMO_OR_SCENARIO': is an empty path",
         EARLY),
        ([*SOLVE, "--start", "", "--out", "OUT"], "argument '--start': is an empty path", EARLY),
        ([*SOLVE, "--start", "no-such-start.csv", "--out", "OUT"], "no-such-start.csv", EARLY),
        (["solve", "report-run1", "--metrics", "", "--out", "OUT"], "'--metrics'", EARLY),
        (["solve", "report-run1", "--metrics", "warp", "--out", "OUT"], "'--metrics'", EARLY),
        ([*SOLVE, "--order", "random", "--out", "OUT"], "--order", EARLY),
        # an --out that names a folder (trailing slash) is not silently the file before it
        ([*SOLVE, "--out", "OUT/"], "names a folder; expected a file name", EARLY),
        ([*SOLVE, "--out", "OUT" + "x" * 300], "longer than the file system allows", EARLY),
        ([*SOLVE, "--on-blocked", "ignore", "--out", "OUT"], "--on-blocked", EARLY),
        (SOLVE, "the following arguments are required: --out", EARLY),
    ],
    "plot": [
        (["plot", "", "--out", "OUT"], "argument 'DEMO_OR_SCENARIO': is an empty path", EARLY),
        ([*PLOT, "--start", "", "--out", "OUT"], "argument '--start': is an empty path", EARLY),
        ([*PLOT, "--metrics", "rotation", "--metrics", "rotaton", "--out", "OUT"], "rotaton",
         EARLY),
        ([*PLOT, "--metrics", "", "--out", "OUT"], "'--metrics'", EARLY),
        ([*PLOT, "--granularity", "coarsest", "--out", "OUT"], "--granularity", EARLY),
    ],
    "scenarios": [
        (["scenarios", "extra"], "unrecognized arguments: extra", EARLY),
        (["nonsense"], "invalid choice: 'nonsense'", EARLY),
    ],
    "imitate": [
        (["imitate", "", "--platform", "robots", *M, "--out", "OUT"],
         "argument 'SCENARIO': is an empty path", EARLY),
        ([*IMITATE, "--start", "", "--out", "OUT"], "argument '--start': is an empty path", EARLY),
        ([*IMITATE, "--env-kwargs", '{"scenario": "report-run2"}', "--out", "OUT"],
         "key 'scenario' is set by SCENARIO", EARLY),
        ([*IMITATE, "--env-kwargs", '{"metrics": "absolute_displacement"}', "--out", "OUT"],
         "key 'metrics' is set by --metrics", EARLY),
        ([*IMITATE, "--env-kwargs", '{"granularity": "end"}', "--out", "OUT"],
         "key 'granularity' is set by --granularity", EARLY),
        ([*IMITATE, "--granularity", "fine", "--env-kwargs", '{"granularity": "end"}', "--out",
          "OUT"], "argument '--env-kwargs'", EARLY),
        ([*IMITATE, "--env-kwargs", '{"imitator_start": "random"}', "--out", "OUT"],
         "key 'imitator_start' is set by --start", EARLY),
        ([*IMITATE, "--env-kwargs", '{"render_mode": "human"}', "--out", "OUT"],
         "key 'render_mode' is set by --no-video", EARLY),
        ([*IMITATE, "--env-kwargs", "[]", "--out", "OUT"], "'--env-kwargs'", EARLY),
        ([*IMITATE, "--env-kwargs", '{"bogus": 1}', "--out", "OUT"], "'--env-kwargs'", LATE),
        (["imitate", "report-run1", "--platform", "submarine", *M, "--out", "OUT"], "--platform",
         EARLY),
        ([*IMITATE, "--controller", "telepathy", "--out", "OUT"],
         "argument '--controller': unknown generating mechanism 'telepathy'", EARLY),
        ([*IMITATE, "--controller", "sb3:", "--out", "OUT"],
         "argument '--controller': is an empty path", EARLY),
        ([*IMITATE, "--controller", "sb3:no-such-model.zip", "--out", "OUT"],
         "argument '--controller'", EARLY),
        ([*IMITATE, "--env-kwargs", '{"max_episode_steps": ' + "9" * 5000 + "}", "--out", "OUT"],
         "argument '--env-kwargs': not valid JSON here: an integer of more than 4300 digits",
         EARLY),
    ],
    "alice stream": [
        ([*STREAM, "--compare", "--fresh-library", "--out", "OUT"], "'--compare'", EARLY),
        ([*STREAM, "--max-entries", "0", "--out", "OUT"], "'--max-entries': must be >= 1", EARLY),
        (["alice", "stream", "--scenarios", "nope:seed=1", *STREAM[4:], "--out", "OUT"], "nope",
         EARLY),
        (["alice", "stream", "--scenarios", "swap:seed=4..1", *STREAM[4:], "--out", "OUT"],
         "range", EARLY),
        (["alice", "stream", "--scenarios", "seed=3", *STREAM[4:], "--out", "OUT"],
         "before any scenario", EARLY),
        ([*STREAM, "--env-kwargs", '{"control": "commands"}', "--out", "OUT"],
         "'--env-kwargs': key 'control' is set by --control", EARLY),
        ([*STREAM, "--overwrite", "--resume", "--out", "OUT"], "cannot be given together", EARLY),
        ([*STREAM, "--key-mode", "object", "--control", "wheels", "--out", "OUT"], "key_mode",
         LATE),
    ],
    "alice run": [
        ([*RUN, "--overwrite", "--resume", "--out", "OUT"], "cannot be given together", EARLY),
        ([*RUN, "--checkpoint-every", "0", "--out", "OUT"], "checkpoint", EARLY),
        (["alice", "run", "", "--platform", "robots", "--generator", "random", *M,
          "--exposures", "1", "--out", "OUT"], "argument 'SCENARIO': is an empty path", EARLY),
        ([*RUN, "--exposures", "0", "--out", "OUT"], "'--exposures': must be >= 1", EARLY),
        ([*RUN, "--exposures", "-5", "--out", "OUT"], "'--exposures': must be >= 1", EARLY),
        ([*RUN, "--exposures", "1.5", "--out", "OUT"], "--exposures: expected an integer", EARLY),
        ([*RUN, "--seed", "-1", "--out", "OUT"], "'--seed': must be >= 0", EARLY),
        ([*RUN, "--max-steps", "0", "--out", "OUT"], "'--max-steps': must be >= 1", EARLY),
        ([*RUN, "--max-steps", "-3", "--out", "OUT"], "'--max-steps': must be >= 1", EARLY),
        ([*RUN, "--threshold", "-0.1", "--out", "OUT"], "'--threshold': must be finite", EARLY),
        ([*RUN, "--threshold", "nan", "--out", "OUT"], "--threshold: expected a finite number",
         EARLY),
        ([*RUN, "--threshold", "inf", "--out", "OUT"], "--threshold: expected a finite number",
         EARLY),
        ([*RUN, "--generator", "nope", "--out", "OUT"], "unknown generating mechanism", EARLY),
        ([*RUN, "--generator", "sb3:model.zip", "--generator-kwargs", '{"path": "other.zip"}',
          "--out", "OUT"], "key 'path' is set by --generator", EARLY),
        ([*RUN, "--generator-kwargs", '"text"', "--out", "OUT"], "'--generator-kwargs'", EARLY),
        ([*RUN, "--generator", "sb3:", "--out", "OUT"], "'--generator': is an empty path", EARLY),
        ([*RUN, "--generator", "sb3:no-such-model.zip", "--out", "OUT"], "'--generator'", EARLY),
        ([*RUN, "--generator", "sb3", "--generator-kwargs", '{"path": "no-such-model.zip"}',
          "--out", "OUT"], "'--generator-kwargs'", EARLY),
        ([*RUN, "--metrics", "warp", "--out", "OUT"], "warp", LATE),
        ([*RUN, "--generator-kwargs", '{"min_length": ' + "9" * 5000 + "}", "--out", "OUT"],
         "argument '--generator-kwargs': not valid JSON here: an integer of more than 4300 digits",
         EARLY),
        ([*RUN, "--max-steps", "99999999999999999999", "--out", "OUT"],
         "'--max-steps': must be an integer in [1, 100000], got 99999999999999999999", EARLY),
        ([*RUN, "--max-steps", "100000000", "--out", "OUT"],
         "'--max-steps': must be an integer in [1, 100000], got 100000000", EARLY),
        ([*RUN, "--exposures", "100001", "--out", "OUT"],
         "'--exposures': must be an integer in [1, 100000], got 100001", EARLY),
        ([*RUN, "--generator", "sb3:robots-commands", "--generator-kwargs",
          '{"deterministic": "false"}', "--out", "OUT"],
         "deterministic must be a JSON boolean, true or false, got 'false'", EARLY),
        # the shipped model on an environment whose observation it was not trained on
        ([*RUN, "--control", "commands", "--generator", "sb3:robots-commands", "--env-kwargs",
          '{"obs_mode": "pixels"}', "--out", "OUT"],
         "robots-commands/model.zip' was trained with obs_mode='state'; the environment has "
         "obs_mode='pixels'", LATE),
        ([*RUN, "--control", "commands", "--generator", "sb3:robots-commands", "--env-kwargs",
          '{"match_orientation": true}', "--out", "OUT"],
         "robots-commands/model.zip' was trained with match_orientation=False", LATE),
        (["alice", "run", "report-run1"], "the following arguments are required", EARLY),
    ],
    "alice plot": [
        (["alice", "plot", ""], "argument 'DIR': is an empty path", EARLY),
        (["alice", "plot", "no-such-run"], "record.csv", EARLY),
        (["alice", "plot", "no-such-run", "--out", "OUT.txt"], "'.txt'", EARLY),
        (["alice", "plot", "no-such-run", "--out", ""], "argument '--out': is an empty path",
         EARLY),
        (["alice"], "the following arguments are required: ACTION", EARLY),
    ],
}
ROWS = [(command, *row) for command, rows in TABLES.items() for row in rows]
IDS = [f"{command}-{i}" for command, rows in TABLES.items() for i in range(len(rows))]


@pytest.mark.parametrize("command, argv, expected, early", ROWS, ids=IDS)
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, capsys, monkeypatch, command,
                                                       argv, expected, early):
    monkeypatch.chdir(tmp_path)  # relative names (no-such-run, ...) resolve in the test folder
    argv = [str(tmp_path / a.replace("OUT", "out")) + ("/" if a.endswith("/") else "")
            if a.startswith("OUT") else a for a in argv]
    if early:
        def tripwire(*args, **kwargs):
            raise AssertionError(f"{command}: an environment was built before the error")

        monkeypatch.setattr(alice_gym.suite.imitate, "make_env", tripwire)
    code = main(argv)
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("alice-gym: error: "), err
    assert expected in lines[0]
    assert "Traceback" not in err and out == ""
    assert list(tmp_path.iterdir()) == []  # no output file, no staging folder


def test_usage_errors_are_one_line_from_the_console_script(tmp_path):
    exe = Path(sys.executable).with_name("alice-gym")
    for argv in (["solve", "report-run1"], ["alice", "run", "report-run1", "--exposures", "x"]):
        res = subprocess.run([str(exe), *argv], capture_output=True, text=True, cwd=tmp_path)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith("alice-gym: error: ") and "--help" in res.stderr
    assert os.listdir(tmp_path) == []


def test_help_exits_0(capsys):
    assert main(["alice", "run", "--help"]) == 0
    assert "--generator-kwargs" in capsys.readouterr().out


# --- the API behind the command line ---------------------------------------------------------

@pytest.mark.parametrize("kwargs, message", [
    ({"env_kwargs": {"granularity": "end"}}, "key 'granularity' is set by granularity"),
    ({"env_kwargs": {"scenario": "report-run2"}}, "key 'scenario' is set by source"),
    ({"env_kwargs": {"render_mode": None}}, "key 'render_mode' is set by video"),
    ({"env_kwargs": {"max_episode_steps": 5}, "max_steps": 10}, "set by max_steps"),
])
def test_imitate_api_rejects_conflicting_env_kwargs(tmp_path, monkeypatch, kwargs, message):
    def tripwire(*args, **kw):
        raise AssertionError("environment built despite the conflict")

    monkeypatch.setattr(alice_gym.suite.imitate, "make_env", tripwire)
    with pytest.raises(ConfigurationError, match=message) as info:
        alice_gym.suite.imitate.imitate("report-run1", "robots", "relative_displacement",
                                  tmp_path / "out", **kwargs)
    assert info.value.argument == "env_kwargs"
    assert list(tmp_path.iterdir()) == []


def test_write_core_figures_checks_every_spec_first(tmp_path, monkeypatch):
    from alice_gym.cli.common import resolve_source
    from alice_gym.core import scenarios
    from alice_gym.core.errors import MetricSpecError
    from alice_gym.core.reproduce import slug, write_core_figures

    src = resolve_source("report-run1")
    with pytest.raises(MetricSpecError, match="rotaton"):
        write_core_figures(src, tmp_path / "figs", metrics=["rotation", "rotaton"])
    assert list(tmp_path.iterdir()) == []
    # long specs that differ only at the end get different file names
    a, b = LONG + "relative_displacement+rotation", LONG + "relative_displacement+orientation"
    assert slug(a) != slug(b) and max(len(slug(a)), len(slug(b))) <= 100
    assert slug("relative_displacement+rotation") == "relative-displacement-rotation"  # unchanged
    assert all(len(slug(s)) < 100 for s in scenarios.load("report-run2").metrics)
    # should two different specs ever share a file name, that is an error, not an overwrite
    monkeypatch.setattr(alice_gym.core.reproduce, "slug", lambda text: "same")
    with pytest.raises(ConfigurationError, match="would both write recipe-same.json"):
        write_core_figures(src, tmp_path / "figs", metrics=["rotation", "orientation"])
    write_core_figures(src, tmp_path / "figs", metrics=["rotation", " rotation"])  # a repeat
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "demonstration.png", "recipe-same.json", "recipe-same.png", "start.png"]


def test_plot_draws_a_repeated_spec_once(tmp_path, capsys):
    assert main([*PLOT, "--metrics", "relative_displacement+rotation", "--metrics",
                 "relative_displacement + rotation", "--out", str(tmp_path / "f")]) == 0
    printed = capsys.readouterr().out.split()
    assert len(printed) == len(set(printed)) == 4


# --- numbers at the edges: a very large table ------------------------------------------------

@pytest.mark.parametrize("extent", [0.01, 0.5, 0.6, 0.61, 1.0, 2.0, 5.0, 100.0, 1e6])
def test_grid_has_a_bounded_number_of_ticks(extent):
    step = grid_step(extent)
    assert extent / step <= MAX_GRID_INTERVALS + 1e-9
    if extent <= 0.05 * MAX_GRID_INTERVALS:
        assert step == 0.05  # the report's 5 cm grid
    else:
        assert extent / step > MAX_GRID_INTERVALS / 2.5  # not coarser than needed


def test_axes_of_a_100_m_table_have_a_dozen_ticks():
    ax = new_axes(SimpleNamespace(width=100.0, height=100.0))  # type: ignore[arg-type]
    assert 2 <= len(ax.get_xticks()) <= MAX_GRID_INTERVALS + 1
    assert 2 <= len(ax.get_yticks()) <= MAX_GRID_INTERVALS + 1
    assert ax.get_xticklabels()[1].get_text() == f"{ax.get_xticks()[1] * 100:.0f}"  # cm


def test_largest_table_plots_and_a_larger_one_is_a_range_error(tmp_path, capsys):
    from alice_gym.core.workspace import MAX_TABLE_SIZE

    rows = "0.0,red,0.10,0.40,0.0\n0.1,red,0.10,0.35,0.0\n0.2,red,0.12,0.30,0.0\n"
    big = tmp_path / "big.csv"
    big.write_text(f"# workspace: {MAX_TABLE_SIZE!r}x{MAX_TABLE_SIZE!r}\n"
                   f"time,object,x,y,theta\n{rows}")
    assert main(["plot", str(big), *M, "--out", str(tmp_path / "figs")]) == 0
    assert (tmp_path / "figs" / "recipe-relative-displacement.png").stat().st_size > 1000
    capsys.readouterr()
    huge = tmp_path / "huge.csv"
    huge.write_text(f"# workspace: 100x100\ntime,object,x,y,theta\n{rows}")
    assert main(["plot", str(huge), *M, "--out", str(tmp_path / "no")]) == 2
    err = capsys.readouterr().err
    assert "huge.csv:1" in err and "out of range" in err and err.count("\n") == 1
    assert not (tmp_path / "no").exists()


def test_metric_spec_messages_stay_short(tmp_path, capsys):
    """A huge misspelt spec is quoted, cut to a readable length, not echoed whole."""
    for spec in ("x" * 5000, f"red={'x' * 5000},*=rotation", f"{'x' * 5000}=rotation",
                 f"2*{'y' * 5000}", f"relative_position({'1' * 5000})"):
        assert main(["solve", "report-run1", "--metrics", spec, "--out",
                     str(tmp_path / "r.json")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and len(err) < 600, err[:200]
    assert list(tmp_path.iterdir()) == []


def _run_folder(folder: Path, rows: str, config: str | None = None) -> Path:
    folder.mkdir()
    (folder / "record.csv").write_text("exposure,library_size,mean_metric,final_metric,hits\n"
                                       + rows)
    (folder / "config.json").write_text(config or '{"format": "alice-gym/alice-run", '
                                        '"version": 1, "generator": "random"}')
    return folder


@pytest.mark.parametrize("rows, config, message", [
    ("0,1,0.5,0.4,0\n0,2,0.3,0.2,1\n", None, "record.csv:3: exposure 0 does not follow"),
    ("0,1,0.5,0.4,0\n1,1_0,0.3,0.2,1\n", None, "record.csv:3: library_size: expected an integer"),
    ("0,٣,0.5,0.4,0\n", None, "record.csv:2: library_size: expected an integer (an optional sign and at most 15 ASCII digits 0-9), got '٣'"),
    ("0,-4,0.5,0.4,0\n", None, "record.csv:2: library_size: must be >= 0"),
    ("0,1e308,0.5,0.4,0\n", None, "record.csv:2: library_size: expected an integer"),
    ("0,1,0.5,0.4\n", None, "record.csv:2: expected 5 comma-separated fields, got 4"),
    ("0,1,-0.5,0.4,0\n", None, "record.csv:2: mean_metric: a metric value must be >= 0"),
    ("0,1,0.5,inf,0\n", None, "record.csv:2: final_metric: expected a finite number"),
    ("0,1,0.5,0.4,0\n", '{"format": 3}', "config.json: 'format' must be 'alice-gym/alice-run'"),
    ("0,1,0.5,0.4,0\n", '{"version": 1.0}', "config.json: unsupported version 1.0"),
])
def test_alice_plot_rejects_a_damaged_run_folder(tmp_path, capsys, rows, config, message):
    run = _run_folder(tmp_path / "run", rows, config)
    assert main(["alice", "plot", str(run), "--out", str(tmp_path / "g.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "g.png").exists()


def test_alice_plot_draws_an_all_nan_metric_quietly(tmp_path, capsys):
    """``nan`` (no finite metric in an exposure) is what the loop writes: drawn, no warning."""
    import warnings

    run = _run_folder(tmp_path / "run", "0,1,nan,nan,0\n1,2,nan,0.2,1\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        assert main(["alice", "plot", str(run), "--out", str(tmp_path / "g.png")]) == 0
    assert (tmp_path / "g.png").is_file() and capsys.readouterr().err == ""
