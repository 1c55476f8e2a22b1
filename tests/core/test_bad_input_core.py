"""Bad input to the core loaders and functions: one clear project error, never another type.

Table-driven, one table per loader (demonstration CSV, LIBERTY, start CSV,
metric spec, workspace header) plus the wrong-type arguments of the public core
functions.
"""

from __future__ import annotations

import argparse
import math
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import alice_gym
from alice_gym.core import demonstration as demo_module
from alice_gym.core import scenarios
from alice_gym.core.demonstration import Demonstration, read_csv, read_start_csv
from alice_gym.core.errors import (
    AliceGymError,
    ConfigurationError,
    DemonstrationError,
    InputError,
    MetricSpecError,
    WorkspaceError,
)
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.motion import Obstacles, move_object
from alice_gym.core.numeric import (
    float_option,
    fmt,
    int_option,
    parse_count,
    parse_integer,
    parse_number,
)
from alice_gym.core.polhemus import read_liberty
from alice_gym.core.readers import text as reader_text
from alice_gym.core.subgoals import extract_subgoals, motion_profile
from alice_gym.core.types import check_poses_array
from alice_gym.core.workspace import MAX_TABLE_SIZE, Workspace

HEADER = "time,object,x,y,theta\n"
ROWS = "0,red,0.1,0.1,0\n0,blue,0.3,0.3,0\n1,red,0.1,0.12,0\n1,blue,0.3,0.3,0\n"
LIB = " 1 10 10 0 0 0 0\n 2 30 30 0 0 0 0\n 1 10 12 0 0 0 0\n 2 30 30 0 0 0 0\n"
LIB8 = " 1 5 10 10 0 0 0 0\n 2 5 30 30 0 0 0 0\n 1 6 10 12 0 0 0 0\n 2 6 30 30 0 0 0 0\n"
START = "object,x,y,theta\nred,0.1,0.1,0\nblue,0.3,0.3,0\n"


def write(tmp_path: Path, text: str | bytes, name: str) -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert "\n" not in msg and len(msg) < 400, msg
    return msg


# ------------------------------------------------------------------ demonstration CSV

CSV_CASES = [
    # (text, expected line, regex, error type)
    (HEADER + "0,red,1_0,0.1,0\n", 2, "x: expected a number, got '1_0'", DemonstrationError),
    (HEADER + "0,red,٣,0.1,0\n", 2, "x: expected a number, got '٣'", DemonstrationError),
    (HEADER + "0,red,0.1,²,0\n", 2, "y: expected a number", DemonstrationError),
    (HEADER + "0,red,0x1,0.1,0\n", 2, "x: expected a number", DemonstrationError),
    (HEADER + "0,red,0.1,0.1,infinity\n", 2, "theta: expected a finite", DemonstrationError),
    (HEADER + "0,red,1e999,0.1,0\n", 2, "too large for a float", DemonstrationError),
    (HEADER + "0,red,1e308,0.1,0\n", 2, r"x = 1e\+308 m is out of range", DemonstrationError),
    (HEADER + "0,red,0.1,-2e3,0\n", 2, r"y = -2000 m is out of range", DemonstrationError),
    (HEADER + "0,red,0.1,0.1,1e300\n", 2, r"theta = 1e\+300 rad is out of range",
     DemonstrationError),
    ("# units: cm deg\n" + HEADER + "0,red,10,10,1e7\n", 3, "theta = .* rad is out of range",
     DemonstrationError),
    (HEADER + "1e10,red,0.1,0.1,0\n", 2, r"time = 1e\+10 s is out of range",
     DemonstrationError),
    (HEADER + "0,red,0.1,0.1,0\n1e-300,red,0.1,0.1,0\n", 3, "at least 1e-06 s apart",
     DemonstrationError),
    (HEADER + "0,red,0.1,0.1,0\n1e-7,red,0.1,0.1,0\n", 3, "at least 1e-06 s apart",
     DemonstrationError),
    ("# workspace: 100x100\n" + HEADER + ROWS, 1, r"table width 100 m is out of range",
     WorkspaceError),
    ("# workspace: 0.5x1e-300\n" + HEADER + ROWS, 1, r"table height 1e-300 m is out of range",
     WorkspaceError),
    ("# workspace: 0.5x1_0\n" + HEADER + ROWS, 1, "malformed workspace", DemonstrationError),
    ("# workspace: 0.5xnan\n" + HEADER + ROWS, 1, "finite", DemonstrationError),
    ("# footprints: red=9x0.08\n" + HEADER + ROWS, 1, "at most 2 m", DemonstrationError),
    ("# footprints: red=0.1x0.0_8\n" + HEADER + ROWS, 1, "expected a number",
     DemonstrationError),
    ("# units: cm deg\n" + HEADER + "0,red,1e308,1,0\n0,blue,1,1,0\n1,red,1,1,0\n", 3,
     r"x = 1e\+306 m is out of range", DemonstrationError),
    (HEADER + "0,red,0.1,0.1,0\n0,blue,0.3,0.3,0\n1,red,0.1,1e3,0\n1,blue,0.3,0.3,0\n", 4,
     r"'red' at frame 2 .* at \(0.1, 1000\) m", WorkspaceError),
    (b"time,object,x,y,theta\n0,red,0.1,0.1,0\x00\n", None, "NUL byte", DemonstrationError),
    (b"time,object,x,y,theta\n0,red,\xff,0.1,0\n", None, "not UTF-8", DemonstrationError),
    (HEADER + "0,re\x07d,0.1,0.1,0\n0,blue,0.3,0.3,0\n1,re\x07d,0.1,0.1,0\n"
     "1,blue,0.3,0.3,0\n", None, "printable", DemonstrationError),
]


