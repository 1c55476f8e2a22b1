"""Gymnasium environments, one per target embodiment (report 9.4).

Registered on ``import alice_gym`` (string entry points, so the simulators are
imported only when an environment is made)::

    import gymnasium as gym
    env = gym.make("alice_gym:Jabberwocky-Manipulator-v0")   # imports alice_gym itself
    env = gym.make("alice_gym:Jabberwocky-Robots-v0", metrics="relative_position")
"""

from __future__ import annotations

from alice_gym.bodies.registration import ENV_IDS, register_envs

__all__ = ["ENV_IDS", "register_envs"]
