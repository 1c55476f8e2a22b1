"""Minari datasets of imitations: written locally, read back, recoverable, replayable."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")

from alice_gym import scenarios  # noqa: E402
from alice_gym.cli.app import main as cli_main  # noqa: E402
from alice_gym.core.demonstration import parse_csv_text  # noqa: E402
from alice_gym.core.errors import ConfigurationError  # noqa: E402
from alice_gym.core.recipe import Recipe  # noqa: E402
from alice_gym.suite.datasets import (  # noqa: E402
    DATASET_FORMAT,
    create_dataset,
    load_dataset,
    parse_dataset_id,
)

DATASET_ID = "alice-gym-test/robots-run1-v0"


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small dataset: robots, report-run1, commands, one analytic and one random episode."""
    out = tmp_path_factory.mktemp("datasets")
    path = create_dataset(DATASET_ID, out, scenario="report-run1", platform="robots",
                          control="commands", episodes=1, generators=("analytic", "random"),
                          seed=11, attempts=1)
    assert path == out / DATASET_ID
    return out


@pytest.fixture
def minari_root(root: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def _episode_seed(dataset, i: int) -> int:
    return int(next(iter(dataset.storage.get_episode_metadata([i])))["seed"])


def test_minari_reads_it_back(minari_root: Path) -> None:
    dataset = minari.load_dataset(DATASET_ID)
    assert dataset.total_episodes == 2 and dataset.id == DATASET_ID
    assert DATASET_ID in minari.list_local_datasets()  # the namespace is listed too
    for i in range(2):
        ep = dataset[i]
        t = len(ep.actions)
        assert t >= 1 and ep.actions.shape == (t, 6) and ep.actions.dtype == np.float32
        assert set(ep.observations) == {"observation", "achieved_goal", "desired_goal"}
        assert all(v.shape[0] == t + 1 for v in ep.observations.values())
        assert ep.rewards.shape == ep.terminations.shape == ep.truncations.shape == (t,)
        assert ep.terminations[-1] or ep.truncations[-1]  # every episode ends
        assert not ep.terminations[:-1].any() and not ep.truncations[:-1].any()
        infos = ep.infos
        for key in ("subgoal", "n_subgoals", "is_success", "sim_steps", "score",
                    "metric_values", "position_errors", "angle_errors"):
            assert key in infos, key
        assert infos["subgoal"].shape == (t + 1,)
        assert set(infos["metric_values"]) == {"red", "green", "blue"}
        # the score only at the environment's episode end (NaN elsewhere), sim_steps 0 at reset
        assert np.isnan(infos["score"][:-1]).all()
        record = dataset.storage.metadata["alice_gym"]["episodes"][i]
        if record["gave_up"]:  # the collection cut the episode: the environment did not end it
            assert ep.truncations[-1] and np.isnan(infos["score"][-1])
        else:
            assert infos["score"][-1] == record["score"]
        assert infos["sim_steps"][0] == 0 and (infos["sim_steps"][1:] >= 0).all()
    analytic = dataset[0]
    assert analytic.terminations[-1] and analytic.infos["is_success"][-1]
    assert analytic.infos["score"][-1] == 1.0
    assert [_episode_seed(dataset, i) for i in range(2)] == [11, 11]  # the same start


def test_metadata_holds_the_demonstration_and_the_recipes(root: Path) -> None:
    dataset = load_dataset(DATASET_ID, root)
    meta = dataset.storage.metadata["alice_gym"]
    assert meta["format"] == DATASET_FORMAT and meta["version"] == 1
    assert meta["scenario"] == "report-run1" and meta["platform"] == "robots"
    assert meta["control"] == "commands" and meta["generators"] == ["analytic", "random"]
    demo = parse_csv_text(meta["demonstration_csv"])
    assert demo == scenarios.load("report-run1").demonstration
    episodes = meta["episodes"]
    assert [e["generator"] for e in episodes] == ["analytic", "random"]
    assert episodes[0]["start"] == episodes[1]["start"]
    recipe = Recipe.from_dict(episodes[0]["recipe"])
    assert np.allclose(recipe.start, episodes[0]["start"])
    assert episodes[0]["success"] and episodes[0]["score"] == 1.0
    assert 0.0 <= episodes[1]["score"] <= 1.0
    assert isinstance(meta["dropped_info_keys"], list)


def test_recover_environment_and_replay_reproduce_the_observations(minari_root: Path) -> None:
    dataset = minari.load_dataset(DATASET_ID)
    env = dataset.recover_environment()
    assert env.spec.kwargs["scenario"] == "report-run1"
    assert env.spec.kwargs["imitator_start"] == "random"
    for i in range(dataset.total_episodes):
        ep = dataset[i]
        obs, _ = env.reset(seed=_episode_seed(dataset, i))
        for key in obs:
            np.testing.assert_array_equal(obs[key], ep.observations[key][0])
        for t, action in enumerate(ep.actions):
            obs, reward, terminated, truncated, info = env.step(action)
            for key in obs:
                np.testing.assert_array_equal(obs[key], ep.observations[key][t + 1])
            assert reward == ep.rewards[t] and terminated == ep.terminations[t]
            assert info["subgoal"] == ep.infos["subgoal"][t + 1]
    env.close()


def test_dataset_ids_are_validated() -> None:
    assert parse_dataset_id("alice-gym/robots-run1-v0") == ("alice-gym", "robots-run1", 0)
    assert parse_dataset_id("a_b/c/d-v12") == ("a_b/c", "d", 12)
    for bad in ("robots-v0", "ns/robots", "ns/robots-v01", "ns/robots-vx", "a/x-v0", "/x-v0",
                "ns//x-v0", "ns/x y-v0", "ns/ä-v0", "ns/-v0", "", 3):
        with pytest.raises(ConfigurationError, match="NAMESPACE/NAME-vN") as info:
            parse_dataset_id(bad)  # type: ignore[arg-type]
        assert info.value.argument == "dataset_id"


def test_bad_input_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "root"
    for kwargs, argument in [
        ({"dataset_id": "bad"}, "dataset_id"), ({"episodes": 0}, "episodes"),
        ({"generators": ("nope",)}, "generator"), ({"generators": ()}, "generators"),
        ({"platform": "boat"}, "platform"), ({"scenario": "nope"}, "scenario"),
        ({"attempts": 0}, "attempts"), ({"seed": -1}, "seed"),
        ({"env_kwargs": {"imitator_start": [[0.1, 0.1, 0.0]] * 3 + [[math.nan] * 3]}},
         "env_kwargs"),
    ]:
        args = {"dataset_id": "ns/x-v0", "scenario": "report-run1", "episodes": 1,
                "control": "commands", **kwargs}
        with pytest.raises(ConfigurationError) as info:
            create_dataset(args.pop("dataset_id"), out, **args)
        assert info.value.argument == argument, kwargs
        assert not out.exists() or not any(out.iterdir()), kwargs


def test_an_existing_dataset_is_never_replaced(root: Path) -> None:
    before = sorted(str(p) for p in root.rglob("*"))
    with pytest.raises(ConfigurationError, match="already exists") as info:
        create_dataset(DATASET_ID, root, control="commands", episodes=1)
    assert info.value.argument == "dataset_id"
    assert sorted(str(p) for p in root.rglob("*")) == before
    assert not any(p.name.startswith(".") for p in root.iterdir())  # no staging folder left


def test_cli_creates_a_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "root"
    argv = ["dataset", "create", "--scenario", "report-run1", "--platform", "robots",
            "--control", "commands", "--episodes", "1", "--id", "ns/cli-v3", "--out", str(out),
            "--quiet"]
    assert cli_main(argv) == 0
    assert "1 episodes" in capsys.readouterr().out
    dataset = load_dataset("ns/cli-v3", out)
    assert dataset.total_episodes == 1
    assert json.loads((out / "ns" / "namespace_metadata.json").read_text()) == {}
    assert cli_main(argv) == 2  # exists: never overwritten
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "argument '--id'" in err[0] and "already exists" in err[0]
    assert cli_main([*argv[:-5], "--id", "ns/bad", "--out", str(out), "--quiet"]) == 2
    assert "argument '--id'" in capsys.readouterr().err
    assert sorted(os.listdir(out / "ns")) == ["cli-v3", "namespace_metadata.json"]


def test_infos_it_cannot_store_are_converted_or_dropped() -> None:
    from alice_gym.suite.datasets import _columns, _dropped, _schema

    infos = [{"a": 1, "b": 0.5, "c": "x", "d": None, "e": {"f": True}, "g": np.zeros(2)},
             {"a": 2.5, "c": "y", "e": {"f": False, "h": [1, 2]}, "g": np.zeros(3), "i": 7},
             {"a": 3, "b": 1.5, "e": {}, "i": 8}]
    schema = _schema(infos)
    assert sorted(_dropped(schema)) == ["d", "e/h", "g"]
    cols = _columns(infos, schema)
    assert sorted(cols) == ["a", "b", "c", "e", "i"]
    np.testing.assert_array_equal(cols["a"], [1.0, 2.5, 3.0])  # int with float: float
    np.testing.assert_array_equal(cols["b"], [0.5, np.nan, 1.5])  # missing float: NaN
    assert cols["c"] == ["x", "y", ""]  # missing string: ""
    np.testing.assert_array_equal(cols["e"]["f"], [True, False, False])  # missing bool: False
    np.testing.assert_array_equal(cols["i"], [0, 7, 8])  # missing int: 0
    assert cols["i"].dtype == np.int64
