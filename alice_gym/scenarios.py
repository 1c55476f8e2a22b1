"""Bundled scenarios: the report's two experimental runs (section 10).

Each scenario is package data, ``alice_gym/data/scenarios/NAME.json`` plus the
demonstration ``NAME.csv``::

    {"format": "alice-gym/scenario", "version": 1, "name": "report-run1",
     "description": "...", "demonstration": "report-run1.csv",
     "imitator_start": {"red": [x, y, theta], ...},        (metres, radians)
     "workspace": {"width": 0.5, "height": 0.5},
     "metrics": ["absolute_displacement", ...], "granularity": "fine"}

The demonstrations are synthetic captures that follow the report's
descriptions (figures 7, 8 and 14): 240 Hz, under 1000 frames, still frames
before, between and after the moves, minimum-jerk (hand-like) velocity
profiles, and i.i.d. Gaussian sensor noise at the Polhemus LIBERTY's static
accuracy (0.08 cm RMS per position axis, 0.15 deg RMS orientation, report
7.2.1).  :func:`generate` rebuilds them in-process (any noise seed, or none);
``demos/make_scenarios.py`` writes the package data with the default seed.

Coordinates are the table's: ``[0, 0.5] x [0, 0.5]`` m, origin lower left, y
up.  They were chosen so that, from the imitator start, every metric
combination of the scenario keeps every target on the table and clear of the
other blocks (>= 1.5 cm) at every critical point (checked in
``tests/core/test_scenarios.py``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from importlib.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.demonstration import Demonstration, format_csv, parse_csv_text
from alice_gym.errors import InputError, choices_text
from alice_gym.types import Scenario, check_poses_array
from alice_gym.workspace import Workspace, default_footprint, validate_configuration

__all__ = [
    "load",
    "is_spec",
    "names",
    "generate",
    "scenario_files",
    "min_jerk",
    "SCENARIO_FORMAT",
    "SCENARIO_VERSION",
    "DEFAULT_SEED",
    "RATE_HZ",
    "POSITION_NOISE",
    "ANGLE_NOISE_DEG",
]

SCENARIO_FORMAT = "alice-gym/scenario"
SCENARIO_VERSION = 1
DEFAULT_SEED = 20070601
RATE_HZ = 240.0
POSITION_NOISE = 0.0008  # m RMS per axis (LIBERTY static accuracy, 0.08 cm)
ANGLE_NOISE_DEG = 0.15  # deg RMS
CSV_DECIMALS = 4  # cm and deg: 1 micrometre, 1e-4 degree


@dataclass(frozen=True)
class _Move:
    """One minimum-jerk sub-movement of one object (centimetres, degrees, seconds)."""

    obj: str
    t0: float
    duration: float
    dx: float = 0.0
    dy: float = 0.0
    dtheta: float = 0.0


def min_jerk(tau: NDArray[np.float64]) -> NDArray[np.float64]:
    """Minimum-jerk position profile ``10 t^3 - 15 t^4 + 6 t^5`` on ``[0, 1]`` (clipped)."""
    s = np.clip(tau, 0.0, 1.0)
    return np.asarray(s**3 * (10.0 - 15.0 * s + 6.0 * s**2))


# ----------------------------------------------------------------- run 1 (figures 7, 8)

_RUN1_START = {"red": (12.0, 38.0, 0.0), "green": (12.0, 10.0, 0.0), "blue": (40.0, 16.0, 0.0)}
_RUN1_MOVES = (
    _Move("red", 0.40, 0.80, dy=-12.0, dtheta=35.0),
    _Move("green", 1.45, 0.65, dx=14.0),
    _Move("blue", 2.35, 0.70, dy=14.0),
)
_RUN1_IMITATOR = {"red": (22.0, 38.0, 90.0), "green": (12.0, 7.0, 45.0),
                  "blue": (38.0, 22.0, 12.0)}
_RUN1_DURATION = 3.50

# ----------------------------------------------------------------- run 2 (figure 14)

_RUN2_START = {"red": (13.0, 14.0, 0.0), "green": (27.0, 30.0, 0.0), "blue": (31.0, 13.0, 0.0)}
_RUN2_RED = _Move("red", 0.35, 0.65, dy=10.0)
_RUN2_GREEN = (  # sideways to the right, with a gentle 22 degree turn half-way (blended)
    _Move("green", 1.25, 0.50, dx=6.5),
    _Move("green", 1.55, 0.50, dx=5.5 * math.cos(math.radians(-22.0)),
          dy=5.5 * math.sin(math.radians(-22.0))),
)
_RUN2_BLUE_T = ((2.30, 0.55), (3.10, 0.45))  # (start, duration) of the two blue segments
_RUN2_RIGHT_ANGLE_DIR = -90.0  # deg: where on the circle over red-green the right angle sits
_RUN2_ISOSCELES_DIST = 19.0  # cm from the red-green midpoint along the perpendicular bisector
_RUN2_IMITATOR = {"red": (16.0, 9.0, 0.0), "green": (27.0, 33.5, 0.0),
                  "blue": (31.0, 13.0, 0.0)}
_RUN2_DURATION = 3.95


def _run2_blue_points() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Blue's right-triangle and isosceles-triangle points (cm), exact by construction."""
    r = np.array(_RUN2_START["red"][:2]) + [_RUN2_RED.dx, _RUN2_RED.dy]
    g = np.array(_RUN2_START["green"][:2]) + sum(
        (np.array([m.dx, m.dy]) for m in _RUN2_GREEN), np.zeros(2))
    mid = (r + g) / 2.0
    radius = float(np.hypot(*(g - r))) / 2.0
    a = math.radians(_RUN2_RIGHT_ANGLE_DIR)
    right = mid + radius * np.array([math.cos(a), math.sin(a)])  # Thales: angle at blue = 90
    normal = np.array([g[1] - r[1], -(g[0] - r[0])]) / (2.0 * radius)  # points below RG
    iso = mid + _RUN2_ISOSCELES_DIST * normal  # on the bisector: |blue-red| = |blue-green|
    return right, iso