@pytest.mark.parametrize(("text", "line", "match", "exc"), CSV_CASES)
def test_bad_csv(tmp_path: Path, text: str | bytes, line: int | None, match: str,
                 exc: type) -> None:
    path = write(tmp_path, text, "demo.csv")
    for load in (read_csv, Demonstration.load):
        with pytest.raises(exc, match=match) as info:
            load(path)
        assert info.value.path == str(path)
        assert info.value.line == line
        one_line(info.value)


def test_huge_number_is_printed_compactly(tmp_path: Path) -> None:
    path = write(tmp_path, HEADER + "0,red,1" + "0" * 400 + ",0.1,0\n", "demo.csv")
    with pytest.raises(DemonstrationError) as info:
        read_csv(path)
    assert "1e+400" not in str(info.value)  # the value overflows: quoted text, cut short
    assert len(one_line(info.value)) < 250


# ------------------------------------------------------------------ LIBERTY

LIBERTY_CASES = [
    (" ² 10 10 0 0 0 0\n" + LIB, {}, 1, "station number"),
    (" 1² 10 10 0 0 0 0\n" + LIB, {}, 1, "station number"),
    (" ١ 10 10 0 0 0 0\n" + LIB, {}, 1, "station number"),
    (" 1 ² 10 10 0 0 0 0\n", {}, 1, "frame counter"),
    (" 1 5 10 10 0 0 0 0\n 2 ٥ 30 30 0 0 0 0\n", {}, 2, "frame counter"),
    (" 1 " + "9" * 40 + " 10 10 0 0 0 0\n", {}, 1, "at most 15 ASCII digits"),
    (" " + "7" * 5000 + " 10 10 0 0 0 0\n", {}, 1, "at most 15 ASCII digits"),
    (" 1 1_0 10 0 0 0 0\n" + LIB, {}, 1, "x: expected a number, got '1_0'"),
    (" 1 10 10 0 1e300 0 0\n" + LIB, {}, 1, "azimuth = 1e\\+300 deg is out of range"),
    (LIB.replace(" 1 10 12", " 1 1e7 12"), {}, 3, "x = 100000 m is out of range"),
    ("# polhemus-liberty: rate_hz=1e30\n" + LIB, {}, 1, "rate_hz must be a positive number"),
    ("# polhemus-liberty: rate_hz=1e-300\n" + LIB, {}, 1, "rate_hz must be a positive"),
    ("# polhemus-liberty: rate_hz=2_40\n" + LIB, {}, 1, "rate_hz: expected a number"),
    ("# polhemus-liberty: rate_hz=٢٤٠\n" + LIB, {}, 1, "rate_hz: expected a number"),
    # two settings lines: not the second silently
    ("# polhemus-liberty: length_unit=cm\n# polhemus-liberty: length_unit=in\n" + LIB, {}, 2,
     r"a second '# polhemus-liberty:' settings line \(the first is line 1\)"),
    ("# polhemus-liberty: rate_hz=240\n" + LIB + "# polhemus-liberty: rate_hz=120\n", {},
     LIB.count("\n") + 2, "a second '# polhemus-liberty:' settings line"),
    ("# polhemus-liberty: rate_hz=240 rate_hz=120\n" + LIB, {}, 1,
     "setting 'rate_hz' is given twice"),
    (LIB, {"rate_hz": 1e30}, None, "rate_hz must be a positive number"),
    (LIB, {"rate_hz": True}, None, "rate_hz must be a number"),
    (LIB, {"rate_hz": "240"}, None, "rate_hz must be a number"),
    (LIB, {"length_unit": 3}, None, "length unit must be a string"),
    (LIB, {"station_map": {1: "red", "2": "blue"}}, None, "station numbers must be positive"),
    (LIB, {"station_map": {1: "red", 2: 7}}, None, "must map to an object name"),
    (LIB, {"station_map": [(1, "red")]}, None, "mapping"),
    (LIB, {"footprints": {"Red": (0.1, 0.08)}}, None, r"unknown object 'Red' \(did you mean"),
    (LIB, {"footprints": {"red": "big"}}, None, "footprint of 'red' must be"),
    (LIB, {"footprints": {"red": (0.1,)}}, None, "footprint of 'red' must be"),
    (LIB, {"footprints": {"red": (1e308, 0.1)}}, None, "at most 2 m"),
    (LIB, {"footprints": ["red"]}, None, "must be a mapping"),
    (LIB, {"workspace": "0.5x0.5"}, None, "Workspace"),
    (LIB8.replace(" 6 ", " 99999999 "), {}, None, None),  # a valid large counter
    (LIB8.replace(" 6 ", " 999999999999999 "), {}, 3, r"time 4.16667e\+12 s \(frame 2\) is out"),
]


