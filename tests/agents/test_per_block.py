"""agents.per_block: the manipulator's task as a chain of single-block goal episodes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402

from agents import train, train_config  # noqa: E402
from agents.per_block import (  # noqa: E402
    HybridRules,
    PerBlockOptions,
    PerBlockPolicy,
    PerBlockVecEnv,
    select_block,
)

ENV_ID = "Jabberwocky-Manipulator-v0"


def _scripted(env):
    u = env.unwrapped
    return u.embodiment.controller(u.embodiment.commands(u.solve_recipe()))


def test_scripted_imitation_through_the_view_chains_block_episodes() -> None:
    """The scripted controller's actions, fed through the view: each block's sub-episode ends
    terminated once it is placed, the environment's success ends the last one, and the
    policy-side selection always names the view's block."""
    env = gym.make(ENV_ID, granularity="end")
    vec = PerBlockVecEnv(env, reach=0.5, disturb=1.0, grip_offset=0.05)
    vec.seed(0)
    vec.reset()
    policy_view = PerBlockPolicy(model=None, env=env)
    ctrl = _scripted(env)
    u = env.unwrapped
    ends = []
    for _ in range(1200):
        parts = policy_view.view.parts(u.observe())
        assert select_block(policy_view.view, parts) == vec._block
        action = ctrl.act(u.embodiment)
        if action is None:
            action = np.zeros(5, np.float32)
        block = vec._block
        _, reward, done, infos = vec.step(action[None])
        info = infos[0]
        assert reward.shape == (1,) and np.isfinite(reward).all()
        if done[0]:
            ends.append((block, info["is_success"], info["TimeLimit.truncated"]))
            assert set(info["terminal_observation"]) == {"observation", "achieved_goal",
                                                         "desired_goal"}
            if info["env_is_success"]:
                break
    assert info["env_is_success"], ends
    placed = [b for b, ok, _ in ends if ok]
    assert sorted(placed) == [0, 1, 2]  # every block ended one sub-episode placed
    assert all(ok != trunc for _, ok, trunc in ends)  # terminated xor truncated


def test_rewards_equal_compute_reward_from_the_stored_info() -> None:
    """HER recomputes rewards from (achieved, desired, info): it must reproduce the step's."""
    env = gym.make(ENV_ID, granularity="end", imitator_start="random")
    vec = PerBlockVecEnv(env, reach=0.7, disturb=2.0, grip_offset=0.05, success_bonus=1.0,
                         fault_penalty=3.0)
    vec.seed(3)
    obs = vec.reset()
    ctrl = _scripted(env)
    rng = np.random.default_rng(0)
    shaping_seen, bonus_seen = [], False
    for t in range(300):
        # scripted (it places blocks: the success bonus), with a few random steps early on
        action = ctrl.act(env.unwrapped.embodiment) if t % 3 or t > 30 else rng.uniform(-1, 1, 5)
        action = np.zeros(5, np.float32) if action is None else action
        new_obs, reward, done, infos = vec.step(np.asarray(action, np.float32)[None])
        final = infos[0]["terminal_observation"] if done[0] else {k: v[0] for k, v in new_obs.items()}
        again = vec.env_method("compute_reward", final["achieved_goal"][None],
                               final["desired_goal"][None], [infos[0]], indices=[0])[0]
        np.testing.assert_allclose(again, reward, rtol=1e-5, atol=1e-6)
        shaping_seen.append(infos[0]["reach"] + infos[0]["disturb"])
        assert "lift" not in infos[0]  # the lift cost was removed (agents.removed)
        bonus_seen |= bool(reward[0] > 0.5)
        obs = new_obs
    assert max(shaping_seen) > 0.0 and bonus_seen
    # without info (no shaping), the goal term alone: zero for a goal equal to the achieved one
    g = obs["achieved_goal"]
    np.testing.assert_allclose(vec.compute_reward(g, g, None), 1.0, atol=1e-6)  # the bonus
    np.testing.assert_allclose(vec.compute_reward(g, g, [{"held": True}]), 0.0, atol=1e-6)
    far = g.copy()
    far[..., 0] += 6.67 * 0.1  # 10 cm in scaled units
    np.testing.assert_allclose(vec.compute_reward(g, far, None), -0.1, rtol=1e-5)


