"""The scripted controller (the analytic generating mechanism) achieves the report's runs.

For both report runs, every metric combination the report uses (section 10),
on both platforms: every sub-goal is achieved within tolerance, and the final
poses match the recipe.
"""

from __future__ import annotations

import json
import math

import pytest

import alice_gym
from alice_gym.suite.imitate import _displacement_only, imitate

CASES = []
for _run in ("report-run1", "report-run2"):
    _sc = alice_gym.scenarios.load(_run)
    for _spec in _sc.metrics:
        CASES.append((_run, "manipulator", _spec))
    for _spec in dict.fromkeys(_displacement_only(s, _sc) for s in _sc.metrics):
        CASES.append((_run, "robots", _spec))


@pytest.mark.parametrize("run, platform, spec", CASES)
def test_scripted_controller_achieves_every_subgoal(tmp_path, run, platform, spec):
    summary = imitate(run, platform, spec, tmp_path, video=False)
    assert summary["success"], summary
    assert summary["subgoals_achieved"] == summary["n_subgoals"]
    for sub in summary["per_subgoal"]:
        assert sub["achieved"]
        # metric value (m + weighted rad) within the position tolerance + the angle tolerance
        for value in sub["residuals"].values():
            assert value <= 0.01 + 0.01 / math.radians(5) * math.radians(5) + 1e-9
    # the body ends where the recipe says (within a few millimetres)
    assert max(summary["final_error_to_recipe"].values()) < 0.005
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["success"] is True
    for name in ("commands.json", "imitation.csv", "commands.png", "behaviour.png"):
        assert (tmp_path / name).stat().st_size > 0
