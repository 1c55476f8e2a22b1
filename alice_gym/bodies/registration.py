"""The table of bodies and their registration with Gymnasium.

:data:`BODIES` is the one table of bodies: each body's platform name, its
environment id and the entry point of its environment class.  Every other
table (:data:`ENV_IDS`, :data:`PLATFORMS`, :data:`PLATFORM_ENV_IDS`, the
commands' ``--platform`` choices) derives from it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

__all__ = ["Body", "BODIES", "ENV_IDS", "PLATFORMS", "PLATFORM_ENV_IDS", "load", "env_class",
           "register_envs"]


@dataclass(frozen=True)
class Body:
    """One registered body.

    Attributes:
        platform: its short platform name (the embodiment's ``name``).
        env_id: its Gymnasium environment id.
        entry_point: ``"module:Class"`` of its environment class.
    """

    platform: str
    env_id: str
    entry_point: str


#: every body, in the order the commands list them
BODIES = (
    Body("robots", "Jabberwocky-Robots-v0", "alice_gym.bodies.robots.env:RobotsEnv"),
    Body("manipulator", "Jabberwocky-Manipulator-v0",
         "alice_gym.bodies.manipulator.env:ManipulatorEnv"),
)

#: environment id -> entry point (ids in alphabetical order)
ENV_IDS = {b.env_id: b.entry_point for b in sorted(BODIES, key=lambda b: b.env_id)}
#: platform name -> entry point (names in alphabetical order)
PLATFORMS = {b.platform: b.entry_point for b in sorted(BODIES, key=lambda b: b.platform)}
#: platform name -> environment id (in the order of :data:`BODIES`)
PLATFORM_ENV_IDS = {b.platform: b.env_id for b in BODIES}


def load(entry_point: str) -> Any:
    """The class an entry point ``"module:Class"`` names (importing its module)."""
    module, cls = entry_point.split(":")
    return getattr(importlib.import_module(module), cls)


def env_class(platform: str) -> Any:
    """The environment class of a platform named in :data:`PLATFORMS` (imports its simulator)."""
    return load(PLATFORMS[platform])


def register_envs() -> None:
    """Register every id (idempotent); the environments enforce their own time limit."""

    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gym.registry:
            # The environments truncate at their own max_episode_steps (computed from
            # the number of sub-goals), so no TimeLimit wrapper is added here.
            gym.register(id=env_id, entry_point=entry_point, disable_env_checker=False)
