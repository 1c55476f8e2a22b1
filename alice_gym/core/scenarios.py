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
from dataclasses import dataclass, replace
from importlib import resources
from importlib.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from alice_gym.core.angles import angle_diff, wrap_angle
from alice_gym.core.demonstration import Demonstration, format_csv, parse_csv_text
from alice_gym.core.errors import AliceGymError, ConfigurationError, InputError, choices_text
from alice_gym.core.numeric import parse_integer
from alice_gym.core.solver import solve
from alice_gym.core.subgoals import extract_subgoals
from alice_gym.core.types import Scenario, Subgoals, check_poses_array
from alice_gym.core.workspace import (
    Workspace,
    default_footprint,
    footprint_polygon,
    validate_configuration,
)

__all__ = [
    "load",
    "is_spec",
    "names",
    "families",
    "family_info",
    "parse_spec",
    "spec_string",
    "FamilyInfo",
    "Parameter",
    "OBJECT_NAMES",
    "COLOUR_ORDER",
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
        # what the demonstrator meant: move and turn each block by what it saw
        "intended": "relative_displacement+rotation",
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
        "intended": "red=absolute_displacement,green=relative_displacement,blue=relative_position",
    },
}


def names() -> list[str]:
    """Names of the bundled scenarios, sorted."""
    return sorted(_SPECS)


def _spec(name: str) -> dict[str, Any]:
    if not isinstance(name, str) or name not in _SPECS:
        raise InputError(f"unknown scenario {name!r}; valid names are {choices_text(names())}",
                         argument="name")
    return _SPECS[name]


def _synthesise(objects: tuple[str, ...], start: dict[str, tuple[float, float, float]],
                moves: tuple[_Move, ...], duration: float) -> tuple[NDArray[np.float64],
                                                                  NDArray[np.float64]]:
    """Noise-free ``(times (T,), poses (T, N, 3) in cm and deg)`` of minimum-jerk moves.

    Each object rests at its ``start`` pose (cm, cm, deg) and each move adds its
    displacement with a minimum-jerk profile over ``[t0, t0 + duration]``;
    frames at :data:`RATE_HZ` over ``[0, duration]`` seconds.
    """
    n_frames = int(round(duration * RATE_HZ)) + 1
    times = np.arange(n_frames) / RATE_HZ
    poses = np.empty((n_frames, len(objects), 3))
    for i, obj in enumerate(objects):
        poses[:, i, :] = start[obj]
    for m in moves:
        i = objects.index(m.obj)
        s = min_jerk((times - m.t0) / m.duration)
        poses[:, i, 0] += m.dx * s
        poses[:, i, 1] += m.dy * s
        poses[:, i, 2] += m.dtheta * s
    return times, poses


def _clean_trajectory(name: str) -> tuple[tuple[str, ...], NDArray[np.float64],
                                          NDArray[np.float64]]:
    """Noise-free ``(objects, times (T,), poses (T, N, 3) in cm and deg)``."""
    spec = _spec(name)
    moves = spec["moves"] if spec["moves"] is not None else _run2_moves()
    objects = tuple(spec["start"])
    times, poses = _synthesise(objects, spec["start"], moves, spec["duration"])
    return objects, times, poses


def _capture_text(objects: tuple[str, ...], times: NDArray[np.float64],
                  poses: NDArray[np.float64], rng: np.random.Generator | None) -> str:
    """The demonstration CSV text (cm and deg, 4 decimals) of a noise-free trajectory in cm
    and deg, with LIBERTY-level Gaussian noise drawn from ``rng`` (None: no noise)."""
    if rng is not None:
        poses = poses.copy()
        poses[..., :2] += rng.normal(0.0, POSITION_NOISE * 100.0, size=poses[..., :2].shape)
        poses[..., 2] += rng.normal(0.0, ANGLE_NOISE_DEG, size=poses[..., 2].shape)
    fps = np.array([default_footprint(o) for o in objects])
    raw = Demonstration(objects, times, poses * [0.01, 0.01, math.pi / 180.0], fps, Workspace())
    return format_csv(raw, units="cm deg", decimals=CSV_DECIMALS)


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
    return _capture_text(objects, times, poses,
                         None if seed is None else np.random.default_rng(seed))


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
                    metrics=tuple(spec["metrics"]), granularity=spec["granularity"],
                    intended_metrics=spec["intended"], family=name, params=_report_params(seed))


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
    return Path(__file__).resolve().parents[1] / "data" / "scenarios"


def _load_bundled(name: str) -> Scenario:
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
                    granularity=str(doc["granularity"]),
                    intended_metrics=_SPECS[name]["intended"], family=name,
                    params=_report_params(doc.get("seed", DEFAULT_SEED)))


# =================================================================== task families
#
# A family generates, from a seed and its parameters, a task (what the
# demonstrator does: a plan of one-block moves from any start), K demonstrator
# starts, the K demonstrations and an imitator start.  Layouts are drawn by
# rejection: a candidate is kept only when every configuration is on the table
# and its blocks are apart, the demonstrator's own moves are collision-free, and
# the imitation under the intended metric, solved from the imitator start
# (alice_gym.core.solver.solve), reaches every target without a blocked move, with
# footprints padded by IMITATION_PAD on every side (so that targets keep 1.5 cm
# between blocks and 0.75 cm from the edges).  The whole table lies within the
# manipulator's reach (alice_gym.bodies.manipulator.embodiment checks it), and its
# wrist turns +-2 pi, so every target on the table is reachable.

