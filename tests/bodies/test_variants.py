"""The named test variants (``variant=``) of both environments.

Both checkers pass for every variant at the default control level and at
``control="commands"``; the default is today's behaviour; draws are seeded,
in their documented ranges, reach the simulators and round-trip through
``get_state``/``set_state``; the analytic mechanism still imitates on Demo,
TestJitter and TestDynamics; the suite's canonical grid is well formed.
"""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

from alice_gym.bodies import variants as V
from alice_gym.bodies.manipulator import variants as manipulator_variants
from alice_gym.bodies.robots import variants as robots_variants
from alice_gym.bodies.variant_env import count_range as _count_range
from alice_gym.core import scenarios
from alice_gym.core.errors import ConfigurationError, InputError
from alice_gym.core.workspace import configuration_problems

IDS = ("Jabberwocky-Manipulator-v0", "Jabberwocky-Robots-v0")
ROBOTS, MANIPULATOR = "Jabberwocky-Robots-v0", "Jabberwocky-Manipulator-v0"
#: the variants that apply to the report's runs (TestCount needs a task family)
REPORT_VARIANTS = [v for v in V.VARIANTS if v != "TestCount"]
DRAWING = ("TestFootprint", "TestDynamics", "TestJitter", "TestAll")
HAS_FAMILIES = hasattr(scenarios, "family_info")


def _make(env_id, **kw):
    return gym.make(env_id, **kw).unwrapped


def _rollout(env, seed, steps=25):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs["observation"].copy()]
    for _ in range(steps):
        obs, reward, term, trunc, _ = env.step(env.action_space.sample())
        out.append(np.concatenate([obs["observation"], obs["desired_goal"], [reward]]))
        if term or trunc:
            break
    return out


def _same(a, b):
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


# ----------------------------------------------------------------- checkers
@pytest.mark.parametrize("control", [None, "commands"])
@pytest.mark.parametrize("variant", REPORT_VARIANTS)
@pytest.mark.parametrize("env_id", IDS)
def test_both_checkers_pass(env_id, variant, control, sb3_check):
    kw = {"variant": variant} if control is None else {"variant": variant, "control": control}
    env = _make(env_id, **kw)
    gym_check_env(env, skip_render_check=True)
    sb3_check(env)
    env.close()


# ------------------------------------------------------------ the default
@pytest.mark.parametrize("env_id", IDS)
def test_default_is_demo_and_teststart_is_random_start(env_id):
    default = _make(env_id)
    assert default.variant == "Demo" and default.start_mode == "scenario"
    demo = _make(env_id, variant="Demo")
    assert _same(_rollout(default, 3), _rollout(demo, 3))
    assert default.variant_properties.keys() == demo.default_properties.keys()
    for key, value in default.variant_properties.items():
        assert np.array_equal(value, default.default_properties[key])
    random_start = _make(env_id, imitator_start="random")
    assert random_start.variant == "TestStart"
    assert _same(_rollout(random_start, 4), _rollout(_make(env_id, variant="TestStart"), 4))
    # the observation space is today's (the shipped models depend on it)
    assert default.observation_space == _make(env_id, variant="TestAll").observation_space


@pytest.mark.parametrize("kw, named", [
    ({"variant": "Demo", "imitator_start": "random"}, "imitator_start='random'"),
    ({"variant": "TestStart", "imitator_start": "scenario"}, "imitator_start='scenario'"),
    ({"variant": "TestAll", "imitator_start": "scenario"}, "imitator_start='scenario'"),
    ({"variant": "TestJitter", "imitator_start": "random"}, "imitator_start='random'"),
    ({"variant": "TestJitter", "imitator_start": np.array(
        [[0.1, 0.1, 0.0], [0.25, 0.25, 0.0], [0.4, 0.4, 0.0]])}, "imitator_start=an array"),
])
def test_a_conflicting_start_names_both_arguments(kw, named):
    with pytest.raises(ConfigurationError, match="variant=") as info:
        _make(ROBOTS, **kw)
    assert named in str(info.value) and info.value.argument == "variant"


