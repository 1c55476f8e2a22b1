"""Bundled scenarios: data files, capture realism, and the geometric design constraint."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from alice_gym.core import scenarios
from alice_gym.core.errors import InputError
from alice_gym.core.subgoals import extract_subgoals
from alice_gym.core.workspace import configuration_problems, footprint_polygon

NAMES = ["report-run1", "report-run2"]
MARGIN = 0.015  # m, from the table edges and between blocks
REPO = Path(__file__).resolve().parents[2]


def test_names_and_unknown_name() -> None:
    assert scenarios.names() == NAMES
    with pytest.raises(InputError, match=r"'report-run1' or 'report-run2'") as info:
        scenarios.load("report-run3")
    assert info.value.argument == "name"
    with pytest.raises(InputError, match="unknown scenario"):
        scenarios.generate("nope")


@pytest.mark.parametrize("name", NAMES)
def test_load(name: str) -> None:
    sc = scenarios.load(name)
    demo = sc.demonstration
    assert sc.name == name and demo.objects == ("red", "green", "blue")
    assert np.allclose(demo.footprints, [[0.10, 0.08], [0.08, 0.05], [0.08, 0.05]])
    assert sc.imitator_start.shape == (3, 3)
    assert configuration_problems(sc.imitator_start, demo.footprints, demo.objects,
                                  sc.workspace) == []
    assert sc.workspace.width == 0.5 and sc.workspace.height == 0.5
    assert sc.granularity == {"report-run1": "fine", "report-run2": "coarse"}[name]
    assert len(sc.metrics) == {"report-run1": 9, "report-run2": 3}[name]
    assert sc.description


def test_metric_specs() -> None:
    run1 = scenarios.load("report-run1").metrics
    assert "relative_displacement+rotation" in run1 and "absolute_displacement" in run1
    assert len(set(run1)) == 9
    assert scenarios.load("report-run2").metrics[0] == (
        "red=absolute_displacement,green=relative_displacement,blue=relative_position")


@pytest.mark.parametrize("name", NAMES)
def test_package_data_is_up_to_date(name: str, tmp_path: Path) -> None:
    loaded = scenarios.load(name)
    generated = scenarios.generate(name)
    assert loaded.demonstration == generated.demonstration
    assert np.array_equal(loaded.imitator_start, generated.imitator_start)
    assert loaded.metrics == generated.metrics
    spec = importlib.util.spec_from_file_location("make_scenarios",
                                                  REPO / "demos" / "make_scenarios.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--out", str(tmp_path), name]) == 0
    shipped = REPO / "alice_gym" / "data" / "scenarios"
    for suffix in (".json", ".csv"):
        assert (tmp_path / f"{name}{suffix}").read_bytes() == \
            (shipped / f"{name}{suffix}").read_bytes()
    doc = json.loads((shipped / f"{name}.json").read_text())
    assert doc["format"] == "alice-gym/scenario" and doc["version"] == 1
    assert doc["demonstration"] == f"{name}.csv"
    assert module.main(["--out", str(tmp_path), "--seed", "5", name]) == 0
    assert (tmp_path / f"{name}.csv").read_bytes() != (shipped / f"{name}.csv").read_bytes()


@pytest.mark.parametrize("name", NAMES)
def test_capture_is_realistic(name: str) -> None:
    demo = scenarios.load(name).demonstration
    clean = scenarios.generate(name, None).demonstration
    assert demo.n_frames < 1000
    assert np.allclose(np.diff(demo.times), 1 / 240.0, atol=1e-6)
    # sensor noise at the LIBERTY's static accuracy
    dxy = (demo.poses[..., :2] - clean.poses[..., :2]).ravel()
    dth = np.degrees(np.angle(np.exp(1j * (demo.poses[..., 2] - clean.poses[..., 2])))).ravel()
    assert np.std(dxy) == pytest.approx(0.0008, rel=0.05)
    assert np.std(dth) == pytest.approx(0.15, rel=0.05)
    # one object moves at a time, with still frames before, between and after
    step = np.hypot(*np.diff(clean.poses[..., :2], axis=0).transpose(2, 0, 1))
    step += np.abs(np.diff(np.unwrap(clean.poses[..., 2], axis=0), axis=0))
    moving = step > 1e-9
    assert moving.sum(axis=1).max() == 1
    assert not moving[:48].any() and not moving[-48:].any()  # 0.2 s still at both ends
    mover = np.where(moving.any(axis=1), moving.argmax(axis=1), -1)
    changes = np.nonzero(np.diff(mover))[0]
    runs = np.split(mover, changes + 1)
    assert [int(r[0]) for r in runs] == [-1, 0, -1, 1, -1, 2, -1] + (
        [2, -1] if name == "report-run2" else [])
    # moves of a few cm to ~15 cm
    for i in range(3):
        travel = np.linalg.norm(clean.poses[-1, i, :2] - clean.poses[0, i, :2])
        assert 0.03 <= travel <= 0.16


def test_run1_rotations_and_directions() -> None:
    clean = scenarios.generate("report-run1", None).demonstration
    d = clean.poses[-1] - clean.poses[0]
    assert d[0, 1] < -0.05 and abs(d[0, 0]) < 1e-9 and math.degrees(d[0, 2]) == pytest.approx(35)
    assert d[1, 0] > 0.05 and abs(d[1, 1]) < 1e-9
    assert d[2, 1] > 0.05 and abs(d[2, 0]) < 1e-9
    start = scenarios.load("report-run1").imitator_start
    rel = start - clean.poses[0]
    assert rel[0, 0] > 0.05 and math.degrees(rel[0, 2]) == pytest.approx(90)
    assert rel[1, 1] < -0.02 and math.degrees(rel[1, 2]) == pytest.approx(45)
    assert rel[2, 0] < 0 and rel[2, 1] > 0 and 10 <= math.degrees(rel[2, 2]) <= 15


def _blue_critical_positions(demo_poses: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Blue's distinct positions at the critical frames (dropping repeats < 1 cm)."""
    out: list[np.ndarray] = []
    for p in demo_poses[frames, 2, :2]:
        if not out or np.linalg.norm(p - out[-1]) > 0.01:
            out.append(p)
    return np.array(out)


