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