#: Block names of the generated families, in object order (the first ``n_objects``).
OBJECT_NAMES: tuple[str, ...] = ("red", "green", "blue", "yellow", "orange", "purple")
#: The colour order ``sort`` arranges the blocks in (the rainbow's).
COLOUR_ORDER: tuple[str, ...] = ("red", "orange", "yellow", "green", "blue", "purple")
#: Largest seed of a family.
MAX_SEED = 2**32 - 1
#: Most demonstrations of one task (``demonstrations=K``).
MAX_DEMONSTRATIONS = 8
#: Seed of a generated family when none is given.
FAMILY_DEFAULT_SEED = 0
#: Padding (m) added on every side of each footprint in the imitation check.
IMITATION_PAD = 0.0075
#: Padding (m) of the demonstrator's own moves' check.
DEMONSTRATOR_PAD = 0.005
#: Smallest largest-block difference (m) between the imitator and demonstrator starts.
MIN_START_DIFFERENCE = 0.02

_LEAD, _GAP, _TAIL = 0.40, 0.25, 0.40  # s: still before, between and after the moves
_TABLE = Workspace()
_ATTEMPTS = 40  # tasks tried before giving up
_START_TRIES = 30  # starts tried per task and demonstration
_SCATTER_TRIES = 120  # poses tried per block


@dataclass(frozen=True)
class Parameter:
    """One parameter of a task family.

    Attributes:
        name: the keyword (and spec-string key).
        default: the value used when it is not given.
        kind: ``"integer"``, ``"choice"`` or ``"boolean"``.
        low: smallest value of an integer (inclusive).
        high: largest value of an integer (inclusive).
        choices: the valid values of a choice.
        doc: one line of documentation.
    """

    name: str
    default: Any
    kind: str
    low: int | None = None
    high: int | None = None
    choices: tuple[str, ...] = ()
    doc: str = ""

    @property
    def fixed(self) -> bool:
        """Whether only the default is valid (e.g. ``n_objects`` of the report's runs)."""
        return self.kind == "integer" and self.low == self.high

    def range_text(self) -> str:
        """The valid values, for listings and error messages."""
        if self.kind == "integer":
            return str(self.low) if self.fixed else f"[{self.low}, {self.high}]"
        if self.kind == "boolean":
            return "true or false"
        return choices_text(self.choices)

    def _bad(self, family: str, value: object) -> InputError:
        want = (f"must be {self.low} ({family} has a fixed value)" if self.fixed else
                f"must be an integer in {self.range_text()}" if self.kind == "integer" else
                f"must be {self.range_text()}")
        return InputError(f"{want}, got {value!r:.40}", argument=self.name)

    def check(self, value: object, family: str) -> Any:
        """``value`` if valid (a Python value), else :class:`InputError` naming the parameter."""
        if self.kind == "integer":
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise self._bad(family, value)
            assert self.low is not None and self.high is not None
            if not self.low <= int(value) <= self.high:
                raise self._bad(family, value)
            return int(value)
        if self.kind == "boolean":
            if not isinstance(value, (bool, np.bool_)):
                raise self._bad(family, value)
            return bool(value)
        if not isinstance(value, str) or value not in self.choices:
            raise self._bad(family, value)
        return value

    def parse(self, text: str, family: str) -> Any:
        """The value of a spec-string field (``seed=3``), checked as :meth:`check`."""
        if self.kind == "integer":
            return self.check(parse_integer(text, self.name, argument=self.name, max_digits=20),
                              family)
        if self.kind == "boolean":
            word = text.strip().lower()
            if word in ("true", "yes", "1"):
                return True
            if word in ("false", "no", "0"):
                return False
            raise self._bad(family, text.strip())
        return self.check(text.strip(), family)

    def text(self, value: Any) -> str:
        """The spec-string form of ``value``."""
        if self.kind == "boolean":
            return "true" if value else "false"
        return str(value)