def test_unknown_variant_lists_the_choices_and_free_combinations_work():
    with pytest.raises(ConfigurationError, match="TestFootprint") as info:
        _make(ROBOTS, variant="testall")
    assert info.value.argument == "variant"
    with pytest.raises(ConfigurationError, match="'jitter'"):
        _make(ROBOTS, imitator_start="jitter")  # TestJitter's own start is not a mode
    env = _make(MANIPULATOR, variant="TestDynamics", imitator_start="random")
    env.reset(seed=2)
    assert env.variant == "TestDynamics" and env.start_mode == "random"
    assert not np.array_equal(env.episode_start, env.scenario_start)


# ---------------------------------------------------------------- TestCount
def test_testcount_on_a_fixed_count_is_a_clear_error():
    for env_id in IDS:
        with pytest.raises(ConfigurationError, match="another number of blocks") as info:
            _make(env_id, variant="TestCount")
        assert "report-run1" in str(info.value) and "fixed count" in str(info.value)
        assert info.value.argument == "variant"
    assert _make(ROBOTS, variant="TestAll").n_objects == 3  # TestAll skips what does not apply


@pytest.mark.skipif(not HAS_FAMILIES, reason="needs the task families of alice_gym.core.scenarios")
@pytest.mark.parametrize("env_id", IDS)
def test_testcount_uses_another_block_count_of_the_family(env_id):
    family = "move-one"  # 2..6 blocks, quick to generate
    low, high = _count_range(scenarios.family_info(family))
    n = _make(env_id, scenario=family).n_objects
    env = _make(env_id, scenario=family, variant="TestCount")
    assert env.n_objects == n + 1 and low <= env.n_objects <= high
    assert env.demonstration.n_objects == n + 1
    at_max = _make(env_id, scenario=f"{family}:n_objects={high}", variant="TestCount")
    assert at_max.n_objects == high - 1
    for variant in ("TestCount", "TestAll"):
        checked = _make(env_id, scenario=family, variant=variant)
        assert checked.n_objects == n + 1
        gym_check_env(checked, skip_render_check=True)
        obs, _ = checked.reset(seed=0)
        assert checked.observation_space.contains(obs)
        assert obs["achieved_goal"].shape == (4 * (n + 1),)


# -------------------------------------------------- seeded draws and ranges
def _draw(env, seed):
    env.reset(seed=seed)
    return env.variant_properties, env.episode_start


def _check_ranges(env, variant):
    props, default = env.variant_properties, env.default_properties
    aspects = V.VARIANT_ASPECTS[variant]
    if env.embodiment.name == "manipulator":
        scale = props["footprints"] / default["footprints"]
        if "footprint" in aspects:
            lo, hi = manipulator_variants.FOOTPRINT_SCALE
            assert np.all((scale >= lo) & (scale <= hi))
        else:
            assert np.array_equal(scale, np.ones_like(scale))
        mass_ratio = props["masses"] / (default["masses"] * scale.prod(axis=1))
        keys = ("block_friction", "table_friction")
    else:
        size = float(props["size"])
        if "footprint" in aspects:
            assert robots_variants.ROBOT_SIZE[0] <= size <= robots_variants.ROBOT_SIZE[1]
        else:
            assert size == float(default["size"])
        mass_ratio = props["masses"] / default["masses"]
        keys = ("wheel_friction", "body_friction")
    if "dynamics" in aspects:
        assert np.all((mass_ratio >= V.MASS_SCALE[0] - 1e-12)
                      & (mass_ratio <= V.MASS_SCALE[1] + 1e-12))
        for key in keys:
            body = manipulator_variants if env.embodiment.name == "manipulator" else robots_variants
            lo, hi = body.DYNAMICS_RANGES[key]
            assert np.all((props[key] >= lo) & (props[key] <= hi)), key
    else:
        assert np.allclose(mass_ratio, 1.0, rtol=1e-12)
        for key in keys:
            assert np.array_equal(props[key], default[key])
    start = env.episode_start
    assert not configuration_problems(start, env.footprints, env.objects, env.workspace)
    if "jitter" in aspects:
        offset = start - env.scenario_start
        offset[:, 2] = (offset[:, 2] + math.pi) % (2 * math.pi) - math.pi
        bounds = V.jitter_bounds(env.workspace.width, env.workspace.height)
        assert np.all(np.abs(offset) <= np.array(bounds) + 1e-12)
        assert np.any(np.abs(offset) > 0.1 * np.array(bounds))
    elif "start" not in aspects:
        assert np.array_equal(start, env.scenario_start)


