"""Every model shipped in agents/trained loads, fits today's environments and still performs.

A failure here means the model must be retrained for the environment as it is
now (see agents/trained/README.md), not that the environment should be frozen.
"""

from __future__ import annotations

import json

import gymnasium as gym
import pytest

pytest.importorskip("stable_baselines3")

import alice_gym  # noqa: E402,F401  (registers the ids)
from agents.evaluate import evaluate_model  # noqa: E402
from agents.sb3_generator import (  # noqa: E402
    TRAINED_DIR,
    SB3Generator,
    resolve_model_path,
    shipped_models,
)
from alice_gym.core.errors import ConfigurationError  # noqa: E402
from alice_gym.core.scenarios import families  # noqa: E402

SHORT = 10  # episodes of the short evaluation, the first of the shipped evaluation's seed


def test_models_are_shipped_for_both_platforms_at_both_levels():
    assert {"robots-commands", "robots-low", "manipulator-commands",
            "manipulator-low"} <= set(shipped_models())


SUITE = [name for name in shipped_models() if name.endswith("-suite")]


def test_a_suite_model_is_shipped():
    assert "robots-commands-suite" in SUITE


@pytest.mark.parametrize("name", SUITE)
def test_suite_model_fits_every_family_and_performs(name):
    """A suite model acts on every family (each at its largest count) of today's environments; its first episodes on a seen family stay within sampling error of its
    shipped per-family evaluation."""
    folder = TRAINED_DIR / name
    config = json.loads((folder / "config.json").read_text())
    shipped = json.loads((folder / "eval.json").read_text())
    assert shipped["format"] == "alice-gym-eval-families"
    for family in families():  # each family at its largest count
        low, high = families()[family].n_objects
        scenario = f"{family}:seed=1" + (f",n_objects={high}" if low < high else "")
        env = gym.make(config["env"], **{**config["env_kwargs"], "scenario": scenario}).unwrapped
        SB3Generator(name).check(env)
        env.close()
    best = max(shipped["families"], key=lambda f: shipped["families"][f]["success_rate"])
    rate = shipped["families"][best]["success_rate"]
    short = evaluate_model(folder / "model.zip", episodes=SHORT, seed=shipped["seed"],
                           env_kwargs={"scenario": f"{best}:seed={shipped['seed']}",
                                       "imitator_start": "random"})
    assert short["success_rate"] >= rate - 0.25, (best, short, rate)


@pytest.mark.parametrize("name", [n for n in shipped_models() if n not in SUITE])
def test_shipped_model_fits_and_performs(name):
    folder = TRAINED_DIR / name
    config = json.loads((folder / "config.json").read_text())
    shipped = json.loads((folder / "eval.json").read_text())
    env = gym.make(config["env"], **config["env_kwargs"]).unwrapped
    SB3Generator(name).check(env)  # the spaces (and the control level) fit today's env
    env.close()
    short = evaluate_model(folder / "model.zip", episodes=SHORT, seed=shipped["seed"])
    # the first SHORT starts of the shipped evaluation: within sampling error of its rate
    assert short["success_rate"] >= shipped["success_rate"] - 0.25, (short, shipped)
    # the model inside the repository is recorded by its repo-relative path, from anywhere
    assert short["model"] == shipped["model"] == f"agents/trained/{name}/model.zip"


def test_an_unknown_bare_name_lists_the_shipped_models():
    with pytest.raises(ConfigurationError, match="robots-commands"):
        resolve_model_path("no-such-model")


def test_a_low_level_model_is_refused_at_command_level(tmp_path):
    folder = TRAINED_DIR / "robots-commands"
    config = json.loads((folder / "config.json").read_text())
    low = gym.make(config["env"], granularity="fine").unwrapped
    with pytest.raises(ConfigurationError, match="control level"):
        SB3Generator("robots-commands").check(low)
    low.close()
