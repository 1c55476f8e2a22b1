"""Registration of the environment ids with Gymnasium."""

from __future__ import annotations

__all__ = ["ENV_IDS", "register_envs"]

#: environment id -> entry point
ENV_IDS = {
    "Jabberwocky-Manipulator-v0": "alice_gym.bodies.manipulator.env:ManipulatorEnv",
    "Jabberwocky-Robots-v0": "alice_gym.bodies.robots.env:RobotsEnv",
}


def register_envs() -> None:
    """Register every id (idempotent); the environments enforce their own time limit."""
    import gymnasium as gym

    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gym.registry:
            # The environments truncate at their own max_episode_steps (computed from
            # the number of sub-goals), so no TimeLimit wrapper is added here.
            gym.register(id=env_id, entry_point=entry_point, disable_env_checker=False)