@pytest.mark.parametrize(("text", "kwargs", "line", "match"), LIBERTY_CASES)
def test_bad_liberty(tmp_path: Path, text: str, kwargs: dict[str, Any], line: int | None,
                     match: str | None) -> None:
    path = write(tmp_path, text, "capture.txt")
    kwargs = {"station_map": {1: "red", 2: "blue"}, **kwargs}
    for load in (read_liberty, Demonstration.load):
        if match is None:
            demo = load(path, **kwargs)
            assert demo.times[-1] == (99999999 - 5) / 240
            continue
        with pytest.raises(DemonstrationError, match=match) as info:
            load(path, **kwargs)
        assert info.value.line == line
        if line is None:
            assert info.value.argument is not None
        one_line(info.value)


# ------------------------------------------------------------------ Demonstration.load options

LOAD_OPTION_CASES = [
    ({"footprints": {"Red": (0.1, 0.08)}}, r"unknown object 'Red' \(did you mean 'red'\?\)"),
    ({"footprints": {"green": (0.1, 0.08)}}, "unknown object 'green'; objects are"),
    ({"footprints": {"red": "big"}}, "footprint of 'red' must be"),
    ({"footprints": {"red": ("a", "b")}}, "footprint of 'red' must be"),
    ({"footprints": {"red": (-0.1, 0.08)}}, "footprint of 'red' must be"),
    ({"footprints": {"red": (math.nan, 0.08)}}, "footprint of 'red' must be"),
    ({"footprints": {3: (0.1, 0.08)}}, "keys must be object names"),
    ({"footprints": "red=0.1x0.08"}, "must be a mapping"),
    ({"workspace": "x"}, "Workspace"),
    ({"units": 3}, "units must be a string"),
    ({"units": "furlong"}, "unknown or repeated unit"),
    ({"station_map": {1: "red"}}, "applies to Polhemus LIBERTY files"),
]