def _run2_moves() -> tuple[_Move, ...]:
    right, iso = _run2_blue_points()
    b0 = np.array(_RUN2_START["blue"][:2])
    (t1, d1), (t2, d2) = _RUN2_BLUE_T
    return (_RUN2_RED, *_RUN2_GREEN,
            _Move("blue", t1, d1, dx=float(right[0] - b0[0]), dy=float(right[1] - b0[1])),
            _Move("blue", t2, d2, dx=float(iso[0] - right[0]), dy=float(iso[1] - right[1])))


_DISPLACEMENTS = ("absolute_displacement", "relative_displacement", "relative_position")

_SPECS: dict[str, dict[str, Any]] = {
    "report-run1": {
        "description": (
            "Report run 1 (section 10.1, figures 7 and 8): the red block is moved downwards "
            "while rotated by 35 degrees, then the green block to the right, then the blue "
            "block upwards, one at a time.  Imitator start: red translated right and rotated "
            "90 degrees, green translated down and rotated 45 degrees, blue translated up and "
            "to the left and rotated 12 degrees."
        ),
        "start": _RUN1_START,
        "moves": _RUN1_MOVES,
        "duration": _RUN1_DURATION,
        "imitator": _RUN1_IMITATOR,
        "metrics": tuple(d if a == "" else f"{d}+{a}"
                         for d in _DISPLACEMENTS for a in ("", "rotation", "orientation")),
        "granularity": "fine",
    },
    "report-run2": {
        "description": (
            "Report run 2 (section 10.2, figure 14): the red block is moved upwards, then the "
            "green block sideways to the right, then the blue block so that at its last two "
            "positions it forms first a right triangle (right angle at blue) and then an "
            "isosceles triangle (blue equidistant) with the red and green blocks; no "
            "rotations.  Imitator start: red offset down and to the right, green up, blue "
            "unchanged."
        ),
        "start": _RUN2_START,
        "moves": None,  # computed by _run2_moves()
        "duration": _RUN2_DURATION,
        "imitator": _RUN2_IMITATOR,
        "metrics": (
            "red=absolute_displacement,green=relative_displacement,blue=relative_position",
            "red=relative_displacement,green=relative_displacement,blue=relative_position",
            "red=relative_position,green=relative_displacement,blue=relative_displacement",
        ),
        "granularity": "coarse",
    },
}


