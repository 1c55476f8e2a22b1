"""Demonstration data type and its CSV files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from alice_gym.core.demonstration import (
    Demonstration,
    format_csv,
    read_csv,
    read_start_csv,
    write_csv,
    write_start_csv,
)
from alice_gym.core.errors import DemonstrationError, InputError, WorkspaceError
from alice_gym.core.types import check_poses_array
from alice_gym.core.workspace import Workspace

OBJECTS = ("red", "green", "blue")
FOOTPRINTS = np.array([[0.10, 0.08], [0.08, 0.05], [0.08, 0.05]])
START = np.array([[0.12, 0.38, 0.0], [0.12, 0.10, 0.3], [0.40, 0.16, -1.0]])


def make_demo(n_frames: int = 6, seed: int = 0) -> Demonstration:
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.001, 0.01, n_frames)) / 3.0
    poses = np.repeat(START[None], n_frames, axis=0)
    poses = poses + rng.normal(0, 0.002, poses.shape)
    return Demonstration(OBJECTS, times, poses, FOOTPRINTS)


def write(tmp_path: Path, text: str, name: str = "demo.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


GOOD = """# units: cm deg
# footprints: red=0.10x0.08,green=0.08x0.05
# workspace: 0.5x0.5
time,object,x,y,theta
0.0,red,12,38,0
0.0,green,12,10,90
0.1,red,12,37,10
0.1,green,13,10,90
"""


# ------------------------------------------------------------------ the data type


def test_properties_and_accessors() -> None:
    demo = make_demo(5)
    assert demo.n_frames == 5 and demo.n_objects == 3
    assert demo.index("green") == 1
    assert demo.frame(-1).shape == (3, 3)
    assert demo.footprint("red") == (0.10, 0.08)
    assert demo.trajectory("blue").shape == (5, 3)
    assert demo.duration == pytest.approx(demo.times[-1] - demo.times[0])
    with pytest.raises(DemonstrationError, match="unknown object 'yellow'"):
        demo.index("yellow")
    with pytest.raises(DemonstrationError, match="out of range"):
        demo.frame(5)


def test_arrays_are_read_only_and_copies_validate() -> None:
    demo = make_demo()
    with pytest.raises(ValueError):
        demo.poses[0, 0, 0] = 1.0
    moved = demo.with_poses(demo.poses + [0.01, 0.0, 0.0])
    assert np.allclose(moved.poses[:, :, 0], demo.poses[:, :, 0] + 0.01)
    with pytest.raises(WorkspaceError):
        demo.with_poses(demo.poses + [1.0, 0.0, 0.0])


def test_angles_are_wrapped() -> None:
    poses = np.repeat(START[None], 2, axis=0)
    poses[1, 0, 2] = 3 * math.pi / 2
    demo = Demonstration(OBJECTS, [0.0, 1.0], poses, FOOTPRINTS)
    assert demo.poses[1, 0, 2] == pytest.approx(-math.pi / 2)
    assert np.all(demo.poses[..., 2] > -math.pi) and np.all(demo.poses[..., 2] <= math.pi)


@pytest.mark.parametrize(
    ("kwargs", "match", "exc"),
    [
        ({"objects": ()}, "at least one object", DemonstrationError),
        ({"objects": ("red", "red", "blue")}, "duplicate", DemonstrationError),
        ({"objects": ("red", "gr,een", "blue")}, "without commas", DemonstrationError),
        ({"times": [0.0]}, "at least 2 frames", DemonstrationError),
        ({"times": [0.0, 0.0]}, "strictly increasing", DemonstrationError),
        ({"times": [0.0, math.nan]}, "NaN", DemonstrationError),
        ({"poses": np.full((2, 3, 3), math.nan)}, "NaN", DemonstrationError),
        ({"poses": np.zeros((2, 3, 2))}, "shape", DemonstrationError),
        ({"footprints": [[0.1, 0.08], [0.08, -0.05], [0.08, 0.05]]}, "positive",
         DemonstrationError),
        ({"footprints": [[0.1, 0.08]]}, "shape", DemonstrationError),
        ({"poses": np.repeat(START[None], 2, 0) + [[[0.45, 0, 0], [0, 0, 0], [0, 0, 0]]]},
         "outside", WorkspaceError),
        ({"poses": np.repeat(np.array([[0.2, 0.2, 0], [0.22, 0.2, 0], [0.4, 0.4, 0]])[None],
                             2, 0)}, "overlap", WorkspaceError),
    ],
)
def test_constructor_rejects(kwargs: dict, match: str, exc: type) -> None:
    args = {"objects": OBJECTS, "times": [0.0, 0.1], "poses": np.repeat(START[None], 2, 0),
            "footprints": FOOTPRINTS}
    args.update(kwargs)
    if "objects" in kwargs and len(args["objects"]) != 3:
        args["poses"] = np.zeros((2, 0, 3)) if not args["objects"] else args["poses"]
    with pytest.raises(exc, match=match) as info:
        Demonstration(**args)
    assert info.value.argument is not None  # names the argument at fault


def test_off_table_names_frame_and_object() -> None:
    poses = np.repeat(START[None], 3, 0)
    poses[2, 1, 1] = 0.01  # green's footprint sticks out at the bottom in frame 3
    with pytest.raises(WorkspaceError, match=r"'green' at frame 3 \(time 2\.0 s\)"):
        Demonstration(OBJECTS, [0.0, 1.0, 2.0], poses, FOOTPRINTS)


def test_overlap_only_checked_in_first_frame() -> None:
    poses = np.repeat(START[None], 2, 0)
    poses[1, 1, :2] = poses[1, 0, :2]  # green on top of red later: allowed (a capture)
    Demonstration(OBJECTS, [0.0, 1.0], poses, FOOTPRINTS)


# ------------------------------------------------------------------ CSV round trips


def test_save_load_round_trip_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    poses = np.repeat(START[None], 50, 0) + rng.normal(0, 0.01, (50, 3, 3))
    times = np.cumsum(rng.uniform(1e-4, 1e-2, 50)) + 1 / 3
    ws = Workspace(0.5, 0.6)
    fps = FOOTPRINTS + rng.uniform(0, 1e-3, FOOTPRINTS.shape)
    demo = Demonstration(OBJECTS, times, poses, fps, ws)
    path = tmp_path / "d.csv"
    demo.save(path)
    back = Demonstration.load(path)
    assert back == demo
    assert np.array_equal(back.poses, demo.poses) and np.array_equal(back.times, demo.times)
    assert back.workspace == ws and np.array_equal(back.footprints, fps)
    assert back.source == str(path)
    assert not (back == demo.with_poses(demo.poses + [1e-9, 0, 0]))


def test_cm_deg_round_trip_is_close(tmp_path: Path) -> None:
    demo = make_demo(8)
    path = tmp_path / "d.csv"
    write_csv(demo, path, units="cm deg")
    assert path.read_text().startswith("# units: cm deg\n")
    back = read_csv(path)
    assert np.allclose(back.poses, demo.poses, atol=1e-12, rtol=0)


def test_units_comment_and_override(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD)
    demo = read_csv(path)
    assert demo.objects == ("red", "green")
    assert np.allclose(demo.poses[1, 0], [0.12, 0.37, math.radians(10)])
    assert np.allclose(demo.poses[0, 1, 2], math.pi / 2)
    assert np.allclose(demo.footprints, [[0.10, 0.08], [0.08, 0.05]])
    with pytest.raises(WorkspaceError):  # read as metres and degrees: 12 m is off the table
        read_csv(path, units="m deg")
    mm = read_csv(write(tmp_path, GOOD.replace("cm deg", "mm rad").replace(",12,", ",120,")
                        .replace(",13,", ",130,").replace(",38,", ",380,")
                        .replace(",37,", ",370,").replace(",10,", ",100,")
                        .replace(",90\n", ",0\n").replace(",10\n", ",0\n"), "mm.csv"))
    assert np.allclose(mm.poses[1, 0, :2], [0.12, 0.37])


def test_default_footprints_and_workspace(tmp_path: Path) -> None:
    text = "time,object,x,y,theta\n0,blue,0.2,0.2,0\n1,blue,0.25,0.2,0\n"
    demo = read_csv(write(tmp_path, text))
    assert demo.footprint("blue") == (0.08, 0.05)
    assert demo.workspace == Workspace()


def test_rows_of_a_frame_may_come_in_any_order(tmp_path: Path) -> None:
    text = ("time,object,x,y,theta\n0,red,0.1,0.1,0\n0,blue,0.3,0.3,0\n"
            "1,blue,0.31,0.3,0\n1,red,0.11,0.1,0\n")
    demo = read_csv(write(tmp_path, text))
    assert np.allclose(demo.poses[1, :, 0], [0.11, 0.31])


def test_format_has_exact_header() -> None:
    lines = format_csv(make_demo(2)).splitlines()
    assert lines[3] == "time,object,x,y,theta"
    assert len(lines) == 4 + 2 * 3


# ------------------------------------------------------------------ CSV errors

HEADER = "time,object,x,y,theta\n"
ROWS = "0,red,0.1,0.1,0\n0,blue,0.3,0.3,0\n1,red,0.11,0.1,0\n1,blue,0.3,0.31,0\n"


@pytest.mark.parametrize(
    ("text", "line", "match", "exc"),
    [
        ("", None, "empty file", DemonstrationError),
        ("\n\n", None, "empty file", DemonstrationError),
        ("time,object,x,y\n" + ROWS, 1, "wrong header", DemonstrationError),
        ("# units: cm\ntime,obj,x,y,theta\n", 2, "expected exactly 'time,object,x,y,theta'",
         DemonstrationError),
        (HEADER, 1, "no data rows", DemonstrationError),
        (HEADER + "0,red,0.1,0.1\n", 2, "expected 5 comma-separated fields", DemonstrationError),
        (HEADER + "0,red,0.1,0.1,0,9\n", 2, "got 6", DemonstrationError),
        (HEADER + "0,red,abc,0.1,0\n", 2, "x: expected a number, got 'abc'", DemonstrationError),
        (HEADER + "zero,red,0.1,0.1,0\n", 2, "time: expected a number", DemonstrationError),
        (HEADER + "0,red,nan,0.1,0\n", 2, "finite", DemonstrationError),
        (HEADER + "0,red,0.1,inf,0\n", 2, "finite", DemonstrationError),
        (HEADER + "0,,0.1,0.1,0\n", 2, "empty object name", DemonstrationError),
        (HEADER + ROWS + "0.5,red,0.1,0.1,0\n0.5,blue,0.3,0.3,0\n", 6, "goes backwards",
         DemonstrationError),
        (HEADER + "0,red,0.1,0.1,0\n0,red,0.1,0.1,0\n", 3, "'red' appears twice",
         DemonstrationError),
        (HEADER + "0,red,0.1,0.1,0\n0,blue,0.3,0.3,0\n1,red,0.11,0.1,0\n2,red,0.1,0.1,0\n"
         "2,blue,0.3,0.3,0\n", 4, r"frame 2 \(time 1\.0 s, lines 4-4\) has no row for object.*"
         r"'blue'", DemonstrationError),
        (HEADER + ROWS + "2,red,0.1,0.1,0\n", 6, "frame 3.*'blue'", DemonstrationError),
        (HEADER + ROWS + "2,red,0.1,0.1,0\n2,blue,0.3,0.3,0\n2,yellow,0.3,0.1,0\n", 8,
         "'yellow' is not in the first frame", DemonstrationError),
        (HEADER + "0,red,0.1,0.1,0\n0,blue,0.3,0.3,0\n", None, "at least 2 frames",
         DemonstrationError),
        ("# units: furlongs deg\n" + HEADER + ROWS, 1,
         r"unknown or repeated unit 'furlongs'.*'m', 'cm' or 'mm'.*'rad' or 'deg'",
         DemonstrationError),
        ("# units: cm cm\n" + HEADER + ROWS, 1, "repeated", DemonstrationError),
        ("# unit: cm\n" + HEADER + ROWS, 1, "did you mean '# units:'", DemonstrationError),
        ("# footprints: red=0.1by0.08\n" + HEADER + ROWS, 1, "malformed footprint",
         DemonstrationError),
        ("# footprints: red0.1x0.08\n" + HEADER + ROWS, 1, "malformed footprint",
         DemonstrationError),
        ("# footprints: red=0.1x-0.08\n" + HEADER + ROWS, 1, "positive", DemonstrationError),
        ("# footprints: yellow=0.1x0.08\n" + HEADER + ROWS, 1, "unknown object",
         DemonstrationError),
        ("# workspace: 0.5\n" + HEADER + ROWS, 1, "malformed workspace", DemonstrationError),
        (HEADER + ROWS + "# late comment\n", 6, "before the header", DemonstrationError),
        (HEADER + ROWS + "2,red,0.1,0.1,0\n2,blue,0.3,0.49,0\n", 7, "'blue' at frame 3",
         WorkspaceError),
        (HEADER + "0,red,0.1,0.1,0\n0,blue,0.12,0.1,0\n1,red,0.1,0.1,0\n1,blue,0.3,0.3,0\n",
         None, "overlap", WorkspaceError),
    ],
)
def test_bad_csv_is_rejected_with_file_and_line(
    tmp_path: Path, text: str, line: int | None, match: str, exc: type
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(exc, match=match) as info:
        Demonstration.load(path)
    err = info.value
    assert err.path == str(path)
    assert str(path) in str(err)
    if line is not None:
        assert err.line == line
        assert f"{path}:{line}:" in str(err)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DemonstrationError, match="no such file") as info:
        read_csv(tmp_path / "nope.csv")
    assert info.value.path == str(tmp_path / "nope.csv")


def test_units_argument_is_validated(tmp_path: Path) -> None:
    path = write(tmp_path, HEADER + ROWS)
    with pytest.raises(DemonstrationError, match="argument 'units'.*'cm'"):
        read_csv(path, units="cm grad")


def test_load_rejects_liberty_arguments_for_csv(tmp_path: Path) -> None:
    path = write(tmp_path, HEADER + ROWS)
    with pytest.raises(DemonstrationError, match="station_map applies to Polhemus"):
        Demonstration.load(path, station_map={1: "red"})


def test_load_unrecognised_content(tmp_path: Path) -> None:
    with pytest.raises(DemonstrationError, match="cannot tell the format"):
        Demonstration.load(write(tmp_path, "hello world\n", "x.bin"))


# ------------------------------------------------------------------ start configuration


def test_start_csv_round_trip_and_order(tmp_path: Path) -> None:
    path = tmp_path / "start.csv"
    write_start_csv(path, OBJECTS, START)
    objects, poses = read_start_csv(path)
    wrapped = check_poses_array(START, ndim=2)  # what every reader stores
    assert objects == OBJECTS and np.array_equal(poses, wrapped)
    objects, poses = read_start_csv(path, objects=("blue", "red", "green"))
    assert objects == ("blue", "red", "green")
    assert np.array_equal(poses, wrapped[[2, 0, 1]])
    write_start_csv(path, OBJECTS, START, units="cm deg")
    assert np.allclose(read_start_csv(path)[1], START, atol=1e-12)
    read_start_csv(path, workspace=Workspace(), footprints=FOOTPRINTS)


@pytest.mark.parametrize(
    ("text", "objects", "match", "exc"),
    [
        ("object,x,y\nred,0.1,0.1\n", None, "wrong header", DemonstrationError),
        ("object,x,y,theta\nred,0.1,0.1\n", None, "expected 4", DemonstrationError),
        ("object,x,y,theta\nred,0.1,x,0\n", None, "y: expected a number", DemonstrationError),
        ("object,x,y,theta\nred,0.1,0.1,0\nred,0.2,0.2,0\n", None, "given twice",
         DemonstrationError),
        ("object,x,y,theta\nred,0.1,0.1,0\n", ("red", "blue"), "no row for object.*'blue'",
         DemonstrationError),
        ("object,x,y,theta\nred,0.1,0.1,0\nblue,0.3,0.3,0\n", ("red",), "unknown object 'blue'",
         DemonstrationError),
        ("# units: cm rad\nobject,x,y,theta\nred,10,10,0\nblue,12,10,0\n", None, "overlap",
         WorkspaceError),
    ],
)
def test_bad_start_csv(tmp_path: Path, text: str, objects: tuple | None, match: str,
                       exc: type) -> None:
    path = write(tmp_path, text, "start.csv")
    with pytest.raises(exc, match=match) as info:
        read_start_csv(path, objects, workspace=Workspace())
    assert isinstance(info.value, InputError) and info.value.path == str(path)