@pytest.mark.parametrize(("kwargs", "match"), LOAD_OPTION_CASES)
def test_load_checks_options(tmp_path: Path, kwargs: dict[str, Any], match: str) -> None:
    path = write(tmp_path, HEADER + ROWS, "demo.csv")
    with pytest.raises(DemonstrationError, match=match):
        Demonstration.load(path, **kwargs)


def test_load_applies_good_footprints(tmp_path: Path) -> None:
    path = write(tmp_path, HEADER + ROWS, "demo.csv")
    demo = Demonstration.load(path, footprints={"red": (0.06, 0.04)})
    assert demo.footprint("red") == (0.06, 0.04)


@pytest.mark.parametrize("path", ["", 3, None, b"demo.csv"])
def test_bad_path_argument(path: Any) -> None:
    for load in (Demonstration.load, read_csv, read_liberty, read_start_csv):
        with pytest.raises(DemonstrationError) as info:
            load(path)
        assert info.value.argument == "path"


# ------------------------------------------------------------------ reading once, bounded

def test_a_pipe_is_read_once(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    text = HEADER + ROWS

    def feed() -> None:
        with open(fifo, "w", encoding="utf-8") as handle:
            handle.write(text)

    writer = threading.Thread(target=feed)
    writer.start()
    try:
        demo = Demonstration.load(fifo)
    finally:
        writer.join(timeout=10)
    assert demo.objects == ("red", "blue") and demo.n_frames == 2


def test_an_unbounded_stream_is_cut_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reader_text, "MAX_FILE_BYTES", 1 << 20)
    with pytest.raises(DemonstrationError, match=r"longer than 1048576 bytes") as info:
        Demonstration.load("/dev/zero")
    assert info.value.path == "/dev/zero"


def test_file_size_cap_is_documented() -> None:
    assert demo_module.MAX_FILE_BYTES == 256 * 1024 * 1024
    assert "256 MB" in (demo_module.__doc__ or "")


# ------------------------------------------------------------------ start CSV

START_CASES = [
    (START.replace("0.1,0.1", "1_0,0.1"), {}, 2, "x: expected a number, got '1_0'"),
    (START.replace("0.1,0.1", "٣,0.1"), {}, 2, "x: expected a number"),
    (START.replace("0.1,0.1,0", "0.1,0.1,1e300"), {}, 2, r"theta = 1e\+300 rad is out"),
    (START.replace("0.1,0.1", "1e308,0.1"), {}, 2, r"x = 1e\+308 m is out of range"),
    ("# units: mm\n" + START.replace("0.1,0.1", "1e7,0.1"), {}, 3, "x = 10000 m is out"),
    (START, {"objects": "red"}, None, "sequence of object names"),
    (START, {"objects": [1, 2]}, None, "sequence of object names"),
    (START, {"workspace": "table"}, None, "Workspace"),
    (START, {"workspace": Workspace(), "footprints": {"Red": (0.1, 0.1)}}, None,
     "unknown object 'Red'"),
    (START, {"workspace": Workspace(), "footprints": {"red": "big"}}, None,
     "footprint of 'red' must be"),
    (START, {"workspace": Workspace(), "footprints": [[0.1, 0.1]]}, None, r"\(2, 2\)"),
    (START, {"units": ["cm"]}, None, "units must be a string"),
]


@pytest.mark.parametrize(("text", "kwargs", "line", "match"), START_CASES)
def test_bad_start_csv(tmp_path: Path, text: str, kwargs: dict[str, Any], line: int | None,
                       match: str) -> None:
    path = write(tmp_path, text, "start.csv")
    with pytest.raises(DemonstrationError, match=match) as info:
        read_start_csv(path, **kwargs)
    assert info.value.line == line
    one_line(info.value)