@dataclass(frozen=True)
class FamilyInfo:
    """A task family: its description, intended metric spec and parameters.

    Attributes:
        name: the family's name (what :func:`load` takes).
        description: what the demonstrator does.
        intended_metrics: the metric spec a demonstrator of the task means
            (:attr:`alice_gym.core.types.Scenario.intended_metrics`).
        granularity: the sub-goal granularity preset used with it.
        parameters: every parameter, ``seed`` and ``n_objects`` first.
        generated: False for the report's runs (package data), True otherwise.
    """

    name: str
    description: str
    intended_metrics: str
    granularity: str
    parameters: tuple[Parameter, ...]
    generated: bool = True

    def parameter(self, name: str) -> Parameter:
        """The parameter ``name``; :class:`InputError` listing the valid ones otherwise."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise InputError(f"unknown parameter {name!r} of scenario family {self.name!r}; valid: "
                         f"{choices_text(p.name for p in self.parameters)}", argument=name)

    @property
    def n_objects(self) -> tuple[int, int]:
        """``(smallest, largest)`` number of blocks (equal when the family fixes it)."""
        p = self.parameter("n_objects")
        assert p.low is not None and p.high is not None
        return (p.low, p.high)

    @property
    def variable_count(self) -> bool:
        """Whether ``n_objects`` may vary (a TestCount variant applies)."""
        low, high = self.n_objects
        return low < high

    def defaults(self) -> dict[str, Any]:
        """``{parameter: default}`` in parameter order."""
        return {p.name: p.default for p in self.parameters}


def _seed_param(default: int, doc: str = "seeds the layout and the sensor noise") -> Parameter:
    return Parameter("seed", default, "integer", 0, MAX_SEED, doc=doc)


def _count_param(default: int, low: int, high: int) -> Parameter:
    return Parameter("n_objects", default, "integer", low, high, doc="number of blocks")


_COMMON = (
    Parameter("demonstrations", 1, "integer", 1, MAX_DEMONSTRATIONS,
              doc="demonstrations of the same task from different demonstrator starts"),
    Parameter("noise", True, "boolean", doc="LIBERTY-level sensor noise (false: clean capture)"),
)
_REPORT_COMMON = (
    Parameter("demonstrations", 1, "integer", 1, 1, doc="the report's one demonstration"),
    Parameter("noise", True, "boolean", doc="LIBERTY-level sensor noise (false: clean capture)"),
)


def _report_params(seed: int | None) -> dict[str, Any]:
    """The parameters of a report run generated with noise ``seed`` (None: no noise)."""
    return {"seed": DEFAULT_SEED if seed is None else int(seed), "n_objects": 3,
            "demonstrations": 1, "noise": seed is not None}


_FAMILIES: dict[str, FamilyInfo] = {}


def _family(name: str, description: str, intended: str, count: tuple[int, int, int],
            *extra: Parameter, granularity: str = "coarse") -> None:
    default, low, high = count
    _FAMILIES[name] = FamilyInfo(name, description, intended, granularity,
                                 (_seed_param(FAMILY_DEFAULT_SEED),
                                  _count_param(default, low, high), *_COMMON, *extra))


for _name in ("report-run1", "report-run2"):
    _FAMILIES[_name] = FamilyInfo(
        _name, str(_SPECS[_name]["description"]), str(_SPECS[_name]["intended"]),
        str(_SPECS[_name]["granularity"]),
        (_seed_param(DEFAULT_SEED, "seeds the sensor noise"), _count_param(3, 3, 3),
         *_REPORT_COMMON), generated=False)

_family("debug", "One block, one move: the red block is translated by 8-15 cm (for checking "
        "pipelines).", "relative_displacement", (1, 1, 1))
_family("move-one", "One block (drawn from the seed) is translated by 6-14 cm and turned by "
        "30-90 degrees; the others stay.", "relative_displacement+rotation", (3, 2, 6))
_family("swap", "Two blocks exchange places: the first is put aside, the second moved into "
        "the first's place, the first along and into the second's; the others stay.  The "
        "imitator's start is a moved and turned copy of the demonstrator's arrangement.",
        "relative_position", (3, 3, 6))
_family("line-up", "The blocks are placed one at a time in a row at even spacing, across the "
        "row, in the order they lay along it, squared to it.  The imitator's start is a moved and "
        "turned copy of the demonstrator's.", "relative_position+rotation", (4, 3, 5))
_family("rotate-all", "Every block is turned in place by 30-90 degrees, one at a time.",
        "relative_displacement+rotation", (3, 2, 6))
_family("triangle", "Report run 2 generalised: red and green are moved, then blue is placed "
        "relative to them, at the apex of a triangle of the given shape over red-green.  The "
        "imitator's start has red and green moved by 3-8 cm.",
        "red=relative_displacement,green=relative_displacement,blue=relative_position",
        (3, 3, 3),
        Parameter("shape", "random", "choice",
                  choices=("random", "right", "isosceles", "equilateral"),
                  doc="the triangle red-green-blue: right (angle at blue), isosceles "
                      "(blue equidistant), equilateral, or a random apex"))
_family("place-setting", "A table place-setting (report 11.2): plate (red), fork (green), "
        "knife (blue), glass (yellow), spoon (orange), napkin (purple) are arranged at fixed "
        "places and orientations, whatever the start.  The imitator's start has every block "
        "moved by 2-5 cm and turned by up to 45 degrees.", "absolute_displacement+orientation",
        (4, 2, 4))
_family("sort", "The blocks are placed one at a time in a row ordered by colour (red, orange, "
        "yellow, green, blue, purple) along the axis, at fixed places, whatever the start.  The "
        "imitator's start has every block moved by 2-5 cm and turned by up to 5 degrees.",
        "absolute_displacement", (4, 2, 4),
        Parameter("axis", "x", "choice", choices=("x", "y"),
                  doc="the axis the row runs along"))


def families() -> dict[str, FamilyInfo]:
    """Every scenario family by name: the report's two runs, then the generated families.

    Each :class:`FamilyInfo` lists its parameters with defaults and ranges,
    including the allowed ``n_objects`` (fixed for the report's runs).
    """
    return dict(_FAMILIES)


def family_info(name: str) -> FamilyInfo:
    """The :class:`FamilyInfo` of family ``name``.

    Raises:
        InputError: an unknown name, listing the valid ones (argument ``name``).
    """
    if not isinstance(name, str) or name not in _FAMILIES:
        raise InputError(f"unknown scenario {name!r:.60}; valid names are "
                         f"{choices_text(_name_order())}", argument="name")
    return _FAMILIES[name]


def _name_order() -> list[str]:
    """Family names for messages: the generated families, then the report's runs."""
    return [n for n in _FAMILIES if n not in _SPECS] + names()


def is_spec(text: str) -> bool:
    """Whether ``text`` names a scenario for :func:`load`: a bundled or family name, alone
    or followed by ``:key=value,...`` parameters (``"line-up:seed=3,n_objects=4"``).

    The environments call this to tell a scenario from a demonstration file path.
    Only the name is checked here; :func:`load` checks the parameters and raises
    an :class:`InputError` naming a bad one and its valid range.
    """
    if not isinstance(text, str):
        return False
    name, sep, rest = text.partition(":")
    return name.strip() in _FAMILIES and (not sep or "=" in rest)


def parse_spec(text: str) -> tuple[str, dict[str, Any]]:
    """``(family, {parameter: value})`` of a spec string ``NAME[:key=value,...]``.

    Raises:
        InputError: an unknown family or parameter, a parameter given twice, a
            field without ``=``, or a value out of range (naming the parameter).
    """
    if not isinstance(text, str):
        raise InputError(f"must be a scenario name or spec string, got {text!r:.40}",
                         argument="name")
    name, sep, rest = text.partition(":")
    info = family_info(name.strip())
    values: dict[str, Any] = {}
    if sep:
        for field_text in rest.split(","):
            key, eq, value = field_text.partition("=")
            key = key.strip()
            if not eq or not key:
                raise InputError(f"expected key=value fields after '{info.name}:', got "
                                 f"{field_text.strip()!r:.40}; parameters: "
                                 f"{choices_text(p.name for p in info.parameters)}",
                                 argument="name")
            param = info.parameter(key)
            if key in values:
                raise InputError("given twice", argument=key)
            values[key] = param.parse(value, info.name)
    return info.name, values


def _resolve_params(info: FamilyInfo, given: dict[str, Any]) -> dict[str, Any]:
    """Every parameter of ``info``: the checked ``given`` values, else the defaults."""
    params = info.defaults()
    for key, value in given.items():
        params[key] = info.parameter(key).check(value, info.name)
    return params


def spec_string(family: str, params: dict[str, Any]) -> str:
    """The canonical spec string: the family, then the parameters that differ from the
    defaults, in the family's order (``"line-up:seed=3,n_objects=4"``)."""
    info = family_info(family)
    parts = [f"{p.name}={p.text(params[p.name])}" for p in info.parameters
             if p.name in params and params[p.name] != p.default]
    return info.name + (":" + ",".join(parts) if parts else "")


def load(name: str, seed: int | None = None, n_objects: int | None = None,
         **params: Any) -> Scenario:
    """Load a bundled scenario or generate a task family's scenario.

    ``load("report-run1")`` reads the package data (works from an installed
    wheel); ``load("line-up", seed=3, n_objects=4)`` and
    ``load("line-up:seed=3,n_objects=4")`` generate the same scenario.  Other
    parameters (``demonstrations``, ``noise``, family-specific ones:
    :func:`family_info`) are keywords or spec-string fields; a parameter may not
    be given both ways.  For the report's runs ``seed`` is the sensor-noise seed
    (:func:`generate`) and ``n_objects`` can only be 3.

    Raises:
        InputError: an unknown name (listing the valid ones), an unknown
            parameter, a value out of range (naming the parameter and its
            range), or a corrupt data file.
    """
    family, values = parse_spec(name)
    info = _FAMILIES[family]
    for key, value in (("seed", seed), ("n_objects", n_objects), *params.items()):
        if value is None and key in ("seed", "n_objects"):
            continue
        if key in values:
            raise InputError("given both in the spec string and as a keyword", argument=key)
        values[key] = value
    resolved = _resolve_params(info, values)
    if not info.generated:
        if resolved == _report_params(DEFAULT_SEED):
            return _load_bundled(family)
        sc = generate(family, resolved["seed"] if resolved["noise"] else None)
        return replace(sc, name=spec_string(family, resolved), params=resolved)
    return _generate_family(info, resolved)


# ----------------------------------------------------------------- geometry helpers


def _footprints(objects: tuple[str, ...]) -> NDArray[np.float64]:
    return np.array([default_footprint(o) for o in objects], dtype=np.float64)


def _clear(poses: NDArray[np.float64], fps: NDArray[np.float64], clearance: float,
           edge: float, fixed: int = 0) -> bool:
    """Whether every footprint lies ``edge`` inside the table and ``clearance`` from the
    others (the first ``fixed`` are obstacles already placed: neither they nor the pairs
    among them are checked again)."""
    polys = [footprint_polygon(p, f) for p, f in zip(poses, fps)]
    for i, poly in enumerate(polys):
        x0, y0, x1, y1 = poly.bounds
        if i >= fixed and (min(x0, y0) < edge or x1 > _TABLE.width - edge
                           or y1 > _TABLE.height - edge):
            return False
        for j in range(max(i + 1, fixed), len(polys)):
            if poly.distance(polys[j]) < clearance:
                return False
    return True


def _scatter(rng: np.random.Generator, fps: NDArray[np.float64], *, clearance: float = 0.03,
             edge: float = 0.02, avoid: list[tuple[NDArray[np.float64], NDArray[np.float64]]]
             | None = None, region: tuple[float, float, float, float] | None = None,
             angle: float | None = None, spread_deg: float = 25.0
             ) -> NDArray[np.float64] | None:
    """Blocks of footprints ``fps`` at random poses, ``clearance`` apart and from the
    ``avoid`` footprints ``(pose, size)``, centres in ``region`` (xmin, ymin, xmax, ymax),
    angles uniform (``angle=None``) or within ``spread_deg`` of ``angle``; None if the
    draw failed."""
    x0, y0, x1, y1 = region or (0.0, 0.0, _TABLE.width, _TABLE.height)
    placed_p = [np.asarray(p, dtype=np.float64) for p, _ in (avoid or [])]
    placed_f = [np.asarray(f, dtype=np.float64) for _, f in (avoid or [])]
    out = []
    for size in fps:
        for _ in range(_SCATTER_TRIES):
            theta = (rng.uniform(-math.pi, math.pi) if angle is None
                     else angle + math.radians(rng.uniform(-spread_deg, spread_deg)))
            pose = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), theta])
            if _clear(np.array([*placed_p, pose]), np.array([*placed_f, size]), clearance,
                      edge, fixed=len(placed_p)):
                placed_p.append(pose)
                placed_f.append(size)
                out.append(pose)
                break
        else:
            return None
    return np.array(out)


