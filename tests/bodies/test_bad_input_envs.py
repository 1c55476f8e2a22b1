"""Bad input to both environments (and their embodiments), through the public API.

Constructor numbers have documented ranges, ``set_state`` rejects
anything but a snapshot of this environment, a non-finite action ends the
episode the same way at every control level, a wrong-shape action names the
expected shape, ``set_state`` of a good snapshot clears an old fault, ``step``
before ``reset`` raises Gymnasium's ``ResetNeeded``, ``compute_reward`` of goals
of mismatched shapes names both shapes, and a script that used the robots
leaves nothing on stderr at exit.
"""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import textwrap
import time

import gymnasium as gym
import numpy as np
import pytest

import alice_gym  # noqa: F401  (registers the ids)
from alice_gym.bodies.manipulator.embodiment import ManipulatorEmbodiment
from alice_gym.bodies.manipulator.env import ManipulatorEnv
from alice_gym.bodies.robots.embodiment import RobotsEmbodiment
from alice_gym.bodies.robots.env import RobotsEnv
from alice_gym.core.errors import ConfigurationError, InputError

# every error path here is clean: no RuntimeWarning (overflow in a cast, invalid value...)
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

MANIPULATOR = "Jabberwocky-Manipulator-v0"
ROBOTS = "Jabberwocky-Robots-v0"
#: (env id, constructor kwargs) of every control level and mode
LEVELS = [
    (MANIPULATOR, {"control": "cartesian"}),
    (MANIPULATOR, {"control": "joint"}),
    (ROBOTS, {}),
    (ROBOTS, {"match_orientation": True, "metrics": "relative_displacement+rotation"}),
    (ROBOTS, {"synchronised": False}),
]
LEVEL_IDS = ["manipulator-cartesian", "manipulator-joint", "robots", "robots-orientation",
             "robots-unsynchronised"]


def _env(env_id, **kw):
    return gym.make(env_id, **kw).unwrapped


@pytest.fixture(scope="module")
def manipulator():
    env = _env(MANIPULATOR)
    yield env
    env.close()


@pytest.fixture(scope="module")
def robots():
    env = _env(ROBOTS)
    yield env
    env.close()


def _short_one_line(exc: BaseException) -> None:
    text = str(exc)
    assert "\n" not in text and len(text) < 300, text


# --------------------------------------------------------------- constructors
BAD_ENV_ARGS = [
    # (env id, kwargs, argument named, text of the range or choices)
    (MANIPULATOR, {"frame_skip": 10**9}, "frame_skip", "[1, 100]"),
    (MANIPULATOR, {"frame_skip": 0}, "frame_skip", "[1, 100]"),
    (MANIPULATOR, {"frame_skip": 2.5}, "frame_skip", "an integer"),
    (MANIPULATOR, {"frame_skip": True}, "frame_skip", "an integer"),
    (MANIPULATOR, {"frame_skip": "10"}, "frame_skip", "an integer"),
    (MANIPULATOR, {"frame_skip": 10**400}, "frame_skip", "[1, 100]"),
    (MANIPULATOR, {"control": "telekinesis"}, "control", "'cartesian', 'joint' or 'commands'"),
    (MANIPULATOR, {"max_episode_steps": 10**10}, "max_episode_steps", "[1, 1000000000]"),
    (ROBOTS, {"max_episode_steps": 0}, "max_episode_steps", "[1, 1000000000]"),
    (ROBOTS, {"max_episode_steps": 5.0}, "max_episode_steps", "an integer"),
    (ROBOTS, {"max_episode_steps": True}, "max_episode_steps", "an integer"),
    (ROBOTS, {"position_tolerance": float("nan")}, "position_tolerance", "(0, 1] m"),
    (ROBOTS, {"position_tolerance": math.inf}, "position_tolerance", "(0, 1] m"),
    (ROBOTS, {"position_tolerance": 0.0}, "position_tolerance", "(0, 1] m"),
    (ROBOTS, {"position_tolerance": 1e300}, "position_tolerance", "(0, 1] m"),
    (ROBOTS, {"position_tolerance": "0.01"}, "position_tolerance", "a number"),
    (MANIPULATOR, {"angle_tolerance": 4.0}, "angle_tolerance", "(0, 3.14159] rad"),
    (MANIPULATOR, {"angle_tolerance": -1e-9}, "angle_tolerance", "(0, 3.14159] rad"),
    (MANIPULATOR, {"angle_weight": 1e308}, "angle_weight", "[0, 1000]"),
    (ROBOTS, {"angle_weight": -math.inf}, "angle_weight", "[0, 1000]"),
    (ROBOTS, {"match_orientation": "yes"}, "match_orientation", "True or False"),
    (ROBOTS, {"synchronised": 1}, "synchronised", "True or False"),
    (ROBOTS, {"granularity": ["fine"]}, "granularity", "'fine', 'coarse' or 'end'"),
    (ROBOTS, {"scenario": ""}, "scenario", "'report-run1'"),
    (MANIPULATOR, {"scenario": "."}, "scenario", "'report-run1'"),
]


