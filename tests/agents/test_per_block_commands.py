"""agents.per_block_commands: the command-level manipulator, every block its own goal."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402

from agents import train  # noqa: E402
from agents.per_block_commands import (  # noqa: E402
    PerBlockCommandPolicy,
    PerBlockCommandVecEnv,
    command_block_spaces,
)
from alice_gym.core.errors import ConfigurationError  # noqa: E402

KWARGS = {"control": "commands", "granularity": "fine", "imitator_start": "random"}


class Oracle:
    """A stand-in model: every block's exact correction (inside the dead zone: a stay)."""

    def __init__(self, scale: float = 6.67, reach: float = 0.25) -> None:
        self.scale, self.reach = scale, reach

    def predict(self, obs, deterministic=True):
        a = np.asarray(obs["achieved_goal"], float)
        d = np.asarray(obs["desired_goal"], float)
        out = []
        for ai, di in zip(a, d):
            dx, dy = (di[:2] - ai[:2]) / self.scale
            dth = math.atan2(di[3] * ai[2] - di[2] * ai[3], di[2] * ai[2] + di[3] * ai[3])
            out.append([dx / self.reach, dy / self.reach, dth / math.pi])
        return np.array(out, np.float32), None


def _view(seed: int = 3) -> tuple[PerBlockCommandVecEnv, dict]:
    vec = PerBlockCommandVecEnv(gym.make("Jabberwocky-Manipulator-v0", **KWARGS))
    vec.seed(seed)
    return vec, vec.reset()


def test_spaces_and_a_step_that_moves_nothing() -> None:
    vec, obs = _view()
    space, action = command_block_spaces(3)
    assert vec.observation_space == space and vec.action_space == action
    assert obs["observation"].shape == (3, 9) and obs["desired_goal"].shape == (3, 4)
    for key in space.spaces:
        assert space[key].contains(obs[key][0]), key
    env = vec.env.unwrapped
    full = env.observe()
    # inside the dead zone (half the tolerances: 0.5 cm, 2.5 degrees): every block stays
    stay = [0.015, 0.0, 0.01]  # 0.375 cm, 1.8 degrees
    assert not vec.view.moves(stay) and vec.view.moves([0.03, 0.0, 0.0])
    assert vec.view.moves([0.0, 0.0, 0.02])  # 3.6 degrees
    _, rewards, dones, infos = vec.step(np.tile(stay, (3, 1)).astype(np.float32))
    # nothing moved: one no-op command, no physics, the blocks' terms sum to the env's reward
    assert not dones.any() and infos[0]["env_steps"] == 1 and infos[0]["sim_steps"] == 0
    assert env._steps == 1 and not any(i["moved"] for i in infos)
    np.testing.assert_allclose(rewards.sum(), env.compute_reward(full["achieved_goal"],
                                                                 full["desired_goal"], None),
                               atol=1e-5)
    vec.close()


def test_moved_blocks_are_placed_in_turn() -> None:
    vec, obs = _view()
    actions = np.array([[0.2, 0.0, 0.0], [0.0, 0, 0], [0.0, -0.2, 0.0]], np.float32)
    before = obs["achieved_goal"].copy()
    after, rewards, _, infos = vec.step(actions)
    assert infos[0]["env_steps"] == 2 and infos[0]["sim_steps"] > 100
    assert [i["moved"] for i in infos] == [True, False, True]
    moved = np.linalg.norm(after["achieved_goal"][:, :2] - before[:, :2], axis=1) / 6.67
    assert moved[0] > 0.02 and moved[1] < 0.005 and moved[2] > 0.02  # 5 cm, unless clamped
    # the reward is against the goal the actions were chosen for
    expected = vec.view.reward(after["achieved_goal"], obs["desired_goal"])
    np.testing.assert_allclose(rewards, expected, atol=1e-5)
    # HER's vectorised call on relabelled goals
    batch = vec.env_method("compute_reward", after["achieved_goal"], after["achieved_goal"],
                           np.array(infos, dtype=object), indices=[0])[0]
    np.testing.assert_allclose(batch, 0.0, atol=1e-6)
    vec.close()