def test_start_off_table_message_is_compact(tmp_path: Path) -> None:
    path = write(tmp_path, START.replace("0.1,0.1", "999.5,0.1"), "start.csv")
    with pytest.raises(WorkspaceError, match=r"'red' at \(999.5, 0.1\) m") as info:
        read_start_csv(path, workspace=Workspace())
    one_line(info.value)


# ------------------------------------------------------------------ metric spec

SPEC_CASES = [
    ("1_0*rotation", "weight: expected a number, got '1_0'"),
    ("٣*rotation", "weight: expected a number, got '٣'"),
    ("²*rotation", "weight: expected a number"),
    ("0x10*rotation", "weight: expected a number"),
    ("1e999*rotation", "too large"),
    ("1e300*rotation", r"weight of rotation 1e\+300 is out of range"),
    ("1e-300*rotation", r"weight of rotation 1e-300 is out of range"),
    ("parallel_orientation(1_0)", "feature angle"),
    ("parallel_orientation(٣٠)", "feature angle"),
    ("parallel_orientation(1e300)", r"feature angle of parallel_orientation .* out of range"),
    ("red=2_0*rotation,*=none", "weight: expected a number"),
]


@pytest.mark.parametrize(("spec", "match"), SPEC_CASES)
def test_bad_spec_numbers(spec: str, match: str) -> None:
    with pytest.raises(MetricSpecError, match=match) as info:
        parse_metrics(spec, ("red", "blue"))
    assert info.value.argument == "metrics"
    one_line(info.value)


def test_spec_and_csv_numbers_agree(tmp_path: Path) -> None:
    """The one grammar: what the CSV reader accepts, a spec weight accepts, and vice versa."""
    # (a leading "+" is left out: in a spec it separates terms)
    for text in ("2", "2.", ".5", "2.5e1", "2E+1", "1_0", "٣", "²", "0x1", "nan",
                 "inf", "1e999", " 2 ", "2 5", ""):
        try:
            w = parse_metrics(f"{text}*rotation", ("red",))["red"].terms[0].weight
        except MetricSpecError:
            w = None
        try:
            x = read_csv(write(tmp_path, HEADER + f"0,red,0.1,0.1,0\n{text},red,0.1,0.1,0\n",
                               "n.csv")).times[1]
        except DemonstrationError:
            x = None
        assert (w is None) == (x is None), text
        if w is not None:
            assert float(w) == float(x)  # type: ignore[arg-type]


# ------------------------------------------------------------------ numbers and workspace

@pytest.mark.parametrize("text", ["1_0", "٣", "²", "1 0", "--1", "1e", "e1", ".", "+", "NaN",
                                  "-inf", "1e400", "１", "0b1", "1j",
                                  # only ASCII white space is ignored around a number
                                  "1\u00a0", "\u20031", "\x1c1"])
def test_parse_number_rejects(text: str) -> None:
    with pytest.raises(InputError):
        parse_number(text, "v")


@pytest.mark.parametrize(("text", "value"), [("1", 1.0), ("-1.5", -1.5), ("+.5", 0.5),
                                             ("5.", 5.0), ("1e-3", 1e-3), ("2E+02", 200.0),
                                             ("  7  ", 7.0), ("1e-400", 0.0)])
def test_parse_number_accepts(text: str, value: float) -> None:
    assert parse_number(text, "v") == value


@pytest.mark.parametrize("text", ["²", "-1", "1.0", "٣", "", "1" * 16])
def test_parse_count_rejects(text: str) -> None:
    with pytest.raises(InputError):
        parse_count(text, "a count")


def test_fmt_is_compact() -> None:
    assert fmt(1e308) == "1e+308"
    assert fmt(0.1234567891) == "0.123457"
    assert fmt("x") == "'x'"


