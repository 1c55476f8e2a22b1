"""Tests of the MuJoCo manipulator embodiment (report 9.4.2)."""

from __future__ import annotations

import json
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from alice_gym.bodies.manipulator.embodiment import (  # noqa: E402
    COMMAND_KINDS,
    ManipulatorController,
    ManipulatorEmbodiment,
    tool_path_xy,
)
from alice_gym.core.angles import angle_diff  # noqa: E402
from alice_gym.core.errors import ConfigurationError  # noqa: E402
from alice_gym.core.recipe import Recipe  # noqa: E402

START = np.array([[0.12, 0.35, 0.3], [0.30, 0.12, 0.0], [0.40, 0.40, -0.5]])
MODES = ("cartesian", "joint")


@pytest.fixture(scope="module")
def emb() -> ManipulatorEmbodiment:
    e = ManipulatorEmbodiment()
    yield e
    e.close()


def _line(p: np.ndarray, q: np.ndarray, n: int = 4) -> np.ndarray:
    d = float(angle_diff(q[2], p[2]))
    return np.array(
        [[p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t, p[2] + d * t]
         for t in np.linspace(0.0, 1.0, n)]
    )


def _recipe(start: np.ndarray, achieved: list[np.ndarray]) -> Recipe:
    """A recipe whose paths are straight lines from the previous achieved pose."""
    ach = np.stack(achieved)
    paths = []
    prev = start
    for k in range(len(ach)):
        paths.append(tuple(
            _line(prev[i], ach[k, i]) if not np.array_equal(prev[i], ach[k, i])
            else ach[k, i][None] for i in range(len(start))
        ))
        prev = ach[k]
    return Recipe(
        objects=("red", "green", "blue"), metrics="relative_displacement+rotation",
        granularity="fine", frames=np.arange(len(ach), dtype=np.int64) * 10, start=start,
        targets=ach.copy(), achieved=ach, paths=tuple(paths), residuals=np.zeros(ach.shape[:2]),
    )


def _run(e: ManipulatorEmbodiment, ctl: ManipulatorController, limit: int = 5000) -> int:
    n = 0
    while (a := ctl.act(e)) is not None:
        assert a.shape == (5,) and a.dtype == np.float32
        assert np.all(a >= e.action_low) and np.all(a <= e.action_high)
        e.step(a)
        n += 1
        assert e.fault() is None, e.fault()
        assert n < limit, "controller did not finish"
    return n


