"""``alice-gym alice run`` and ``alice-gym alice plot`` through :func:`alice_gym.cli.main`."""

from __future__ import annotations

import csv
import json

import pytest

from alice_gym.alice import CorrespondenceLibrary
from alice_gym.cli.app import main

RUN = ["alice", "run", "report-run1", "--platform", "robots", "--generator", "random",
       "--metrics", "relative_displacement", "--granularity", "end", "--exposures", "2",
       "--quiet"]  # fmt: skip


def test_run_and_plot(tmp_path, capsys):
    dirs = []
    for seed in (0, 1):
        out = tmp_path / f"seed{seed}"
        assert main([*RUN, "--seed", str(seed), "--out", str(out)]) == 0
        rows = list(csv.DictReader((out / "record.csv").open()))
        assert [int(r["exposure"]) for r in rows] == [0, 1]
        config = json.loads((out / "config.json").read_text())
        assert config["seed"] == seed and config["generator"] == "random" and config["history"]
        lib = CorrespondenceLibrary.load(out / "library.json")
        assert len(lib) == int(rows[-1]["library_size"]) >= 1
        dirs.append(str(out))
    other = tmp_path / "nohist"
    assert main([*RUN, "--no-history", "--out", str(other)]) == 0
    assert json.loads((other / "config.json").read_text())["history"] is False
    png = tmp_path / "growth.png"
    assert main(["alice", "plot", *dirs, str(other), "--out", str(png)]) == 0
    assert png.stat().st_size > 1000
    assert "3 runs in 2 groups" in capsys.readouterr().out
    assert main(["alice", "plot", dirs[0]]) == 0  # default: DIR/growth.png
    assert (tmp_path / "seed0" / "growth.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "change, message",
    [
        (["--generator", "nope"], "unknown generating mechanism"),
        (["--exposures", "0"], "--exposures"),
        (["--metrics", "no_such_metric"], "no_such_metric"),
        (["--generator-kwargs", "{bad"], "--generator-kwargs"),
        (["--generator-kwargs", '{"bogus": 1}'], "bad arguments"),
        (["--max-steps", "0"], "--max-steps"),
    ],
)
def test_bad_run_input_exits_2(tmp_path, capsys, change, message):
    args = list(RUN)
    for flag, value in zip(change[::2], change[1::2]):
        if flag in args:
            args[args.index(flag) + 1] = value
        else:
            args += [flag, value]
    out = tmp_path / "out"
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("alice-gym: error:") and message in err and err.count("\n") == 1
    assert not (out / "record.csv").exists()


def test_bad_plot_input_exits_2(tmp_path, capsys):
    assert main(["alice", "plot", str(tmp_path), "--out", str(tmp_path / "g.png")]) == 2
    assert "record.csv" in capsys.readouterr().err
    (tmp_path / "record.csv").write_text("exposure,library_size\n0,1\n")
    (tmp_path / "config.json").write_text("{}")
    assert main(["alice", "plot", str(tmp_path), "--out", str(tmp_path / "g.png")]) == 2
    assert "malformed record" in capsys.readouterr().err
    assert not (tmp_path / "g.png").exists()


def test_unknown_scenario_exits_2(tmp_path, capsys):
    args = list(RUN)
    args[2] = "no-such-scenario"
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    assert "no-such-scenario" in capsys.readouterr().err


STREAM = ["alice", "stream", "--scenarios", "move-one:seed=5..6", "--platform", "manipulator",
          "--generator", "analytic", "--exposures", "1", "--quiet"]  # fmt: skip