@pytest.mark.parametrize("variant", DRAWING)
@pytest.mark.parametrize("env_id", IDS)
def test_draws_are_seeded_differ_across_seeds_and_stay_in_range(env_id, variant):
    env, twin = _make(env_id, variant=variant), _make(env_id, variant=variant)
    seen = []
    for seed in range(4):
        props, start = _draw(env, seed)
        props2, start2 = _draw(twin, seed)
        assert np.array_equal(start, start2)
        assert all(np.array_equal(props[k], props2[k]) for k in props)
        _check_ranges(env, variant)
        seen.append(np.concatenate([start.ravel()] + [np.ravel(v) for v in props.values()]))
    assert len({row.tobytes() for row in seen}) == len(seen)  # every seed draws anew
    assert _same(_rollout(env, 7), _rollout(twin, 7))


@pytest.mark.parametrize("variant", ["TestFootprint", "TestDynamics"])
def test_manipulator_draws_reach_the_mujoco_model(variant):
    env = _make(MANIPULATOR, variant=variant)
    env.reset(seed=5)
    props, m, emb = env.variant_properties, env.model, env.embodiment
    for i, name in enumerate(env.objects):
        g, b = m.geom(f"block_{name}").id, m.body(f"block_{name}").id
        assert np.allclose(m.geom_size[g, :2] * 2, props["footprints"][i])
        assert m.body_mass[b] == props["masses"][i]
        assert m.geom_friction[g, 0] == props["block_friction"][i]
    assert m.geom_friction[m.geom("table").id, 0] == props["table_friction"]
    assert np.array_equal(env.footprints, props["footprints"])
    assert np.array_equal(emb.footprints, props["footprints"])


@pytest.mark.parametrize("control", [None, "commands"])
def test_robots_draws_reach_the_pymunk_space(control):
    kw = {"variant": "TestAll"} if control is None else {"variant": "TestAll", "control": control}
    env = _make(ROBOTS, **kw)
    env.reset(seed=6)
    props, emb = env.variant_properties, env.embodiment
    assert emb.robot_size == float(props["size"]) != 0.04
    for i, body in enumerate(emb.bodies):
        assert body.mass == pytest.approx(props["masses"][i], rel=1e-12)
        (shape,) = body.shapes
        assert shape.friction == props["body_friction"][i]
        xs = [v.x for v in shape.get_vertices()]
        assert max(xs) - min(xs) == pytest.approx(emb.robot_size)
    assert np.all(emb.imitation_footprints == emb.robot_size)
    if control == "commands":  # the command layer keeps robots of this size on the table
        margin = emb.robot_size * math.sqrt(0.5) + 0.002
        assert env.command_layer._box[0] == pytest.approx(margin)


# ------------------------------------------------------------ state round trip
@pytest.mark.parametrize("variant", ["TestFootprint", "TestDynamics", "TestAll"])
@pytest.mark.parametrize("env_id", IDS)
def test_get_state_set_state_restores_the_variant(env_id, variant):
    env = _make(env_id, variant=variant)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(5):
        env.step(env.action_space.sample())
    snapshot = env.get_state()
    actions = [env.action_space.sample() for _ in range(10)]
    expected = [env.step(a)[0]["observation"].copy() for a in actions]
    drawn = env.variant_properties
    env.reset(seed=1)  # other draws
    assert any(not np.array_equal(drawn[k], v) for k, v in env.variant_properties.items())
    for target in (env, _make(env_id, variant=variant)):  # the same and a fresh instance
        target.reset(seed=2)
        target.set_state(snapshot)
        assert all(np.array_equal(drawn[k], v) for k, v in target.variant_properties.items())
        again = [target.step(a)[0]["observation"].copy() for a in actions]
        assert all(np.array_equal(x, y) for x, y in zip(again, expected))


@pytest.mark.parametrize("env_id", IDS)
def test_pickle_keeps_the_draws_and_the_generator(env_id):
    import pickle

    env = _make(env_id, variant="TestAll")
    env.reset(seed=4)
    clone = pickle.loads(pickle.dumps(env))
    assert all(np.array_equal(v, clone.variant_properties[k])
               for k, v in env.variant_properties.items())
    action = env.action_space.sample()
    assert np.array_equal(env.step(action)[0]["observation"], clone.step(action)[0]["observation"])
    assert np.array_equal(env.reset()[0]["observation"], clone.reset()[0]["observation"])


