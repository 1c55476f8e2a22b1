"""agents.per_robot: the shared per-robot view of Jabberwocky-Robots-v0."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402

from agents import train  # noqa: E402
from agents.per_robot import PerRobotVecEnv, split_observation  # noqa: E402


def test_per_robot_rewards_sum_to_the_environment_reward() -> None:
    env = gym.make("Jabberwocky-Robots-v0", imitator_start="random", granularity="end")
    vec = PerRobotVecEnv(env)
    vec.seed(1)
    obs = vec.reset()
    assert obs["observation"].shape == (3, 11) and obs["desired_goal"].shape == (3, 2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        vec.step_async(rng.uniform(-1, 1, (3, 2)))
        before_step = env.unwrapped
        split, rewards, dones, infos = vec.step_wait()
        if dones.any():
            break
        full = before_step.observe()
        env_reward = before_step.compute_reward(full["achieved_goal"], full["desired_goal"], None)
        np.testing.assert_allclose(rewards.sum(), env_reward, atol=1e-5)
        np.testing.assert_allclose(split["desired_goal"], split_observation(full, 3)["desired_goal"])
    batch = vec.env_method("compute_reward", np.zeros((5, 2)), np.ones((5, 2)), [{}] * 5,
                           indices=[0])[0]
    np.testing.assert_allclose(batch, -np.sqrt(2) * np.ones(5))


def test_per_robot_training_and_sb3_generator(tmp_path: Path) -> None:
    from agents.sb3_generator import SB3Generator

    out = tmp_path / "run"
    argv = ["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--her", "--timesteps", "160",
            "--out", str(out), "--env-kwargs", json.dumps({"max_episode_steps": 40,
                                                           "imitator_start": "random"}),
            "--eval-freq", "80", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--no-progress", "--hyperparams", "vec_env_wrapper=agents.zoo.PerRobotView",
            "vec_env_wrapper.scale=6.67", "learning_starts=150",
            "batch_size=16", "buffer_size=2000", "policy_kwargs={net_arch: [16, 16]}"]
    assert train.main(argv) == 0
    assert json.loads((out / "config.json").read_text())["per_robot"] is True
    rows = (out / "eval.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:3]] == ["80", "160"]  # environment steps, not transitions
    sim = [int(r.split(",")[1]) for r in rows[1:3]]  # physics control steps, counted once per step
    assert rows[0].split(",")[1] == "sim_steps" and 80 <= sim[0] < sim[1]

    from alice_gym.alice.generators import Situation

    mech = SB3Generator(out / "model.zip")
    env = gym.make("Jabberwocky-Robots-v0").unwrapped
    env.reset(seed=0)
    sit = Situation(observation=env.observe(), snapshot=env.get_state(), subgoal=env.subgoal_index,
                    targets=env.targets, rng=np.random.default_rng(0), max_steps=10)
    actions = mech.propose(env, sit)
    assert actions.shape[1] == 6 and 1 <= len(actions) <= 10


def test_per_robot_rejected_on_the_manipulator(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert train.main(["--env", "Jabberwocky-Manipulator-v0", "--algo", "sac", "--out",
                       str(tmp_path), "--timesteps", "10", "--hyperparams",
                       "vec_env_wrapper=agents.zoo.PerRobotView"]) == 2
    assert "agents.zoo.PerRobotView applies to Jabberwocky-Robots-v0 only" in capsys.readouterr().err


def test_per_robot_view_counts_the_physics_steps_of_commands(tmp_path: Path) -> None:
    """At command level one environment step runs many physics steps: the per-robot view
    passes ``info["sim_steps"]`` on, so eval.csv counts them (not one per step)."""
    from agents import train

    out = tmp_path / "run"
    argv = ["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--her", "--timesteps", "40",
            "--out", str(out), "--env-kwargs", json.dumps({"control": "commands",
                                                           "imitator_start": "random",
                                                           "max_episode_steps": 10}),
            "--eval-freq", "20", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--no-progress", "--hyperparams", "vec_env_wrapper=agents.zoo.PerRobotView",
            "learning_starts=30",
            "batch_size=8", "buffer_size=500", "policy_kwargs={net_arch: [8]}"]
    assert train.main(argv) == 0
    rows = (out / "eval.csv").read_text().splitlines()
    steps = [int(r.split(",")[0]) for r in rows[1:3]]
    sim = [int(r.split(",")[1]) for r in rows[1:3]]
    assert steps == [20, 40] and sim[0] > 5 * steps[0] and sim[1] > sim[0]