def test_an_oracle_through_the_view_and_through_the_policy_succeeds() -> None:
    """The view's step and the policy's one command per step both execute a correct
    per-block model to success: what the learner must find exists in these spaces."""
    vec, obs = _view(seed=5)
    oracle = Oracle()
    for _ in range(40):
        obs, _, dones, infos = vec.step(oracle.predict(obs)[0])
        if dones[0]:
            break
    assert dones[0] and infos[0]["is_success"]
    vec.close()
    env = gym.make("Jabberwocky-Manipulator-v0", **KWARGS)
    policy = PerBlockCommandPolicy(oracle, env.unwrapped)
    wins = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            command, _ = policy.predict(obs)
            assert command.shape == (4,)
            obs, _, terminated, truncated, info = env.step(command)
            done = terminated or truncated
        wins += bool(info["is_success"])
    assert wins == 3
    env.close()


def test_the_policy_places_a_block_whose_target_is_free_first() -> None:
    """At granularity "end" every block moves in one sub-goal; where the first block's target
    lies under another block the policy starts with a block whose target is free."""
    from agents.per_block import target_free

    env = gym.make("Jabberwocky-Manipulator-v0", **{**KWARGS, "granularity": "end"})
    policy = PerBlockCommandPolicy(Oracle(), env.unwrapped)
    view, cases = policy.view, 0
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        moved = [i for i, a in enumerate(Oracle().predict(view.observe(obs))[0]) if view.moves(a)]
        free = [i for i in moved if target_free(view.blocks, view.blocks.parts(obs), i)]
        if not free:
            continue  # a swap: the policy makes room (the make_room test)
        assert policy.predict(obs)[0][0] == pytest.approx(view.layer.select_value(free[0]))
        cases += free[0] != moved[0]
    assert cases >= 1  # seeds 2 and 11: block 0's target is covered, block 1's free
    obs, _ = env.reset(seed=2)
    for _ in range(12):
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        if terminated or truncated:
            break
    assert info["is_success"]
    env.close()


RUN2 = {**KWARGS, "scenario": "report-run2",
        "metrics": "red=absolute_displacement,green=relative_displacement,blue=relative_position"}


class NoRoom(PerBlockCommandPolicy):
    """The rule before make_room: with every target covered, the first moved block anyway."""

    def make_room(self, *args, **kwargs):
        return None


def _swap_start(env, policy: PerBlockCommandPolicy) -> tuple[int, dict]:
    """The first report-run2 start from seed 50000 on whose moved blocks all have covered targets."""
    from agents.per_block import target_free

    view = policy.view
    for seed in range(50_000, 50_100):
        obs, _ = env.reset(seed=seed)
        parts = view.blocks.parts(obs)
        moved = [i for i, a in enumerate(Oracle().predict(view.observe(obs))[0]) if view.moves(a)]
        if len(moved) > 1 and not any(target_free(view.blocks, parts, i) for i in moved):
            return seed, obs
    pytest.fail("no swap among 100 report-run2 starts")


def test_make_room_parks_the_block_on_a_covered_target_and_the_episode_succeeds() -> None:
    """report-run2: a relative_position block's target follows another block, so a start can
    have every moved block's target under another block.  The policy then gives the block on
    the first target a parking spot clear of every block and target, and the episode
    succeeds; the rule without it puts a block down on another and fails."""
    from alice_gym.core.workspace import overlap_area

    env = gym.make("Jabberwocky-Manipulator-v0", **RUN2)
    u = env.unwrapped
    policy = PerBlockCommandPolicy(Oracle(), u)
    view = policy.view
    seed, obs = _swap_start(u, policy)
    parts = view.blocks.parts(obs)
    moved = [i for i, a in enumerate(Oracle().predict(view.observe(obs))[0]) if view.moves(a)]
    command, _ = policy.predict(obs)
    j, place = view.layer.goal(command)
    sizes = u.embodiment.footprints
    des = parts["desired"]
    covers = overlap_area((des[moved[0], 0], des[moved[0], 1], math.atan2(des[moved[0], 3],
                                                                             des[moved[0], 2])),
                          sizes[moved[0]], u.embodiment.object_poses()[j], sizes[j])
    assert j != moved[0] and covers > 0  # the block on the first moved block's target
    radius = 0.5 * np.hypot(sizes[:, 0], sizes[:, 1])
    for k in range(u.n_objects):
        if k != j:
            for centre in (parts["achieved"][k, :2], des[k, :2]):
                assert math.hypot(*(place[:2] - centre)) >= radius[j] + radius[k]
    outcomes = []
    for rule in (PerBlockCommandPolicy, NoRoom):
        chooser = rule(Oracle(), u)
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(chooser.predict(obs)[0])
            done = terminated or truncated
        outcomes.append(bool(info["is_success"]))
    assert outcomes == [True, False]
    env.close()


