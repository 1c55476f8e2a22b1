"""Random imitator starts: the fast configuration check, the unchanged draws, the fallback."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import alice_gym  # noqa: F401
from alice_gym.bodies import task
from alice_gym.core.angles import wrap_angle
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.workspace import (
    EDGE_TOLERANCE,
    SCREEN_AMBIGUOUS,
    Workspace,
    configuration_ok,
    configuration_problems,
    configuration_screen,
)

ROBOTS, MANIPULATOR = "Jabberwocky-Robots-v0", "Jabberwocky-Manipulator-v0"
SIZES = [(0.10, 0.08), (0.08, 0.05), (0.05, 0.05), (0.12, 0.02)]
#: offsets (m) that put two blocks exactly touching, nearly touching or barely overlapping
NEAR = [0.0, 1e-15, -1e-15, 1e-12, -1e-12, 1e-9, -1e-9, 1e-7, -1e-7, 1e-5, -1e-5, -1e-4, 2e-3]
ANGLES = [0.0, math.pi / 2, math.pi, -math.pi / 2, math.pi / 4, 1e-12, -1e-9]


def _exact_ok(poses: np.ndarray, footprints: np.ndarray, ws: Workspace) -> bool:
    return not configuration_problems(poses, footprints, [str(i) for i in range(len(poses))], ws)


@st.composite
def configurations(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, Workspace]:
    """Random, touching and edge-grazing configurations of 2-6 blocks."""
    ws = Workspace(draw(st.sampled_from([0.5, 0.3, 1.0])), draw(st.sampled_from([0.5, 0.4])))
    n = draw(st.integers(2, 6))
    f = np.array([draw(st.sampled_from(SIZES)) for _ in range(n)])
    coord = st.floats(-0.05, 0.55, allow_nan=False)
    angle = st.one_of(st.sampled_from(ANGLES), st.floats(-math.pi, math.pi))
    p = np.array([[draw(coord), draw(coord), draw(angle)] for _ in range(n)])
    for k in range(1, n):
        mode = draw(st.sampled_from(["free", "touch", "touch", "edge"]))
        if mode == "touch":  # block k beside block j along j's own x or y axis, maybe turned
            j = draw(st.integers(0, k - 1))
            p[k, 2] = p[j, 2] + draw(st.sampled_from([0.0, math.pi / 2, math.pi, 0.3]))
            axis = draw(st.integers(0, 1))
            along = 0.5 * (f[j, axis] + (f[k, axis] if p[k, 2] == p[j, 2] else f[k, 1 - axis]))
            gap = along + draw(st.sampled_from(NEAR))
            slide = draw(st.floats(-0.05, 0.05))
            c, s = math.cos(p[j, 2]), math.sin(p[j, 2])
            u, v = (c, s), (-s, c)
            a, b = (u, v) if axis == 0 else (v, u)
            p[k, :2] = p[j, :2] + gap * np.array(a) + slide * np.array(b)
        elif mode == "edge":  # an edge on the table's border, within rounding of the tolerance
            p[k, 2] = draw(st.sampled_from([0.0, math.pi / 2]))
            half = f[k, 0 if p[k, 2] == 0.0 else 1] / 2
            p[k, 0] = half - EDGE_TOLERANCE + draw(st.sampled_from(NEAR))
    return p, f, ws


def _check(p: np.ndarray, f: np.ndarray, ws: Workspace) -> None:
    exact = _exact_ok(p, f, ws)
    assert configuration_ok(p, f, ws) == exact
    code, _, _ = configuration_screen(p, f, ws)
    if code != SCREEN_AMBIGUOUS:
        assert bool(code) == exact  # a clear decision of the screen is the exact one
    batch, _, _ = configuration_screen(np.stack([p, p]), f, ws)
    assert (batch == code).all()


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configurations())
def test_configuration_ok_decides_as_configuration_problems(
        config: tuple[np.ndarray, np.ndarray, Workspace]) -> None:
    _check(*config)


@st.composite
def touching_pairs(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, Workspace]:
    """Two blocks in the middle of a large table, side to side, corner to side or corner to
    corner, touching, a hair apart or overlapping by about the tolerance's area."""
    f = np.array([draw(st.sampled_from(SIZES)), draw(st.sampled_from(SIZES))])
    ta = draw(st.one_of(st.sampled_from(ANGLES), st.floats(-math.pi, math.pi)))
    turn = draw(st.one_of(st.sampled_from([0.0, math.pi / 2, math.pi, math.pi / 4]),
                          st.floats(-math.pi, math.pi)))
    tb = ta + turn
    axis = draw(st.sampled_from([0.0, math.pi / 2, math.pi, -math.pi / 2]))
    direction = np.array([math.cos(ta + axis), math.sin(ta + axis)])
    cb, sb = abs(math.cos(tb - ta - axis)), abs(math.sin(tb - ta - axis))
    reach_a = f[0, 0] / 2 if axis in (0.0, math.pi) else f[0, 1] / 2
    reach_b = f[1, 0] / 2 * cb + f[1, 1] / 2 * sb  # b's support along the direction
    slide = draw(st.one_of(st.floats(-0.08, 0.08), st.sampled_from(
        [(f[0, 1 if axis in (0.0, math.pi) else 0] + f[1, 1]) / 2 * k
         for k in (-1.0, 1.0)])))
    side = np.array([-direction[1], direction[0]])
    gap = reach_a + reach_b + draw(st.sampled_from(NEAR + [-2e-4, -5e-5]))
    centre_b = np.array([1.0, 1.0]) + gap * direction + slide * side
    p = np.array([[1.0, 1.0, ta], [centre_b[0], centre_b[1], tb]])
    p[:, 2] = wrap_angle(p[:, 2])
    return p, f, Workspace(2.0, 2.0)