def _triangles(demo_poses: np.ndarray, frames: np.ndarray) -> tuple[float, float]:
    """(cos of the angle at blue at the right-triangle point, |BR| - |BG| at the last)."""
    blue = _blue_critical_positions(demo_poses, frames)
    red, green = demo_poses[-1, 0, :2], demo_poses[-1, 1, :2]
    right, iso = blue[-2], blue[-1]
    u, v = red - right, green - right
    cos = float(u @ v / np.linalg.norm(u) / np.linalg.norm(v))
    return cos, float(np.linalg.norm(iso - red) - np.linalg.norm(iso - green))


def test_run2_triangles() -> None:
    sc = scenarios.load("report-run2")
    clean = scenarios.generate("report-run2", None).demonstration
    d = clean.poses[-1] - clean.poses[0]
    assert d[0, 1] > 0.05 and abs(d[0, 0]) < 1e-9  # red upwards
    assert d[1, 0] > 0.05 and abs(d[1, 1]) < 0.03  # green sideways to the right
    assert np.allclose(clean.poses[..., 2], 0.0)  # no rotations
    for g in ("coarse", "fine"):
        frames = extract_subgoals(sc.demonstration, g).frames
        assert len(_blue_critical_positions(clean.poses, frames)) == 3  # start, right, iso
        cos, diff = _triangles(clean.poses, frames)  # exact up to where the move stops
        assert abs(cos) < 1e-3 and abs(diff) < 1e-4
        cos, diff = _triangles(sc.demonstration.poses, frames)  # up to the noise
        assert abs(cos) < 0.05 and abs(diff) < 0.004
    start = sc.imitator_start - clean.poses[0]
    assert start[0, 0] > 0.01 and start[0, 1] < -0.01  # red down and to the right
    assert start[1, 1] > 0.01 and abs(start[1, 0]) < 1e-12  # green up
    assert np.allclose(start[2], 0.0)  # blue unchanged


# ----------------------------------------------------------------- the design constraint


def _margins(poses: np.ndarray, footprints: np.ndarray) -> tuple[float, float]:
    """(smallest distance of a footprint to a table edge, smallest gap between blocks)."""
    polys = [footprint_polygon(poses[i], footprints[i]) for i in range(len(poses))]
    edge = min(min(b[0], b[1], 0.5 - b[2], 0.5 - b[3]) for b in (p.bounds for p in polys))
    gap = min(polys[i].distance(polys[j]) if not polys[i].intersects(polys[j]) else -1.0
              for i in range(len(polys)) for j in range(i + 1, len(polys)))
    return edge, gap


