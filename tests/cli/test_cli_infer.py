"""``alice-gym infer``: the table, the JSON file and the error cases."""

from __future__ import annotations

import json

import numpy as np
from strategies import FOOTPRINTS, OBJECTS, make_task

from alice_gym.cli.app import main
from alice_gym.core.demonstration import Demonstration


def _files(tmp_path, demos):
    paths = []
    for k, d in enumerate(demos):
        p = tmp_path / f"demo{k}.csv"
        d.save(p)
        paths.append(str(p))
    return paths


def _error(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("alice-gym: error: "), err
    return err[0]


def test_infer_prints_the_table_and_writes_json(tmp_path, capsys):
    paths = _files(tmp_path, make_task("absolute_displacement", "orientation", 3, seed=9))
    out = tmp_path / "inferred.json"
    assert main(["infer", *paths, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "spec: red=absolute_displacement+orientation" in text
    assert "AMBIGUOUS" in text  # green and blue never move
    doc = json.loads(out.read_text())
    assert doc["format"] == "alice-gym/metric-inference"
    assert doc["spec"].startswith("red=absolute_displacement+orientation,")
    assert set(doc["ambiguous"]) == {"green", "blue"}
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_infer_a_scenario_spec(capsys):
    assert main(["infer", "triangle:seed=1,demonstrations=3"]) == 0
    text = capsys.readouterr().out
    assert "blue=relative_position" in text


def test_one_demonstration_names_the_argument(tmp_path, capsys):
    paths = _files(tmp_path, make_task("relative_displacement", "rotation", 1, seed=1))
    assert main(["infer", *paths]) == 2
    line = _error(capsys)
    assert "'DEMO'" in line and "at least 2 demonstrations" in line


def test_different_objects(tmp_path, capsys):
    d = make_task("relative_displacement", "rotation", 2, seed=1)
    other = Demonstration(("red", "green", "cyan"), d[1].times, d[1].poses, FOOTPRINTS)
    paths = _files(tmp_path, [d[0], other])
    assert main(["infer", *paths]) == 2
    assert "same objects" in _error(capsys)


def test_mismatched_steps(tmp_path, capsys):
    from alice_gym.core.scenarios import min_jerk

    d = make_task("relative_displacement", "rotation", 1, seed=5)[0]
    n = len(d.times)
    t = np.concatenate([d.times, d.times[-1] + d.times[1:]])
    poses = np.concatenate([d.poses, np.repeat(d.poses[-1:], n - 1, axis=0)])
    poses[n:, 1, 0] += 0.06 * min_jerk((t[n:] - t[n] - 0.3) / 0.8)
    longer = Demonstration(OBJECTS, t, poses, FOOTPRINTS)
    paths = _files(tmp_path, [d, longer])
    assert main(["infer", *paths]) == 2
    assert "numbers of effect steps" in _error(capsys)


def test_missing_file_bad_candidate_and_bad_out(tmp_path, capsys):
    paths = _files(tmp_path, make_task("relative_displacement", "rotation", 2, seed=1))
    assert main(["infer", paths[0], str(tmp_path / "nope.csv")]) == 2
    assert "nope.csv" in _error(capsys)
    assert main(["infer", *paths, "--candidates", "rotation,bogus"]) == 2
    assert "--candidates" in _error(capsys)
    assert main(["infer", *paths, "--out", str(tmp_path)]) == 2  # a directory
    assert "--out" in _error(capsys)
    assert main(["infer", *paths, "--out", str(tmp_path / "x.txt")]) == 2
    assert "--out" in _error(capsys)
    assert main(["infer", *paths, "--confidence", "2"]) == 2
    assert "--confidence" in _error(capsys)
    assert not (tmp_path / "x.txt").exists()


def test_a_scenario_with_one_demonstration(capsys):
    assert main(["infer", "triangle:seed=1"]) == 2
    assert "at least 2 demonstrations" in _error(capsys)