@pytest.mark.parametrize("env_id, kwargs, argument, expected", BAD_ENV_ARGS)
def test_bad_constructor_argument_is_one_clear_error(env_id, kwargs, argument, expected):
    # the classes themselves: gym.make takes max_episode_steps for its own TimeLimit
    cls = ManipulatorEnv if env_id == MANIPULATOR else RobotsEnv
    t0 = time.perf_counter()
    with pytest.raises(ConfigurationError) as info:
        cls(**kwargs)
    assert time.perf_counter() - t0 < 10.0
    assert info.value.argument == argument
    assert expected in str(info.value)
    _short_one_line(info.value)


BAD_EMBODIMENT_ARGS = [
    (ManipulatorEmbodiment, {"frame_skip": 10**9}, "frame_skip", "[1, 100]"),
    (ManipulatorEmbodiment, {"timestep": 1e-300}, "timestep", "[0.0001, 0.01] s"),
    (ManipulatorEmbodiment, {"timestep": float("nan")}, "timestep", "[0.0001, 0.01] s"),
    (ManipulatorEmbodiment, {"timestep": "0.002"}, "timestep", "a number"),
    (ManipulatorEmbodiment, {"render_size": (10**6, 480)}, "render_size", "[1, 1280]"),
    (ManipulatorEmbodiment, {"render_size": 480}, "render_size", "(width, height)"),
    (ManipulatorEmbodiment, {"objects": None}, "objects", "sequence of non-empty names"),
    (ManipulatorEmbodiment, {"footprints": "abc"}, "footprints", "(0, 0.3]"),
    (ManipulatorEmbodiment, {"footprints": np.full((3, 2), 1e300)}, "footprints", "(0, 0.3]"),
    (ManipulatorEmbodiment, {"footprints": np.full((3, 2), np.nan)}, "footprints", "(0, 0.3]"),
    (RobotsEmbodiment, {"substeps": 10**9}, "substeps", "[1, 1000]"),
    (RobotsEmbodiment, {"substeps": 5.0}, "substeps", "an integer"),
    (RobotsEmbodiment, {"control_dt": 1e-300}, "control_dt", "[0.001, 1] s"),
    (RobotsEmbodiment, {"control_dt": 1e300}, "control_dt", "[0.001, 1] s"),
    (RobotsEmbodiment, {"trail_length": 10**12}, "trail_length", "[2, 1000000]"),
    (RobotsEmbodiment, {"robot_size": 1e-9}, "robot_size", "[0.01, 0.25] m"),
    (RobotsEmbodiment, {"wheel_base": float("nan")}, "wheel_base", "[0.005, 0.5] m"),
    (RobotsEmbodiment, {"max_wheel_speed": 1e9}, "max_wheel_speed", "(0, 2] m/s"),
    (RobotsEmbodiment, {"max_wheel_speed": True}, "max_wheel_speed", "a number"),
    (RobotsEmbodiment, {"workspace": (0.5, 0.5)}, "workspace", "Workspace"),
    (RobotsEmbodiment, {"objects": "red"}, "objects", "names"),
]


@pytest.mark.parametrize("cls, kwargs, argument, expected", BAD_EMBODIMENT_ARGS)
def test_bad_embodiment_argument_is_one_clear_error(cls, kwargs, argument, expected):
    with pytest.raises(ConfigurationError) as info:
        cls(**kwargs)
    assert info.value.argument == argument
    assert expected in str(info.value)
    _short_one_line(info.value)