def test_diagnose_finds_an_exact_correction_exact_and_counts_its_commands() -> None:
    """agents.diagnose at command level: the exact correction's commanded pose has no error,
    every command places its block, none moves a block already on target."""
    from agents.diagnose import diagnose_commands

    env = gym.make("Jabberwocky-Manipulator-v0", **KWARGS)
    out = diagnose_commands(PerBlockCommandPolicy(Oracle(), env.unwrapped), env, 2, 5)
    s = out["summary"]
    assert s["successes"] == 2 and s["on_target_moves"] == s["knocked_out"] == 0
    assert s["commands"] == s["off_target_moves"] == sum(r["commands"] for r in out["per_episode"])
    assert s["commands"] >= 2 * 3 and s["placed_within_tolerance"] == 1.0
    assert s["command_position_error"][1] < 1e-6 and s["command_angle_error"][1] < 1e-6
    assert all(r["subgoal"] == 11 for r in out["per_episode"])


def test_diagnose_measures_a_biased_policy_3_cm_off() -> None:
    """The exact correction plus 3 cm in x for every block: each command's place pose is
    3 cm from the target, no block ends inside the tolerances, a block already on target is
    moved out of them, and once every block lies 3 cm off its move is nil: a no-op."""
    from agents.diagnose import diagnose_commands

    class Biased(Oracle):
        def predict(self, obs, deterministic=True):
            a, _ = super().predict(obs)
            a[:, 0] += 0.03 / 0.25
            return a, None

    env = gym.make("Jabberwocky-Manipulator-v0", **{**KWARGS, "max_episode_steps": 6})
    s = diagnose_commands(PerBlockCommandPolicy(Biased(), env.unwrapped), env, 2, 5)["summary"]
    assert s["successes"] == 0 and s["commands"] + s["noops"] == 12 and s["noops"] > 0
    assert s["on_target_moves"] + s["off_target_moves"] == s["commands"]
    assert s["on_target_moves"] == s["knocked_out"]
    assert s["off_target_moves"] > 0 and s["placed_within_tolerance"] == 0.0
    np.testing.assert_allclose(s["command_position_error"], [0.03, 0.03], atol=1e-6)


def test_the_view_refuses_the_low_level_and_other_platforms() -> None:
    with pytest.raises(ConfigurationError, match="control='commands'"):
        PerBlockCommandVecEnv(gym.make("Jabberwocky-Manipulator-v0"))
    with pytest.raises(ConfigurationError, match="control='commands'"):
        PerBlockCommandVecEnv(gym.make("Jabberwocky-Robots-v0", control="commands"))
    with pytest.raises(ConfigurationError, match="dead_zone"):
        PerBlockCommandVecEnv(gym.make("Jabberwocky-Manipulator-v0", control="commands"),
                              dead_zone=1.5)