def _similar_copy(rng: np.random.Generator, poses: NDArray[np.float64],
                  centre: NDArray[np.float64] | None = None, max_deg: float = 20.0
                  ) -> NDArray[np.float64]:
    """``poses`` turned by 5 to ``max_deg`` degrees about ``centre`` (default: their
    centroid), blocks turned along, and moved by 3-8 cm: a direct similarity image of the
    arrangement."""
    phi = float(rng.uniform(math.radians(5), math.radians(max_deg)) * rng.choice([-1, 1]))
    c = poses[:, :2].mean(axis=0) if centre is None else np.asarray(centre[:2])
    rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    shift = rng.uniform(0.03, 0.08) * _unit(rng.uniform(-math.pi, math.pi))
    out = poses.copy()
    out[:, :2] = (poses[:, :2] - c) @ rot.T + c + shift
    out[:, 2] = np.asarray(wrap_angle(poses[:, 2] + phi))
    return out


def _jitter(rng: np.random.Generator, poses: NDArray[np.float64], *, max_turn_deg: float
            ) -> NDArray[np.float64]:
    """``poses`` with every block moved by 2-5 cm and turned by up to ``max_turn_deg``."""
    out = poses.copy()
    for p in out:
        p[:2] += rng.uniform(0.02, 0.05) * _unit(rng.uniform(-math.pi, math.pi))
        p[2] = float(wrap_angle(p[2] + math.radians(rng.uniform(-max_turn_deg, max_turn_deg))))
    return out


