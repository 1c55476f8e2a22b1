"""``metrics="infer"`` in the environments and the ALICE loop.

The inferred spec replaces "infer" wherever a spec is recorded: the
environment's ``metric_spec``, the analytic recipe and the loop's run config.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import alice_gym
from alice_gym.core.errors import ConfigurationError
from alice_gym.suite.imitate import make_env

SCENARIO = "triangle:seed=1,demonstrations=3"


@pytest.fixture(scope="module")
def scenario():
    return alice_gym.scenarios.load(SCENARIO)


def test_manipulator_infers_and_records_the_spec(scenario):
    expected = alice_gym.infer_metrics(scenario.demonstrations, scenario.granularity)
    env = make_env("manipulator", scenario=scenario, metrics="infer")
    try:
        u = env.unwrapped
        assert u.inferred_metrics is not None
        assert u.metric_spec.to_string() == expected.spec
        # what the family means, on the aspects it names
        assert u.metric_spec["blue"].displacement_terms[0].name == "relative_position"
        assert u.metric_spec["red"].displacement_terms[0].name == "relative_displacement"
        env.reset(seed=0)
        recipe = u.solve_recipe()
        assert recipe.metrics == expected.spec
        assert json.loads(recipe.to_json())["metrics"] == expected.spec
    finally:
        env.close()


def test_robots_keep_the_inferred_displacement_terms(scenario):
    env = make_env("robots", scenario=SCENARIO, metrics="infer")
    try:
        u = env.unwrapped
        assert not u.metric_spec.uses_angle  # the robots cannot match orientation here
        assert u.metric_spec.to_string() == u.inferred_metrics.displacement_spec()
    finally:
        env.close()


def test_alice_loop_records_the_inferred_spec(scenario):
    from alice_gym.alice.loop import run

    env = make_env("robots", scenario=scenario, metrics="infer", control="commands")
    try:
        record = run(env, "analytic", exposures=1, seed=0, progress=False)
    finally:
        env.close()
    assert record.config["metrics"] == env.unwrapped.metric_spec.to_string()
    assert record.config["metrics"] != "infer"
    assert np.isfinite(record.rows[-1]["mean_metric"])


def test_one_demonstration_is_a_clear_error():
    with pytest.raises(ConfigurationError, match="several demonstrations") as info:
        make_env("robots", scenario="triangle:seed=1", metrics="infer")
    assert info.value.argument == "metrics"


def test_alice_run_cli_with_metrics_infer(tmp_path):
    from alice_gym.cli.app import main

    out = tmp_path / "run"
    assert main(["alice", "run", SCENARIO, "--platform", "robots", "--generator", "analytic",
                 "--metrics", "infer", "--exposures", "1", "--out", str(out), "--quiet"]) == 0
    config = json.loads((out / "config.json").read_text())
    inferred = config["metrics_inferred"]
    assert config["metrics"] != "infer"
    assert config["metrics"] == alice_gym.metrics.parse_metrics(
        config["metrics"], ("red", "green", "blue")).to_string()
    assert inferred["n_demonstrations"] == 3
    assert inferred["spec"].startswith("red=relative_displacement")
