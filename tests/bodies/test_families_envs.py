"""Every scenario family works on every embodiment and control level.

For every family on its default seed (with few blocks, to keep this quick),
the analytic generating mechanism achieves every sub-goal of the Demo variant
(the scenario's own imitator start) under the family's intended metric spec,
on both platforms at every control level.  The robots match orientation
(``match_orientation=True``) where the intended spec has an angular term.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import alice_gym  # noqa: F401  (registers the environments)
from alice_gym.alice import run
from alice_gym.bodies.env import decode_poses
from alice_gym.core import scenarios
from alice_gym.core.metrics import parse_metrics

CONTROLS = {
    "Jabberwocky-Robots-v0": ("wheels", "commands"),
    "Jabberwocky-Manipulator-v0": ("cartesian", "joint", "commands"),
}
CASES = [(family, env_id, control) for family in scenarios.families()
         for env_id, controls in CONTROLS.items() for control in controls]
_CACHE: dict[str, scenarios.Scenario] = {}


def small(family: str) -> scenarios.Scenario:
    """The family's scenario on its default seed with at most three blocks (cached)."""
    if family not in _CACHE:
        low, _ = scenarios.family_info(family).n_objects
        n = max(low, min(3, scenarios.family_info(family).defaults()["n_objects"]))
        _CACHE[family] = scenarios.load(family, n_objects=n)
    return _CACHE[family]


@pytest.mark.parametrize("family, env_id, control", CASES)
def test_analytic_mechanism_succeeds_on_the_demo_variant(family: str, env_id: str,
                                                         control: str) -> None:
    sc = small(family)
    spec = sc.intended_metrics
    kwargs = {}
    if env_id == "Jabberwocky-Robots-v0" and parse_metrics(spec, sc.demonstration.objects).uses_angle:
        kwargs["match_orientation"] = True
    env = gym.make(env_id, scenario=sc, metrics=spec, control=control, **kwargs)
    try:
        base = env.unwrapped
        obs, _ = env.reset(seed=0)  # the Demo variant: the scenario's imitator start
        at_start = decode_poses(obs["achieved_goal"], len(sc.demonstration.objects))
        assert np.allclose(at_start[:, :2], sc.imitator_start[:, :2], atol=2e-3)
        rec = run(env, "analytic", exposures=1, history=False, seed=0, progress=False)
    finally:
        env.close()
    row = rec.rows[0]
    assert row["success"], (family, env_id, control, row)
    assert row["subgoals_achieved"] == len(base.subgoals) >= 2


def test_environments_resolve_a_family_spec_string() -> None:
    text = "line-up:seed=3,n_objects=3"
    expected = scenarios.load("line-up", seed=3, n_objects=3)
    for env_id in CONTROLS:
        env = gym.make(env_id, scenario=text, metrics=expected.intended_metrics,
                       **({"match_orientation": True} if "Robots" in env_id else {}))
        try:
            base = env.unwrapped
            assert base.scenario_name == text == expected.name
            assert base.demonstration == expected.demonstration
            obs, _ = env.reset(seed=0)
            at_start = decode_poses(obs["achieved_goal"], 3)
            assert np.allclose(at_start[:, :2], expected.imitator_start[:, :2], atol=2e-3)
        finally:
            env.close()


@pytest.mark.parametrize("family", [f for f in scenarios.families() if f not in ("report-run1",
                                                                                   "report-run2")])
def test_a_family_default_metric_is_its_intended_one(family: str) -> None:
    """With no ``metrics=``, an environment imitates the family's intended spec (on the robots,
    which cannot match orientation, its displacement terms); the report's runs keep theirs."""
    from alice_gym.bodies.env import displacement_spec
    from alice_gym.core.metrics import parse_metrics

    sc = scenarios.load(family)
    intended = parse_metrics(sc.intended_metrics, sc.demonstration.objects)
    manip = gym.make("Jabberwocky-Manipulator-v0", scenario=family).unwrapped
    robots = gym.make("Jabberwocky-Robots-v0", scenario=family).unwrapped
    assert manip.metric_spec == intended
    assert robots.metric_spec == parse_metrics(displacement_spec(intended, sc.demonstration.objects),
                                               sc.demonstration.objects)
    assert not robots.metric_spec.uses_angle


def test_the_report_runs_keep_the_environments_default_metrics() -> None:
    for report_run in ("report-run1", "report-run2"):
        env = gym.make("Jabberwocky-Manipulator-v0", scenario=report_run).unwrapped
        assert env.metric_spec == parse_default(env)


def parse_default(env: object) -> object:
    """The environment class's own default spec, parsed for its objects."""
    from alice_gym.core.metrics import parse_metrics

    return parse_metrics(type(env).default_metrics, env.objects)  # type: ignore[attr-defined]