def _unit(angle: float) -> NDArray[np.float64]:
    return np.array([math.cos(angle), math.sin(angle)])


def _turn(rng: np.random.Generator, low_deg: float = 30.0, high_deg: float = 90.0) -> float:
    return float(math.radians(rng.uniform(low_deg, high_deg)) * rng.choice([-1, 1]))


def _fraction(poses: NDArray[np.float64]) -> float:
    """A number in ``[0, 1)`` that is a fixed function of ``poses`` (a task's plan must give
    the same moves for the same start every time it is asked, so it cannot draw)."""
    return float(np.modf(abs(float(np.sum(poses[:, :2]))) * 1000.0)[0])


def _row_slots(order: list[int], n: int, fps: NDArray[np.float64], axis: str, offset: float,
               across: float) -> dict[int, NDArray[np.float64]]:
    """Poses of a row of ``n`` blocks (across the row) at even spacing along ``axis``.

    ``order`` lists the block indices from the low end; ``offset`` (m) shifts
    the row's centre along it, ``across`` is its coordinate on the other axis.
    """
    span = 0.44 - float(fps.max(axis=0)[0])  # centre-to-centre length available (m)
    spacing = min(0.11, span / max(n - 1, 1))
    slots = {}
    for rank, i in enumerate(order):
        along = 0.25 + offset + (rank - (n - 1) / 2) * spacing
        slots[i] = (np.array([along, across, math.pi / 2]) if axis == "x"
                    else np.array([across, along, 0.0]))
    return slots


# ----------------------------------------------------------------- the families' tasks


@dataclass
class _Task:
    """What the demonstrator does, for any start: ``plan(start)`` lists the one-block moves
    ``(object index, target pose)``; ``start(rng, k, first)`` draws demonstrator start ``k``
    (``first`` is start 0, or None); ``imitator(rng, first)`` draws the imitator start."""

    objects: tuple[str, ...]
    text: str
    plan: Any
    start: Any
    imitator: Any


def _moves(start: NDArray[np.float64], plan: list[tuple[int, NDArray[np.float64]]],
           objects: tuple[str, ...]) -> tuple[tuple[_Move, ...], float]:
    """Timed minimum-jerk moves (cm, deg) of ``plan`` from ``start``; and the duration."""
    current = start.copy()
    t = _LEAD
    moves = []
    for i, target in plan:
        d = target[:2] - current[i, :2]
        turn = float(angle_diff(target[2], current[i, 2]))
        dist = float(np.hypot(*d))
        duration = float(np.clip(0.45 + 2.0 * dist + 0.3 * abs(turn) / (math.pi / 2), 0.5, 1.0))
        moves.append(_Move(objects[i], round(t, 6), round(duration, 6), dx=float(d[0]) * 100.0,
                           dy=float(d[1]) * 100.0, dtheta=math.degrees(turn)))
        current[i, :2] = target[:2]
        current[i, 2] = current[i, 2] + turn
        t += duration + _GAP
    return tuple(moves), t - _GAP + _TAIL


def _clean_demo(objects: tuple[str, ...], start: NDArray[np.float64],
                moves: tuple[_Move, ...], duration: float) -> tuple[NDArray[np.float64],
                                                                    NDArray[np.float64]]:
    """The noise-free ``(times, poses in cm and deg)`` of ``moves`` from ``start`` (m, rad)."""
    start_cm = {o: (float(p[0]) * 100.0, float(p[1]) * 100.0, math.degrees(float(p[2])))
                for o, p in zip(objects, start)}
    return _synthesise(objects, start_cm, moves, duration)