@pytest.mark.parametrize(("width", "height", "match"), [
    (100.0, 0.5, "table width 100 m is out of range"),
    (0.5, MAX_TABLE_SIZE * 1.01, "table height 2.02 m is out of range"),
    (1e-300, 0.5, "out of range"),
    (math.inf, 0.5, "out of range"),
    (math.nan, 0.5, "out of range"),
    ("0.5", 0.5, "must be a number of metres"),
    (True, 0.5, "must be a number of metres"),
])
def test_workspace_range(width: Any, height: Any, match: str) -> None:
    with pytest.raises(WorkspaceError, match=match):
        Workspace(width, height)


def test_workspace_limits_accepted() -> None:
    assert Workspace(MAX_TABLE_SIZE, 0.01).width == MAX_TABLE_SIZE
    with pytest.raises(WorkspaceError):
        Workspace.from_dict({"width": 1.0})


@pytest.mark.parametrize(("poses", "match"), [
    ([[1e308, 0.1, 0.0]], r"x = 1e\+308 m .* out of range"),
    ([[0.1, -1001.0, 0.0]], r"y = -1001 m .* out of range"),
    ([[0.1, 0.1, 1e300]], r"theta = 1e\+300 rad .* out of range"),
    ([[0.1, 0.1, -1e4 - 1]], r"theta = -10001 rad"),
])
def test_check_poses_array_range(poses: list[list[float]], match: str) -> None:
    with pytest.raises(DemonstrationError, match=match) as info:
        check_poses_array(poses, 1, ndim=2, argument="imitator_start")
    assert info.value.argument == "imitator_start"


def test_angles_inside_the_range_wrap_exactly() -> None:
    arr = check_poses_array([[0.1, 0.1, 1e4], [0.1, 0.1, -1e4]], 2, ndim=2)
    assert np.all(np.abs(arr[:, 2]) <= math.pi)
    assert math.isclose(arr[0, 2], math.remainder(1e4, 2 * math.pi), abs_tol=1e-11)


# ------------------------------------------------------------------ wrong-type arguments

@pytest.fixture(scope="module")
def run1() -> Any:
    sc = scenarios.load("report-run1")
    return sc, extract_subgoals(sc.demonstration, granularity="end")


@pytest.mark.parametrize("demo", [None, "report-run1", 3, np.zeros((2, 1, 3))])
def test_subgoal_functions_need_a_demonstration(demo: Any) -> None:
    for func in (extract_subgoals, motion_profile, alice_gym.critical_points_per_object
                 if hasattr(alice_gym, "critical_points_per_object")
                 else alice_gym.core.subgoals.critical_points_per_object):
        with pytest.raises(InputError) as info:
            func(demo)
        assert info.value.argument == "demo"


@pytest.mark.parametrize("kwargs", [{"smoothing_window": True}, {"merge_window": "0.1"},
                                    {"denoise": "yes"}, {"speed_threshold": True},
                                    {"granularity": None}])
def test_extract_subgoals_bad_options(run1: Any, kwargs: dict[str, Any]) -> None:
    with pytest.raises(InputError):
        extract_subgoals(run1[0].demonstration, **kwargs)


def test_huge_smoothing_window_does_not_overflow(run1: Any) -> None:
    sg = extract_subgoals(run1[0].demonstration, smoothing_window=1e308)
    assert sg.frames[0] == 0 and sg.frames[-1] == run1[0].demonstration.n_frames - 1


def test_fastest_rate_does_not_overflow() -> None:
    n = 50
    t = np.arange(n) * 1e-6
    poses = np.zeros((n, 1, 3))
    poses[:, 0] = [0.2, 0.2, 0.0]
    poses[:, 0, 0] += np.linspace(0, 0.01, n)
    demo = Demonstration(("red",), t, poses, [[0.1, 0.08]])
    sg = extract_subgoals(demo)
    assert sg.frames[0] == 0 and sg.frames[-1] == n - 1