def test_stream_writes_every_file(tmp_path, capsys):
    out = tmp_path / "stream"
    assert main([*STREAM, "--shuffle", "3", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "growth.png",
                                                     "library.json", "stream.csv"]
    rows = list(csv.DictReader((out / "stream.csv").open()))
    assert [r["condition"] for r in rows] == ["carried", "carried"]
    assert sorted(r["scenario"] for r in rows) == ["move-one:seed=5", "move-one:seed=6"]
    lib = CorrespondenceLibrary.load(out / "library.json")
    assert len(lib) == int(rows[-1]["library_size"]) >= 1
    assert lib.key_config["key_mode"] == "object"
    config = json.loads((out / "config.json").read_text())
    assert config["format"] == "alice-gym/alice-stream" and config["shuffle"] == 3
    assert "carried: 2 demonstrations" in capsys.readouterr().out
    fresh = tmp_path / "fresh"
    assert main([*STREAM, "--fresh-library", "--out", str(fresh)]) == 0
    rows = list(csv.DictReader((fresh / "stream.csv").open()))
    assert all(r["condition"] == "fresh" and r["library_size"] == r["entries_added"]
               for r in rows)


def test_stream_compare_writes_each_library(tmp_path):
    out = tmp_path / "compare"
    assert main([*STREAM, "--compare", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {
        "config.json", "growth.png", "stream.csv", "library-carried.json",
        "library-carried-no-history.json"}
    rows = list(csv.DictReader((out / "stream.csv").open()))
    assert len(rows) == 8


@pytest.mark.parametrize("change, message", [
    (["--compare", "--fresh-library"], "--compare"),
    (["--max-entries", "0"], "--max-entries"),
    (["--scenarios", "nope:seed=1"], "nope"),
    (["--scenarios", "swap:seed=4..1"], "range"),
    (["--key-mode", "object", "--control", "cartesian"], "key_mode"),
    (["--env-kwargs", '{"control": "commands"}'], "--env-kwargs"),
])
def test_bad_stream_input_exits_2(tmp_path, capsys, change, message):
    args = list(STREAM)
    for flag, value in zip(change[::2], change[1::2]):
        if flag in args:
            args[args.index(flag) + 1] = value
        elif flag in ("--compare", "--fresh-library"):
            args.append(flag)
            if value.startswith("--"):
                args.append(value)
        else:
            args += [flag, value]
    out = tmp_path / "out"
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_run_defaults_to_intended_metrics_and_takes_env_kwargs(tmp_path):
    out = tmp_path / "rot"
    assert main(["alice", "run", "rotate-all:seed=1", "--platform", "robots", "--control",
                 "commands", "--generator", "analytic", "--exposures", "1", "--env-kwargs",
                 '{"match_orientation": true}', "--quiet", "--out", str(out)]) == 0
    config = json.loads((out / "config.json").read_text())
    assert "rotation" in config["metrics"]
    rows = list(csv.DictReader((out / "record.csv").open()))
    assert rows[0]["success"] == "1"


def _saved_library(tmp_path, control, platform="robots", metrics="relative_displacement"):
    out = tmp_path / f"made-{control}"
    args = ["alice", "run", "report-run1", "--platform", platform, "--generator", "random",
            "--metrics", metrics, "--granularity", "end", "--exposures", "1", "--quiet",
            "--out", str(out)]  # fmt: skip
    if control != "low":
        args += ["--control", control]
    assert main(args) == 0
    return out / "library.json"


@pytest.mark.parametrize("made, used", [("commands", "low"), ("low", "commands")])
def test_library_of_another_control_level_is_refused_naming_the_file(tmp_path, capsys, made,
                                                                      used):
    lib = _saved_library(tmp_path, made)
    args = [*RUN, "--library", str(lib), "--out", str(tmp_path / "out")]
    if used != "low":
        args += ["--control", used]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "library.json" in err and "control" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_library_of_other_widths_is_refused_naming_the_file(tmp_path, capsys):
    """An old-style library (empty key_config) with 3-wide actions on the robots (6 wide)."""
    lib = CorrespondenceLibrary(0.02)
    lib.create([0.0] * 12, [[0.1, 0.2, 0.3]])
    path = tmp_path / "old.json"
    lib.save(path)
    assert main([*RUN, "--library", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "old.json" in err and "3 wide" in err and len(err.splitlines()) == 1


def test_threshold_with_library_is_applied(tmp_path):
    lib = _saved_library(tmp_path, "low")
    out = tmp_path / "again"
    assert main([*RUN, "--library", str(lib), "--threshold", "0.05", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["threshold"] == 0.05
    assert CorrespondenceLibrary.load(out / "library.json").threshold == 0.05


def test_stored_sequences_are_cut_to_max_steps(tmp_path):
    """A library sequence longer than --max-steps is replayed only up to it."""
    from alice_gym.alice.loop import run
    from alice_gym.suite.imitate import make_env

    env = make_env("robots", scenario="report-run1", metrics="relative_displacement",
                   granularity="end")
    first = run(env, "random", exposures=1, seed=0, progress=False, max_steps_per_subgoal=30)
    second = run(env, "random", exposures=1, seed=0, progress=False, max_steps_per_subgoal=4,
                 library=first.library, history=False)
    env.close()
    row = second.rows[0]
    assert row["hits"] >= 1
    assert row["actions"] <= 4 * (second.rows[0]["subgoals_achieved"] + 10)
    needing = len(row["subgoal_metrics"]) - row["already_achieved"]
    assert row["actions"] <= 4 * needing