def _demonstrator_ok(objects: tuple[str, ...], start: NDArray[np.float64],
                     plan: list[tuple[int, NDArray[np.float64]]]) -> bool:
    """Whether the demonstrator's own moves, straight from each configuration to the next
    (as the minimum-jerk trajectory goes), stay on the table and collision-free (padded)."""
    configs = [start.copy()]
    fps = _footprints(objects)
    for i, target in plan:
        nxt = configs[-1].copy()
        nxt[i] = target
        # a quick test first: the hull of the block's two footprints against the others
        hull = shapely.convex_hull(shapely.union(footprint_polygon(configs[-1][i], fps[i]),
                                                 footprint_polygon(target, fps[i])))
        if any(hull.distance(footprint_polygon(nxt[j], fps[j])) < 2 * DEMONSTRATOR_PAD
               for j in range(len(objects)) if j != i):
            return False
        configs.append(nxt)
    k = len(configs)
    try:
        sub = Subgoals(objects, np.arange(k), np.arange(k, dtype=np.float64), np.array(configs),
                       granularity="custom", footprints=fps, workspace=_TABLE)
        recipe = solve(sub, "absolute_displacement+orientation", start, _TABLE,
                       footprints=fps + 2 * DEMONSTRATOR_PAD)
    except AliceGymError:
        return False
    return int(recipe.info["blocked_moves"]) == 0


def _configurations(objects: tuple[str, ...], start: NDArray[np.float64],
                    plan: list[tuple[int, NDArray[np.float64]]]) -> Subgoals:
    """The exact configurations between the plan's moves, as sub-goals."""
    configs = [start.copy()]
    for i, target in plan:
        configs.append(configs[-1].copy())
        configs[-1][i] = target
    k = len(configs)
    return Subgoals(objects, np.arange(k), np.arange(k, dtype=np.float64), np.array(configs),
                    granularity="custom", footprints=_footprints(objects), workspace=_TABLE)


def _imitation_ok(demo: Demonstration | Subgoals, start: NDArray[np.float64], spec: str,
                  granularity: str | None) -> bool:
    """Whether the imitation under ``spec`` from ``start`` reaches every target unobstructed
    with padded footprints (and the start differs from the demonstrator's).

    ``demo`` is a demonstration (its sub-goals at ``granularity``) or sub-goals.
    """
    first = demo.poses[0]
    if np.max(np.hypot(*(start[:, :2] - first[:, :2]).T)) < MIN_START_DIFFERENCE:
        return False
    try:
        sub = demo if isinstance(demo, Subgoals) else extract_subgoals(demo, str(granularity))
        fps = _footprints(sub.objects)
        recipe = solve(sub, spec, start, _TABLE, footprints=fps + 2 * IMITATION_PAD)
    except AliceGymError:
        return False
    return int(recipe.info["blocked_moves"]) == 0


def _task_debug(rng: np.random.Generator, n: int, params: dict[str, Any]) -> _Task:
    objects = OBJECT_NAMES[:n]
    fps = _footprints(objects)
    heading = rng.uniform(-math.pi, math.pi)
    d = rng.uniform(0.08, 0.15) * _unit(heading)
    return _Task(objects, f"red moved by ({d[0] * 100:.1f}, {d[1] * 100:.1f}) cm",
                 lambda s: [(0, s[0] + [d[0], d[1], 0.0])],
                 lambda r, k, first: _scatter(r, fps),
                 lambda r, first: _scatter(r, fps))


def _task_move_one(rng: np.random.Generator, n: int, params: dict[str, Any]) -> _Task:
    objects = OBJECT_NAMES[:n]
    fps = _footprints(objects)
    m = int(rng.integers(n))
    d = rng.uniform(0.06, 0.14) * _unit(rng.uniform(-math.pi, math.pi))
    turn = _turn(rng)
    return _Task(objects, f"{objects[m]} moved by ({d[0] * 100:.1f}, {d[1] * 100:.1f}) cm and "
                 f"turned by {math.degrees(turn):.0f} degrees",
                 lambda s: [(m, s[m] + [d[0], d[1], turn])],
                 lambda r, k, first: _scatter(r, fps),
                 lambda r, first: _scatter(r, fps))


def _task_rotate_all(rng: np.random.Generator, n: int, params: dict[str, Any]) -> _Task:
    objects = OBJECT_NAMES[:n]
    fps = _footprints(objects)
    turns = [_turn(rng) for _ in range(n)]
    text = ", ".join(f"{o} by {math.degrees(t):.0f}" for o, t in zip(objects, turns))
    return _Task(objects, f"turned in place: {text} degrees",
                 lambda s: [(i, s[i] + [0.0, 0.0, turns[i]]) for i in range(n)],
                 lambda r, k, first: _scatter(r, fps, clearance=0.045),
                 lambda r, first: _scatter(r, fps, clearance=0.045))