def _errors(p: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos = np.hypot(*(p[:, :2] - target[:, :2]).T)
    ang = np.degrees(np.abs(angle_diff(p[:, 2], target[:, 2])))
    return pos, ang


def _move_to(e: ManipulatorEmbodiment, goal: tuple[float, float, float], steps: int = 150) -> None:
    """Drive the tool target toward ``goal`` (x, y, z) with cartesian actions, suction off."""
    step = np.array(e.ee_step[:3])
    for _ in range(steps):
        d = np.asarray(goal) - e.ee_target[:3]
        a = np.zeros(5, dtype=np.float32)
        a[:3] = np.clip(d / step * 0.5, -1, 1)
        a[4] = -1.0
        e.step(a)


def test_model_loads(emb: ManipulatorEmbodiment) -> None:
    m = emb.model
    assert m.nu == 4 and m.neq == 3
    assert m.opt.gravity[2] == pytest.approx(-9.81)
    assert emb.control_dt == pytest.approx(emb.frame_skip * m.opt.timestep)
    assert emb.aspects == frozenset({"displacement", "orientation"})
    table = m.geom("table")
    assert table.pos[2] + table.size[2] == pytest.approx(0.0)
    masses = [float(m.body(f"block_{o}").mass[0]) for o in emb.objects]
    assert all(0.05 < w < 0.25 for w in masses)
    assert masses[0] > masses[1]  # the red block is the larger one
    assert np.all(m.actuator_forcelimited[:4])
    assert np.all(m.jnt_limited[[m.joint(j).id for j in ("shoulder", "elbow", "lift", "wrist")]])
    assert m.nmocap == 0


def test_invalid_control() -> None:
    with pytest.raises(ConfigurationError, match="'cartesian' or 'joint'"):
        ManipulatorEmbodiment(control="teleport")


def test_other_objects() -> None:
    e = ManipulatorEmbodiment(objects=("a", "b"), footprints=[[0.06, 0.04], [0.05, 0.05]])
    e.reset(np.array([[0.1, 0.1, 0.0], [0.4, 0.4, 1.0]]))
    np.testing.assert_allclose(e.object_poses(), [[0.1, 0.1, 0.0], [0.4, 0.4, 1.0]], atol=1e-9)


def test_ik_round_trip(emb: ManipulatorEmbodiment) -> None:
    rng = np.random.default_rng(0)
    pts = np.column_stack([
        rng.uniform(0, 0.5, 500), rng.uniform(0, 0.5, 500),
        rng.uniform(0.0, 0.2, 500), rng.uniform(-math.pi, math.pi, 500),
    ])
    corners = [[x, y, z, 0.0] for x in (0, 0.5) for y in (0, 0.5) for z in (0, 0.2)]
    pts = np.vstack([pts, corners])
    m, d = emb.model, mujoco.MjData(emb.model)
    lo, hi = m.jnt_range[[m.joint(j).id for j in ("shoulder", "elbow", "lift", "wrist")]].T
    worst = 0.0
    for p in pts:
        q = emb.inverse_kinematics(p)
        assert np.all(q >= lo) and np.all(q <= hi)
        fk = emb.forward_kinematics(q)
        worst = max(worst, float(np.max(np.abs(fk[:3] - p[:3]))))
        assert abs(float(angle_diff(fk[3], p[3]))) < 1e-9
        # the analytic model agrees with the MJCF kinematics
        for j, v in zip(("shoulder", "elbow", "lift", "wrist"), q):
            d.qpos[m.joint(j).qposadr[0]] = v
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.site_xpos[m.site("tip").id], p[:3], atol=1e-4)
    assert worst < 1e-4


def test_reaches_corners_and_home() -> None:
    e = ManipulatorEmbodiment()
    e.reset(START)
    for goal in [(0, 0, 0.05), (0.5, 0, 0.05), (0.5, 0.5, 0.05), (0, 0.5, 0.05), e.home]:
        _move_to(e, goal)
        tool = e.tool_pose()
        assert np.hypot(tool[0] - goal[0], tool[1] - goal[1]) < 2e-3, (goal, tool)
        assert abs(tool[2] - goal[2]) < 3e-3
    assert e.fault() is None


def test_blocks_rest_still(emb: ManipulatorEmbodiment) -> None:
    emb.reset(START)
    for _ in range(100):
        emb.step(np.zeros(5, dtype=np.float32))
    pos, ang = _errors(emb.object_poses(), START)
    assert np.all(pos < 1e-4) and np.all(ang < 0.05)
    assert np.allclose(emb.object_heights(), emb.block_height / 2, atol=5e-4)


def test_suction_only_when_touching_and_on() -> None:
    e = ManipulatorEmbodiment()
    e.reset(START)
    x, y = START[1, :2]
    on = np.array([0, 0, 0, 0, 1], dtype=np.float32)
    # suction on in free air above the green block: nothing is grabbed
    _move_to(e, (x, y, 0.06))
    for _ in range(10):
        e.step(on)
    assert e.suction and e.gripped is None
    # touching the top face but suction off: nothing is grabbed
    _move_to(e, (x, y, e.block_height + 0.001))
    assert e.gripped is None
    e.step(on)
    assert e.gripped == 1
    # lift with suction on: the block rises with the tool
    for _ in range(40):
        e.step(np.array([0, 0, 0.5, 0, 1], dtype=np.float32))
    z = e.object_heights()
    assert z[1] > e.block_height / 2 + 0.05
    assert z[0] == pytest.approx(e.block_height / 2, abs=5e-4)
    assert e.proprioception()[8] == 1.0 and e.proprioception()[9 + 1] == 1.0
    # release: the block drops back onto the table
    for _ in range(50):
        e.step(np.zeros(5, dtype=np.float32) - np.array([0, 0, 0, 0, 1], dtype=np.float32))
    assert e.gripped is None and not e.suction
    assert e.object_heights()[1] == pytest.approx(e.block_height / 2, abs=5e-4)
    assert e.fault() is None