def test_bad_controller_argument_is_one_clear_error():
    from alice_gym.bodies.manipulator.embodiment import ManipulatorController
    from alice_gym.bodies.robots.embodiment import RobotsController

    commands = {"path": []}
    for kwargs, argument in (({"speed": 0.0}, "speed"), ({"speed": math.nan}, "speed"),
                             ({"tolerance": 1e300}, "tolerance"),
                             ({"max_steps_per_waypoint": 10**9}, "max_steps_per_waypoint"),
                             ({"settle_steps": -1}, "settle_steps"),
                             ({"corrections": 2.5}, "corrections")):
        with pytest.raises(ConfigurationError) as info:
            ManipulatorController(commands, **kwargs)
        assert info.value.argument == argument
    with pytest.raises(ConfigurationError, match="'path'"):
        ManipulatorController(None)
    emb = RobotsEmbodiment()
    robots_commands = {"platform": "robots", "robots": {o: [] for o in emb.objects}}
    for kwargs, argument in (({"max_steps": 0}, "max_steps"), ({"max_steps": 10**12}, "max_steps"),
                             ({"reverse": "no"}, "reverse")):
        with pytest.raises(ConfigurationError) as info:
            RobotsController(robots_commands, emb, **kwargs)
        assert info.value.argument == argument


def test_the_edges_of_the_ranges_work():
    env = ManipulatorEnv(frame_skip=100, max_episode_steps=2)
    env.reset(seed=0)
    t0 = time.perf_counter()
    *_, truncated, info = env.step(np.zeros(5, np.float32))
    env.step(np.zeros(5, np.float32))
    assert time.perf_counter() - t0 < 5.0 and env.frame_skip == 100
    env.close()
    emb = RobotsEmbodiment(substeps=1000, trail_length=2)
    emb.step(np.ones(6, np.float32))
    assert emb.fault() is None and emb.substeps == 1000


def test_render_size_is_checked():
    emb = ManipulatorEmbodiment()
    with pytest.raises(ConfigurationError, match=r"\[1, 1280\]"):
        emb.render(width=0)
    emb.close()


def test_reset_options_and_begin_subgoal_are_checked(robots):
    for options in ({"imitator_strat": None}, "imitator_start", [("imitator_start", None)]):
        with pytest.raises(ConfigurationError, match="'imitator_start'") as info:
            robots.reset(seed=0, options=options)
        assert info.value.argument == "options"
    robots.reset(seed=0)
    for targets, argument in ((np.full((3, 3), np.nan), "targets"), (np.zeros((2, 3)), "targets"),
                              (np.full((3, 3), 1e300), "targets"), ("abc", "targets")):
        with pytest.raises(InputError) as info:
            robots.begin_subgoal(0, targets)
        assert info.value.argument == argument
        _short_one_line(info.value)
    with pytest.raises(InputError) as info:
        robots.begin_subgoal(0, np.zeros((3, 3)), subgoal_start=np.full((3, 3), np.inf))
    assert info.value.argument == "subgoal_start"


# ------------------------------------------------------------------ set_state
def _bad_env_snapshots(good):
    """(label, broken snapshot) pairs of every class of bad input."""
    out = [("ndarray", np.zeros(9)), ("list", [good]), ("None", None), ("string", "state")]
    for key in good:
        broken = dict(good)
        del broken[key]
        out.append((f"missing {key}", broken))
    for key in ("targets", "chain", "subgoal_start", "start"):
        for bad in (np.nan, np.inf, -np.inf, 1e300):
            broken = copy.deepcopy(good)
            broken[key] = np.array(broken[key], dtype=np.float64)
            broken[key].flat[0] = bad
            out.append((f"{key} {bad}", broken))
        broken = copy.deepcopy(good)
        broken[key] = np.zeros((2, 2))
        out.append((f"{key} shape", broken))
        broken = copy.deepcopy(good)
        broken[key] = "abc"
        out.append((f"{key} text", broken))
    for key, value in (("k", 10**6), ("k", -1), ("k", 0.5), ("k", True), ("k", "0"),
                       ("steps", -3), ("steps", float("nan")), ("fault", 3),
                       ("achievements", "none"), ("achievements", [5]),
                       ("embodiment", np.zeros(4)), ("embodiment", None)):
        broken = copy.deepcopy(good)
        broken[key] = value
        out.append((f"{key}={value!r}", broken))
    return out


