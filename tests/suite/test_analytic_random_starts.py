"""The reference mechanism solves the suite's own tasks from random imitator starts.

Every family on both bodies at command level, two held-out episodes each (seeds
70000 and 70001).  The leaderboard (``alice-gym benchmark``) measures the rate over
more episodes and every variant; this guards the mechanism's fallbacks (parking a
block, free intermediate hops, the robots' swept footprints).
"""

from __future__ import annotations

import pytest

import alice_gym
from alice_gym.core import scenarios
from alice_gym.suite.grid import SUITE_ENV_IDS

FAMILIES = list(scenarios.families())


@pytest.mark.parametrize("env_id", SUITE_ENV_IDS)
@pytest.mark.parametrize("family", FAMILIES)
def test_analytic_from_random_starts(family, env_id):
    report = alice_gym.evaluate("analytic", env_id, scenario=family, episodes=2, seed=70000,
                                control="commands", imitator_start="random")
    failed = [(e.seed, e.subgoals_achieved, e.n_subgoals) for e in report.episodes if not e.success]
    assert not failed, f"{family} on {env_id}: failed episodes (seed, achieved, of) {failed}"