@pytest.mark.parametrize("control", MODES)
def test_pick_and_place_each_block_with_rotation(control: str) -> None:
    e = ManipulatorEmbodiment(control=control)
    goal = START.copy()
    goal[0] = [0.38, 0.30, START[0, 2] + math.radians(60)]
    goal[1] = [0.10, 0.10, START[1, 2] - math.radians(60)]
    goal[2] = [0.20, 0.42, START[2, 2] + math.radians(60)]
    r = _recipe(START, [goal])
    e.reset(START)
    _run(e, e.controller(e.commands(r)))
    pos, ang = _errors(e.object_poses(), goal)
    print(f"\n[{control}] pick-and-place error: {pos * 1e3} mm, {ang} deg")
    assert np.all(pos < 0.01) and np.all(ang < 5.0)
    e.close()


@pytest.mark.parametrize("control", MODES)
def test_recipe_two_subgoals(control: str) -> None:
    e = ManipulatorEmbodiment(control=control)
    a0 = START.copy()
    a0[0] = [0.15, 0.15, 0.3 + math.radians(60)]
    a1 = a0.copy()
    a1[1] = [0.38, 0.22, math.radians(-100)]
    r = _recipe(START, [a0, a1])
    assert [r.moves(k) for k in range(2)] == [[0], [1]]
    cmd = e.commands(r)
    e.reset(START)
    ctl = e.controller(cmd)
    _run(e, ctl)
    assert ctl.done and ctl.act(e) is None
    assert ctl.timeouts == [] and ctl.failed_grasps == []
    pos, ang = _errors(e.object_poses(), r.achieved[-1])
    print(f"\n[{control}] recipe error: {pos * 1e3} mm, {ang} deg")
    assert np.all(pos < 0.01) and np.all(ang < 5.0)
    tool = e.tool_pose()
    assert np.hypot(tool[0] - e.home[0], tool[1] - e.home[1]) < 3e-3
    e.close()


def test_commands_structure(emb: ManipulatorEmbodiment) -> None:
    a0 = START.copy()
    a0[0] = [0.15, 0.15, 0.3 + math.radians(60)]
    a0[2] = [0.40, 0.30, -0.2]
    a1 = a0.copy()
    a1[1] = [0.38, 0.22, math.radians(-100)]
    r = _recipe(START, [a0, a1])
    cmd = emb.commands(r)
    json.loads(json.dumps(cmd))
    assert cmd["platform"] == "manipulator"
    path = cmd["path"]
    assert path[0]["kind"] == "home" and path[-1]["kind"] == "home"
    assert path[0]["xyz"] == path[-1]["xyz"] == cmd["home"]
    assert cmd["home"][:2] == [0.0, 0.5]
    assert all(p["kind"] in COMMAND_KINDS for p in path)
    # visit order: red, blue at sub-goal 0 (green unchanged), green at sub-goal 1
    order = [(p["subgoal"], p["object"]) for p in path if p["kind"] == "suction_on"]
    assert order == [(0, "red"), (0, "blue"), (1, "green")]
    # one object at a time: suction on/off alternate
    sucks = [p["kind"] for p in path if p["kind"].startswith("suction")]
    assert sucks == ["suction_on", "suction_off"] * 3
    # the tool yaw is the block yaw plus a grasp offset that is constant during a carry
    carrying = False
    offset = 0.0
    for p in path:
        if p["kind"] == "suction_on":
            carrying, offset = True, p["yaw"] - p["object_pose"][2]
        if carrying and p["object_pose"] is not None:
            assert abs(float(angle_diff(p["yaw"] - p["object_pose"][2], offset))) < 1e-9
        if p["kind"] == "suction_off":
            carrying = False
    xy = tool_path_xy(cmd)
    assert xy.shape == (len(path), 2)


