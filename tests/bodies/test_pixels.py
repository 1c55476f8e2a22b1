"""Pixel observations (``obs_mode``, ``pixel_size``) on both environments."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import alice_gym  # noqa: F401  (registers the ids)
from alice_gym.bodies import ENV_IDS
from alice_gym.bodies import render as pixels_module
from alice_gym.bodies.render import OBS_MODES, check_pixel_size
from alice_gym.core.errors import ConfigurationError

IDS = sorted(ENV_IDS)
PIXEL_MODES = ("pixels", "state+pixels")
# A start away from the arm's home corner: x, y, theta per object (report order).
START = np.array([[0.40, 0.40, 0.3], [0.40, 0.10, 0.0], [0.25, 0.25, 1.0]])


def _make(env_id: str, **kw):
    return gym.make(env_id, **kw).unwrapped


def _image(obs: dict, mode: str) -> np.ndarray:
    return obs["observation"] if mode == "pixels" else obs["pixels"]


def _run(env, seed: int, steps: int) -> list[dict]:
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        out.append(obs)
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_state_mode_is_the_default_and_never_renders(env_id, monkeypatch):
    def no_render(*args, **kwargs):
        raise AssertionError("state mode must not render")

    env = _make(env_id)
    monkeypatch.setattr(type(env), "renderer_class", no_render)
    monkeypatch.setattr(env.embodiment, "render", no_render)
    assert env.obs_mode == "state" and env._pixels is None
    assert set(env.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    obs = _run(env, 0, 5)[-1]
    assert obs["observation"].dtype == np.float32 and obs["observation"].ndim == 1
    env.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", PIXEL_MODES)
def test_spaces_and_observations(env_id, mode):
    env = _make(env_id, obs_mode=mode, pixel_size=(40, 64))
    state = _make(env_id)
    space = env.observation_space
    image_key = "observation" if mode == "pixels" else "pixels"
    keys = {"observation", "achieved_goal", "desired_goal"} | ({"pixels"} if mode != "pixels"
                                                               else set())
    assert set(space.spaces) == keys
    box = space[image_key]
    assert box.shape == (40, 64, 3) and box.dtype == np.uint8
    assert (box.low == 0).all() and (box.high == 255).all()
    for key in ("achieved_goal", "desired_goal"):  # goals stay state vectors (HER)
        assert space[key] == state.observation_space[key]
    if mode == "state+pixels":
        assert space["observation"] == state.observation_space["observation"]
    obs, _ = env.reset(seed=3)
    s_obs, _ = state.reset(seed=3)
    assert space.contains(obs)
    assert obs[image_key].shape == (40, 64, 3) and obs[image_key].dtype == np.uint8
    for key in ("achieved_goal", "desired_goal") + (("observation",) if mode != "pixels" else ()):
        np.testing.assert_array_equal(obs[key], s_obs[key])
    env.close()
    state.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", PIXEL_MODES)
def test_gymnasium_check_env(env_id, mode):
    env = _make(env_id, obs_mode=mode)
    gym_check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", PIXEL_MODES)
def test_sb3_check_env(env_id, mode, sb3_check):
    env = _make(env_id, obs_mode=mode)
    sb3_check(env)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_images(env_id):
    mode = "pixels"
    a = _make(env_id, obs_mode=mode, imitator_start="random")
    b = _make(env_id, obs_mode=mode, imitator_start="random")
    run_a, run_b = _run(a, 7, 15), _run(b, 7, 15)
    assert len(run_a) == len(run_b)
    for oa, ob in zip(run_a, run_b):
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key])
    other = _make(env_id, obs_mode=mode, imitator_start="random")
    first_other = _run(other, 8, 0)[0]
    assert not np.array_equal(first_other["observation"], run_a[0]["observation"])
    for env in (a, b, other):
        env.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", PIXEL_MODES)
def test_set_state_then_observe_gives_the_same_observation(env_id, mode):
    env = _make(env_id, obs_mode=mode)
    env.reset(seed=0)
    env.action_space.seed(0)
    push = np.ones(env.action_space.shape, np.float32)  # move every robot / the arm
    for _ in range(5):
        env.step(push)
    snapshot = env.get_state()
    before = env.observe()
    for _ in range(10):
        env.step(push)
    moved = env.observe()
    assert not np.array_equal(_image(moved, mode), _image(before, mode))  # the test can fail
    env.set_state(snapshot)
    after = env.observe()
    assert set(after) == set(before)
    for key in before:
        np.testing.assert_array_equal(after[key], before[key])
    env.close()


def test_robot_images_show_each_robot_in_its_colour():
    from alice_gym.bodies.robots.embodiment import ROBOT_COLOURS

    env = _make("Jabberwocky-Robots-v0", obs_mode="pixels", imitator_start=START)
    obs, _ = env.reset(seed=0)
    img = obs["observation"]
    renderer = env._pixels.renderer
    for name, (x, y, theta) in zip(env.objects, START):
        back = (x - 0.01 * np.cos(theta), y - 0.01 * np.sin(theta))  # behind the heading stripe
        row, col = (int(round(v)) for v in renderer.pixel_of(*back))
        assert tuple(img[row, col]) == ROBOT_COLOURS[name], name
        row, col = (int(round(v)) for v in renderer.pixel_of(x + 0.06, y))  # 6 cm away: table
        assert tuple(img[row, col]) == pixels_module._TABLE
    corner = renderer.pixel_of(-0.015, -0.015)  # outside the table
    assert tuple(img[int(round(corner[0])), int(round(corner[1]))]) == pixels_module._SURROUND
    env.close()


def test_manipulator_images_show_the_blocks_from_above():
    env = _make("Jabberwocky-Manipulator-v0", obs_mode="pixels", imitator_start=START)
    obs, _ = env.reset(seed=0)
    img = obs["observation"].astype(int)
    renderer = env._pixels.renderer
    channel = {"red": 0, "green": 1, "blue": 2}
    for name, (x, y, theta) in zip(env.objects, START):
        back = (x - 0.012 * np.cos(theta), y - 0.012 * np.sin(theta))  # off the top-face arrow
        row, col = (int(round(v)) for v in renderer.pixel_of(*back))
        rgb = img[row, col]
        c = channel[name]
        assert rgb[c] - max(np.delete(rgb, c)) > 40, (name, rgb)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_close_frees_the_renderer_and_a_later_observation_makes_a_new_one(env_id):
    env = _make(env_id, obs_mode="state+pixels")
    assert env._pixels.renderer is None  # nothing rendered before the first observation
    obs, _ = env.reset(seed=0)
    assert env._pixels.renderer is not None
    env.close()
    assert env._pixels.renderer is None
    np.testing.assert_array_equal(env.observe()["pixels"], obs["pixels"])
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_pickle_round_trip_keeps_the_mode(env_id):
    env = _make(env_id, obs_mode="state+pixels", pixel_size=48)
    env.reset(seed=1)
    env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    assert clone.obs_mode == "state+pixels" and clone.pixel_size == (48, 48)
    a, b = env.observe(), clone.observe()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    env.close()
    clone.close()


@pytest.mark.parametrize("env_id", IDS)
def test_non_finite_action_still_gives_an_image(env_id):
    env = _make(env_id, obs_mode="pixels")
    env.reset(seed=0)
    action = np.full(env.action_space.shape, np.nan, np.float32)
    obs, _, terminated, truncated, info = env.step(action)
    assert truncated and info["invalid_action"]
    assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_command_level_renders_once_per_command(env_id, monkeypatch):
    env = _make(env_id, obs_mode="pixels", control="commands")
    env.reset(seed=0)
    frames = []
    original = env._pixels.frame
    monkeypatch.setattr(env._pixels, "frame", lambda poses: frames.append(1) or original(poses))
    obs, _, _, _, info = env.step(np.full(env.action_space.shape, 0.3, np.float32))
    assert info["sim_steps"] > 1 and len(frames) == 1  # one image per env step, not per sim step
    assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sync_vector_env_stacks_images(env_id):
    venv = gym.vector.SyncVectorEnv(
        [lambda: gym.make(env_id, obs_mode="state+pixels", pixel_size=(32, 48))] * 2)
    obs, _ = venv.reset(seed=0)
    assert obs["pixels"].shape == (2, 32, 48, 3) and obs["pixels"].dtype == np.uint8
    obs, *_ = venv.step(venv.action_space.sample())
    assert obs["pixels"].shape == (2, 32, 48, 3)
    venv.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"obs_mode": "rgb"}, "obs_mode"),
        ({"obs_mode": None}, "obs_mode"),
        ({"obs_mode": "pixels", "pixel_size": (8, 96)}, "pixel_size"),
        ({"obs_mode": "pixels", "pixel_size": (96, 2000)}, "pixel_size"),
        ({"obs_mode": "pixels", "pixel_size": (96,)}, "pixel_size"),
        ({"obs_mode": "pixels", "pixel_size": "96"}, "pixel_size"),
        ({"obs_mode": "pixels", "pixel_size": (96.0, 96)}, "pixel_size"),
        ({"obs_mode": "pixels", "pixel_size": True}, "pixel_size"),
        ({"pixel_size": 0}, "pixel_size"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, match):
    for env_id in IDS:
        with pytest.raises(ConfigurationError, match=match) as info:
            gym.make(env_id, **kwargs)
        assert info.value.argument == match
        if match == "obs_mode":
            assert all(m in str(info.value) for m in OBS_MODES)


def test_pixel_size_forms():
    assert check_pixel_size(64) == (64, 64)
    assert check_pixel_size((32, 80)) == (32, 80)
    assert check_pixel_size([np.int64(16), 1024]) == (16, 1024)


@pytest.fixture
def one_torch_thread():
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny networks: extra threads only contend on a busy machine
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize("env_id", IDS)
def test_sac_her_multi_input_learns_in_state_plus_pixels(env_id, one_torch_thread):
    sb3 = pytest.importorskip("stable_baselines3")
    env = gym.make(env_id, obs_mode="state+pixels", pixel_size=(48, 48), max_episode_steps=20)
    model = sb3.SAC("MultiInputPolicy", env, buffer_size=200, learning_starts=20, batch_size=8,
                    replay_buffer_class=sb3.HerReplayBuffer,
                    replay_buffer_kwargs={"n_sampled_goal": 2,
                                          "goal_selection_strategy": "future"},
                    policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    model.learn(50)
    assert model.num_timesteps == 50
    buffer = model.replay_buffer
    assert buffer.size() == 50
    # the images reach the buffer (channel-first after SB3's VecTransposeImage)
    assert buffer.observations["pixels"].shape[-3:] == (3, 48, 48)
    assert buffer.observations["pixels"][:50].any()
    obs = model.env.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1, *env.action_space.shape)
    env.close()
