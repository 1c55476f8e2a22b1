"""The RL Baselines3 Zoo reads agents/hyperparams/*.yml: our views are its wrappers and callbacks."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rl_zoo3")

import gymnasium as gym  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import alice_gym  # noqa: E402,F401  (registers the ids)
from agents import train, train_config  # noqa: E402
from agents.per_block import PerBlockOptions, PerBlockVecEnv  # noqa: E402
from agents.per_robot import PerRobotVecEnv  # noqa: E402
from agents.zoo import PerBlockCommandView, PerBlockView, PerRobotView, ScriptedPrefill  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ENV_IDS = ("Jabberwocky-Robots-v0", "Jabberwocky-Manipulator-v0")
#: the keys rl_zoo3's ExperimentManager takes out of an entry before the algorithm sees the rest
ZOO_POPPED = {"n_timesteps", "n_envs", "env_kwargs", "normalize", "monitor_kwargs", "frame_stack",
              "env_wrapper", "vec_env_wrapper", "callback", "noise_type", "noise_std"}


def _entries(algo: str, folder: str = "") -> dict[str, dict]:
    """The entries as the Zoo reads them: the env id's own entry alone (YAML merge keys
    resolved), no merging with ``default``.  ``folder``: ``commands`` for the command-level
    file."""
    return yaml.safe_load((ROOT / "agents" / "hyperparams" / folder / f"{algo}.yml").read_text())


def _view(entry: dict, env_id: str) -> tuple[object, int]:
    """The learner's vectorised environment the entry builds, and its longest episode in
    environment steps."""
    env = gym.make(env_id, **entry.get("env_kwargs", {}))
    episode = int(env.unwrapped.max_episode_steps)
    if env.spec is not None and env.spec.max_episode_steps is not None:
        episode = min(episode, int(env.spec.max_episode_steps))
    venv = DummyVecEnv([lambda: Monitor(env)])
    for item in entry.get("vec_env_wrapper") or []:
        (name, kwargs), = item.items()
        venv = {"agents.zoo.PerRobotView": PerRobotView,
                "agents.zoo.PerBlockView": PerBlockView,
                "agents.zoo.PerBlockCommandView": PerBlockCommandView}[name](venv, **kwargs)
    if isinstance(venv, PerBlockVecEnv):  # the learner's episodes are the sub-episodes
        episode = min(episode, venv.max_steps)
    return venv, episode


@pytest.mark.parametrize("algo,folder", [(a, "") for a in train_config.ALGOS]
                         + [("sac", "commands"), ("tqc", "commands"), ("ppo", "commands")])
def test_every_entry_is_complete_and_zoo_clean(algo: str, folder: str) -> None:
    """Each env id's entry alone has what the Zoo needs, and after the Zoo's own keys only
    constructor arguments of the algorithm remain (the Zoo passes them on as they are)."""
    accepted = set(inspect.signature(train_config.algo_class(algo).__init__).parameters) - {"self", "env"}
    for env_id in ENV_IDS:
        entry = _entries(algo, folder)[env_id]
        assert {"policy", "n_timesteps"} <= set(entry), (algo, env_id)
        rest = set(entry) - ZOO_POPPED
        assert rest <= accepted, (algo, env_id, sorted(rest - accepted))
        if "replay_buffer_class" in entry:
            assert entry["replay_buffer_class"] == "HerReplayBuffer"


def test_her_learning_starts_exceed_every_entrys_episode_length() -> None:
    """HER samples finished episodes only ("Unable to sample before the end of the first
    episode"): learning_starts, in learner transitions, must exceed one episode of every
    environment the learner sees."""
    checked = []
    for algo, folder in (("sac", ""), ("td3", ""), ("tqc", ""), ("sac", "commands"),
                         ("tqc", "commands")):
        for env_id in ENV_IDS:
            entry = _entries(algo, folder)[env_id]
            if entry.get("replay_buffer_class") != "HerReplayBuffer":
                continue
            venv, episode = _view(entry, env_id)
            transitions = episode * venv.num_envs * int(entry.get("n_envs", 1))
            venv.close()
            assert entry["learning_starts"] > transitions, (algo, env_id, transitions)
            checked.append((algo, env_id, transitions))
    assert len(checked) == 10, checked
    assert ("sac", "Jabberwocky-Robots-v0", 600) in checked  # 200 steps x 3 robots
    assert ("sac", "Jabberwocky-Manipulator-v0", 198) in checked  # 66 commands x 3 blocks


def test_agents_train_reads_the_zoo_form_of_the_views() -> None:
    """The shipped entries' wrappers and callback become agents.train's per_robot / per_block
    configuration (what config.json records for agents.evaluate and the sb3 mechanism)."""
    def run(env_id: str, *hp: str) -> dict:
        args = train.build_parser().parse_args(["--env", env_id, "--her", "--out", "x",
                                                "--hyperparams", *hp])
        return train_config.resolve_run(args)

    robots = run("Jabberwocky-Robots-v0")
    assert robots["per_robot"] is True and robots["per_robot_scale"] == 6.67
    assert robots["her_kwargs"] == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    assert "replay_buffer_class" not in robots["kwargs"]
    manip = run("Jabberwocky-Manipulator-v0")
    wrapper = _entries("sac")["Jabberwocky-Manipulator-v0"]["vec_env_wrapper"][0]
    for key, value in wrapper["agents.zoo.PerBlockView"].items():
        assert manip["per_block_kwargs"][key] == value, key
    assert manip["per_block"] is True and manip["scripted_episodes"] == 100
    # KEY.OPTION overrides set one option of the entry's view; vec_env_wrapper=null lapses its
    # options and the entry's scripted prefill with it
    tuned = run("Jabberwocky-Manipulator-v0", "vec_env_wrapper.auto_grip=false",
                "callback.episodes=3")
    assert tuned["per_block_kwargs"]["auto_grip"] is False and tuned["scripted_episodes"] == 3
    assert {k: v for k, v in tuned["per_block_kwargs"].items() if k != "auto_grip"} == {
        k: v for k, v in manip["per_block_kwargs"].items() if k != "auto_grip"}
    plain = run("Jabberwocky-Manipulator-v0", "vec_env_wrapper=null")
    assert plain["per_block"] is False
    assert plain["per_block_kwargs"] is None and plain["scripted_episodes"] == 0
    fresh = run("Jabberwocky-Manipulator-v0", "vec_env_wrapper=agents.zoo.PerBlockView")
    assert fresh["per_block_kwargs"] == PerBlockOptions().as_dict()
    assert fresh["scripted_episodes"] == 100
    listed = run("Jabberwocky-Manipulator-v0",
                 "vec_env_wrapper=[{agents.zoo.PerBlockView: {auto_place: 0}}]")
    assert listed["per_block_kwargs"] == {**PerBlockOptions().as_dict(), "auto_place": 0.0}
    robots = run("Jabberwocky-Robots-v0", "vec_env_wrapper.scale=2",
                 "env_wrapper=agents.zoo.FeasibleStarts", "replay_buffer_kwargs.n_sampled_goal=8")
    assert robots["per_robot_scale"] == 2.0 and robots["feasible_starts"] is True
    assert robots["her_kwargs"] == {"n_sampled_goal": 8, "goal_selection_strategy": "future"}
    with pytest.raises(train_config.TrainConfigurationError, match="docs/notes/"):
        run("Jabberwocky-Manipulator-v0", "per_block_auto_release=0.005")
    with pytest.raises(train_config.TrainConfigurationError, match="auto_release was removed"):
        run("Jabberwocky-Manipulator-v0", "vec_env_wrapper.auto_release=0.005")
    with pytest.raises(train_config.TrainConfigurationError, match="needs the per-block view"):
        run("Jabberwocky-Manipulator-v0", "vec_env_wrapper=null", "callback.episodes=2")
    with pytest.raises(train_config.TrainConfigurationError, match="one view at a time"):
        run("Jabberwocky-Manipulator-v0", "vec_env_wrapper=[agents.zoo.PerBlockView, "
            "agents.zoo.PerBlockCommandView]")
    with pytest.raises(train_config.TrainConfigurationError, match="agents.zoo.PerBlockView"):
        run("Jabberwocky-Manipulator-v0", "vec_env_wrapper=agents.zoo.NoSuchView")


def test_per_robot_view_steps_like_the_per_robot_vec_env() -> None:
    """The Zoo's wrapper is agents.train's view: same observations, rewards and ends under one
    seed; its dones' truth value is the environment's one end (rl_zoo3.enjoy's `if done`)."""
    kwargs = {"granularity": "end", "imitator_start": "random", "max_episode_steps": 30}
    zoo = PerRobotView(DummyVecEnv([lambda: Monitor(gym.make("Jabberwocky-Robots-v0", **kwargs))]),
                       scale=6.67)
    plain = PerRobotVecEnv(Monitor(gym.make("Jabberwocky-Robots-v0", **kwargs)), 6.67)
    zoo.seed(4)
    plain.seed(4)
    np.testing.assert_array_equal(zoo.reset()["observation"], plain.reset()["observation"])
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(70):
        actions = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        a, b = zoo.step(actions), plain.step(actions)
        np.testing.assert_array_equal(a[0]["observation"], b[0]["observation"])
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[2], b[2])
        assert bool(a[2]) == bool(b[2].all()) and a[2].shape == (3,)
        ends += bool(a[2])
    assert ends == 2  # 30-step episodes
    with pytest.raises(Exception, match="one environment"):
        PerRobotView(DummyVecEnv([lambda: gym.make("Jabberwocky-Robots-v0")] * 2))


def test_scripted_prefill_callback_fills_the_buffer_and_counts_the_budget() -> None:
    """ScriptedPrefill: the scripted episodes go into the replay buffer at the start of
    learning, and learning stops once learner, scripted and prefix steps reach the budget."""
    from stable_baselines3 import SAC, HerReplayBuffer

    env = Monitor(gym.make("Jabberwocky-Manipulator-v0", granularity="end",
                           imitator_start="random", max_episode_steps=120))
    view = PerBlockView(DummyVecEnv([lambda: env]), grip_offset=0.05, prefix_starts=1.0,
                        prefix_max=30, max_steps=40)
    model = SAC("MultiInputPolicy", view, buffer_size=2000, learning_starts=1000, batch_size=8,
                policy_kwargs={"net_arch": [8]}, replay_buffer_class=HerReplayBuffer, seed=0)
    callback = ScriptedPrefill(episodes=1)
    model.learn(400, callback=callback)
    assert callback.scripted_steps == 120  # one whole environment episode
    assert view.prefix_steps > 0
    # SB3 does not store the step on which a callback stops learning
    assert model.replay_buffer.size() == callback.scripted_steps + model.num_timesteps - 1
    assert model.num_timesteps + callback.scripted_steps + view.prefix_steps == 400
    with pytest.raises(Exception, match="episodes"):
        ScriptedPrefill(episodes=-1)
    plain = SAC("MultiInputPolicy", gym.make("Jabberwocky-Manipulator-v0", max_episode_steps=20),
                learning_starts=1000, policy_kwargs={"net_arch": [8]}, buffer_size=100)
    with pytest.raises(Exception, match="PerBlockView"):
        plain.learn(10, callback=ScriptedPrefill(1))


def _zoo(module: str, *args: str, cwd: Path = ROOT) -> subprocess.Popen[str]:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    if cwd == ROOT:
        env["PYTHONPATH"] = str(ROOT)
    return subprocess.Popen([sys.executable, "-m", module, "--algo", "sac", "--gym-packages",
                             "alice_gym", "--seed", "0", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def test_rl_zoo_reads_our_yaml_by_absolute_path_from_another_folder(tmp_path: Path) -> None:
    """The installed ``agents`` serves the Zoo from any folder: the YAML by its absolute path,
    its views imported as ``agents.zoo.*`` without the checkout on the path."""
    work = tmp_path / "elsewhere"
    work.mkdir()
    proc = _zoo("rl_zoo3.train", "--env", "Jabberwocky-Robots-v0", "--conf-file",
                str(ROOT / "agents" / "hyperparams" / "sac.yml"), "-f", str(tmp_path / "logs"),
                "--eval-freq", "-1", "-n", "200",
                cwd=work)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out[-3000:]
    assert (tmp_path / "logs" / "sac" / "Jabberwocky-Robots-v0_1").is_dir(), out[-2000:]


def test_rl_zoo_trains_and_replays_both_platforms_with_our_yaml(tmp_path: Path) -> None:
    """``python -m rl_zoo3.train`` with agents/hyperparams/sac.yml runs a few hundred steps on
    both ids and saves a model (the per-block entry with one scripted episode instead of 100),
    and ``rl_zoo3.enjoy`` replays the robots' model through the per-robot view."""
    conf = ["--conf-file", "agents/hyperparams/sac.yml", "-f", str(tmp_path), "--eval-freq", "-1",
            "-n", "300"]
    runs = {env_id: _zoo("rl_zoo3.train", "--env", env_id, *conf, *(
        ["--hyperparams", "callback:[{'agents.zoo.ScriptedPrefill': {'episodes': 1}}]"]
        if "Manipulator" in env_id else [])) for env_id in ENV_IDS}
    for env_id, proc in runs.items():
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out[-3000:]
        assert (tmp_path / "sac" / f"{env_id}_1" / f"{env_id}.zip").is_file(), out[-2000:]
    commands = _zoo("rl_zoo3.train", "--env", "Jabberwocky-Manipulator-v0", "--conf-file",
                    "agents/hyperparams/commands/sac.yml", "-f", str(tmp_path / "commands"),
                    "--eval-freq", "-1", "-n", "60", "--hyperparams", "learning_starts:30",
                    # the Zoo's --env-kwargs replace the entry's: 6 commands, 18 transitions
                    "--env-kwargs", "control:'commands'", "granularity:'fine'",
                    "imitator_start:'random'", "max_episode_steps:6")
    out, _ = commands.communicate(timeout=300)
    assert commands.returncode == 0, out[-3000:]
    assert (tmp_path / "commands" / "sac" / "Jabberwocky-Manipulator-v0_1").is_dir(), out[-2000:]
    enjoy = _zoo("rl_zoo3.enjoy", "--env", "Jabberwocky-Robots-v0", "-f", str(tmp_path),
                 "--exp-id", "1", "--no-render", "-n", "210")
    out, _ = enjoy.communicate(timeout=300)
    assert enjoy.returncode == 0, out[-3000:]
    assert "Episode Length 200" in out and "Success rate" in out, out[-2000:]