@pytest.mark.parametrize(("args", "kwargs", "argument"), [
    ((None,), {}, "subgoals"),
    (("subgoals",), {}, "subgoals"),
    ((), {"workspace": "x"}, "workspace"),
    ((), {"workspace": (0.5, 0.5)}, "workspace"),
    ((), {"on_blocked": 3}, "on_blocked"),
    ((), {"order": None}, "order"),
    ((), {"angle_weight": "1"}, "angle_weight"),
    ((), {"angle_weight": 1e300}, "angle_weight"),
    ((), {"footprints": "big"}, "footprints"),
    ((), {"footprints": [[9.0, 0.1]] * 3}, "footprints"),
])
def test_solve_wrong_arguments(run1: Any, args: tuple[Any, ...], kwargs: dict[str, Any],
                               argument: str) -> None:
    sc, sg = run1
    call_args = args or (sg,)
    with pytest.raises(ConfigurationError) as info:
        alice_gym.solve(*call_args, "rotation", sc.imitator_start, **kwargs)
    assert info.value.argument == argument


def test_solve_rejects_out_of_range_start(run1: Any) -> None:
    sc, sg = run1
    start = np.array(sc.imitator_start)
    start[0, 2] = 1e300
    with pytest.raises(DemonstrationError, match="out of range") as info:
        alice_gym.solve(sg, "rotation", start)
    assert info.value.argument == "imitator_start"


def test_spec_taking_functions_need_a_spec(run1: Any) -> None:
    from alice_gym.core.solver import ideal_targets, solve_order, target_function
    from alice_gym.core.taxonomy import classify, correspondence_class

    sc, sg = run1
    p = sg.poses[0]
    for call in (lambda: solve_order("rotation"), lambda: ideal_targets(None, p, p, p),
                 lambda: target_function("rotation", p, p), lambda: classify(None, "fine"),
                 lambda: correspondence_class(None, "fine"),
                 lambda: parse_metrics("rotation", None)):  # type: ignore[arg-type]
        with pytest.raises(AliceGymError):
            call()


def test_motion_wrong_arguments() -> None:
    ws = Workspace()
    with pytest.raises(ConfigurationError):
        Obstacles(np.zeros((0, 3)), np.zeros((0, 2)), "table")  # type: ignore[arg-type]
    obs = Obstacles(np.zeros((0, 3)), np.zeros((0, 2)), ws)
    for start, target, size, o in ((None, [0.2, 0.2, 0], [0.1, 0.1], obs),
                                   ([0.1, 0.1, 0], [0.2, 0.2], [0.1, 0.1], obs),
                                   ([0.1, 0.1, 0], [0.2, 0.2, math.nan], [0.1, 0.1], obs),
                                   ([0.1, 0.1, 0], [0.2, 0.2, 0], [-0.1, 0.1], obs),
                                   ([0.1, 0.1, 0], [0.2, 0.2, 0], [0.1, 0.1], None)):
        with pytest.raises(ConfigurationError):
            move_object(start, target, size, o)  # type: ignore[arg-type]


@pytest.mark.parametrize("policy", ["stop", "clamp", "plan"])
def test_far_target_is_bounded(policy: str) -> None:
    """A target kilometres away costs no more than one across the table (bounded samples)."""
    ws = Workspace()
    obs = Obstacles(np.array([[0.4, 0.4, 0.0]]), np.array([[0.1, 0.08]]), ws)
    move = move_object([0.1, 0.1, 0.0], [1e6, -7e5, 3.0], [0.1, 0.08], obs, policy)
    assert move.blocked
    assert ws.contains_footprint(move.achieved, [0.1, 0.08])
    near = move_object([0.1, 0.1, 0.0], [0.3, 0.1, 0.0], [0.1, 0.08], obs, policy)
    assert not near.blocked