def _bad_body_snapshots(body, env_id):
    out = []
    for key in body:
        broken = dict(body)
        del broken[key]
        out.append((f"body missing {key}", broken))
    arrays = (["physics", "eq_data", "target", "q"] if env_id == MANIPULATOR
              else ["positions", "angles", "velocities", "angular_velocities", "trail"])
    for key in arrays:
        for bad in (np.nan, np.inf):
            broken = copy.deepcopy(body)
            broken[key] = np.array(broken[key], dtype=np.float64)
            broken[key].flat[-1] = bad
            out.append((f"body {key} {bad}", broken))
        broken = copy.deepcopy(body)
        broken[key] = np.zeros(1)
        out.append((f"body {key} shape", broken))
    if env_id == MANIPULATOR:
        extra = [("gripped", 7), ("gripped", 0.0), ("suction", "on"), ("warnings", [-1] * 7),
                 ("warning_counts", [0.5] * 7)]
    else:
        extra = [("objects", ["a", "b", "c"]), ("objects", None), ("step_count", -1),
                 ("trail_count", 1.5), ("trail_steps", np.full(4096, 0.5))]
    for key, value in extra:
        broken = copy.deepcopy(body)
        broken[key] = value
        out.append((f"body {key}={value!r}", broken))
    return out


@pytest.mark.parametrize("env_id", [MANIPULATOR, ROBOTS])
def test_set_state_rejects_everything_but_a_snapshot(env_id, manipulator, robots):
    env = manipulator if env_id == MANIPULATOR else robots
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
    good = env.get_state()
    cases = _bad_env_snapshots(good)
    cases += [(label, {**copy.deepcopy(good), "embodiment": body})
              for label, body in _bad_body_snapshots(good["embodiment"], env_id)]
    poses = env.embodiment.object_poses()
    for label, broken in cases:
        with pytest.raises(InputError) as info:
            env.set_state(broken)
        assert info.value.argument == "state", label
        assert "snapshot" in str(info.value), (label, info.value)
        _short_one_line(info.value)
        after = env.get_state()  # unchanged
        assert after["steps"] == good["steps"] == 3, label
        np.testing.assert_array_equal(after["targets"], good["targets"])
        np.testing.assert_array_equal(env.embodiment.object_poses(), poses, err_msg=label)
    env.set_state(good)  # the good one still works


# -------------------------------------------------------------------- actions
@pytest.mark.parametrize("env_id, kwargs", LEVELS, ids=LEVEL_IDS)
def test_non_finite_action_ends_the_episode_at_every_level(env_id, kwargs):
    env = _env(env_id, **kwargs)
    env.reset(seed=0)
    env.step(np.full(env.action_space.shape, 0.5, np.float32))
    snap = env.get_state()
    size = env.action_space.shape[0]
    for i in range(size):
        for bad in (np.nan, np.inf, -np.inf):
            for dtype in (np.float32, np.float64):
                env.set_state(snap)
                before = env.embodiment.object_poses(), env.embodiment.proprioception()
                a = np.full(size, 0.5, dtype)
                a[i] = bad
                obs, reward, terminated, truncated, info = env.step(a)
                assert truncated and not terminated
                assert info["fault"].startswith("non-finite action") and str([i]) in info["fault"]
                assert info["invalid_action"] is True
                assert math.isfinite(reward) and env.observation_space.contains(obs)
                np.testing.assert_array_equal(env.embodiment.object_poses(), before[0])
                np.testing.assert_array_equal(env.embodiment.proprioception(), before[1])
                assert env.get_state()["fault"] == info["fault"]
    env.close()