def names() -> list[str]:
    """Names of the bundled scenarios, sorted."""
    return sorted(_SPECS)


def is_spec(text: str) -> bool:
    """Whether ``text`` names a scenario that :func:`load` accepts (a bundled name).

    The environments call this to tell a scenario from a demonstration file path.
    """
    return isinstance(text, str) and text in _SPECS


def _spec(name: str) -> dict[str, Any]:
    if not isinstance(name, str) or name not in _SPECS:
        raise InputError(f"unknown scenario {name!r}; valid names are {choices_text(names())}",
                         argument="name")
    return _SPECS[name]


def _clean_trajectory(name: str) -> tuple[tuple[str, ...], NDArray[np.float64],
                                          NDArray[np.float64]]:
    """Noise-free ``(objects, times (T,), poses (T, N, 3) in cm and deg)``."""
    spec = _spec(name)
    moves = spec["moves"] if spec["moves"] is not None else _run2_moves()
    objects = tuple(spec["start"])
    n_frames = int(round(spec["duration"] * RATE_HZ)) + 1
    times = np.arange(n_frames) / RATE_HZ
    poses = np.empty((n_frames, len(objects), 3))
    for i, obj in enumerate(objects):
        poses[:, i, :] = spec["start"][obj]
    for m in moves:
        i = objects.index(m.obj)
        s = min_jerk((times - m.t0) / m.duration)
        poses[:, i, 0] += m.dx * s
        poses[:, i, 1] += m.dy * s
        poses[:, i, 2] += m.dtheta * s
    return objects, times, poses


def _check_seed(seed: object) -> None:
    """Raise :class:`InputError` unless ``seed`` is None or a non-negative integer."""
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                             or seed < 0):
        raise InputError(f"must be a non-negative integer or None, got {seed!r:.40}",
                         argument="seed")


def scenario_csv_text(name: str, seed: int | None = DEFAULT_SEED) -> str:
    """The demonstration CSV text of scenario ``name`` (cm and deg, 4 decimals).

    ``seed=None`` gives the noise-free trajectory.
    """
    objects, times, poses = _clean_trajectory(name)
    _check_seed(seed)
    if seed is not None:
        rng = np.random.default_rng(seed)
        poses = poses.copy()
        poses[..., :2] += rng.normal(0.0, POSITION_NOISE * 100.0, size=poses[..., :2].shape)
        poses[..., 2] += rng.normal(0.0, ANGLE_NOISE_DEG, size=poses[..., 2].shape)
    fps = np.array([default_footprint(o) for o in objects])
    raw = Demonstration(objects, times, poses * [0.01, 0.01, math.pi / 180.0], fps, Workspace())
    return format_csv(raw, units="cm deg", decimals=CSV_DECIMALS)


def _imitator_start(name: str) -> NDArray[np.float64]:
    spec = _spec(name)
    start = [[v[0] / 100.0, v[1] / 100.0, math.radians(v[2])] for v in spec["imitator"].values()]
    return check_poses_array(start, len(start), ndim=2, argument="imitator_start")


def generate(name: str, seed: int | None = DEFAULT_SEED) -> Scenario:
    """Rebuild scenario ``name`` in-process, with noise drawn from ``seed`` (None: no noise).

    With the default seed the result equals :func:`load` (``demos/make_scenarios.py``
    writes exactly this).
    """
    spec = _spec(name)
    demo = parse_csv_text(scenario_csv_text(name, seed), f"<generated {name}>")
    start = _imitator_start(name)
    validate_configuration(start, demo.footprints, demo.objects, demo.workspace,
                           what=f"{name} imitator start", argument="imitator_start")
    return Scenario(name=name, demonstration=demo, imitator_start=start,
                    workspace=demo.workspace, description=spec["description"],
                    metrics=tuple(spec["metrics"]), granularity=spec["granularity"])


