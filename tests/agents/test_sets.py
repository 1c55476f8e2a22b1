"""Count-free set policies and the task mixture (agents/sets.py, set_views.py, mixture.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import alice_gym  # noqa: F401
from agents.mixture import (
    MixtureVecEnv,
    SuiteOptions,
    Task,
    TaskMixture,
    TaskSwitcher,
    parse_count_range,
    task_env_kwargs,
)
from agents.set_views import (
    SetBlockCommandPolicy,
    SetBlockCommandVecEnv,
    SetRobotPolicy,
    SetRobotVecEnv,
    block_goal_errors,
)
from agents.sets import (
    MAX_OBJECTS,
    MaskedHerReplayBuffer,
    SetExtractor,
    others_features,
    set_spaces,
)
from alice_gym.core.errors import ConfigurationError

torch = pytest.importorskip("torch")


def _robot_view(env):
    view = SetRobotVecEnv(env, 6.67)
    view.autoreset = False
    return view


def _mixture(seed: int = 0, slots: int = 8) -> MixtureVecEnv:
    mix = TaskMixture.parse("move-one,swap,sort", "2-4", "Demo,TestDynamics")
    return MixtureVecEnv("Jabberwocky-Robots-v0", {"control": "commands", "granularity": "fine"},
                         mix, _robot_view, slots=slots, seed=seed)


# ------------------------------------------------------------------ set observations
@given(st.integers(1, MAX_OBJECTS), st.integers(0, 2**31 - 1))
@settings(max_examples=30, deadline=None)
def test_others_features_hold_every_other_object_once(n: int, seed: int) -> None:
    xy = np.random.default_rng(seed).uniform(-1.5, 1.5, (n, 2))
    others, mask = others_features(xy)
    assert others.shape == (n, MAX_OBJECTS - 1, 4) and mask.shape == (n, MAX_OBJECTS - 1)
    for i in range(n):
        assert mask[i].sum() == n - 1
        rows = others[i, : n - 1]
        np.testing.assert_allclose(rows[:, :2], np.delete(xy, i, axis=0), atol=1e-6)
        np.testing.assert_allclose(rows[:, 2:], np.delete(xy, i, axis=0) - xy[i], atol=1e-6)
        assert not others[i, n - 1:].any()


def test_others_features_refuse_more_than_the_padding() -> None:
    with pytest.raises(ValueError, match=f"at most {MAX_OBJECTS}"):
        others_features(np.zeros((MAX_OBJECTS + 1, 2)))


def _extractor() -> tuple[SetExtractor, object]:
    space, _ = set_spaces(7, 2, 2)
    torch.manual_seed(0)
    return SetExtractor(space, embed=16, features_dim=32), space


def _batch(xy: np.ndarray, i: int) -> dict:
    others, mask = others_features(xy)
    return {"observation": torch.ones(1, 7), "others": torch.as_tensor(others[i:i + 1]),
            "others_mask": torch.as_tensor(mask[i:i + 1]),
            "achieved_goal": torch.zeros(1, 2), "desired_goal": torch.zeros(1, 2)}


def test_extractor_is_order_free_and_takes_any_count() -> None:
    ext, _ = _extractor()
    xy = np.random.default_rng(3).uniform(-1, 1, (6, 2))
    order = [0, 4, 2, 5, 1, 3]  # object 0 stays first, the others reordered
    with torch.no_grad():
        a = ext(_batch(xy, 0))
        b = ext(_batch(xy[order], 0))
        torch.testing.assert_close(a, b)
        for n in (1, 2, 5, MAX_OBJECTS):  # the same parameters for every count
            assert ext(_batch(np.random.default_rng(n).uniform(-1, 1, (n, 2)), 0)).shape == (1, 32)


def test_extractor_rows_follow_the_objects() -> None:
    """Equivariance: permuting a scene's objects permutes their features (row i is object i)."""
    ext, _ = _extractor()
    xy = np.random.default_rng(8).uniform(-1, 1, (5, 2))
    perm = [3, 0, 4, 1, 2]
    with torch.no_grad():
        rows = torch.cat([ext(_batch(xy, i)) for i in range(5)])
        permuted = torch.cat([ext(_batch(xy[perm], i)) for i in range(5)])
    torch.testing.assert_close(permuted, rows[perm])


def test_extractor_ignores_the_padding() -> None:
    ext, _ = _extractor()
    xy = np.random.default_rng(4).uniform(-1, 1, (3, 2))
    batch = _batch(xy, 1)
    noisy = dict(batch, others=batch["others"].clone())
    noisy["others"][0, 2:] = 7.0  # padding rows, mask 0
    with torch.no_grad():
        torch.testing.assert_close(ext(batch), ext(noisy))