@pytest.mark.parametrize("env_id, kwargs", LEVELS, ids=LEVEL_IDS)
def test_finite_out_of_range_actions_are_clipped_to_the_box(env_id, kwargs):
    env = _env(env_id, **kwargs)
    env.reset(seed=0)
    snap = env.get_state()
    signs = np.where(np.arange(env.action_space.shape[0]) % 2 == 0, 1.0, -1.0)
    results = []
    for scale in (1.0, 1e30, 1e300):
        env.set_state(snap)
        obs, reward, terminated, truncated, info = env.step(signs * scale)  # float64
        assert not info["invalid_action"] and "fault" not in info
        results.append((obs["observation"].copy(), reward))
    for obs, reward in results[1:]:
        np.testing.assert_array_equal(obs, results[0][0])
        assert reward == results[0][1]
    env.close()


BAD_SHAPES = [np.zeros(4), np.zeros(7), np.zeros((1, 5)), np.zeros((5, 1)), np.float32(0.0),
              [0.0, 0.0], None, "abcde", np.array(["a"] * 5), np.zeros(5, complex),
              np.zeros(5, bool), [[0.0], [0.0, 0.0]], {"a": 1}]


@pytest.mark.parametrize("env_id", [MANIPULATOR, ROBOTS])
def test_wrong_shape_action_names_the_expected_shape(env_id, manipulator, robots):
    env = manipulator if env_id == MANIPULATOR else robots
    env.reset(seed=0)
    shape = env.action_space.shape
    for action in BAD_SHAPES:  # none is a real-valued array of the action's shape
        with pytest.raises(InputError) as info:
            env.step(action)
        assert info.value.argument == "action"
        assert str(shape) in str(info.value), str(info.value)
        _short_one_line(info.value)
    assert env.get_state()["steps"] == 0  # no step was counted
    obs, *_ = env.step(list(np.zeros(shape)))  # a list of the right length is fine
    assert env.observation_space.contains(obs)


# -------------------------------------------------------------- stale faults
def _break_physics(env):
    emb = env.embodiment
    if isinstance(emb, ManipulatorEmbodiment):
        emb.data.qvel[:] = np.nan
    else:
        emb.bodies[0].velocity = (float("nan"), 0.0)


# --------------------------------------------------------------- order and goals
@pytest.mark.parametrize("cls", [RobotsEnv, ManipulatorEnv], ids=["robots", "manipulator"])
def test_step_before_reset_is_gymnasiums_reset_needed(cls):
    """Constructed directly (no gym.make order wrapper), step() before reset() raises
    ResetNeeded instead of stepping against zero targets; reset() or set_state() starts."""
    env = cls()
    try:
        action = np.zeros(env.action_space.shape, np.float32)
        with pytest.raises(gym.error.ResetNeeded, match=rf"{cls.__name__}.step\(\) before reset"):
            env.step(action)
        env.reset(seed=0)
        snapshot = env.get_state()
        env.step(action)
        again = cls()
        again.set_state(snapshot)
        assert np.array_equal(again.step(action)[0]["desired_goal"],
                              env.observe()["desired_goal"])
        again.close()
    finally:
        env.close()


BAD_GOALS = [
    # (achieved_goal, desired_goal, the shapes the message names)
    (np.zeros(12), np.zeros(8), "got shape (12,) and shape (8,)"),
    (np.zeros(0), np.zeros(0), "got shape (0,) and shape (0,)"),
    (np.zeros(8), np.zeros(8), "got shape (8,) and shape (8,)"),
    (np.zeros((2, 12)), np.zeros((2, 8)), "got shape (2, 12) and shape (2, 8)"),
    (np.zeros((300, 12)), np.zeros((300, 8)), "got shape (300, 12) and shape (300, 8)"),
    (np.zeros((3, 12)), np.zeros(12), "got shape (3, 12) and shape (12,)"),
    (np.float32(0.0), np.float32(0.0), "got shape () and shape ()"),
    ([[0.0] * 12, [0.0]], np.zeros(12), "got a ragged list and shape (12,)"),
]


@pytest.mark.parametrize(("achieved", "desired", "shapes"), BAD_GOALS,
                         ids=[s.split("got ")[1] for _, _, s in BAD_GOALS])