def test_a_snapshot_of_another_variant_or_bad_properties_is_rejected():
    env = _make(MANIPULATOR, variant="TestDynamics")
    env.reset(seed=0)
    before = env.get_state()
    other = _make(MANIPULATOR, variant="TestFootprint")
    other.reset(seed=0)
    with pytest.raises(InputError, match="variant 'TestFootprint'"):
        env.set_state(other.get_state())
    bad = env.get_state()
    bad["variant"] = {"name": "TestDynamics",
                      "properties": dict(bad["variant"]["properties"], masses=np.array([1, -1, 1.]))}
    with pytest.raises(InputError, match="masses"):
        env.set_state(bad)
    after = env.get_state()
    assert all(np.array_equal(after["variant"]["properties"][k], v)
               for k, v in before["variant"]["properties"].items())
    assert np.array_equal(after["embodiment"]["physics"], before["embodiment"]["physics"])


# ------------------------------------------------------- analytic imitation
def _analytic_success(env, seed):
    from alice_gym.suite.imitate import _execute

    env.reset(seed=seed)
    recipe = env.solve_recipe()
    actor = env.embodiment.controller(env.embodiment.commands(recipe))
    run = _execute(env, actor, video=False, video_fps=25)
    return run["fault"] is None and env.subgoal_index == len(env.subgoals)


@pytest.mark.parametrize("variant", ["Demo", "TestJitter", "TestDynamics"])
@pytest.mark.parametrize("env_id", IDS)
def test_the_analytic_mechanism_still_imitates(env_id, variant):
    env = _make(env_id, variant=variant)
    assert all(_analytic_success(env, seed) for seed in range(3))


# ------------------------------------------------------------------ suite
def test_canonical_grid_is_well_formed_and_every_cell_makes_its_environment():
    from dataclasses import FrozenInstanceError

    from alice_gym.suite.grid import SUITE_ENV_IDS, SUITE_VERSION, SuiteEntry, canonical_grid

    grid = canonical_grid()
    assert SUITE_VERSION == 1 and grid == canonical_grid()
    assert len(set(grid)) == len(grid) and all(isinstance(e, SuiteEntry) for e in grid)
    with pytest.raises(FrozenInstanceError):
        grid[0].variant = "Demo"  # type: ignore[misc]
    families = {e.family for e in grid}
    expected = set(scenarios.families()) if HAS_FAMILIES else {
        "report-run1", "report-run2"}
    assert families == expected
    for family in families:
        cells = [e for e in grid if e.family == family]
        assert {e.env_id for e in cells} == set(SUITE_ENV_IDS)
        assert {e.variant for e in cells} >= set(REPORT_VARIANTS)
    quick = {"report-run1", "report-run2", "debug", "move-one"}  # generated in well under 1 s
    for entry in grid:
        if entry.family in quick:
            env = gym.make(entry.env_id, **entry.env_kwargs()).unwrapped
            env.reset(seed=0)
            assert env.variant == entry.variant
            env.close()
    count_cells = {e.family for e in grid if e.variant == "TestCount"}
    assert "report-run1" not in count_cells
    if HAS_FAMILIES:
        assert count_cells == {f for f, info in scenarios.families().items()
                               if info.n_objects[1] > info.n_objects[0]}
    with pytest.raises(ConfigurationError, match="variant"):
        SuiteEntry("report-run1", ROBOTS, "Jitter", "relative_displacement")


# -------------------------------------------------------------------- CLI
def test_alice_run_takes_a_variant(tmp_path):
    from alice_gym.cli.app import main

    out = tmp_path / "run"
    assert main(["alice", "run", "report-run1", "--platform", "robots", "--generator", "analytic",
                 "--metrics", "relative_displacement", "--exposures", "1", "--control",
                 "commands", "--variant", "TestDynamics", "--quiet", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["variant"] == "TestDynamics"
    assert main(["alice", "run", "report-run1", "--platform", "robots", "--generator", "analytic",
                 "--metrics", "relative_displacement", "--exposures", "1", "--variant", "Jitter",
                 "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