def test_extractor_names_missing_keys() -> None:
    space, _ = set_spaces(7, 2, 2)
    partial = gym.spaces.Dict({k: v for k, v in space.spaces.items() if k != "others_mask"})
    with pytest.raises(ValueError, match="missing others_mask"):
        SetExtractor(partial)


def test_block_goal_flags_switch_aspects_off() -> None:
    a = np.array([0.0, 0.0, 1.0, 0.0, 1, 1, 0])
    d = np.array([0.3, 0.4, 0.0, 1.0, 1, 1, 0])
    pos, ang = block_goal_errors(a, d)
    assert pos == pytest.approx(0.5) and ang == pytest.approx(np.pi / 2)
    pos, ang = block_goal_errors(a, np.r_[d[:4], 1, 0, 0])
    assert ang == 0.0 and pos == pytest.approx(0.5)
    _, ang = block_goal_errors(np.r_[1.0, 0, -1, 0, 1, 1, 1], np.r_[1.0, 0, 1, 0, 1, 1, 1])
    assert ang == pytest.approx(0.0, abs=1e-9)  # a half turn, symmetric


# ------------------------------------------------------------------ the mixture
def test_mixture_parsing_and_errors() -> None:
    mix = TaskMixture.parse("swap,sort", "2-6", "Demo,TestFootprint")
    assert mix.counts == {"swap": (3, 4, 5, 6), "sort": (2, 3, 4)}
    assert parse_count_range("4") == (4, 4)
    assert set(TaskMixture.parse("all").scenarios) >= {"line-up", "report-run1"}
    assert "debug" not in TaskMixture.parse("all").scenarios
    for bad, arg in [(("nope",), "--scenarios"), (("swap", "1-2"), "--n-objects"),
                     (("swap", None, "TestCount"), "--variants")]:
        with pytest.raises(ConfigurationError, match=arg):
            TaskMixture.parse(*bad)
    with pytest.raises(ConfigurationError, match="LOW-HIGH"):
        parse_count_range("2-x")
    with pytest.raises(ValueError, match="slots"):
        SuiteOptions(scenarios="swap", n_objects="2-6", slots=3)


def test_mixture_draws_are_seeded() -> None:
    mix = TaskMixture.parse("move-one,swap,line-up", "2-6", "Demo,TestJitter")
    a = [mix.draw(np.random.default_rng(5)) for _ in range(3)]
    b = [mix.draw(np.random.default_rng(5)) for _ in range(3)]
    assert a == b
    many = {mix.draw(np.random.default_rng(s)).family for s in range(40)}
    assert many == {"move-one", "swap", "line-up"}


def test_task_kwargs_random_start_unless_the_variant_decides() -> None:
    assert task_env_kwargs(Task("swap", 3, 4), {"control": "commands"})["imitator_start"] == "random"
    jitter = task_env_kwargs(Task("swap", 3, 4, "TestJitter"), {"imitator_start": "random"})
    assert "imitator_start" not in jitter and jitter["variant"] == "TestJitter"
    assert Task("swap", 3, 4).scenario == "swap:seed=3,n_objects=4"
    assert Task("report-run1", 2, 3).scenario == "report-run1:seed=2"


def test_mixture_slots_idle_and_deterministic() -> None:
    runs = []
    for _ in range(2):
        venv = _mixture(seed=11)
        obs = venv.reset()
        rng = np.random.default_rng(0)
        trace, idle_seen, ends = [], 0, 0
        for _ in range(110):
            used = [s for t in venv._scenes for s in t.slots]
            assert len(used) == len(set(used)) <= venv.num_envs
            obs, rew, done, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)))
            idle = [i.get("idle", False) for i in infos]
            idle_seen += sum(idle)
            ends += int(done.sum())
            assert not any(d and i for d, i in zip(done, idle))
            for slot in np.flatnonzero(idle):  # idle slots: nothing behind them
                assert rew[slot] == 0.0
            trace.append((obs["desired_goal"].copy(), rew.copy(), done.copy()))
        venv.close()
        runs.append(trace)
        assert ends > 0 and idle_seen > 0
    for (g1, r1, d1), (g2, r2, d2) in zip(*runs):
        np.testing.assert_array_equal(g1, g2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)


class _NoSortStarts(SetRobotVecEnv):
    """A view whose ``sort`` scenes find no feasible start (as a few line-up demonstrations
    with 5 blocks do)."""

    def reset(self):
        if self.env.unwrapped.scenario_name.startswith("sort"):
            raise ConfigurationError("no feasible start", argument="imitator_start")
        return super().reset()