def _task_swap(rng: np.random.Generator, n: int, params: dict[str, Any]) -> _Task:
    objects = OBJECT_NAMES[:n]
    fps = _footprints(objects)
    a, b = (int(v) for v in rng.choice(n, size=2, replace=False))
    side = float(rng.choice([-1.0, 1.0]))
    aside = rng.uniform(0.12, 0.16)

    def plan(s: NDArray[np.float64]) -> list[tuple[int, NDArray[np.float64]]]:
        u = s[b, :2] - s[a, :2]
        u = u / max(float(np.hypot(*u)), 1e-9)
        w = side * aside * np.array([-u[1], u[0]])
        return [(a, np.array([*(s[a, :2] + w), s[a, 2]])),  # aside
                (b, np.array([s[a, 0], s[a, 1], s[b, 2]])),  # into the first's place
                (a, np.array([*(s[b, :2] + w), s[a, 2]])),  # along, beside the second's
                (a, np.array([s[b, 0], s[b, 1], s[a, 2]]))]  # into it

    def start(r: np.random.Generator, k: int, first: NDArray[np.float64] | None
              ) -> NDArray[np.float64] | None:
        if first is not None:
            return _similar_copy(r, first)
        pair = _scatter(r, fps[[a, b]])
        if pair is None or np.hypot(*(pair[0, :2] - pair[1, :2])) < 0.13:
            return None
        s = np.zeros((n, 3))
        s[[a, b]] = pair
        moves = plan(s)
        # the others keep clear of the corridor the pair's moves sweep
        u = pair[1, :2] - pair[0, :2]
        centre = (pair[0, :2] + moves[2][1][:2]) / 2.0
        corridor = (np.array([centre[0], centre[1], math.atan2(u[1], u[0])]),
                    np.array([float(np.hypot(*u)) + 0.13, aside + 0.13]))
        rest = [i for i in range(n) if i not in (a, b)]
        others = _scatter(r, fps[rest], avoid=[(pair[0], fps[a]), (pair[1], fps[b]), corridor])
        if others is None:
            return None
        s[rest] = others
        return s

    return _Task(objects, f"{objects[a]} and {objects[b]} exchange places", plan, start,
                 lambda r, first: _similar_copy(r, first))


def _task_line_up(rng: np.random.Generator, n: int, params: dict[str, Any]) -> _Task:
    objects = OBJECT_NAMES[:n]
    fps = _footprints(objects)
    low = bool(rng.integers(2))  # the row along the lower or the upper side
    across = rng.uniform(0.12, 0.16) if low else rng.uniform(0.34, 0.38)
    region = (0.0, across + 0.10, 0.5, 0.5) if low else (0.0, 0.0, 0.5, across - 0.10)
    offset = rng.uniform(-0.02, 0.02)
    order: list[int] = []

    def plan(s: NDArray[np.float64]) -> list[tuple[int, NDArray[np.float64]]]:
        # the row's place varies with the demonstrator start (up to 2 cm across it): what
        # the demonstrator keeps is the row's shape, so that K demonstrations tell
        # relative_position from absolute_displacement (alice_gym.core.inference)
        shift = 0.02 * (2.0 * _fraction(s) - 1.0)
        slots = _row_slots(order, n, fps, "x", offset, across + shift)
        return [(i, slots[i]) for i in order]

    def start(r: np.random.Generator, k: int, first: NDArray[np.float64] | None
              ) -> NDArray[np.float64] | None:
        s = _scatter(r, fps, region=region, angle=math.pi / 2)
        if s is None:
            return None
        if k == 0:
            order[:] = [int(i) for i in np.argsort(s[:, 0])]
            return s
        # another start with the blocks in the same order along the row, at the same
        # angles (the same turns into the row: the intended rotation)
        out = np.empty_like(s)
        out[order] = s[np.argsort(s[:, 0])]
        if first is not None:
            out[:, 2] = first[:, 2]
        return out

    return _Task(objects, f"a row along x at y = {across * 100:.1f} cm", plan, start,
                 lambda r, first: _similar_copy(r, first, np.array([0.25 + offset, across]), 12.0))


def _task_triangle(rng: np.random.Generator, n: int, params: dict[str, Any]) -> _Task:
    objects = OBJECT_NAMES[:n]
    fps = _footprints(objects)
    d_red = rng.uniform(0.05, 0.12) * _unit(rng.uniform(-math.pi, math.pi))
    d_green = rng.uniform(0.05, 0.12) * _unit(rng.uniform(-math.pi, math.pi))
    shape = params["shape"]
    side = float(rng.choice([-1.0, 1.0]))
    if shape == "right":  # on the Thales circle over red-green: the right angle at blue
        psi = rng.uniform(math.radians(50), math.radians(130))
        along, perp = 0.5 + 0.5 * math.cos(psi), 0.5 * math.sin(psi)
    elif shape == "isosceles":  # on the perpendicular bisector
        along, perp = 0.5, rng.uniform(0.6, 1.2)
    elif shape == "equilateral":
        along, perp = 0.5, math.sqrt(3.0) / 2.0
    else:
        along, perp = rng.uniform(-0.2, 1.2), rng.uniform(0.5, 1.2)
    perp *= side

    def plan(s: NDArray[np.float64]) -> list[tuple[int, NDArray[np.float64]]]:
        r = s[0, :2] + d_red
        g = s[1, :2] + d_green
        u = g - r
        apex = r + along * u + perp * np.array([-u[1], u[0]])
        return [(0, np.array([r[0], r[1], s[0, 2]])), (1, np.array([g[0], g[1], s[1, 2]])),
                (2, np.array([apex[0], apex[1], s[2, 2]]))]

    def start(r: np.random.Generator, k: int, first: NDArray[np.float64] | None
              ) -> NDArray[np.float64] | None:
        s = _scatter(r, fps)
        if s is None or np.hypot(*(s[0, :2] + d_red - s[1, :2] - d_green)) < 0.13:
            return None
        return s

    def imitator(r: np.random.Generator, first: NDArray[np.float64]) -> NDArray[np.float64]:
        out = first.copy()
        for i in (0, 1):
            out[i, :2] += r.uniform(0.03, 0.08) * _unit(r.uniform(-math.pi, math.pi))
        return out

    return _Task(objects, f"blue at a {shape} triangle's apex over red-green", plan, start,
                 imitator)