def test_training_through_agents_train_and_the_sb3_mechanism(tmp_path: Path) -> None:
    from agents.sb3_generator import SB3Generator
    from alice_gym.alice.generators import Situation

    out = tmp_path / "run"
    argv = ["--env", "Jabberwocky-Manipulator-v0", "--algo", "sac", "--her", "--timesteps", "40",
            "--out", str(out), "--env-kwargs", json.dumps({**KWARGS, "max_episode_steps": 12}),
            "--eval-freq", "20", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--no-progress", "--hyperparams", "vec_env_wrapper=agents.zoo.PerBlockCommandView",
            "callback=null", "learning_starts=30", "batch_size=8", "buffer_size=500",
            "policy_kwargs={net_arch: [8]}"]
    assert train.main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["per_block_commands"] is True
    assert config["per_block_commands_kwargs"] == {"scale": 6.67, "dead_zone": 0.5}
    header, *rows = [r.split(",") for r in (out / "eval.csv").read_text().splitlines()]
    row = dict(zip(header, rows[-1]))
    # a view step takes one environment step per moved block (at least one)
    assert int(row["timesteps"]) == 40 and int(row["env_steps"]) >= 40
    assert int(row["sim_steps"]) > int(row["env_steps"])
    env = gym.make("Jabberwocky-Manipulator-v0", control="commands").unwrapped
    env.reset(seed=0)
    mech = SB3Generator(out / "model.zip")
    sit = Situation(observation=env.observe(), snapshot=env.get_state(), subgoal=env.subgoal_index,
                    targets=env.targets, rng=np.random.default_rng(0), max_steps=4)
    actions = mech.propose(env, sit)
    assert actions.shape[1] == 4 and 1 <= len(actions) <= 4
    with pytest.raises(ConfigurationError, match="control level"):
        SB3Generator(out / "model.zip").check(gym.make("Jabberwocky-Manipulator-v0").unwrapped)
    from agents import diagnose

    assert diagnose.main([str(out / "model.zip"), "--episodes", "1", "--seed", "3",
                          "--out", str(tmp_path / "diag.json")]) == 0
    diag = json.loads((tmp_path / "diag.json").read_text())
    assert diag["summary"]["episodes"] == 1 and "command_position_error" in diag["summary"]
    # a dead zone of 0 trains (every move executes) and so must load; outside [0, 1] it names
    # the config.json
    for dead_zone, ok in ((0.0, True), (1.5, False)):
        config["per_block_commands_kwargs"]["dead_zone"] = dead_zone
        (out / "config.json").write_text(json.dumps(config))
        if ok:
            SB3Generator(out / "model.zip").check(env)
        else:
            with pytest.raises(ConfigurationError, match="config.json"):
                SB3Generator(out / "model.zip").check(env)


def test_per_block_commands_needs_the_manipulator(capsys: pytest.CaptureFixture[str],
                                                  tmp_path: Path) -> None:
    assert train.main(["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--out", str(tmp_path),
                       "--timesteps", "10", "--hyperparams",
                       "vec_env_wrapper=agents.zoo.PerBlockCommandView"]) == 2
    assert ("agents.zoo.PerBlockCommandView applies to Jabberwocky-Manipulator-v0"
            in capsys.readouterr().err)


def test_tqc_trains_through_the_view_and_loads_for_evaluation(tmp_path: Path) -> None:
    """TQC (sb3-contrib) is one more --algo: it trains through the view and its model zip
    loads back (config.json names the algorithm) for agents.evaluate."""
    from agents.evaluate import evaluate_model

    out = tmp_path / "tqc"
    argv = ["--env", "Jabberwocky-Manipulator-v0", "--algo", "tqc", "--her", "--timesteps", "40",
            "--out", str(out), "--hyperparams-dir", str(Path(train.__file__).parent / "hyperparams" / "commands"),
            "--env-kwargs", json.dumps({**KWARGS, "max_episode_steps": 12}),
            "--eval-freq", "off", "--final-eval-episodes", "1", "--no-progress",
            "--hyperparams", "learning_starts=30", "batch_size=8", "buffer_size=500",
            "policy_kwargs={net_arch: [8], n_critics: 2}"]
    assert train.main(argv) == 0
    assert json.loads((out / "config.json").read_text())["algo"] == "tqc"
    result = evaluate_model(out / "model.zip", episodes=1, seed=0)
    assert result["episodes"] == 1 and 0.0 <= result["success_rate"] <= 1.0


def test_two_manipulator_views_at_once_are_refused(capsys: pytest.CaptureFixture[str],
                                                   tmp_path: Path) -> None:
    """Two views in one vec_env_wrapper (the per-block view and the command view beside it)
    are an error, not a silent choice of one."""
    assert train.main(["--env", "Jabberwocky-Manipulator-v0", "--algo", "sac", "--out",
                       str(tmp_path / "x"), "--timesteps", "10", "--hyperparams",
                       "vec_env_wrapper=[agents.zoo.PerBlockView, "
                       "agents.zoo.PerBlockCommandView]"]) == 2
    assert "one view at a time" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