@settings(max_examples=600, deadline=None)
@given(touching_pairs())
def test_touching_pairs_decide_as_configuration_problems(
        config: tuple[np.ndarray, np.ndarray, Workspace]) -> None:
    _check(*config)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(SIZES), st.one_of(st.sampled_from(ANGLES), st.floats(-math.pi, math.pi)),
       st.sampled_from(NEAR), st.integers(0, 3), st.floats(0.15, 0.35))
def test_blocks_at_the_table_edge_decide_as_configuration_problems(
        size: tuple[float, float], theta: float, offset: float, edge: int, along: float) -> None:
    ws = Workspace(0.5, 0.5)
    c, s = abs(math.cos(theta)), abs(math.sin(theta))
    ext = (size[0] * c + size[1] * s) / 2 if edge < 2 else (size[0] * s + size[1] * c) / 2
    depth = ext - EDGE_TOLERANCE + offset  # the extreme corner at the edge's tolerance
    x, y = [(depth, along), (0.5 - depth, along), (along, depth), (along, 0.5 - depth)][edge]
    _check(np.array([[x, y, theta], [0.25, 0.25, 0.0]]), np.array([size, (0.01, 0.01)]), ws)


def test_configuration_screen_batch_matches_exact() -> None:
    rng = np.random.default_rng(7)
    ws = Workspace()
    f = np.array([SIZES[0], SIZES[1], SIZES[1], SIZES[2], SIZES[3]]) + 0.04
    poses = np.concatenate([rng.uniform(0, 0.5, (4000, 5, 2)),
                            rng.uniform(-math.pi, math.pi, (4000, 5, 1))], axis=2)
    code, _, _ = configuration_screen(poses, f, ws)
    assert (code != SCREEN_AMBIGUOUS).mean() > 0.9
    for t in range(0, 4000, 7):
        exact = _exact_ok(poses[t], f, ws)
        assert configuration_ok(poses[t], f, ws) == exact
        if code[t] != SCREEN_AMBIGUOUS:
            assert bool(code[t]) == exact


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_non_finite_poses_are_not_decided_by_the_screen() -> None:
    ws = Workspace()
    p = np.array([[np.nan, 0.2, 0.0], [0.3, 0.3, 0.0]])
    f = np.array(SIZES[:2])
    code, unsure_on, _ = configuration_screen(p, f, ws)
    assert code == SCREEN_AMBIGUOUS and unsure_on[0]
    for bad in (np.nan, np.inf, -np.inf):  # the same result, or the same error (shapely's)
        for index in ((0, 0), (0, 2), (1, 1)):
            q = p.copy()
            q[index] = bad
            assert _outcome(configuration_ok, q, f, ws) == _outcome(_exact_ok, q, f, ws)


def _outcome(check: object, *args: object) -> object:
    try:
        return check(*args)  # type: ignore[operator]
    except Exception as exc:
        return type(exc)