def scenario_files(name: str, seed: int | None = DEFAULT_SEED) -> dict[str, str]:
    """``{file name: text}`` of the package data of scenario ``name``."""
    spec = _spec(name)
    objects = tuple(spec["start"])
    start = _imitator_start(name)
    doc = {
        "format": SCENARIO_FORMAT,
        "version": SCENARIO_VERSION,
        "name": name,
        "description": spec["description"],
        "demonstration": f"{name}.csv",
        "imitator_start": {o: [float(v) for v in start[i]] for i, o in enumerate(objects)},
        "workspace": Workspace().to_dict(),
        "metrics": list(spec["metrics"]),
        "granularity": spec["granularity"],
        "seed": seed,
    }
    return {f"{name}.json": json.dumps(doc, indent=2) + "\n",
            f"{name}.csv": scenario_csv_text(name, seed)}


def _data_dir() -> Traversable:
    """The package-data directory of the scenarios.

    ``importlib.resources`` first (works from an installed wheel or zip); if the
    package was imported as a namespace package (a stale editable install), whose
    resource reader cannot handle the editable finder's path entry, the
    directory next to this module.
    """
    try:
        base = resources.files("alice_gym") / "data" / "scenarios"
        if base.is_dir():
            return base
    except (NotADirectoryError, TypeError, ModuleNotFoundError):
        pass
    return Path(__file__).resolve().parent / "data" / "scenarios"


def load(name: str) -> Scenario:
    """Load bundled scenario ``name`` from the package data (works from an installed wheel).

    Raises:
        InputError: an unknown name (listing the valid ones) or a corrupt data file.
    """
    _spec(name)
    base = _data_dir()
    json_res = base / f"{name}.json"
    where = f"alice_gym/data/scenarios/{name}.json"
    try:
        doc = json.loads(json_res.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("missing package data; run demos/make_scenarios.py",
                         path=where) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", path=where, line=exc.lineno) from None
    if not isinstance(doc, dict) or doc.get("format") != SCENARIO_FORMAT:
        raise InputError(f"not an {SCENARIO_FORMAT!r} file", path=where)
    if doc.get("version") != SCENARIO_VERSION:
        raise InputError(f"unsupported version {doc.get('version')!r}; this alice-gym reads "
                         f"version {SCENARIO_VERSION}", path=where)
    for key in ("name", "description", "demonstration", "imitator_start", "workspace",
                "metrics", "granularity"):
        if key not in doc:
            raise InputError(f"missing key {key!r}", path=where)
    if doc["name"] != name:
        raise InputError(f"name is {doc['name']!r}, expected {name!r}", path=where)
    try:
        ws = Workspace.from_dict(doc["workspace"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"bad workspace {doc['workspace']!r:.60}: {exc}", path=where) from None
    csv_name = str(doc["demonstration"])
    csv_res = base / csv_name
    csv_where = f"alice_gym/data/scenarios/{csv_name}"
    try:
        text = csv_res.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"demonstration {csv_name!r} is missing", path=where) from None
    demo = parse_csv_text(text, csv_where, workspace=ws)
    starts = doc["imitator_start"]
    if not isinstance(starts, dict) or set(starts) != set(demo.objects):
        raise InputError(f"imitator_start must give exactly the objects "
                         f"{choices_text(demo.objects)}", path=where)
    start = check_poses_array([starts[o] for o in demo.objects], demo.n_objects, ndim=2,
                              argument=f"{where}: imitator_start")
    validate_configuration(start, demo.footprints, demo.objects, ws,
                           what="imitator start", path=where)
    return Scenario(name=name, demonstration=demo, imitator_start=start, workspace=ws,
                    description=str(doc["description"]),
                    metrics=tuple(str(m) for m in doc["metrics"]),
                    granularity=str(doc["granularity"]))