#: The place-setting's places, relative to the plate (m, rad), in object order.
_SETTING = ((0.0, 0.0, 0.0), (-0.12, 0.0, math.pi / 2), (0.12, 0.0, math.pi / 2),
            (0.12, 0.13, 0.0), (0.0, 0.13, 0.0), (-0.12, 0.13, math.pi / 4))


def _task_place_setting(rng: np.random.Generator, n: int, params: dict[str, Any]) -> _Task:
    objects = OBJECT_NAMES[:n]
    fps = _footprints(objects)
    centre = np.array([0.25 + rng.uniform(-0.03, 0.03), rng.uniform(0.10, 0.14), 0.0])
    slots = [centre + _SETTING[i] + [rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01),
                                     math.radians(rng.uniform(-10, 10))] for i in range(n)]
    avoid = [(slots[i], fps[i]) for i in range(n)]
    where = f"({centre[0] * 100:.1f}, {centre[1] * 100:.1f}) cm"
    return _Task(objects, f"the setting around a plate at {where}",
                 lambda s: [(i, slots[i]) for i in range(n)],
                 lambda r, k, first: _scatter(r, fps, avoid=avoid),
                 lambda r, first: _jitter(r, first, max_turn_deg=45.0))


def _task_sort(rng: np.random.Generator, n: int, params: dict[str, Any]) -> _Task:
    objects = OBJECT_NAMES[:n]
    fps = _footprints(objects)
    axis = params["axis"]
    order = sorted(range(n), key=lambda i: COLOUR_ORDER.index(objects[i]))
    low = bool(rng.integers(2))
    across = rng.uniform(0.08, 0.12) if low else rng.uniform(0.38, 0.42)
    slots = _row_slots(order, n, fps, axis, rng.uniform(-0.02, 0.02), across)
    region = ((0.0, across + 0.10, 0.5, 0.5) if low else (0.0, 0.0, 0.5, across - 0.10))
    if axis == "y":
        region = (region[1], region[0], region[3], region[2])
    col = 0 if axis == "x" else 1

    def start(r: np.random.Generator, k: int, first: NDArray[np.float64] | None
              ) -> NDArray[np.float64] | None:
        s = _scatter(r, fps, region=region, angle=slots[0][2], spread_deg=10.0)
        if s is None or [int(i) for i in np.argsort(s[:, col])] == order:
            return None  # already in colour order along the axis
        return s

    return _Task(objects, f"a row along {axis} in colour order",
                 lambda s: [(i, slots[i]) for i in order], start,
                 lambda r, first: _jitter(r, first, max_turn_deg=5.0))


_TASKS = {"debug": _task_debug, "move-one": _task_move_one, "swap": _task_swap,
          "line-up": _task_line_up, "rotate-all": _task_rotate_all, "triangle": _task_triangle,
          "place-setting": _task_place_setting, "sort": _task_sort}


def _generate_family(info: FamilyInfo, params: dict[str, Any]) -> Scenario:
    """Draw a feasible task, its demonstrations and the imitator start (module comment)."""
    n, k_demos = int(params["n_objects"]), int(params["demonstrations"])
    index = list(_FAMILIES).index(info.name)
    rng = np.random.default_rng([int(params["seed"]), index, n])
    for _ in range(_ATTEMPTS):
        task = _TASKS[info.name](rng, n, params)
        demos: list[Demonstration] = []
        starts: list[NDArray[np.float64]] = []
        clean: list[Subgoals] = []
        for k in range(k_demos):
            for _ in range(_START_TRIES):
                s = task.start(rng, k, starts[0] if starts else None)
                if s is None or not _clear(s, _footprints(task.objects), 0.02, 0.01):
                    continue
                plan = task.plan(s)
                if _demonstrator_ok(task.objects, s, plan):
                    break
            else:
                break
            moves, duration = _moves(s, plan, task.objects)
            times, poses = _clean_demo(task.objects, s, moves, duration)
            starts.append(s)
            clean.append(_configurations(task.objects, s, plan))
            noise = (np.random.default_rng([int(params["seed"]), index, n, k])
                     if params["noise"] else None)
            where = f"<generated {info.name} demonstration {k}>"
            demos.append(parse_csv_text(_capture_text(task.objects, times, poses, noise), where))
        if len(demos) < k_demos:
            continue
        for _ in range(_START_TRIES):
            im = task.imitator(rng, starts[0])
            if im is not None and _clear(im, demos[0].footprints, 0.02, 0.01) and \
                    _imitation_ok(clean[0], im, info.intended_metrics, None) and \
                    _imitation_ok(demos[0], im, info.intended_metrics, info.granularity):
                break
        else:
            continue
        start = check_poses_array(im, n, ndim=2, argument="imitator_start")
        name = spec_string(info.name, params)
        return Scenario(name=name, demonstration=demos[0], imitator_start=start,
                        workspace=_TABLE, description=f"{info.description}  This one: "
                        f"{task.text}.", metrics=(info.intended_metrics,),
                        granularity=info.granularity, demonstrations=tuple(demos),
                        intended_metrics=info.intended_metrics, family=info.name,
                        params=dict(params))
    raise ConfigurationError(f"no feasible layout found for {spec_string(info.name, params)!r} "
                             f"after {_ATTEMPTS} tasks; try another seed", argument="seed")