def test_compute_reward_of_mismatched_goals_names_both_shapes(robots, achieved, desired, shapes):
    robots.reset(seed=0)
    with pytest.raises(InputError) as info:
        robots.compute_reward(achieved, desired, None)
    _short_one_line(info.value)
    assert info.value.argument == "achieved_goal, desired_goal"
    assert "one shape (..., 12) (3 objects, 4 numbers each)" in str(info.value)
    assert shapes in str(info.value)


@pytest.mark.parametrize("env_id", [MANIPULATOR, ROBOTS])
@pytest.mark.parametrize("how", ["physics", "action"])
def test_set_state_of_a_good_snapshot_clears_the_fault(env_id, how):
    env = _env(env_id)
    env.reset(seed=0)
    zeros = np.zeros(env.action_space.shape, np.float32)
    env.step(zeros)
    good = env.get_state()
    if how == "physics":
        _break_physics(env)
        bad_action = zeros
    else:
        bad_action = np.full(env.action_space.shape, np.nan, np.float32)
    *_, truncated, info = env.step(bad_action)
    assert truncated and info["fault"]
    faulted = env.get_state()
    env.set_state(good)
    assert env.get_state()["fault"] is None and env.embodiment.fault() is None
    for _ in range(3):
        _, reward, terminated, truncated, info = env.step(zeros)
        assert not (terminated or truncated) and "fault" not in info and math.isfinite(reward)
    body = faulted["embodiment"]
    finite = all(np.isfinite(np.asarray(v, dtype=float)).all() for v in body.values()
                 if isinstance(v, np.ndarray))
    if finite:  # restoring is exact both ways: the faulted snapshot keeps its fault
        env.set_state(faulted)
        assert env.get_state()["fault"] == faulted["fault"]
    else:  # NaN robots: such a snapshot is not restorable
        with pytest.raises(InputError, match="NaN or infinity"):
            env.set_state(faulted)
    env.close()


def test_manipulator_faulted_snapshot_restores_the_warning():
    env = _env(MANIPULATOR)
    env.reset(seed=0)
    _break_physics(env)
    *_, truncated, info = env.step(np.zeros(5, np.float32))
    assert truncated and "MuJoCo warning" in info["fault"]
    faulted = env.get_state()
    other = _env(MANIPULATOR)
    other.reset(seed=0)
    other.set_state(faulted)
    assert other.embodiment.fault() == env.embodiment.fault() is not None
    env.close()
    other.close()


# ----------------------------------------------------------------- quiet exit
EXIT_SCRIPTS = {
    "no close": """
        import gymnasium as gym, alice_gym
        e = gym.make("Jabberwocky-Robots-v0"); e.reset(seed=0); e.step(e.action_space.sample())
    """,
    "close": """
        import gymnasium as gym, alice_gym
        e = gym.make("Jabberwocky-Robots-v0"); e.reset(seed=0); e.step(e.action_space.sample())
        e.close()
    """,
    # the simulators imported first: pymunk's modules are wiped before the env is freed
    "after the manipulator": """
        import gymnasium as gym, alice_gym
        import alice_gym.bodies.manipulator.env
        e = gym.make("Jabberwocky-Robots-v0"); e.reset(seed=0); e.step(e.action_space.sample())
    """,
    "failed construction": """
        import gymnasium as gym, alice_gym
        import alice_gym.bodies.manipulator.env
        from alice_gym.core.errors import ConfigurationError
        try:
            gym.make("Jabberwocky-Robots-v0", metrics="rotation")  # rejected after the body is built
        except ConfigurationError as exc:
            err = exc
        assert err.argument == "metrics"
    """,
}


@pytest.mark.parametrize("name", sorted(EXIT_SCRIPTS))
def test_robots_script_exits_with_nothing_on_stderr(name):
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(EXIT_SCRIPTS[name])],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "", proc.stderr


def test_uncaught_construction_error_prints_only_its_traceback():
    script = """
        import gymnasium as gym, alice_gym
        import alice_gym.bodies.manipulator.env
        gym.make("Jabberwocky-Robots-v0", metrics="rotation")
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    assert proc.stderr.rstrip().splitlines()[-1].startswith("alice_gym.core.errors.ConfigurationError")
    assert "Exception ignored" not in proc.stderr and "Warning" not in proc.stderr