def _angles(angular: str, model: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Imitator angles (K, N): start angle, start + model rotation, or model angle."""
    if angular == "":
        return np.repeat(start[None, :, 2], len(model), axis=0)
    if angular == "rotation":
        return start[None, :, 2] + model[:, :, 2] - model[0, :, 2]
    assert angular == "orientation"
    return model[:, :, 2]


def _displacement_xy(metric: str, model: np.ndarray, start: np.ndarray, i: int) -> np.ndarray:
    if metric == "absolute_displacement":  # X'_I = X'_M
        return model[:, i, :2]
    assert metric == "relative_displacement"  # X'_I = X_I + X'_M - X_M
    return start[i, :2] + model[:, i, :2] - model[0, i, :2]


def _similarity(p: np.ndarray, q: np.ndarray) -> tuple[complex, complex, complex]:
    """Least-squares similarity z -> a (z - pm) + qm taking points p onto q (complex)."""
    zp = p[:, 0] + 1j * p[:, 1]
    zq = q[:, 0] + 1j * q[:, 1]
    pm, qm = zp.mean(), zq.mean()
    a = np.sum(np.conj(zp - pm) * (zq - qm)) / np.sum(np.abs(zp - pm) ** 2)
    return complex(a), complex(pm), complex(qm)


def _apply(sim: tuple[complex, complex, complex], p: np.ndarray) -> np.ndarray:
    a, pm, qm = sim
    z = qm + a * ((p[..., 0] + 1j * p[..., 1]) - pm)
    return np.stack([z.real, z.imag], axis=-1)


def _model_sets(name: str) -> dict[str, np.ndarray]:
    """Model poses at the critical points of each preset (bundled capture), and at every
    4th frame of the noise-free capture (which covers any granularity)."""
    sc = scenarios.load(name)
    out = {g: sc.demonstration.poses[extract_subgoals(sc.demonstration, g).frames]
           for g in ("fine", "coarse")}
    out["all frames (noise-free)"] = scenarios.generate(name, None).demonstration.poses[::4]
    return out


def _check(targets_xy: np.ndarray, angles: np.ndarray, footprints: np.ndarray,
           what: str) -> None:
    for k in range(len(targets_xy)):
        pose = np.concatenate([targets_xy[k], angles[k][:, None]], axis=1)
        edge, gap = _margins(pose, footprints)
        assert edge >= MARGIN, f"{what}: critical point {k}: {edge * 100:.2f} cm from the edge"
        assert gap >= MARGIN, f"{what}: critical point {k}: blocks {gap * 100:.2f} cm apart"


def test_run1_targets_stay_on_the_table_and_apart() -> None:
    sc = scenarios.load("report-run1")
    start, fps = sc.imitator_start, sc.demonstration.footprints
    for label, model in _model_sets("report-run1").items():
        for spec in sc.metrics:
            displacement, _, angular = spec.partition("+")
            angles = _angles(angular, model, start)
            what = f"{spec} ({label})"
            if displacement != "relative_position":
                xy = np.stack([_displacement_xy(displacement, model, start, i)
                               for i in range(3)], axis=1)
                _check(xy, angles, fps, what)
                continue
            # relative position for all three: the model's configuration mapped by the
            # similarity that best takes the model's start onto the imitator's start ...
            sim = _similarity(model[0, :, :2], start[:, :2])
            _check(_apply(sim, model[:, :, :2]), angles, fps, what + " fixed similarity")
            if label.startswith("all"):
                continue
            # ... or, sub-goal by sub-goal, onto the imitator's previous configuration
            previous = start[:, :2]
            xy = []
            for k in range(len(model)):
                previous = _apply(_similarity(model[k, :, :2], previous), model[k, :, :2])
                xy.append(previous)
            _check(np.array(xy), angles, fps, what + " sequential similarity")


def test_run2_targets_stay_on_the_table_and_apart() -> None:
    sc = scenarios.load("report-run2")
    start, fps = sc.imitator_start, sc.demonstration.footprints
    objects = sc.demonstration.objects
    for label, model in _model_sets("report-run2").items():
        for spec in sc.metrics:
            metric = dict(item.split("=") for item in spec.split(","))
            xy = np.zeros(model[:, :, :2].shape)
            rel = [objects.index(o) for o in objects if metric[o] == "relative_position"]
            assert len(rel) == 1
            for i, o in enumerate(objects):
                if i not in rel:
                    xy[:, i] = _displacement_xy(metric[o], model, start, i)
            i = rel[0]
            others = [j for j in range(3) if j != i]
            for k in range(len(model)):  # similar triangle on the other two targets
                sim = _similarity(model[k, others, :2], xy[k, others])
                xy[k, i] = _apply(sim, model[k, i, :2])
            _check(xy, _angles("", model, start), fps, f"{spec} ({label})")
