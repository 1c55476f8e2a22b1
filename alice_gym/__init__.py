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
    "Demonstration": ("alice_gym.core.demonstration", "Demonstration"),
    "extract_subgoals": ("alice_gym.core.subgoals", "extract_subgoals"),
    "Subgoals": ("alice_gym.core.types", "Subgoals"),
    "Scenario": ("alice_gym.core.types", "Scenario"),
    "solve": ("alice_gym.core.solver", "solve"),
    "Recipe": ("alice_gym.core.recipe", "Recipe"),
    "Workspace": ("alice_gym.core.workspace", "Workspace"),
    "parse_metrics": ("alice_gym.core.metrics", "parse_metrics"),
    "AliceGymError": ("alice_gym.core.errors", "AliceGymError"),
    "evaluate": ("alice_gym.suite.evaluation", "evaluate"),
    "infer_metrics": ("alice_gym.core.inference", "infer_metrics"),
}
#: public submodules -> where they live
_SUBMODULES = {
    "scenarios": "alice_gym.core.scenarios",
    "metrics": "alice_gym.core.metrics",
    "taxonomy": "alice_gym.core.taxonomy",
    "workspace": "alice_gym.core.workspace",
    "subgoals": "alice_gym.core.subgoals",
    "solver": "alice_gym.core.solver",
    "alice": "alice_gym.alice",
}

__all__ = sorted(list(_LAZY) + list(_SUBMODULES))

# Register the environment ids with Gymnasium (string entry points: the
# simulators are imported only when an environment is made).
from alice_gym.bodies.registration import register_envs as _register_envs  # noqa: E402

_register_envs()


def __getattr__(name: str) -> Any:
    """Import public names lazily so that ``import alice_gym`` stays cheap."""
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        value = importlib.import_module(_SUBMODULES[name])
        globals()[name] = value
        return value
    raise AttributeError(f"module 'alice_gym' has no attribute {name!r}")
