"""Task families: generated, seeded scenarios loadable by name or spec string."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alice_gym.core import scenarios
from alice_gym.core.errors import InputError
from alice_gym.core.metrics import parse_metrics, similarity_transform
from alice_gym.core.solver import solve
from alice_gym.core.subgoals import extract_subgoals
from alice_gym.core.workspace import configuration_problems, footprint_polygon

GENERATED = [f for f, info in scenarios.families().items() if info.generated]
ALL = list(scenarios.families())


def test_every_family_is_listed_with_its_parameters() -> None:
    assert ALL[:2] == ["report-run1", "report-run2"]
    assert set(GENERATED) == {"debug", "move-one", "swap", "line-up", "rotate-all", "triangle",
                              "place-setting", "sort"}
    for name in ALL:
        info = scenarios.family_info(name)
        assert [p.name for p in info.parameters][:4] == ["seed", "n_objects", "demonstrations",
                                                         "noise"]
        low, high = info.n_objects
        assert 1 <= low <= info.defaults()["n_objects"] <= high <= 6
        parse_metrics(info.intended_metrics, scenarios.OBJECT_NAMES[:low])
    for run in ("report-run1", "report-run2"):
        info = scenarios.family_info(run)
        assert info.n_objects == (3, 3) and not info.variable_count and not info.generated
    assert scenarios.family_info("debug").n_objects == (1, 1)
    assert scenarios.family_info("move-one").n_objects == (2, 6)
    assert scenarios.family_info("place-setting").intended_metrics == \
        "absolute_displacement+orientation"
    assert scenarios.names() == ["report-run1", "report-run2"]  # the bundled ones


@pytest.mark.parametrize("family", GENERATED)
def test_deterministic_under_the_seed(family: str) -> None:
    a = scenarios.load(family, seed=1)
    b = scenarios.load(family, seed=1)
    c = scenarios.load(family, seed=2)
    assert a.demonstration == b.demonstration
    assert np.array_equal(a.imitator_start, b.imitator_start)
    assert a.demonstration != c.demonstration
    assert a.family == family and a.name == f"{family}:seed=1"
    assert a.metrics == (a.intended_metrics,) == (scenarios.family_info(family).intended_metrics,)
    assert a.granularity == scenarios.family_info(family).granularity
    assert a.demonstrations == (a.demonstration,)
    assert a.params == {**scenarios.family_info(family).defaults(), "seed": 1}
    regenerated = scenarios.load(a.family, **a.params)
    assert regenerated.demonstration == a.demonstration and regenerated.name == a.name


def test_spec_string_equals_keywords() -> None:
    text = "line-up:seed=3,n_objects=3"
    a = scenarios.load(text)
    b = scenarios.load("line-up", seed=3, n_objects=3)
    assert a.name == b.name == text
    assert a.demonstration == b.demonstration
    assert np.array_equal(a.imitator_start, b.imitator_start)
    assert a.demonstration.objects == ("red", "green", "blue")
    # the name leaves out the defaults (4 blocks); spaces, any order, booleans
    assert scenarios.load("line-up:seed=3,n_objects=4").name == "line-up:seed=3"
    c = scenarios.load(" line-up : n_objects = 3 , seed=3,noise=false")
    assert c.name == "line-up:seed=3,n_objects=3,noise=false" and c.params["noise"] is False
    assert scenarios.load("sort:axis=y,n_objects=2").params["axis"] == "y"
    assert scenarios.load("triangle:shape=right").params["shape"] == "right"
    for good in (text, "line-up", "report-run1", "report-run2:seed=4", "debug:noise=true"):
        assert scenarios.is_spec(good), good
    for bad in ("nope", "report-run3", "run.csv", "", "line-up:", "line-upx", "line-up:3"):
        assert not scenarios.is_spec(bad), bad
    assert not scenarios.is_spec(3)  # type: ignore[arg-type]


def test_report_runs_are_unchanged() -> None:
    for run in ("report-run1", "report-run2"):
        sc = scenarios.load(run)
        assert sc.name == sc.family == run and sc.demonstrations == (sc.demonstration,)
        assert sc.intended_metrics in sc.metrics
        assert sc.params == {"seed": scenarios.DEFAULT_SEED, "n_objects": 3,
                             "demonstrations": 1, "noise": True}
        assert scenarios.load(run, seed=scenarios.DEFAULT_SEED, n_objects=3).demonstration == \
            sc.demonstration
        other = scenarios.load(f"{run}:seed=5")
        assert other.name == f"{run}:seed=5" and other.params["seed"] == 5
        assert other.demonstration == scenarios.generate(run, 5).demonstration
        assert scenarios.load(run, noise=False).demonstration == \
            scenarios.generate(run, None).demonstration
    assert scenarios.load("report-run1").intended_metrics == "relative_displacement+rotation"


@pytest.mark.parametrize("call, argument, message", [
    (lambda: scenarios.load("line-ups"), "name", r"'debug', .*'report-run1' or 'report-run2'"),
    (lambda: scenarios.load("line-up", n_objects=9), "n_objects", r"integer in \[3, 5\], got 9"),
    (lambda: scenarios.load("line-up:n_objects=2"), "n_objects", r"in \[3, 5\], got 2"),
    (lambda: scenarios.load("line-up:n_objects=four"), "n_objects", "integer"),
    (lambda: scenarios.load("line-up:n_objects=4.0"), "n_objects", "integer"),
    (lambda: scenarios.load("line-up", n_objects=True), "n_objects", "integer"),
    (lambda: scenarios.load("line-up:bogus=1"), "bogus",
     r"unknown parameter 'bogus' of scenario family 'line-up'; valid: 'seed', 'n_objects'"),
    (lambda: scenarios.load("line-up", colour="red"), "colour", "unknown parameter"),
    (lambda: scenarios.load("line-up:seed"), "name", "expected key=value"),
    (lambda: scenarios.load("line-up:seed=1,seed=2"), "seed", "given twice"),
    (lambda: scenarios.load("line-up:seed=1", seed=1), "seed", "both in the spec string"),
    (lambda: scenarios.load("line-up", seed=-1), "seed", r"\[0, 4294967295\]"),
    (lambda: scenarios.load("line-up:seed=99999999999"), "seed", r"\[0, 4294967295\]"),
    (lambda: scenarios.load("line-up", demonstrations=9), "demonstrations", r"\[1, 8\]"),
    (lambda: scenarios.load("line-up:noise=maybe"), "noise", "true or false"),
    (lambda: scenarios.load("line-up", noise="yes"), "noise", "true or false"),
    (lambda: scenarios.load("triangle:shape=square"), "shape", "'random', 'right', "),
    (lambda: scenarios.load("triangle", n_objects=4), "n_objects", "must be 3 "),
    (lambda: scenarios.load("report-run1", n_objects=4), "n_objects", "must be 3 "),
    (lambda: scenarios.load("report-run1", demonstrations=2), "demonstrations", "must be 1 "),
    (lambda: scenarios.load("sort", shape="right"), "shape", "unknown parameter"),
    (lambda: scenarios.family_info("nope"), "name", "unknown scenario"),
])
def test_bad_input_names_the_parameter_and_the_valid_values(call, argument, message) -> None:
    with pytest.raises(InputError, match=message) as info:
        call()
    assert info.value.argument == argument


# --------------------------------------------------------------- feasibility


def _check_feasible(sc: scenarios.Scenario) -> None:
    """Starts and targets on the table, blocks apart, imitator start different, every
    intended target reached unobstructed (the arm reaches the whole table)."""
    demo = sc.demonstration
    fps, objects, ws = demo.footprints, demo.objects, sc.workspace
    assert configuration_problems(sc.imitator_start, fps, objects, ws) == []
    for d in sc.demonstrations:
        assert d.objects == objects and d.n_frames < 2000
        assert configuration_problems(d.poses[0], fps, objects, ws) == []
        assert configuration_problems(d.poses[-1], fps, objects, ws) == []
    moved = np.hypot(*(sc.imitator_start[:, :2] - demo.poses[0, :, :2]).T)
    assert moved.max() >= 0.02  # the imitation is not a replay
    recipe = solve(extract_subgoals(demo, sc.granularity), sc.intended_metrics,
                   sc.imitator_start, ws, footprints=fps)
    assert recipe.info["blocked_moves"] == 0
    assert float(np.max(recipe.residuals)) < 1e-9
    for k in range(len(recipe.targets)):
        assert configuration_problems(recipe.targets[k], fps, objects, ws) == [], k
        polys = [footprint_polygon(p, f) for p, f in zip(recipe.targets[k], fps)]
        for i in range(len(polys)):  # 1.5 cm between blocks, as the report's runs
            for j in range(i + 1, len(polys)):
                assert polys[i].distance(polys[j]) >= 0.015 - 1e-9, (k, i, j)


@st.composite
def _family_cases(draw: st.DrawFn) -> tuple[str, int, int]:
    family = draw(st.sampled_from(GENERATED))
    low, high = scenarios.family_info(family).n_objects
    return family, draw(st.integers(0, 10**6)), draw(st.integers(low, min(high, 4)))


@settings(max_examples=25, deadline=None)
@given(_family_cases())
def test_starts_and_targets_are_feasible_for_many_seeds(case: tuple[str, int, int]) -> None:
    family, seed, n = case
    sc = scenarios.load(family, seed=seed, n_objects=n)
    assert sc.demonstration.objects == scenarios.OBJECT_NAMES[:n]
    _check_feasible(sc)


@pytest.mark.parametrize("family", GENERATED)
def test_largest_count_is_feasible(family: str) -> None:
    _check_feasible(scenarios.load(family, n_objects=scenarios.family_info(family).n_objects[1]))


def test_capture_is_realistic() -> None:
    sc = scenarios.load("move-one", seed=4, n_objects=4)
    clean = scenarios.load("move-one", seed=4, n_objects=4, noise=False).demonstration
    demo = sc.demonstration
    assert np.allclose(np.diff(demo.times), 1 / 240.0, atol=1e-6)
    dxy = (demo.poses[..., :2] - clean.poses[..., :2]).ravel()
    assert np.std(dxy) == pytest.approx(0.0008, rel=0.1)
    step = np.hypot(*np.diff(clean.poses[..., :2], axis=0).transpose(2, 0, 1))
    step += np.abs(np.diff(np.unwrap(clean.poses[..., 2], axis=0), axis=0))
    moving = step > 1e-9
    assert moving.sum(axis=1).max() == 1  # one block at a time
    assert not moving[:48].any() and not moving[-48:].any()  # still at both ends
    assert moving.any(axis=0).sum() == 1  # move-one: one block moves


def test_every_line_up_ends_in_an_even_row() -> None:
    for seed in range(3):
        final = scenarios.load("line-up", seed=seed, noise=False).demonstration.poses[-1]
        xs = np.sort(final[:, 0])
        assert np.allclose(np.diff(xs), np.diff(xs)[0], atol=1e-5) and np.ptp(final[:, 1]) < 1e-5


def test_sort_orders_by_colour_along_the_axis() -> None:
    for axis, col in (("x", 0), ("y", 1)):
        sc = scenarios.load("sort", axis=axis, noise=False, seed=2)
        demo = sc.demonstration
        ranks = [scenarios.COLOUR_ORDER.index(o) for o in demo.objects]
        along = demo.poses[-1, :, col]
        assert list(np.argsort(along)) == list(np.argsort(ranks))
        assert list(np.argsort(demo.poses[0, :, col])) != list(np.argsort(ranks))


def test_swap_exchanges_two_places() -> None:
    demo = scenarios.load("swap", seed=5, noise=False).demonstration
    start, final = demo.poses[0, :, :2], demo.poses[-1, :, :2]
    moved = np.nonzero(np.hypot(*(final - start).T) > 1e-6)[0]
    assert len(moved) == 2
    a, b = moved
    assert np.allclose(final[a], start[b], atol=1e-5) and np.allclose(final[b], start[a], atol=1e-5)


@pytest.mark.parametrize("shape", ["right", "isosceles", "equilateral"])
def test_triangle_shapes(shape: str) -> None:
    final = scenarios.load("triangle", shape=shape, noise=False).demonstration.poses[-1, :, :2]
    r, g, b = final
    # exact up to the capture file's rounding (1e-4 cm)
    if shape == "right":
        u, v = r - b, g - b
        assert abs(float(u @ v)) / float(np.hypot(*u) * np.hypot(*v)) < 1e-4
    else:
        assert np.hypot(*(b - r)) == pytest.approx(np.hypot(*(b - g)), abs=1e-5)
    if shape == "equilateral":
        assert np.hypot(*(b - r)) == pytest.approx(np.hypot(*(g - r)), abs=1e-5)


# ---------------------------------------------------- K demonstrations, one task


def _same_effect(spec: str, a: object, b: object) -> None:
    """Demonstrations ``a`` and ``b`` have the same intended effect under ``spec`` (noise-free
    captures: exact up to the file's rounding, 1e-4 cm and 1e-4 degree)."""
    objects = a.objects  # type: ignore[attr-defined]
    parsed = parse_metrics(spec, objects)
    a0, a1 = a.poses[0], a.poses[-1]  # type: ignore[attr-defined]
    b0, b1 = b.poses[0], b.poses[-1]  # type: ignore[attr-defined]
    sim = similarity_transform(a1[:, :2], b1[:, :2])
    for i, metric in enumerate(parsed.per_object):
        for term in metric.displacement_terms:
            if term.name == "absolute_displacement":
                assert np.allclose(a1[i, :2], b1[i, :2], atol=1e-5)
            elif term.name == "relative_displacement":
                assert np.allclose(a1[i, :2] - a0[i, :2], b1[i, :2] - b0[i, :2], atol=1e-5)
            else:  # relative_position: the same arrangement, up to a direct similarity
                assert term.name == "relative_position"
                z = sim[0] * complex(*a1[i, :2]) + sim[1]
                assert abs(z - complex(*b1[i, :2])) < 1e-5
        for term in metric.angular_terms:
            if term.name == "orientation":
                assert math.cos(a1[i, 2] - b1[i, 2]) == pytest.approx(1.0)
            else:
                assert term.name == "rotation"
                turn_a, turn_b = a1[i, 2] - a0[i, 2], b1[i, 2] - b0[i, 2]
                assert math.cos(turn_a - turn_b) == pytest.approx(1.0)


@pytest.mark.parametrize("family", GENERATED)
def test_k_demonstrations_share_the_intended_effect(family: str) -> None:
    sc = scenarios.load(family, demonstrations=3, noise=False, seed=7)
    assert len(sc.demonstrations) == 3 and sc.demonstrations[0] is sc.demonstration
    assert sc.name == f"{family}:seed=7,demonstrations=3,noise=false"
    first = sc.demonstration
    for other in sc.demonstrations[1:]:
        assert not np.allclose(other.poses[0], first.poses[0])  # another start
        _same_effect(sc.intended_metrics, first, other)
    # the first demonstration does not depend on how many there are
    alone = scenarios.load(family, noise=False, seed=7)
    assert alone.demonstration == first


def test_the_cli_lists_every_family_with_its_parameters(capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    from alice_gym.cli.app import main

    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ALL:
        assert f"\n{name}" in "\n" + out
    assert "n_objects" in out and "[3, 5]" in out and "relative_position+rotation" in out
    assert "shape" in out and "'equilateral'" in out


def test_every_block_name_has_its_own_colour_everywhere() -> None:
    """The families' blocks are drawn in the colour they are named after, in the figures and in
    both simulators (``sort`` orders them by colour): each simulator's shade is nearest in hue
    to the figures' colour of its own name, and the six names have six different hues."""
    import matplotlib.colors as mcolors

    from alice_gym.bodies.manipulator import embodiment as manipulator
    from alice_gym.bodies.robots import embodiment as robots
    from alice_gym.core.viz import object_color

    def hue(rgb: object) -> float:
        return float(mcolors.rgb_to_hsv(np.asarray(rgb, dtype=float))[0])

    def apart(a: float, b: float) -> float:  # on the hue circle
        return min(abs(a - b), 1.0 - abs(a - b))

    names = scenarios.OBJECT_NAMES
    reference = {n: hue(mcolors.to_rgb(object_color(n, i))) for i, n in enumerate(names)}
    assert min(apart(reference[a], reference[b]) for a in names for b in names if a != b) > 0.05
    for name in names:
        for shade in (np.array(robots.ROBOT_COLOURS[name]) / 255.0,
                      np.array(manipulator._COLOURS[name][:3])):
            nearest = min(names, key=lambda n: apart(reference[n], hue(shade)))
            assert nearest == name, (name, shade)