def test_writers_check_their_arguments(tmp_path: Path, run1: Any) -> None:
    from alice_gym.core.demonstration import format_csv, write_start_csv
    from alice_gym.core.polhemus import write_liberty

    demo = run1[0].demonstration
    with pytest.raises(DemonstrationError):
        format_csv("demo")  # type: ignore[arg-type]
    with pytest.raises(DemonstrationError):
        format_csv(demo, decimals=10**9)
    with pytest.raises(DemonstrationError):
        write_liberty(demo, tmp_path / "x.txt", decimals=-1)
    with pytest.raises(DemonstrationError):
        write_liberty(demo, tmp_path / "x.txt", z=1e308)
    with pytest.raises(DemonstrationError):
        write_liberty(demo, tmp_path / "x.txt", station_map={"1": "red"})
    with pytest.raises(DemonstrationError):
        write_start_csv(tmp_path / "s.csv", "red", [[0.1, 0.1, 0.0]])
    assert not list(tmp_path.iterdir())


def test_scenario_seed_is_checked() -> None:
    with pytest.raises(InputError) as info:
        scenarios.generate("report-run1", seed="x")  # type: ignore[arg-type]
    assert info.value.argument == "seed"


@pytest.mark.parametrize("text", ["1_0", "٣", "1e3", "1.5", "", "--1", "9" * 101, "1\u00a0"])
def test_parse_integer_rejects(text: str) -> None:
    with pytest.raises(InputError, match="expected an integer"):
        parse_integer(text, "n")
    with pytest.raises(argparse.ArgumentTypeError):
        int_option(text)


def test_number_options_use_the_one_grammar() -> None:
    """``type=`` of number options: what a file accepts, with ``inf`` only where allowed."""
    assert int_option(" -12 ") == -12 and float_option()("2.5e1") == 25.0
    assert float_option(allow_inf=True)("inf") == math.inf
    for text in ("inf", "1_0", "٣", "nan", "1e999"):
        with pytest.raises(argparse.ArgumentTypeError):
            float_option()(text)


# ------------------------------------------------------------------ recipe consistency

def _recipe_doc() -> dict[str, Any]:
    import json

    from alice_gym.cli.common import resolve_source
    from alice_gym.core.solver import solve

    src = resolve_source("report-run1")
    sg = extract_subgoals(src.demonstration, granularity="end")
    return json.loads(solve(sg, "relative_displacement", src.start, src.workspace).to_json())


def _put(value: Any, *keys: Any) -> Any:
    def edit(doc: dict[str, Any]) -> None:
        for k in keys[:-1]:
            doc = doc[k]
        doc[keys[-1]] = value
    return edit


@pytest.mark.parametrize(("edit", "match"), [
    (_put(1.0, "version"), "unsupported version 1.0"),
    (_put([5e300, 0.1, 0.0], "subgoals", 0, "targets", "red"),
     r"subgoals\[0\].targets.red: x = 5e\+300 m is out of range"),
    (_put([0.1, 0.1, 1e300], "subgoals", 0, "targets", "green"), r"targets.green: theta = 1e\+300"),
    (_put([0.1, 0.1, 1e300], "start", "blue"), r"start.blue: theta = 1e\+300 rad is out of range"),
    (_put(["red", "green", "x" * 5000], "objects"), "object names must be printable strings"),
    (_put(["red", "green", " blue"], "objects"), "without commas or surrounding spaces"),
    (_put(["red", "green", "bl\x07ue"], "objects"), "printable"),
])
def test_recipe_fields_are_checked(edit: Any, match: str) -> None:
    from alice_gym.core.errors import RecipeError
    from alice_gym.core.recipe import Recipe

    doc = _recipe_doc()
    Recipe.from_dict(doc)  # the unedited document is valid
    edit(doc)
    with pytest.raises(RecipeError, match=match) as info:
        Recipe.from_dict(doc)
    assert len(str(info.value)) < 400


def test_recipe_path_points_are_range_checked() -> None:
    from alice_gym.core.errors import RecipeError
    from alice_gym.core.recipe import Recipe

    doc = _recipe_doc()
    doc["subgoals"][0]["paths"]["red"].insert(1, [0.1, 2e3, 0.0])
    with pytest.raises(RecipeError, match=r"paths.red: y = 2000 m at index \(1,\) is out of range"):
        Recipe.from_dict(doc)
