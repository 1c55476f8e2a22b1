"""agents.train over a task mixture, and the model it writes used on other families and counts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import alice_gym
from agents.evaluate import evaluate_families
from agents.evaluate import main as evaluate_main
from agents.train import main as train_main
from alice_gym.suite.leaderboard import SB3_SUITE, shipped_model_exists

pytest.importorskip("stable_baselines3")

SUITE_YAML = Path(__file__).resolve().parents[2] / "agents" / "hyperparams" / "suite"


@pytest.fixture(scope="module")
def suite_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("suite") / "run"
    code = train_main(["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--her",
                       "--hyperparams-dir", str(SUITE_YAML), "--scenarios", "swap,sort",
                       "--n-objects", "2-4", "--variants", "Demo,TestDynamics",
                       "--timesteps", "200", "--eval-freq", "off", "--final-eval-episodes", "2",
                       "--hyperparams", "learning_starts=960", "batch_size=64",
                       "vec_env_wrapper.slots=8",
                       "--no-progress", "--out", str(out)])
    assert code == 0
    return out


def test_a_mixture_run_writes_its_folder(suite_run: Path) -> None:
    config = json.loads((suite_run / "config.json").read_text())
    assert config["suite"]["scenarios"] == "swap,sort"
    assert config["suite"]["n_objects"] == "2-4" and config["suite"]["slots"] == 8
    assert config["per_robot"] is True
    final = json.loads((suite_run / "final_eval.json").read_text())
    assert final["timesteps"] == 200 and final["env_steps"] > 200
    assert (suite_run / "model.zip").is_file()


def test_the_model_acts_on_counts_and_families_it_never_saw(suite_run: Path) -> None:
    for scenario in ("move-one:seed=2,n_objects=6", "rotate-all:seed=2,n_objects=5"):
        report = alice_gym.evaluate(f"sb3:{suite_run / 'model.zip'}", "robots", episodes=1,
                                    seed=5, scenario=scenario, control="commands",
                                    imitator_start="random", granularity="end")
        assert len(report.episodes) == 1


def test_evaluate_per_family_marks_unseen(suite_run: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    result = evaluate_families(suite_run / "model.zip", ["swap", "triangle"], episodes=1)
    assert result["families"]["swap"]["seen"] and not result["families"]["triangle"]["seen"]
    assert result["families"]["triangle"]["env_kwargs"]["scenario"] == "triangle:seed=50000"
    out = tmp_path / "families.json"
    assert evaluate_main([str(suite_run / "model.zip"), "--families", "sort", "--episodes", "1",
                          "--out", str(out)]) == 0
    assert json.loads(out.read_text())["families"]["sort"]["seen"] is True
    capsys.readouterr()


@pytest.mark.parametrize("argv, message", [
    (["--scenarios", "nope"], "unknown family"),
    (["--scenarios", "swap", "--n-objects", "1-2"], "outside --n-objects"),
    (["--scenarios", "swap", "--variants", "TestCount"], "cannot be drawn"),
])
def test_bad_mixtures_are_one_line(argv: list[str], message: str, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    code = train_main(["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--her",
                       "--hyperparams-dir", str(SUITE_YAML), *argv, "--out",
                       str(tmp_path / "x")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_the_leaderboard_prefers_a_shipped_suite_model() -> None:
    name = SB3_SUITE.format(platform="robots", control="commands")
    assert name == "sb3:robots-commands-suite"
    assert not shipped_model_exists("sb3:no-such-model")