def old_sample_start(env: task.TaskEnv) -> np.ndarray | None:
    """The loop before the fast check, as it was (reference); None where it raised."""
    n, m, rng = env.n_objects, env.start_margin, env.np_random
    for _ in range(10_000):
        poses = np.column_stack([rng.uniform(m, env.workspace.width - m, n),
                                 rng.uniform(m, env.workspace.height - m, n),
                                 rng.uniform(-math.pi, math.pi, n)])
        poses[:, 2] = wrap_angle(poses[:, 2])
        if configuration_problems(poses, env.footprints + 2 * m, env.objects, env.workspace):
            continue
        if not env.require_feasible_start or old_feasible(env, poses):
            return poses
    return None


def old_feasible(env: task.TaskEnv, start: np.ndarray) -> bool:
    """The feasibility test before the fast check (reference)."""
    chain = env._target_chain(start)
    return not any(configuration_problems(chain[k], env.footprints, env.objects, env.workspace)
                   for k in range(env._n_subgoals))


def _base(env_id: str, scenario: str) -> task.TaskEnv:
    env = gym.make(env_id, scenario=scenario, control="commands", imitator_start="random")
    return env.unwrapped  # type: ignore[return-value]


@pytest.mark.parametrize("env_id,scenario,seeds", [
    (ROBOTS, "line-up:seed=5", (0,)),
    (ROBOTS, "move-one:seed=3", (0, 1, 2, 3)),
    (ROBOTS, "rotate-all:seed=2,n_objects=4", (0, 1, 2)),
    (ROBOTS, "place-setting:seed=1,n_objects=4", (0, 1, 2)),
    (MANIPULATOR, "sort:seed=0,n_objects=4", (0, 1, 2)),
    (MANIPULATOR, "swap:seed=0,n_objects=4", (0, 1)),
])
def test_start_same_as_before(env_id: str, scenario: str, seeds: tuple[int, ...]) -> None:
    env = _base(env_id, scenario)
    for seed in seeds:
        env.reset(seed=seed)
        state = env.np_random.bit_generator.state
        before = old_sample_start(env)
        state_before = env.np_random.bit_generator.state
        env.np_random.bit_generator.state = state
        now = env.sample_start()
        assert before is not None
        assert np.array_equal(now, before) and now.dtype == before.dtype
        assert env.np_random.bit_generator.state == state_before


def test_start_same_as_before_without_feasibility() -> None:
    env = _base(ROBOTS, "swap:seed=1,n_objects=4")
    env.require_feasible_start = False
    for seed in range(3):
        env.reset(seed=seed)
        state = env.np_random.bit_generator.state
        before = old_sample_start(env)
        state_before = env.np_random.bit_generator.state
        env.np_random.bit_generator.state = state
        assert np.array_equal(env.sample_start(), before)
        assert env.np_random.bit_generator.state == state_before


def test_fallback_starts_after_the_same_ten_thousand_tries(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    env = _base(ROBOTS, "move-one:seed=3,n_objects=6")
    seen: list[dict[str, object]] = []
    original = env._fallback_start
    monkeypatch.setattr(env, "_fallback_start",
                        lambda: (seen.append(env.np_random.bit_generator.state), original())[1])
    for seed in range(4):
        env.reset(seed=seed)
        seen.clear()
        state = env.np_random.bit_generator.state
        env.sample_start()
        if seen:
            reference = np.random.Generator(type(env.np_random.bit_generator)())
            reference.bit_generator.state = state
            reference.random(3 * env.n_objects * 10_000)
            assert seen[0] == reference.bit_generator.state
            return
    pytest.fail("no seed needed the fallback")


@pytest.mark.parametrize("env_id", [ROBOTS, MANIPULATOR])
@pytest.mark.parametrize("scenario", ["line-up:seed=5,n_objects=5", "move-one:seed=3,n_objects=6"])
def test_fallback_gives_valid_deterministic_starts(env_id: str, scenario: str) -> None:
    env = _base(env_id, scenario)
    for seed in range(3):
        env.reset(seed=seed)
        start = env._start.copy()
        margin = env.start_margin
        assert not configuration_problems(start, env.footprints + 2 * margin, env.objects,
                                          env.workspace)
        assert old_feasible(env, start)
        env.reset(seed=seed)
        assert np.array_equal(env._start, start)


def test_unsampleable_start_names_scenario_and_count(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(task, "_FALLBACK_TRIES", 3)
    env = _base(ROBOTS, "move-one:seed=3,n_objects=6")
    env.start_margin = 0.1  # six blocks 20 cm apart do not fit on the 50 cm table
    with pytest.raises(ConfigurationError) as info:
        env.reset(seed=0)
    message = str(info.value)
    assert "\n" not in message
    assert "'move-one:seed=3,n_objects=6' with 6 objects" in message
    assert "do not fit on the table" in message