def test_per_block_training_smoke_and_errors(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    argv = ["--env", ENV_ID, "--algo", "sac", "--her", "--timesteps", "120", "--out", str(out),
            "--env-kwargs", json.dumps({"granularity": "end", "imitator_start": "random",
                                        "max_episode_steps": 60}),
            "--eval-freq", "60", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--no-progress", "--hyperparams", "callback.episodes=0",
            "vec_env_wrapper.prefix_starts=0",  # the evaluation rows at exactly 60 and 120 steps
            "vec_env_wrapper.select=furthest", "vec_env_wrapper.no_regrip=false",  # overridden below
            "vec_env_wrapper.disturb=1.0", "vec_env_wrapper.fine=true",
            "vec_env_wrapper.grip_offset=0.05", "vec_env_wrapper.max_steps=30",
            "learning_starts=100",
            "batch_size=16", "buffer_size=2000", "policy_kwargs={net_arch: [16, 16]}"]
    assert train.main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["per_block"] is True and config["per_block_kwargs"]["disturb"] == 1.0
    assert config["per_block_kwargs"]["fine"] is True  # evaluate and sb3 below read it back
    rows = list(csv.DictReader((out / "eval.csv").open()))
    assert [r["timesteps"] for r in rows][:2] == ["60", "120"]  # then the final evaluation
    assert all(0.0 <= float(r["mean_objects_within_tolerance"]) <= 3.0 for r in rows)
    assert (out / "model.zip").exists() and not list(out.glob("*.partial.zip"))
    # evaluated again, as agents.train evaluates it
    from agents import evaluate

    report = tmp_path / "eval.json"
    assert evaluate.main([str(out / "model.zip"), "--episodes", "1", "--seed", "7",
                          "--env-kwargs", '{"max_episode_steps": 20}', "--out", str(report)]) == 0
    result = json.loads(report.read_text())
    assert result["episodes"] == 1 and result["env_kwargs"]["max_episode_steps"] == 20
    assert result["mean_episode_length"] <= 20 and 0.0 <= result["success_rate"] <= 1.0
    assert result["deterministic"] is True
    # --stochastic samples the actions, seeded: the same command gives the same result
    sampled = []
    for k in range(2):
        path = tmp_path / f"stochastic{k}.json"
        assert evaluate.main([str(out / "model.zip"), "--episodes", "1", "--seed", "7",
                              "--env-kwargs", '{"max_episode_steps": 20}', "--stochastic",
                              "--out", str(path)]) == 0
        sampled.append({k: v for k, v in json.loads(path.read_text()).items() if k != "wall_time"})
    assert sampled[0] == sampled[1] and sampled[0]["deterministic"] is False
    (tmp_path / "lonely").mkdir()
    (tmp_path / "lonely" / "m.zip").write_bytes((out / "model.zip").read_bytes())
    capsys.readouterr()
    assert evaluate.main([str(tmp_path / "lonely" / "m.zip")]) == 2
    assert "config.json" in capsys.readouterr().err
    assert evaluate.main([str(out / "model.zip"), "--threads", "0"]) == 2
    assert "--threads" in capsys.readouterr().err
    # --per-block-kwargs: the policy-side options overridden for a probe, checked
    probe = tmp_path / "probe.json"
    view = '{"auto_place": 0.005, "no_regrip": true, "select": "free_target"}'
    assert evaluate.main([str(out / "model.zip"), "--episodes", "1", "--env-kwargs",
                          '{"max_episode_steps": 20}', "--per-block-kwargs", view,
                          "--out", str(probe)]) == 0
    assert json.loads(probe.read_text())["per_block_kwargs"] == json.loads(view)
    from agents.evaluate import load_run_policy

    policy = load_run_policy(out / "model.zip", 1, None, json.loads(view))[-1]
    assert (policy.rules.auto_place, policy.rules.no_regrip, policy.view.select) == (0.005, True,
                                                                        "free_target")
    assert load_run_policy(out / "model.zip", 1)[-1].view.select == "furthest"  # the run's
    capsys.readouterr()
    for bad, word in (('{"reach": 1}', "valid: no_regrip, select"),
                      ('{"select": "nearest"}', "furthest, free_target"),
                      ('{"auto_release": 0.03}', "auto_release was removed; its measurements "
                                                 "are recorded in docs/notes/"),
                      ('{"auto_place": 0.5}', "auto_place"), ("[1]", "object"),
                      ('{"no_regrip": "false"}', "true or false")):
        assert evaluate.main([str(out / "model.zip"), "--per-block-kwargs", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--per-block-kwargs" in err[0] and word in err[0], err
    # agents.diagnose: grips, releases, holding over the target, the critic's view of releasing
    from agents import diagnose

    diag = tmp_path / "diag.json"
    assert diagnose.main([str(out / "model.zip"), "--episodes", "2", "--seed", "3",
                          "--env-kwargs", '{"max_episode_steps": 25}', "--out", str(diag)]) == 0
    d = json.loads(diag.read_text())
    assert d["summary"]["episodes"] == 2 and len(d["per_episode"]) == 2
    for row in d["per_episode"]:
        assert row["length"] <= 25 and len(row["grips"]) == 3
        assert 0 <= row["objects_placed"] <= 3
        assert row["held_in_tolerance_steps"] <= row["length"]
    assert d["summary"]["releases"] == sum(len(r["releases"]) for r in d["per_episode"])
    capsys.readouterr()
    assert diagnose.main([str(tmp_path / "lonely" / "m.zip")]) == 2
    assert "per_block" in capsys.readouterr().err
    assert diagnose.main([str(out / "model.zip"), "--episodes", "0"]) == 2
    assert "--episodes" in capsys.readouterr().err
    # the model drives the sb3 generating mechanism through the per-block policy
    from alice_gym.alice import generators

    mech = generators.get("sb3", path=str(out / "model.zip"))
    env = gym.make(ENV_ID, granularity="end").unwrapped
    env.reset(seed=4)
    snapshot, before = env.get_state(), env.embodiment.object_poses().copy()
    sit = generators.Situation(observation=env.observe(), snapshot=snapshot,
                               subgoal=env.subgoal_index, targets=env.targets,
                               rng=np.random.default_rng(0), max_steps=15)
    actions = mech.propose(env, sit)
    assert actions.shape == (15, 5) and np.all(np.abs(actions) <= 1)
    assert type(mech.policy).__name__ == "PerBlockPolicy"
    np.testing.assert_array_equal(env.embodiment.object_poses(), before)
    robots = gym.make("Jabberwocky-Robots-v0").unwrapped
    robots.reset(seed=0)
    with pytest.raises(Exception, match="manipulator"):
        mech.propose(robots, generators.Situation(
            observation=robots.observe(), snapshot=robots.get_state(), subgoal=0,
            targets=robots.targets, rng=np.random.default_rng(0), max_steps=5))
    capsys.readouterr()
    bad = ["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--timesteps", "10", "--out",
           str(tmp_path / "bad"), "--no-progress", "--hyperparams",
           "vec_env_wrapper=agents.zoo.PerBlockView"]
    assert train.main(bad) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "PerBlockView applies to Jabberwocky-Manipulator-v0 only" in err[0]
    # continuing from a model: a missing file, or one of other spaces, is a one-line error
    again = [*argv[:argv.index("--out") + 1], str(tmp_path / "again"), *argv[argv.index("--out") + 2:]]
    assert train.main([*again, "--init-model", str(tmp_path / "none.zip")]) == 2
    assert "init-model" in capsys.readouterr().err
    assert train.main([*again, "--init-model", str(out / "model.zip"), "--timesteps", "20"]) == 0
    assert json.loads((tmp_path / "again" / "config.json").read_text())["init_model"].endswith(
        "model.zip")
    capsys.readouterr()


def test_fine_features_measure_the_selected_blocks_errors() -> None:
    """The five fine-error inputs: tanh of 30/m times the block-to-target and cup-to-block
    offsets and of 6/rad times the signed angle error; zero position and angle features for a
    block lying on its target, and the plain observation is a prefix of the fine one."""
    from agents.per_block import BlockView, block_spaces
    from alice_gym.bodies.manipulator.embodiment import ManipulatorEmbodiment

    env = gym.make(ENV_ID, granularity="end", imitator_start="random")
    obs, _ = env.reset(seed=3)
    plain, fine = BlockView(env), BlockView(env, fine=True)
    parts = fine.parts(obs)
    for i in range(fine.n):
        o_fine, o_plain = fine.observe(parts, i)["observation"], plain.observe(parts, i)["observation"]
        assert o_fine.shape == block_spaces(fine.n, fine=True)[0]["observation"].shape
        assert o_plain.shape == block_spaces(fine.n)[0]["observation"].shape
        np.testing.assert_array_equal(o_fine[: o_plain.size], o_plain)
        b, g = parts["achieved"][i], parts["desired"][i]
        tool = ManipulatorEmbodiment.forward_kinematics(parts["q"])
        dth = np.angle(complex(g[2], g[3]) / complex(b[2], b[3]))
        expected = np.tanh([30 * (g[0] - b[0]), 30 * (g[1] - b[1]), 6 * dth,
                            30 * (b[0] - tool[0]), 30 * (b[1] - tool[1])])
        np.testing.assert_allclose(o_fine[o_plain.size:], expected, atol=1e-6)
    on_target = {**parts, "achieved": parts["desired"].copy()}
    np.testing.assert_allclose(fine.observe(on_target, 0)["observation"][-5:-2], 0.0, atol=1e-6)
    vec = PerBlockVecEnv(env, fine=True)
    assert vec.observation_space["observation"].shape == o_fine.shape


def test_prefill_with_scripted_fills_the_her_buffer_with_whole_episodes() -> None:
    from stable_baselines3 import SAC, HerReplayBuffer

    from agents.per_block import prefill_with_scripted

    env = gym.make(ENV_ID, granularity="end", imitator_start="random")
    vec = PerBlockVecEnv(env, grip_offset=0.05)
    vec.seed(5)
    model = SAC("MultiInputPolicy", vec, buffer_size=5000, learning_starts=10, batch_size=16,
                policy_kwargs={"net_arch": [16, 16]}, replay_buffer_class=HerReplayBuffer,
                seed=0)
    steps = prefill_with_scripted(model, vec, episodes=2)
    buf = model.replay_buffer
    assert buf.size() == steps > 0 and vec.env_episodes == 3  # two done, the third just begun
    dones = buf.dones[:steps, 0]
    assert dones[steps - 1] == 1.0  # the last episode is complete: HER never mixes episodes
    rewards = buf.rewards[:steps, 0]
    assert np.all(rewards <= 0.0) and np.any(dones[: steps - 1] == 1.0)
    model.learn(20)  # learning continues from the filled buffer


def test_prefill_stores_the_controllers_own_actions_without_the_hybrids_rules() -> None:
    """With every hybrid rule on, the scripted prefill still executes (and stores) exactly
    the controller's actions, and the rules are back on for the learner afterwards."""
    from stable_baselines3 import SAC, HerReplayBuffer

    from agents.per_block import prefill_with_scripted

    kwargs = {"auto_place": 0.005, "no_regrip": True, "auto_grip": True}
    env = gym.make(ENV_ID, granularity="end", imitator_start="random")
    vec = PerBlockVecEnv(env, grip_offset=0.05, **kwargs)
    executed: list[np.ndarray] = []
    step = env.unwrapped.step

    def recording_step(action):
        executed.append(np.asarray(action, np.float32).copy())
        return step(action)

    env.unwrapped.step = recording_step
    vec.seed(50000)
    model = SAC("MultiInputPolicy", vec, buffer_size=5000, learning_starts=10, batch_size=16,
                policy_kwargs={"net_arch": [16, 16]}, replay_buffer_class=HerReplayBuffer,
                seed=0)
    steps = prefill_with_scripted(model, vec, episodes=1)
    stored = model.replay_buffer.actions[:steps, 0]
    np.testing.assert_array_equal(np.stack(executed[-steps:]), stored)
    assert vec._rules_enabled
    vec.step_async(np.ones((1, 5), np.float32))  # the rules apply to the learner again
    parts = vec._parts
    expected = HybridRules(no_regrip=True, auto_place=0.005, auto_grip=True).apply(
        vec.view, parts, vec._block, np.ones(5, np.float32))
    np.testing.assert_array_equal(vec._action, expected)


def test_scripted_episodes_need_the_per_block_view(tmp_path: Path, capsys) -> None:
    argv = ["--env", ENV_ID, "--algo", "sac", "--timesteps", "10", "--out", str(tmp_path / "x"),
            "--no-progress", "--hyperparams", "vec_env_wrapper=null", "callback.episodes=2"]
    assert train.main(argv) == 2
    assert "ScriptedPrefill needs the per-block view" in capsys.readouterr().err


def test_scripted_prefix_starts_move_the_start_and_are_counted() -> None:
    """With prefix_starts=1 every environment episode begins after 1..prefix_max scripted
    steps: counted, reproducible under a seed, switched off while demonstrations are
    recorded, and the arm has moved from the plain start."""
    from stable_baselines3 import SAC, HerReplayBuffer

    from agents.per_block import prefill_with_scripted

    def started(prefix: float, seed: int = 2):
        env = gym.make(ENV_ID, granularity="end", imitator_start="random")
        vec = PerBlockVecEnv(env, prefix_starts=prefix, prefix_max=120)
        vec.seed(seed)
        return vec, vec.reset()

    vec, obs = started(1.0)
    plain_vec, plain = started(0.0)
    assert vec.prefix_episodes == 1 and 1 <= vec.prefix_steps <= 120
    assert plain_vec.prefix_episodes == 0 and plain_vec.prefix_steps == 0
    assert vec.env.unwrapped._steps == vec.prefix_steps  # the env counts them as steps
    assert not np.array_equal(obs["observation"], plain["observation"])  # the arm has moved
    again, obs2 = started(1.0)
    assert again.prefix_steps == vec.prefix_steps
    np.testing.assert_array_equal(obs["observation"], obs2["observation"])
    other, _ = started(1.0, seed=3)
    lengths, total = [other.prefix_steps], other.prefix_steps
    for _ in range(4):
        other.reset()
        lengths.append(other.prefix_steps - total)
        total = other.prefix_steps
    assert other.prefix_episodes == 5 and len(set(lengths)) > 1  # random lengths
    assert all(1 <= n <= 120 for n in lengths)
    # demonstrations are recorded from true starts, and prefixes resume afterwards
    model = SAC("MultiInputPolicy", vec, buffer_size=3000, learning_starts=10, batch_size=8,
                policy_kwargs={"net_arch": [8]}, replay_buffer_class=HerReplayBuffer, seed=0)
    before = vec.prefix_steps
    prefill_with_scripted(model, vec, episodes=1)
    assert vec.prefix_steps == before
    assert vec._prefix_enabled
    vec.reset()
    assert vec.prefix_steps > before
    with pytest.raises(ValueError, match="prefix_starts"):
        PerBlockVecEnv(vec.env, prefix_starts=1.5)
    with pytest.raises(ValueError, match="prefix_max"):
        PerBlockVecEnv(vec.env, prefix_max=0)


def test_training_budget_counts_the_prefix_steps(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    argv = ["--env", ENV_ID, "--algo", "sac", "--her", "--timesteps", "300", "--out", str(out),
            "--env-kwargs", json.dumps({"granularity": "end", "imitator_start": "random",
                                        "max_episode_steps": 80}),
            "--eval-freq", "100", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--no-progress", "--hyperparams", "callback.episodes=0",
            "vec_env_wrapper.prefix_starts=1.0", "vec_env_wrapper.prefix_max=40",
            "vec_env_wrapper.max_steps=20",
            "learning_starts=50", "batch_size=8", "buffer_size=2000",
            "policy_kwargs={net_arch: [8]}"]
    assert train.main(argv) == 0
    final = json.loads((out / "final_eval.json").read_text())
    config = json.loads((out / "config.json").read_text())
    assert config["per_block_kwargs"]["prefix_starts"] == 1.0
    assert config["per_block_kwargs"]["prefix_max"] == 40
    assert final["prefix_steps"] > 0
    assert final["timesteps"] == 300  # learner steps + prefix steps, the budget exactly
    rows = list(csv.DictReader((out / "eval.csv").open()))
    stamps = [int(r["timesteps"]) for r in rows]
    assert stamps == sorted(stamps) and stamps[-1] == 300
    capsys.readouterr()
    for bad, word in (("vec_env_wrapper.prefix_starts=2", "prefix_starts"),
                      ("vec_env_wrapper.prefix_max=0", "prefix_max"),
                      ("vec_env_wrapper=null", "give vec_env_wrapper first")):
        assert train.main([*argv, bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and word in err[0], err


def test_init_model_restores_the_entropy_coefficient(tmp_path: Path) -> None:
    """--init-model brings back SAC's learned entropy coefficient along with the networks:
    set_parameters alone would leave it at its initial 1.0."""
    import torch
    from stable_baselines3 import SAC

    env = gym.make("Pendulum-v1")
    trained = SAC("MlpPolicy", env, learning_starts=10, batch_size=8,
                  policy_kwargs={"net_arch": [8]}, seed=0)
    trained.learn(60)
    with torch.no_grad():
        trained.log_ent_coef.fill_(-4.0)
    trained.save(tmp_path / "m.zip")
    fresh = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=1)
    assert fresh.log_ent_coef.detach().item() == 0.0
    train.init_from_model(fresh, tmp_path / "m.zip")
    assert fresh.log_ent_coef.detach().item() == pytest.approx(-4.0)
    # the optimiser still updates the same tensor
    assert fresh.ent_coef_optimizer.param_groups[0]["params"][0] is fresh.log_ent_coef
    for a, b in zip(trained.policy.parameters(), fresh.policy.parameters()):
        torch.testing.assert_close(a, b)
    other = SAC("MlpPolicy", gym.make("MountainCarContinuous-v0"),
                policy_kwargs={"net_arch": [8]}, seed=1)
    with pytest.raises((ValueError, RuntimeError)):
        train.init_from_model(other, tmp_path / "m.zip")


def test_success_truncates_ends_placements_as_truncations() -> None:
    """success_truncates: the scripted run's placements (and the environment's successful end)
    end their sub-episodes as truncations, which the replay buffer bootstraps; the rewards and
    the successes are those of the terminating view."""
    runs = {}
    for flag in (False, True):
        env = gym.make(ENV_ID, granularity="end")
        vec = PerBlockVecEnv(env, reach=0.5, disturb=1.0, grip_offset=0.05, success_bonus=0.2,
                             success_truncates=flag)
        vec.seed(0)
        vec.reset()
        ctrl = _scripted(env)
        ends, rewards = [], []
        for _ in range(1200):
            action = ctrl.act(env.unwrapped.embodiment)
            if action is None:
                action = np.zeros(5, np.float32)
            _, reward, done, infos = vec.step(action[None])
            rewards.append(float(reward[0]))
            if done[0]:
                ends.append((infos[0]["is_success"], infos[0]["TimeLimit.truncated"]))
                if infos[0]["env_is_success"]:
                    break
        runs[flag] = (ends, rewards)
    (ends_t, rewards_t), (ends_f, rewards_f) = runs[False], runs[True]
    assert rewards_t == rewards_f
    assert [ok for ok, _ in ends_t] == [ok for ok, _ in ends_f]
    assert sum(ok for ok, _ in ends_f) == 3  # three placements
    assert all(trunc for _, trunc in ends_f)  # none terminated
    assert all(ok != trunc for ok, trunc in ends_t)  # the default still terminates them


def test_no_regrip_keeps_the_suction_off_over_a_placed_block(tmp_path: Path, capsys) -> None:
    """The grip gate: a cup pressed onto a block it has just placed, suction on, picks it up
    again without the gate and not with it; the training view and PerBlockPolicy apply it
    where BlockView.over_placed says (whose geometry the next test checks); the scripted
    run still completes."""
    from agents.per_block import BlockView

    press = np.array([0.0, 0.0, -1.0, 0.0, 1.0], np.float32)  # down, suction on

    class Press:
        def predict(self, obs, deterministic=True):
            return press, None

    regripped = {}
    for gate in (False, True):
        env = gym.make(ENV_ID, granularity="end")
        vec = PerBlockVecEnv(env, reach=0.5, grip_offset=0.05, no_regrip=gate)
        vec.seed(0)
        vec.reset()
        view, u = BlockView(env), env.unwrapped
        policy = PerBlockPolicy(Press(), env, no_regrip=gate)
        ctrl = _scripted(env)
        placed = None
        for _ in range(1200):  # the scripted run, up to its first placement
            _, _, done, infos = vec.step(np.asarray(ctrl.act(u.embodiment))[None])
            if done[0] and infos[0]["is_success"]:
                parts = view.parts(u.observe())
                placed = [i for i in range(3) if view.done(parts, i)]
                break
        assert placed is not None and len(placed) == 1
        held = []
        for _ in range(40):  # then press down on it with the suction on
            parts = view.parts(u.observe())
            gated = view.over_placed(parts)
            if gated:  # the conditions, checked independently
                tool = u.embodiment.forward_kinematics(parts["q"])
                b = parts["achieved"][placed[0]]
                assert parts["held"] == -1 and np.hypot(tool[0] - b[0], tool[1] - b[1]) < 0.05
            assert (policy.predict(u.observe())[0][4] == -1.0) == (gate and gated)
            vec.step_async(press[None])
            assert vec._action[4] == (-1.0 if gate and gated else 1.0)
            vec.step_wait()
            held.append(view.parts(u.observe())["held"])
        regripped[gate] = placed[0] in held
    assert regripped == {False: True, True: False}
    # the scripted controller still completes report-run1 through the gated view
    env = gym.make(ENV_ID, granularity="end")
    vec = PerBlockVecEnv(env, reach=0.5, grip_offset=0.05, no_regrip=True, auto_place=0.005)
    vec.seed(0)
    vec.reset()
    ctrl = _scripted(env)
    for _ in range(1200):
        action = ctrl.act(env.unwrapped.embodiment)
        _, _, done, infos = vec.step(np.asarray(action if action is not None
                                                else np.zeros(5, np.float32))[None])
        if done[0] and infos[0]["env_is_success"]:
            break
    assert infos[0]["env_is_success"]
    argv = ["--env", ENV_ID, "--algo", "sac", "--timesteps", "10", "--out", str(tmp_path / "x"),
            "--no-progress", "--hyperparams", "vec_env_wrapper=null",
            "vec_env_wrapper.no_regrip=true"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "vec_env_wrapper.no_regrip sets an option" in err[0], err
    for value in ("0.5", "'false'"):  # an on/off flag takes true or false only
        assert train.main([*argv[:-2], f"vec_env_wrapper.no_regrip={value}"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "PerBlockView: no_regrip must be true or false" in err[0], err


def test_over_placed_follows_the_blocks_footprint_and_yaw() -> None:
    """The gate's geometry: the cup's centre inside a placed block's rotated footprint (its
    length along the block's own x axis), not outside it, not over an unplaced block, and
    never while something is held."""
    from agents.per_block import BlockView

    env = gym.make(ENV_ID, granularity="end")
    env.reset(seed=0)
    view, emb = BlockView(env), env.unwrapped.embodiment
    hx, hy = view.half_footprints[0]
    assert hx > hy  # the test needs an oblong block
    d = 0.5 * (hx + hy)  # inside along the block's length, outside across it

    def parts_with_cup(x, y, yaw, placed=True, held=-1):
        block = [0.25, 0.25, np.cos(yaw), np.sin(yaw)]
        ach = np.array([block, [0.08, 0.42, 1.0, 0.0], [0.42, 0.08, 1.0, 0.0]])
        des = ach.copy()
        if not placed:
            des[0, :2] += 0.1
        q = emb.inverse_kinematics([x, y, 0.04, 0.0])
        np.testing.assert_allclose(emb.forward_kinematics(q)[:2], [x, y], atol=1e-9)
        return {"q": q, "held": held, "achieved": ach, "desired": des}

    for yaw in (0.0, np.pi / 2, 0.7):
        along = np.array([np.cos(yaw), np.sin(yaw)])
        across = np.array([-np.sin(yaw), np.cos(yaw)])
        inside, outside = 0.25 + d * along, 0.25 + d * across
        assert view.over_placed(parts_with_cup(*inside, yaw))
        assert not view.over_placed(parts_with_cup(*outside, yaw))
        assert not view.over_placed(parts_with_cup(*inside, yaw, placed=False))
        assert not view.over_placed(parts_with_cup(*inside, yaw, held=1))


def test_free_target_selection_moves_the_occupier_first(tmp_path: Path, capsys) -> None:
    """select="free_target": a block whose target another block occupies waits for it; the
    default rule takes the furthest block regardless.  Held and all-done cases as before."""
    from agents.per_block import BlockView

    env = gym.make(ENV_ID, granularity="end")

    def enc(x, y, th):
        return [x, y, np.cos(th), np.sin(th)]

    # block 0 is furthest, but its target is where block 1 lies; block 2 has a free target
    parts = {"held": -1,
             "achieved": np.array([enc(0.10, 0.10, 0.0), enc(0.40, 0.40, 0.0),
                                   enc(0.10, 0.40, 0.0)]),
             "desired": np.array([enc(0.40, 0.40, 0.0), enc(0.25, 0.10, 0.0),
                                  enc(0.10, 0.30, 0.0)])}
    furthest, free = BlockView(env), BlockView(env, select="free_target")
    assert select_block(furthest, parts) == 0
    assert select_block(free, parts) == 1  # the occupier, the furthest of the free ones
    parts["achieved"][1] = enc(0.40, 0.35, 0.0)  # block 1 still overlaps block 0's target
    assert select_block(free, parts) == 1
    # rotations count: block 0's target (0.1 x 0.08 m) turned a quarter turn reaches
    # 5 cm along y; block 1 (0.08 x 0.05 m) beside it, turned or not
    parts["desired"][0] = enc(0.40, 0.40, np.pi / 2)
    parts["achieved"][1] = enc(0.40, 0.31, 0.0)  # 2.5 cm half width: 0.335 < 0.35, free
    assert select_block(free, parts) == 0
    parts["achieved"][1] = enc(0.40, 0.31, np.pi / 2)  # 4 cm half length: 0.35 reached
    assert select_block(free, parts) == 0  # touching, not overlapping
    parts["achieved"][1] = enc(0.40, 0.32, np.pi / 2)  # 0.36 > 0.35: overlaps
    assert select_block(free, parts) == 1
    parts["desired"][0] = enc(0.40, 0.40, 0.0)
    parts["achieved"][1] = enc(0.25, 0.10, 0.0)  # block 1 placed: block 0's target is free
    assert select_block(free, parts) == 0 and select_block(furthest, parts) == 0
    parts["held"] = 2
    assert select_block(free, parts) == 2
    parts["held"] = -1
    parts["achieved"] = parts["desired"].copy()  # all done: the furthest overall (all 0)
    assert select_block(free, parts) == 0
    with pytest.raises(ValueError, match="free_target"):
        BlockView(env, select="nearest")
    argv = ["--env", ENV_ID, "--algo", "sac", "--timesteps", "10", "--out", str(tmp_path / "x"),
            "--no-progress", "--hyperparams", "vec_env_wrapper.select=nearest"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "PerBlockView: select must be one of furthest, free_target" in err[0]


def test_scripted_order_reaches_the_prefill_and_the_prefixes(tmp_path: Path, capsys) -> None:
    """scripted_order: the recipes of the demonstrations and of the prefixes are solved with it
    (default "dependency"); an unknown order is an error naming the choices."""
    from stable_baselines3 import SAC, HerReplayBuffer

    from agents.per_block import prefill_with_scripted

    env = gym.make(ENV_ID, granularity="end", imitator_start="random")
    asked: list[str] = []
    solve_recipe = env.unwrapped.solve_recipe
    env.unwrapped.solve_recipe = lambda **kw: (asked.append(kw["order"]), solve_recipe(**kw))[1]
    vec = PerBlockVecEnv(env, scripted_order="search", prefix_starts=1.0, prefix_max=5)
    vec.seed(5)
    model = SAC("MultiInputPolicy", vec, buffer_size=3000, learning_starts=10, batch_size=8,
                policy_kwargs={"net_arch": [8]}, replay_buffer_class=HerReplayBuffer, seed=0)
    prefill_with_scripted(model, vec, episodes=1)
    vec.reset()  # a prefix start
    assert vec.prefix_episodes >= 1 and len(asked) >= 2 and set(asked) == {"search"}
    assert PerBlockVecEnv(gym.make(ENV_ID)).scripted_order == "dependency"
    with pytest.raises(ValueError, match="dependency, objects, search"):
        PerBlockVecEnv(gym.make(ENV_ID), scripted_order="best")
    argv = ["--env", ENV_ID, "--algo", "sac", "--timesteps", "10", "--out", str(tmp_path / "x"),
            "--no-progress", "--hyperparams", "vec_env_wrapper.scripted_order=best"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "PerBlockView: scripted_order must be one of" in err[0], err


def test_auto_place_lowers_and_releases_a_block_held_within_tolerance(tmp_path: Path,
                                                                      capsys) -> None:
    """The place primitive: while the selected block is held within both tolerances it
    replaces the action by straight down with the suction on, and suction off once the cup
    is at most h above a resting block's top, in the training view and in PerBlockPolicy
    alike; driven by the scripted controller otherwise, the run still completes."""
    from agents.per_block import BlockView

    env = gym.make(ENV_ID, granularity="end")
    vec = PerBlockVecEnv(env, reach=0.5, grip_offset=0.05, auto_place=0.005, no_regrip=True)
    vec.seed(0)
    vec.reset()
    view, u = BlockView(env), env.unwrapped
    ctrl = _scripted(env)

    class Hold:  # a model that always asks for suction on and no motion
        def predict(self, obs, deterministic=True):
            return np.array([0.3, -0.3, 0.5, 0.2, 1.0], np.float32), None

    policy = PerBlockPolicy(Hold(), env, auto_place=0.005, no_regrip=True)
    placing, released = 0, set()
    for _ in range(1200):
        parts = view.parts(u.observe())
        block = select_block(view, parts)
        p, a = view.block_errors(parts["achieved"], parts["desired"], block)
        active = (parts["held"] == block and p <= view.position_tolerance
                  and a <= view.angle_tolerance)
        expected = None
        if active:
            low = view.cup_lift(parts) <= 0.005
            expected = np.array([0, 0, -1, 0, -1.0 if low else 1.0], np.float32)
            np.testing.assert_array_equal(policy.predict(u.observe())[0], expected)
            placing += 1
            if low:
                released.add(block)
        else:
            assert view.place_action(parts, block, 0.005, np.zeros(5, np.float32)) is None
        action = ctrl.act(u.embodiment)
        if action is None:
            action = np.zeros(5, np.float32)
        vec.step_async(np.asarray(action, np.float32)[None])
        if expected is not None:
            np.testing.assert_array_equal(vec._action, expected)
        _, _, done, infos = vec.step_wait()
        if done[0] and infos[0]["env_is_success"]:
            break
    assert infos[0]["env_is_success"] and placing > 0 and released == {0, 1, 2}  # every block
    assert view.place_action(parts, 0, 0.0, np.zeros(5, np.float32)) is None  # 0: off
    with pytest.raises(ValueError, match="auto_place"):
        PerBlockVecEnv(env, auto_place=0.5)
    argv = ["--env", ENV_ID, "--algo", "sac", "--timesteps", "10", "--out", str(tmp_path / "x"),
            "--no-progress", "--hyperparams", "vec_env_wrapper.auto_place=0.5"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "PerBlockView: auto_place must be a height" in err[0], err


@pytest.mark.parametrize("truncates", [False, True])
def test_fault_penalty_charges_a_block_pushed_off_the_table(truncates: bool) -> None:
    """fault_penalty: the step whose environment episode ends with a block off the table costs
    the penalty more than the same step without it, compute_reward charges it again from the
    stored info (HER), and ordinary steps are not charged."""
    rewards = {}
    for penalty in (0.0, 5.0):
        env = gym.make(ENV_ID, granularity="end")
        vec = PerBlockVecEnv(env, reach=0.5, disturb=1.0, grip_offset=0.05,
                             success_truncates=truncates, fault_penalty=penalty)
        vec.seed(0)
        obs = vec.reset()
        _, r0, done0, infos0 = vec.step(np.zeros((1, 5), np.float32))
        assert not done0[0] and infos0[0]["fault"] is False
        emb = env.unwrapped.embodiment
        adr = int(emb.model.joint("block_red").qposadr[0])
        emb.data.qpos[adr] = -0.2  # red off the table's left edge
        _, r, done, infos = vec.step(np.zeros((1, 5), np.float32))
        assert done[0] and infos[0]["fault"] is True
        assert infos[0]["TimeLimit.truncated"] is truncates
        term = infos[0]["terminal_observation"]
        again = vec.compute_reward(term["achieved_goal"][None], term["desired_goal"][None],
                                   [infos[0]])
        assert again[0] == pytest.approx(float(r[0]), abs=1e-5)
        ordinary = vec.compute_reward(obs["achieved_goal"], obs["desired_goal"], [infos0[0]])
        assert ordinary[0] > float(r[0]) + penalty - 1.0
        rewards[penalty] = float(r[0])
    assert rewards[5.0] == pytest.approx(rewards[0.0] - 5.0, abs=1e-5)
    with pytest.raises(ValueError, match="fault_penalty"):
        PerBlockVecEnv(gym.make(ENV_ID), fault_penalty=-1.0)


@pytest.mark.parametrize("value, message", [
    ("-2", "PerBlockView: fault_penalty must be in [0, 100]"),
    ("1", "vec_env_wrapper.fault_penalty sets an option of the entry's vec_env_wrapper")])
def test_fault_penalty_bad_values_fail_in_one_line(tmp_path: Path, capsys, value: str,
                                                   message: str) -> None:
    """agents.train checks the view's fault_penalty before it builds anything."""
    view = [] if value == "-2" else ["vec_env_wrapper=null"]
    argv = ["--env", ENV_ID, "--algo", "sac", "--timesteps", "10", "--out", str(tmp_path / "x"),
            "--no-progress", "--hyperparams", *view, f"vec_env_wrapper.fault_penalty={value}"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "x").exists()


def test_auto_grip_lowers_the_cup_onto_the_block_beneath_it(tmp_path: Path, capsys) -> None:
    """The grip primitive: a model that only brings the cup over the selected block, high up
    and with the suction off, grips it once auto_grip is on (never without); the primitive's
    action is "straight down to 1 mm above the face, suction on", the same in the training
    view and in PerBlockPolicy, and it leaves a placed block alone."""
    from agents.per_block import BlockView

    class Hover:  # over the block (from the single-block view's cup-to-block dx, dy), high
        def predict(self, obs, deterministic=True):
            o = obs["observation"]
            return np.array([np.clip(5 * o[16], -1, 1), np.clip(5 * o[17], -1, 1), 1.0, 0.0,
                             -1.0], np.float32), None

    gripped = {}
    for flag in (False, True):
        env = gym.make(ENV_ID, granularity="end")
        vec = PerBlockVecEnv(env, auto_grip=flag)
        vec.seed(3)
        vec.reset()
        u = env.unwrapped
        view = BlockView(env)
        policy = PerBlockPolicy(Hover(), env, auto_grip=flag)
        gripped[flag], active = -1, 0
        for _ in range(150):
            obs = u.observe()
            parts = view.parts(obs)
            block = select_block(view, parts)
            if parts["held"] >= 0:
                gripped[flag] = parts["held"]
                break
            action = policy.predict(obs)[0]
            asked = Hover().predict(view.observe(parts, block))[0]
            primitive = view.grip_action(parts, block, asked)
            if flag and primitive is not None:
                active += 1
                lift = view.cup_lift(parts)
                expected = np.array([0, 0, np.clip((0.001 - lift) / 0.01, -1, 1), 0, 1],
                                    np.float32)
                np.testing.assert_allclose(action, expected, atol=1e-6)
            vec.step_async(asked[None])
            np.testing.assert_array_equal(vec._action, action)
            vec.step_wait()
        if flag:
            assert active > 0
    assert gripped[False] == -1 and gripped[True] >= 0
    # not over a placed block: with its target where it lies, the block is done
    parts = view.parts(u.observe())
    placed = dict(parts, held=-1, desired=parts["achieved"].copy())
    assert view.grip_action(placed, 0, np.zeros(5, np.float32)) is None
    argv = ["--env", ENV_ID, "--algo", "sac", "--timesteps", "10", "--out", str(tmp_path / "x"),
            "--no-progress", "--hyperparams", "vec_env_wrapper.auto_grip=0.5"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "PerBlockView: auto_grip must be true or false" in err[0], err


def test_the_entrys_per_block_options_lapse_with_the_view(tmp_path: Path, capsys) -> None:
    """The YAML entry sets the hybrid's per-block options; vec_env_wrapper=null on the command
    line turns the view off and those options with it, and the entry's scripted prefill (no
    error), while an option of the view given on the command line without it is an error."""
    entry = train_config.resolve_hyperparams("sac", ENV_ID, {})
    view = entry["vec_env_wrapper"][0]["agents.zoo.PerBlockView"]
    assert view["auto_grip"] is True and view["prefix_starts"] > 0
    out = tmp_path / "plain"
    argv = ["--env", ENV_ID, "--algo", "sac", "--timesteps", "20", "--out", str(out),
            "--eval-freq", "20", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--env-kwargs", '{"max_episode_steps": 10}', "--no-progress", "--hyperparams",
            "vec_env_wrapper=null", "learning_starts=10", "batch_size=8",
            "buffer_size=500", "policy_kwargs={net_arch: [8]}"]
    assert train.main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["per_block"] is False and config["per_block_kwargs"] is None
    assert config["scripted_episodes"] == 0
    capsys.readouterr()
    assert train.main([*argv, "vec_env_wrapper.auto_grip=true"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "vec_env_wrapper.auto_grip sets an option" in err[0], err


def test_the_primitives_are_the_command_layers_steps() -> None:
    """The grip and place primitives are the command layer's grip and place steps (one
    definition), at the pick-and-place's own grasp clearance."""
    from agents.per_block import BlockView
    from alice_gym.bodies.manipulator import embodiment as manipulator
    from alice_gym.bodies.manipulator.commands import GRASP_CLEARANCE, ManipulatorCommandLayer

    assert GRASP_CLEARANCE == manipulator._GRASP_CLEARANCE
    env = gym.make(ENV_ID, granularity="end")
    obs, _ = env.reset(seed=0)
    view = BlockView(env)
    parts = view.parts(obs)
    assert view.block_top == env.unwrapped.embodiment.block_height
    for lift in (0.2, 0.004, 0.0005):
        grip = ManipulatorCommandLayer.grip_step(lift)
        assert grip[4] == 1.0 and np.all(grip[[0, 1, 3]] == 0.0)
        assert grip[2] == pytest.approx(max(-1.0, (0.001 - lift) / 0.01))
        place = ManipulatorCommandLayer.place_step(lift, 0.005)
        assert place[2] == -1.0 and place[4] == (1.0 if lift > 0.005 else -1.0)
    held = dict(parts, held=0, desired=parts["achieved"].copy())  # block 0 held on its target
    np.testing.assert_array_equal(
        view.place_action(held, 0, 0.005, np.zeros(5, np.float32)),
        ManipulatorCommandLayer.place_step(view.cup_lift(held), 0.005))


def test_options_are_checked_and_removed_ones_refused() -> None:
    """PerBlockOptions names the bad option; the removed options load at their "off" values
    (an old run's config.json) and are refused otherwise, in the view and in the policy."""
    assert PerBlockOptions().as_dict()["max_steps"] == 150
    for bad, word in (({"scale": 0}, "scale must be a number > 0"),
                      ({"fine": 1}, "fine must be true or false"),
                      ({"select": "nearest"}, "furthest, free_target"),
                      ({"max_steps": 0}, "max_steps must be at least 1")):
        with pytest.raises(ValueError, match=word):
            PerBlockOptions(**bad)
    old = {"suction": "threshold", "auto_release": 0.0, "lift": 0.0, "release_goal": 0.0,
           "hold_cost": 0.0, "reach": 0.7}
    assert PerBlockOptions.from_mapping(old).reach == 0.7
    env = gym.make(ENV_ID)
    assert PerBlockPolicy.from_kwargs(None, env, old).rules.auto_place == 0.0
    for key, value in (("suction", "bernoulli"), ("auto_release", 0.03), ("lift", 0.2),
                       ("release_goal", 0.05), ("hold_cost", 1.0)):
        with pytest.raises(ValueError, match=f"{key} was removed"):
            PerBlockOptions.from_mapping({key: value})
        with pytest.raises(ValueError, match=f"{key} was removed"):
            PerBlockPolicy.from_kwargs(None, env, {key: value})
    with pytest.raises(ValueError, match="unknown per-block option"):
        PerBlockOptions.from_mapping({"bogus": 1})
    with pytest.raises(TypeError):
        PerBlockVecEnv(env, PerBlockOptions(), reach=1.0)