def test_a_task_without_a_feasible_start_is_skipped() -> None:
    def view(env):
        made = _NoSortStarts(env, 6.67)
        made.autoreset = False
        return made

    mix = TaskMixture.parse("swap,sort", "3-4")
    venv = MixtureVecEnv("Jabberwocky-Robots-v0", {"control": "commands"}, mix, view, slots=8,
                         seed=4)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(60):
        venv.step(rng.uniform(-1, 1, (8, 2)))
        assert all(t.family == "swap" for t in venv.scenes)
    assert venv.skipped and all(s.startswith("sort") for s in venv.skipped)
    venv.close()


def test_masked_buffer_never_samples_idle_slots() -> None:
    venv = _mixture(seed=2, slots=8)
    buf = MaskedHerReplayBuffer(5000, venv.observation_space, venv.action_space, env=venv,
                                n_envs=venv.num_envs, n_sampled_goal=4,
                                goal_selection_strategy="future")
    obs = venv.reset()
    rng = np.random.default_rng(1)
    idle_at = np.zeros((buf.buffer_size, venv.num_envs), bool)
    for _ in range(160):
        act = rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32)
        nxt, rew, done, infos = venv.step(act)
        idle_at[buf.pos] = [i.get("idle", False) for i in infos]
        stored = {k: v.copy() for k, v in nxt.items()}
        for i, d in enumerate(done):
            if d:
                for k in stored:
                    stored[k][i] = infos[i]["terminal_observation"][k]
        buf.add(obs, stored, act, rew, done, infos)
        obs = nxt
    assert idle_at.any()
    assert not (buf.ep_length[idle_at] > 0).any()
    assert (buf.ep_length > 0).any()
    venv.close()


def test_task_switcher_cycles_families_on_held_out_seeds() -> None:
    mix = TaskMixture.parse("swap,sort", "2-6")
    env = TaskSwitcher("Jabberwocky-Robots-v0", {"control": "commands"}, mix)
    seen = []
    for s in (10000, 10001, 10002):
        env.reset(seed=s)
        seen.append((env.task.family, env.unwrapped.n_objects, env.task.seed))
    env.close()
    assert [f for f, _, _ in seen] == ["swap", "sort", "swap"]
    assert seen[0][1] == 3 and seen[1][1] == 4  # the families' own counts


# ------------------------------------------------------------------ policies on any count
class _Zero:
    """A stand-in model: acts 0 for every object (the shapes are what is tested)."""

    def predict(self, obs, deterministic=True):
        return np.zeros((len(obs["observation"]), 3 if obs["desired_goal"].shape[1] == 7 else 2),
                        np.float32), None


@pytest.mark.parametrize("n", [2, 5])
def test_set_policies_act_on_any_count(n: int) -> None:
    robots = gym.make("Jabberwocky-Robots-v0", scenario=f"move-one:seed=1,n_objects={n}",
                      control="commands", imitator_start="random")
    obs, _ = robots.reset(seed=0)
    action, _ = SetRobotPolicy(_Zero(), 1, 6.67).predict(obs)
    assert action.shape == robots.action_space.shape
    arm = gym.make("Jabberwocky-Manipulator-v0", scenario=f"move-one:seed=1,n_objects={n}",
                   control="commands", imitator_start="random")
    obs, _ = arm.reset(seed=0)
    command, _ = SetBlockCommandPolicy(_Zero(), arm.unwrapped).predict(obs)
    assert command.shape == arm.action_space.shape
    view = SetBlockCommandVecEnv(arm.unwrapped)
    split = view.reset()
    assert split["others_mask"].sum(axis=1).tolist() == [n - 1] * n
    assert split["desired_goal"].shape == (n, 7)
    robots.close()
    arm.close()


def test_the_zoo_suite_view_builds_the_mixture_from_the_zoo_env() -> None:
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.zoo import SuiteView

    zoo = DummyVecEnv([lambda: Monitor(gym.make("Jabberwocky-Robots-v0", control="commands"))])
    view = SuiteView(zoo, scenarios="swap,sort", n_objects="2-4", slots=8)
    obs = view.reset()
    assert view.num_envs == 8 and obs["others"].shape == (8, MAX_OBJECTS - 1, 4)
    assert {t.family for t in view.scenes} <= {"swap", "sort"}
    reward = view.env_method("compute_reward", obs["achieved_goal"], obs["desired_goal"], None)[0]
    assert reward.shape == (8,) and np.all(reward <= 0)
    view.close()