def test_state_restore_exact() -> None:
    e = ManipulatorEmbodiment()
    goal = START.copy()
    goal[0] = [0.30, 0.30, 1.0]
    r = _recipe(START, [goal])
    e.reset(START)
    ctl = e.controller(e.commands(r))
    for _ in range(60):  # mid-carry: the red block is held
        e.step(ctl.act(e))
    assert e.gripped == 0
    snap = e.get_state()
    actions = []
    for _ in range(40):
        a = ctl.act(e)
        actions.append(a)
        e.step(a)
    poses, qpos, qvel = e.object_poses(), e.data.qpos.copy(), e.data.qvel.copy()
    e.reset(START)  # scramble
    e.set_state(snap)
    assert e.gripped == 0 and e.suction
    for a in actions:
        e.step(a)
    assert np.array_equal(poses, e.object_poses())
    assert np.array_equal(qpos, e.data.qpos) and np.array_equal(qvel, e.data.qvel)


def test_faults() -> None:
    e = ManipulatorEmbodiment()
    e.reset(START)
    assert e.fault() is None
    off = START.copy()
    off[2] = [0.6, 0.3, 0.0]
    e.reset(off)
    assert "off the table" in (e.fault() or "")
    e.reset(START)
    e.data.qpos[e.model.joint("elbow").qposadr[0]] = np.nan
    assert "non-finite" in (e.fault() or "")
    e.reset(START)
    assert e.fault() is None


def test_proprioception_bounds(emb: ManipulatorEmbodiment) -> None:
    emb.reset(START)
    lo, hi = emb.proprioception_bounds
    p = emb.proprioception()
    assert p.shape == lo.shape == hi.shape == (4 + 4 + 1 + 3,)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    assert np.all(p >= lo) and np.all(p <= hi)


def test_render(emb: ManipulatorEmbodiment) -> None:
    emb.reset(START)
    img = emb.render(160, 120)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert img.std() > 5.0
    img2 = emb.render(160, 120)
    assert np.array_equal(img, img2)
    emb.close()


@pytest.mark.parametrize("control", MODES)
def test_random_sequential_recipes(control: str) -> None:
    """Whole-table random recipes, one block moved (and turned) per sub-goal."""
    from alice_gym.core.workspace import Workspace, configuration_problems

    rng = np.random.default_rng(7)
    e = ManipulatorEmbodiment(control=control)
    names = e.objects

    def valid(p: np.ndarray) -> bool:
        return not configuration_problems(p, e.footprints, names, Workspace())

    for _ in range(2):
        while not valid(start := np.column_stack(
            [rng.uniform(0, 0.5, 3), rng.uniform(0, 0.5, 3), rng.uniform(-math.pi, math.pi, 3)]
        )):
            pass
        cur, ach = start.copy(), []
        for k in range(3):
            while True:
                nxt = cur.copy()
                nxt[k] = [rng.uniform(0, 0.5), rng.uniform(0, 0.5), rng.uniform(-math.pi, math.pi)]
                if valid(nxt):
                    break
            ach.append(nxt)
            cur = nxt
        r = _recipe(start, ach)
        e.reset(start)
        ctl = e.controller(e.commands(r))
        _run(e, ctl)
        assert ctl.timeouts == [] and ctl.failed_grasps == []
        pos, ang = _errors(e.object_poses(), r.achieved[-1])
        assert np.all(pos < 0.01) and np.all(ang < 5.0), (pos, ang)


def test_joint_action_semantics() -> None:
    e = ManipulatorEmbodiment(control="joint")
    e.reset(START)
    q0 = e.joint_target
    e.step(np.array([1.0, -1.0, -0.5, 0.5, -1.0], dtype=np.float32))
    np.testing.assert_allclose(
        e.joint_target - q0, [e.joint_step[0], -e.joint_step[1], -0.5 * e.joint_step[2],
                              0.5 * e.joint_step[3]], atol=1e-12)
    np.testing.assert_allclose(e.ee_target, e.forward_kinematics(e.joint_target))
