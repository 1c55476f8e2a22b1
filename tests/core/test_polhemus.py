"""Polhemus LIBERTY ASCII reader and writer."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from alice_gym.core import scenarios
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import DemonstrationError, WorkspaceError
from alice_gym.core.polhemus import read_liberty, write_liberty
from alice_gym.core.workspace import Workspace


def write(tmp_path: Path, text: str, name: str = "capture.txt") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def small_demo(n: int = 10, rate: float = 240.0) -> Demonstration:
    t = np.arange(n) / rate
    poses = np.zeros((n, 3, 3))
    poses[:, 0] = [0.12, 0.38, 0.2]
    poses[:, 1] = [0.12, 0.10, -0.5]
    poses[:, 2] = [0.40, 0.16, 3.0]
    poses[:, 0, 1] -= np.linspace(0, 0.05, n)
    return Demonstration(("red", "green", "blue"), t, poses,
                         [[0.10, 0.08], [0.08, 0.05], [0.08, 0.05]])


def test_round_trip_through_liberty(tmp_path: Path) -> None:
    demo = scenarios.load("report-run1").demonstration
    path = tmp_path / "run1.liberty"
    write_liberty(demo, path)
    back = read_liberty(path)
    assert back.objects == demo.objects
    assert np.allclose(back.times, np.arange(demo.n_frames) / 240.0)
    assert np.allclose(back.poses[..., :2], demo.poses[..., :2], atol=0.6e-6, rtol=0)
    dth = np.angle(np.exp(1j * (back.poses[..., 2] - demo.poses[..., 2])))
    assert np.max(np.abs(dth)) < math.radians(1e-4)
    assert Demonstration.load(path) == back  # detected by content and suffix


def test_inches_rate_and_station_map(tmp_path: Path) -> None:
    demo = small_demo(rate=120.0)
    path = tmp_path / "cap.dat"
    write_liberty(demo, path, {5: "red", 7: "green", 8: "blue"}, length_unit="in", rate_hz=120)
    text = path.read_text()
    assert text.splitlines()[1].split()[0] == "5"
    back = read_liberty(path, {5: "red", 7: "green", 8: "blue"})  # unit and rate from the file
    assert np.allclose(back.poses[..., :2], demo.poses[..., :2], atol=2e-6)
    assert np.allclose(back.times, demo.times)
    forced = read_liberty(path, {5: "red", 7: "green", 8: "blue"}, length_unit="cm",
                          rate_hz=60.0, workspace=Workspace(2, 2),
                          footprints={"red": (0.01, 0.01), "green": (0.01, 0.01),
                                      "blue": (0.01, 0.01)})
    assert np.allclose(forced.poses[..., :2], demo.poses[..., :2] / 2.54, atol=2e-6)
    assert np.array_equal(forced.footprints, np.full((3, 2), 0.01))
    assert np.allclose(forced.times, np.arange(10) / 60.0)


def test_projection_drops_z_elevation_and_roll(tmp_path: Path) -> None:
    text = (" 1  12.0  38.0  5.5  30.0  10.0  -20.0\n"
            " 2  12.0  10.0  1.0  -90.0 45.0  170.0\n"
            " 1  12.5  37.5  5.0  31.0  11.0  -21.0\n"
            " 2  12.0  10.0  1.0  -90.0 45.0  170.0\n")
    demo = read_liberty(write(tmp_path, text))
    assert demo.objects == ("red", "green")
    assert np.allclose(demo.poses[1, 0], [0.125, 0.375, math.radians(31.0)])
    assert np.allclose(demo.poses[0, 1], [0.12, 0.10, -math.pi / 2])
    assert np.allclose(demo.times, [0.0, 1 / 240])


def test_frame_counter_gives_times_with_gaps(tmp_path: Path) -> None:
    demo = small_demo(6)
    path = tmp_path / "c.txt"
    write_liberty(demo, path, frame_counter=True)
    lines = path.read_text().splitlines()
    # drop frame 2 (a lost sample): the counter keeps the gap
    kept = [ln for ln in lines if ln.startswith("#") or ln.split()[1] != "2"]
    back = read_liberty(write(tmp_path, "\n".join(kept) + "\n", "gap.txt"))
    assert np.allclose(back.times, np.array([0, 1, 3, 4, 5]) / 240.0)
    assert back.n_frames == 5


GOOD = " 1 12 38 0 0 0 0\n 2 12 10 0 0 0 0\n 1 12 37 0 0 0 0\n 2 12 10 0 0 0 0\n"


@pytest.mark.parametrize(
    ("text", "kwargs", "line", "match"),
    [
        ("", {}, None, "empty file"),
        ("# only a comment\n", {}, None, "no samples"),
        (" 1 12 38 0 0 0\n", {}, 1, "expected 7 fields"),
        (GOOD + " 1 12 37 0 0 0\n", {}, 5, "expected 7 fields like the first data line"),
        (" 1 12 abc 0 0 0 0\n", {}, 1, "y: expected a number, got 'abc'"),
        (" 1 12 38 0 nan 0 0\n", {}, 1, "azimuth: expected a finite number"),
        (" 1 12 38 x 0 0 0\n", {}, 1, "z: expected a number"),
        (" x 12 38 0 0 0 0\n", {}, 1, "station number"),
        (" 4 12 38 0 0 0 0\n 4 12 37 0 0 0 0\n", {}, 1, "unknown station 4"),
        (GOOD + " 3 30 30 0 0 0 0\n", {"station_map": {1: "red", 2: "green"}}, 5,
         r"unknown station 3; station_map has '1' or '2'"),
        (GOOD, {"station_map": {1: "red", 2: "green", 3: "blue"}}, 1,
         r"station 3 \('blue'\) has no sample in the first frame"),
        (" 1 12 38 0 0 0 0\n 2 12 10 0 0 0 0\n 1 12 37 0 0 0 0\n 1 12 36 0 0 0 0\n"
         " 2 12 10 0 0 0 0\n", {}, 4, r"expected station 2 \('green'\) in frame 2"),
        (GOOD + " 1 12 36 0 0 0 0\n", {}, 5, r"frame 3 .* no sample for station 2"),
        (" 1 12 38 0 0 0 0\n 2 12 10 0 0 0 0\n", {}, None, "at least 2 frames"),
        (GOOD, {"length_unit": "furlong"}, None, r"unknown length unit 'furlong'.*'cm' or 'in'"),
        ("# polhemus-liberty: length_unit=ft\n" + GOOD, {}, 1, r"'cm' or 'in'"),
        ("# polhemus-liberty: speed=3\n" + GOOD, {}, 1, "unknown setting 'speed'"),
        ("# polhemus-liberty: rate_hz=fast\n" + GOOD, {}, 1, "rate_hz: expected a number, got 'fast'"),
        (GOOD, {"rate_hz": -5.0}, None, "positive"),
        (" 1 7 12 38 0 0 0 0\n 2 7 12 10 0 0 0 0\n 1 6 12 37 0 0 0 0\n 2 6 12 10 0 0 0 0\n",
         {}, 3, "frame counter 6 does not increase"),
        (" 1 7 12 38 0 0 0 0\n 2 7 12 10 0 0 0 0\n 1 8 12 37 0 0 0 0\n 2 9 12 10 0 0 0 0\n",
         {}, 4, r"frame 8 .* no sample for station 2"),
        (" 1 x 12 38 0 0 0 0\n", {}, 1, "integer frame counter"),
    ],
)
def test_bad_liberty_is_rejected(tmp_path: Path, text: str, kwargs: dict, line: int | None,
                                 match: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(DemonstrationError, match=match) as info:
        read_liberty(path, **kwargs)
    if "argument" not in str(info.value):
        assert info.value.path == str(path)
    if line is not None:
        assert info.value.line == line
        assert f"{path}:{line}:" in str(info.value)


def test_pose_off_table_names_the_line(tmp_path: Path) -> None:
    text = GOOD + " 1 12 49 0 0 0 0\n 2 12 10 0 0 0 0\n"
    with pytest.raises(WorkspaceError, match="'red' at frame 3") as info:
        read_liberty(write(tmp_path, text))
    assert info.value.line == 5


def test_writer_rejects_off_grid_times(tmp_path: Path) -> None:
    demo = small_demo(4)
    skewed = demo.replace(times=demo.times * 1.5)
    with pytest.raises(DemonstrationError, match="not on a 240 Hz grid"):
        write_liberty(skewed, tmp_path / "x.txt", rate_hz=240.0)
    with pytest.raises(DemonstrationError, match="no station for object"):
        write_liberty(demo, tmp_path / "x.txt", {1: "red"})


def test_load_dispatch_and_argument_checks(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD, "no_suffix")
    assert Demonstration.load(path).objects == ("red", "green")  # by content
    with pytest.raises(DemonstrationError, match="units applies to demonstration CSV"):
        Demonstration.load(path, units="cm deg")
    inches = Demonstration.load(path, length_unit="in", workspace=Workspace(1.5, 1.5))
    assert inches.poses[0, 0, 1] == pytest.approx(38 * 0.0254)
