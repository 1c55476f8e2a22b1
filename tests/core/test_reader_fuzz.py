"""Fuzzing the demonstration readers: any bytes give a valid Demonstration or an AliceGymError.

For arbitrary bytes, and for mutations of valid demonstration-CSV and Polhemus
LIBERTY files (characters replaced, inserted or deleted, numbers swapped for
hostile ones), :meth:`Demonstration.load`, :func:`read_csv`,
:func:`read_liberty` and :func:`read_start_csv` either return a valid result
or raise an :class:`~alice_gym.core.errors.AliceGymError`, within the Hypothesis
deadline; no other exception type escapes.  A demonstration that loads also
goes through :func:`extract_subgoals`, which must not fail on it.
"""

from __future__ import annotations

import math
import re
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from alice_gym.core.demonstration import Demonstration, read_csv, read_start_csv
from alice_gym.core.errors import AliceGymError
from alice_gym.core.numeric import MAX_ANGLE, MAX_COORDINATE
from alice_gym.core.polhemus import read_liberty
from alice_gym.core.subgoals import extract_subgoals

VALID_CSV = (
    "# units: cm deg\n# footprints: red=0.10x0.08,blue=0.08x0.05\n# workspace: 0.5x0.5\n"
    "time,object,x,y,theta\n"
    "0.0,red,12.0,38.0,0.0\n0.0,blue,40.0,16.0,90.0\n"
    "0.1,red,13.0,37.0,5.0\n0.1,blue,40.0,16.0,90.0\n"
    "0.2,red,14.0,36.0,10.0\n0.2,blue,40.0,16.0,90.0\n"
)
VALID_LIBERTY = (
    "# polhemus-liberty: length_unit=cm rate_hz=240.0\n"
    " 1 1 12.0 38.0 1.2 0.0 0.0 0.0\n 2 1 40.0 16.0 1.2 90.0 0.0 0.0\n"
    " 1 2 13.0 37.0 1.2 5.0 0.0 0.0\n 2 2 40.0 16.0 1.2 90.0 0.0 0.0\n"
    " 1 4 14.0 36.0 1.2 10.0 0.0 0.0\n 2 4 40.0 16.0 1.2 90.0 0.0 0.0\n"
)
VALID_START = "# units: cm\nobject,x,y,theta\nred,12.0,38.0,0.0\nblue,40.0,16.0,1.5\n"

#: Characters a hostile or careless edit brings in.
ALPHABET = list("0123456789.,-+eE x#:=_\n\t") + ["²", "٣", "١", "\x00", "é", "\r", "\u2028",
                                                   "\ufeff", "\x0c"]
#: Numbers at the edges (and a few ordinary ones, so that some mutants stay valid).
HOSTILE_NUMBERS = ["1e308", "-1e308", "1e-300", "1e999", "nan", "inf", "-0", "1_0", "٣",
                   "²", "9" * 30, "0x10", "1e-7", "4e-6", "1e9", "1e10", "", "+", ".", "1e",
                   "99999999999999999999", "00001", "1.7976931348623157e308",
                   "0.5", "20", "-1", "3e1", "45.5"]  # and a few harmless ones

LOADERS: dict[str, Callable[[Path], Any]] = {
    "load": Demonstration.load,
    "csv": read_csv,
    "liberty": lambda p: read_liberty(p, {1: "red", 2: "blue"}),
    "liberty-default": read_liberty,
}

FUZZ = settings(max_examples=120, deadline=3000,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


def check_valid(demo: Demonstration) -> None:
    """The invariants every loaded demonstration keeps, and sub-goal extraction works on it."""
    assert isinstance(demo, Demonstration)
    assert demo.n_frames >= 2 and demo.n_objects >= 1
    assert np.all(np.isfinite(demo.times)) and np.all(np.diff(demo.times) > 0)
    assert np.all(np.isfinite(demo.poses))
    assert np.all(np.abs(demo.poses[..., :2]) <= MAX_COORDINATE)
    th = demo.poses[..., 2]
    assert np.all((th > -math.pi) & (th <= math.pi))
    assert np.all(demo.footprints > 0)
    sg = extract_subgoals(demo)
    assert sg.frames[0] == 0 and sg.frames[-1] == demo.n_frames - 1


def run_loader(load: Callable[[Path], Any], path: Path) -> None:
    try:
        result = load(path)
    except AliceGymError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg and len(msg) < 1000, msg
        return
    if isinstance(result, Demonstration):
        check_valid(result)
    else:  # read_start_csv
        objects, poses = result
        assert len(objects) == poses.shape[0] >= 1
        assert np.all(np.isfinite(poses)) and np.all(np.abs(poses[:, 2]) <= math.pi)
        assert np.all(np.abs(poses[:, :2]) <= MAX_COORDINATE)


@st.composite
def mutated(draw: st.DrawFn, base: str) -> str:
    """``base`` with a few random edits: characters, or whole numbers swapped for hostile ones."""
    text = base
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["replace", "insert", "delete", "number", "line"]))
        if kind == "number":
            spans = [m.span() for m in re.finditer(r"[0-9.]+", text)]
            if spans:
                a, b = draw(st.sampled_from(spans))
                text = text[:a] + draw(st.sampled_from(HOSTILE_NUMBERS)) + text[b:]
            continue
        if kind == "line":
            lines = text.split("\n")
            i = draw(st.integers(0, len(lines) - 1))
            op = draw(st.sampled_from(["drop", "dup", "swap"]))
            if op == "drop":
                del lines[i]
            elif op == "dup":
                lines.insert(i, lines[i])
            elif i + 1 < len(lines):
                lines[i], lines[i + 1] = lines[i + 1], lines[i]
            text = "\n".join(lines)
            continue
        pos = draw(st.integers(0, max(0, len(text) - 1)))
        ch = draw(st.sampled_from(ALPHABET))
        if kind == "replace":
            text = text[:pos] + ch + text[pos + 1:]
        elif kind == "insert":
            text = text[:pos] + ch + text[pos:]
        else:
            text = text[:pos] + text[pos + 1:]
    return text


