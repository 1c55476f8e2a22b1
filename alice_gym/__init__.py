"""alice-gym: JABBERWOCKY and the ALICE framework as a Gymnasium environment suite.

The pure core (no simulator) is importable from here::

    import alice_gym
    scenario = alice_gym.scenarios.load("report-run1")
    subgoals = alice_gym.extract_subgoals(scenario.demonstration, granularity="fine")
    recipe = alice_gym.solve(subgoals, "relative_displacement+rotation", scenario.imitator_start)
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "Demonstration": ("alice_gym.demonstration", "Demonstration"),
    "extract_subgoals": ("alice_gym.subgoals", "extract_subgoals"),
    "Subgoals": ("alice_gym.types", "Subgoals"),
    "Scenario": ("alice_gym.types", "Scenario"),
    "solve": ("alice_gym.solver", "solve"),
    "Recipe": ("alice_gym.recipe", "Recipe"),
    "Workspace": ("alice_gym.workspace", "Workspace"),
    "parse_metrics": ("alice_gym.metrics", "parse_metrics"),
    "AliceGymError": ("alice_gym.errors", "AliceGymError"),
    "evaluate": ("alice_gym.evaluation", "evaluate"),
    "infer_metrics": ("alice_gym.inference", "infer_metrics"),
}
_SUBMODULES = {"scenarios", "metrics", "taxonomy", "workspace", "subgoals", "solver", "alice", "envs"}

__all__ = sorted(list(_LAZY) + list(_SUBMODULES))

# Register the environment ids with Gymnasium (string entry points: the
# simulators are imported only when an environment is made).
from alice_gym.envs.registration import register_envs as _register_envs  # noqa: E402

_register_envs()


def __getattr__(name: str) -> Any:
    """Import public names lazily so that ``import alice_gym`` stays cheap."""
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        value = importlib.import_module(f"alice_gym.{name}")
        globals()[name] = value
        return value
    raise AttributeError(f"module 'alice_gym' has no attribute {name!r}")
