"""agents.train: smoke trainings, YAML loading, overrides and configuration errors."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402

from agents import train, train_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TINY = ["buffer_size=2000", "batch_size=16", "policy_kwargs={net_arch: [16, 16]}"]
ENVS = {
    "Jabberwocky-Robots-v0": {"granularity": "end", "imitator_start": "random",
                              "max_episode_steps": 40},
    "Jabberwocky-Manipulator-v0": {"granularity": "end", "imitator_start": "random",
                                   "max_episode_steps": 40},
}
#: learner transitions before training; the robots entry of sac.yml is per-robot (3 transitions
#: per environment step) and HER needs one finished episode (40 steps) first
STARTS = {"Jabberwocky-Robots-v0": 150, "Jabberwocky-Manipulator-v0": 50}
CASES = [(env, algo, her) for env in ENVS for algo, her in
         (("sac", True), ("sac", False), ("td3", True), ("td3", False), ("ppo", False))]


def _argv(tmp_path: Path, env: str, algo: str, her: bool, steps: int = 150) -> list[str]:
    hp = ["n_steps=64", "batch_size=32", "n_epochs=1", "policy_kwargs={net_arch: [16]}"] \
        if algo == "ppo" else [*TINY, f"learning_starts={STARTS[env]}"]
    argv = ["--env", env, "--algo", algo, "--seed", "0", "--timesteps", str(steps),
            "--out", str(tmp_path / "run"), "--env-kwargs", json.dumps(ENVS[env]),
            "--eval-freq", "100", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--no-progress", "--hyperparams", *hp]
    if algo == "ppo":
        argv += ["--n-envs", "1"]
    if algo == "sac" and env == "Jabberwocky-Manipulator-v0":
        argv += ["callback.episodes=1"]  # the YAML's per-block entry, with one scripted episode
    return argv + (["--her"] if her else [])


@pytest.mark.parametrize(("env", "algo", "her"), CASES,
                         ids=[f"{e.split('-')[1]}-{a}{'-her' if h else ''}" for e, a, h in CASES])
def test_smoke_training_writes_the_run(tmp_path: Path, env: str, algo: str, her: bool) -> None:
    assert train.main(_argv(tmp_path, env, algo, her)) == 0
    out = tmp_path / "run"
    for name in ("config.json", "model.zip", "eval.csv", "learning_curve.png", "final_eval.json"):
        assert (out / name).is_file(), name
    config = json.loads((out / "config.json").read_text())
    assert config["algo"] == algo and config["her"] is her and config["env"] == env
    with open(out / "eval.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and {"timesteps", "success_rate", "mean_final_metric",
                     "mean_episode_length"} <= set(rows[0])
    assert 0.0 <= float(rows[-1]["success_rate"]) <= 1.0
    assert int(rows[-1]["sim_steps"]) > 0  # the learner's physics control steps
    # the process's CPU time (0.1 s resolution: a smoke run's first rows may read 0) never
    # decreases and cannot exceed wall time by more than the threads allow
    cpu = [float(r["cpu_time"]) for r in rows]
    wall = [float(r["wall_time"]) for r in rows]
    assert cpu[0] >= 0 and cpu == sorted(cpu)
    assert all(c <= 4 * w + 0.2 for c, w in zip(cpu, wall))
    # without the evaluations: never more than the whole, never decreasing (0.1 s rounding)
    bare = [float(r["cpu_time_excl_eval"]) for r in rows]
    assert bare == sorted(bare) and all(0 <= b <= c + 0.1 for b, c in zip(bare, cpu))
    final = json.loads((out / "final_eval.json").read_text())
    assert 0 <= final["train_cpu_time"] <= 4 * final["train_wall_time"] + 0.2


def test_checkpoints_keep_the_model_of_every_evaluation(tmp_path: Path) -> None:
    from stable_baselines3 import SAC

    env = "Jabberwocky-Robots-v0"
    assert train.main(_argv(tmp_path, env, "sac", False, steps=250) + ["--checkpoints"]) == 0
    out = tmp_path / "run"
    with open(out / "eval.csv", newline="") as fh:
        steps = {int(r["timesteps"]) for r in csv.DictReader(fh)}
    kept = {int(p.stem.removeprefix("model-")) for p in (out / "checkpoints").glob("model-*.zip")}
    assert len(steps) >= 2 and kept == steps
    # snapshots, not copies of the final model: the actor moved on after the first one
    first = SAC.load(out / "checkpoints" / f"model-{min(steps)}.zip").policy.state_dict()
    last = SAC.load(out / "model.zip").policy.state_dict()
    assert any(not (first[k] == last[k]).all() for k in first if k.startswith("actor."))
    # a checkpoint evaluates with its run's config.json, from the run folder above it
    from agents.evaluate import evaluate_model

    report = evaluate_model(out / "checkpoints" / f"model-{min(steps)}.zip", episodes=1, seed=0)
    assert report["env_kwargs"] == json.loads((out / "config.json").read_text())["env_kwargs"]
    assert not any(out.glob("**/*.partial.zip"))


def test_yaml_default_env_entry_and_overrides(tmp_path: Path) -> None:
    (tmp_path / "sac.yml").write_text(
        "default:\n  batch_size: 64\n  gamma: 0.9\n"
        "Jabberwocky-Robots-v0:\n  gamma: 0.95\n  tau: 0.01\n")
    hp = train_config.resolve_hyperparams("sac", "Jabberwocky-Robots-v0",
                                   train_config.parse_overrides(["tau=0.02", "policy_kwargs={net_arch: [8]}"]),
                                   tmp_path)
    assert hp == {"batch_size": 64, "gamma": 0.95, "tau": 0.02, "policy_kwargs": {"net_arch": [8]}}
    other = train_config.resolve_hyperparams("sac", "Jabberwocky-Manipulator-v0", {}, tmp_path)
    assert other == {"batch_size": 64, "gamma": 0.9}


def test_shipped_yaml_files_resolve() -> None:
    for algo in train_config.ALGOS:
        for env in ENVS:
            hp = train_config.resolve_hyperparams(algo, env, {})
            assert hp["policy"] == "MultiInputPolicy"


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "agents.train", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(("args", "needle"), [
    (["--algo", "a3c"], "unknown algorithm 'a3c'"),
    (["--env", "CartPole-v9"], "unknown environment 'CartPole-v9'"),
    (["--hyperparams", "not_a_param=3"], "unknown hyperparameter(s) 'not_a_param'"),
    (["--algo", "ppo", "--her"], "--her needs an off-policy algorithm"),
    (["--env-kwargs", "{not json"], "--env-kwargs"),
])
def test_bad_configuration_exits_2_with_one_line(tmp_path: Path, args: list[str], needle: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert train.main(["--out", str(tmp_path / "x"), "--timesteps", "10", *args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], lines


def test_malformed_yaml_exits_2_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / "sac.yml").write_text("default:\n  gamma: [0.9\n  tau: 1\n")
    res = _cli("--out", str(tmp_path / "x"), "--timesteps", "10",
               "--hyperparams-dir", str(tmp_path))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "sac.yml" in lines[0] and "malformed YAML" in lines[0]


def test_evaluate_passes_the_deterministic_flag_and_seeds_sampling() -> None:
    """train.evaluate asks the policy for its mean action by default and for a sample with
    deterministic=False, after seeding torch with the evaluation seed."""
    import torch

    env = gym.make("Jabberwocky-Robots-v0", max_episode_steps=3)
    asked: list[bool] = []
    draws: list[float] = []

    class Recorder:
        def predict(self, obs, deterministic=True):
            asked.append(deterministic)
            draws.append(float(torch.rand(1)))
            return env.action_space.sample() * 0.0, None

    train.evaluate(Recorder(), env, 1, 5)
    assert asked == [True] * 3
    asked.clear()
    draws.clear()
    train.evaluate(Recorder(), env, 1, 5, deterministic=False)
    first = list(draws)
    draws.clear()
    train.evaluate(Recorder(), env, 1, 5, deterministic=False)
    assert asked == [False] * 6 and draws == first


def test_scenario_and_variant_flags_reach_the_environment(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    argv = ["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--timesteps", "40", "--out", str(out),
            "--scenario", "report-run2", "--variant", "TestJitter", "--eval-freq", "off",
            "--final-eval-episodes", "1", "--no-progress", "--env-kwargs",
            '{"max_episode_steps": 20}', "--hyperparams", "learning_starts=10", "batch_size=8",
            "buffer_size=200", "policy_kwargs={net_arch: [8]}", "vec_env_wrapper=null"]
    assert train.main(argv) == 0
    kwargs = json.loads((out / "config.json").read_text())["env_kwargs"]
    assert kwargs["scenario"] == "report-run2" and kwargs["variant"] == "TestJitter"
    bad = list(argv)
    bad[bad.index("--out") + 1] = str(tmp_path / "bad")
    bad[bad.index("--env-kwargs") + 1] = '{"variant": "Demo"}'
    assert train.main(bad) == 2
    assert "contradicts" in capsys.readouterr().err and not (tmp_path / "bad").exists()