def test_the_bases_are_valid(scratch: Path) -> None:
    """The mutation bases load (so that mutants explore near-valid files)."""
    (scratch / "base.csv").write_text(VALID_CSV, encoding="utf-8")
    (scratch / "base.txt").write_text(VALID_LIBERTY, encoding="utf-8")
    (scratch / "start.csv").write_text(VALID_START, encoding="utf-8")
    check_valid(read_csv(scratch / "base.csv"))
    check_valid(read_liberty(scratch / "base.txt", {1: "red", 2: "blue"}))
    assert read_start_csv(scratch / "start.csv")[0] == ("red", "blue")


@FUZZ
@given(data=st.binary(max_size=600), loader=st.sampled_from(sorted(LOADERS)),
       suffix=st.sampled_from([".csv", ".txt", ".dat", ""]))
def test_any_bytes(scratch: Path, data: bytes, loader: str, suffix: str) -> None:
    path = scratch / f"bytes{suffix}"
    path.write_bytes(data)
    run_loader(LOADERS[loader], path)


@FUZZ
@given(text=mutated(VALID_CSV), loader=st.sampled_from(["load", "csv"]),
       encoding=st.sampled_from(["utf-8", "utf-8-sig", "latin-1"]))
def test_mutated_csv(scratch: Path, text: str, loader: str, encoding: str) -> None:
    path = scratch / "mutant.csv"
    path.write_bytes(text.encode(encoding, errors="replace"))
    run_loader(LOADERS[loader], path)


@FUZZ
@given(text=mutated(VALID_LIBERTY), loader=st.sampled_from(["load", "liberty",
                                                            "liberty-default"]))
def test_mutated_liberty(scratch: Path, text: str, loader: str) -> None:
    path = scratch / "mutant.txt"
    path.write_text(text, encoding="utf-8")
    load = LOADERS[loader]
    if loader == "load":
        def load(p: Path) -> Any:
            return Demonstration.load(p, station_map={1: "red", 2: "blue"})
    run_loader(load, path)


@settings(max_examples=60, deadline=3000)
@given(text=mutated(VALID_START))
def test_mutated_start_csv(scratch: Path, text: str) -> None:
    path = scratch / "start-mutant.csv"
    path.write_text(text, encoding="utf-8")
    run_loader(read_start_csv, path)


@settings(max_examples=60, deadline=3000)
@given(step=st.sampled_from([1e-6, 1e-3, 1.0, 1e3, 1e6]),
       t0=st.sampled_from([0.0, -1e8, 1e8]),
       angle=st.floats(-MAX_ANGLE, MAX_ANGLE),
       window=st.sampled_from([0.0, 0.15, 1e300]))
def test_extreme_but_valid_demonstrations(step: float, t0: float, angle: float,
                                          window: float) -> None:
    """Times, steps and angles anywhere in the valid range: sub-goals work, no overflow."""
    n = 30
    times = t0 + np.arange(n) * step
    poses = np.zeros((n, 1, 3))
    poses[:, 0, 0] = np.linspace(0.1, 0.3, n)
    poses[:, 0, 1] = 0.2
    poses[:, 0, 2] = angle
    try:
        demo = Demonstration(("red",), times, poses, [[0.1, 0.08]])
    except AliceGymError:
        return  # e.g. steps below 1 microsecond after rounding at |t0| = 1e8
    sg = extract_subgoals(demo, smoothing_window=window)
    assert sg.frames[0] == 0 and sg.frames[-1] == n - 1
    assert np.all(np.isfinite(sg.poses))
