"""``alice-gym imitate``: outputs, exit statuses, and cultural transmission (report 7.1)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from alice_gym.cli.app import main
from alice_gym.core.demonstration import Demonstration


def test_imitate_writes_everything_and_chains(tmp_path, capsys):
    gen1 = tmp_path / "gen1"
    code = main(["imitate", "report-run2", "--platform", "robots", "--metrics",
                 "relative_displacement", "--out", str(gen1)])
    assert code == 0
    for name in ("commands.json", "imitation.csv", "summary.json", "commands.png",
                 "behaviour.png"):
        assert (gen1 / name).stat().st_size > 0
    assert (gen1 / "video.mp4").exists() or (gen1 / "video.gif").exists()
    commands = json.loads((gen1 / "commands.json").read_text())
    assert commands["platform"] == "robots" and set(commands["robots"]) == {"red", "green", "blue"}
    capture = Demonstration.load(gen1 / "imitation.csv")
    dt = np.diff(capture.times)
    np.testing.assert_allclose(dt, 1 / 240.0, rtol=1e-6)  # at the capture rate
    # the captured imitation is a demonstration for the next imitator: cultural transmission
    gen2 = tmp_path / "gen2"
    code = main(["imitate", str(gen1 / "imitation.csv"), "--platform", "manipulator",
                 "--metrics", "absolute_displacement", "--no-video", "--out", str(gen2)])
    assert code == 0
    summary = json.loads((gen2 / "summary.json").read_text())
    assert summary["success"]
    # absolute displacement: the blocks end where the first imitator's robots ended
    final = Demonstration.load(gen2 / "imitation.csv").poses[-1, :, :2]
    np.testing.assert_allclose(final, capture.poses[-1, :, :2], atol=0.01)


def test_imitate_exit_1_when_falling_short(tmp_path):
    out = tmp_path / "short"
    code = main(["imitate", "report-run1", "--platform", "robots", "--metrics",
                 "relative_displacement", "--no-video", "--out", str(out),
                 "--env-kwargs", '{"max_episode_steps": 10}'])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is False and summary["subgoals_achieved"] < summary["n_subgoals"]


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["imitate", "report-run1", "--platform", "robots", "--metrics", "relative_displacement+rotation"],
         "orientation"),
        (["imitate", "nowhere.csv", "--platform", "robots", "--metrics", "relative_displacement"],
         "report-run1"),
        (["imitate", "report-run1", "--platform", "robots", "--metrics", "jump"], "absolute_displacement"),
    ],
)
def test_imitate_bad_input_exits_2_without_output(tmp_path, capsys, argv, expected):
    out = tmp_path / "out"
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("value, expected", [("{bad", "not valid JSON"), ('[1]', "JSON object"),
                                             ('{"no_such_argument": 1}', "no_such_argument")])
def test_imitate_bad_env_kwargs_exit_2(tmp_path, capsys, value, expected):
    out = tmp_path / "out"
    code = main(["imitate", "report-run1", "--platform", "robots", "--metrics",
                 "relative_displacement", "--env-kwargs", value, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_imitate_with_a_block_at_the_edge_writes_a_summary(tmp_path):
    """A footprint pressed to an edge must not crash the capture (exit 0 or 1, never 2)."""
    start = tmp_path / "start.csv"
    # green 1 mm from the right edge: the robots press against it
    start.write_text("object,x,y,theta\nred,0.22,0.38,0.0\ngreen,0.459,0.07,0.0\n"
                     "blue,0.38,0.22,0.0\n")
    out = tmp_path / "edge"
    code = main(["imitate", "report-run1", "--platform", "robots", "--metrics",
                 "relative_displacement", "--start", str(start), "--no-video", "--out", str(out)])
    assert code in (0, 1)
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["per_subgoal"][0]["residuals"]) == {"red", "green", "blue"}
    Demonstration.load(out / "imitation.csv")


def test_imitate_with_a_generating_mechanism_as_controller(tmp_path):
    out = tmp_path / "rs"
    code = main(["imitate", "report-run1", "--platform", "robots", "--metrics",
                 "relative_displacement", "--granularity", "end", "--no-video",
                 "--controller", "random_search", "--out", str(out)])
    assert code in (0, 1)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "random_search" and summary["steps"] > 0
    code = main(["imitate", "report-run1", "--platform", "robots", "--metrics",
                 "relative_displacement", "--controller", "telepathy", "--out", str(tmp_path / "x")])
    assert code == 2 and not (tmp_path / "x").exists()


def test_imitate_order_search_unblocks_a_start(tmp_path):
    """--order search: from this start green's target is under blue, so the scripted
    controller's default order (red, green, blue) falls short on the manipulator; the searched
    order moves blue first."""
    start = tmp_path / "start.csv"
    start.write_text("object,x,y,theta\nred,0.11991725,0.18077175,1.13312084\n"
                     "green,0.29643579,0.18854621,1.79242911\nblue,0.42759457,0.2117012,2.77062134\n")
    results = {}
    for order, controller in (("dependency", "scripted"), ("search", "scripted"),
                              ("dependency", "analytic"), ("search", "analytic")):
        out = tmp_path / f"{order}-{controller}"
        code = main(["imitate", "report-run1", "--platform", "manipulator", "--metrics",
                     "relative_displacement+rotation", "--granularity", "end", "--start", str(start),
                     "--no-video", "--order", order, "--controller", controller, "--out", str(out)])
        summary = json.loads((out / "summary.json").read_text())
        results[order, controller] = (code, summary["success"], summary["order"])
    assert results["dependency", "scripted"] == (1, False, ["red", "green", "blue"])
    assert results["search", "scripted"] == (0, True, ["red", "blue", "green"])
    # the analytic mechanism as controller: where its recipe is blocked it falls back to the
    # rearranging plan (alice_gym.core.rearrange), so it places green in either order
    assert results["dependency", "analytic"] == (0, True, None)
    assert results["search", "analytic"] == (0, True, None)
