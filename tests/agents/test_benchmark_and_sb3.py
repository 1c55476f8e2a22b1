"""The sb3 generating mechanism in the ALICE loop, and agents.benchmark on both backends."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
generators = pytest.importorskip("alice_gym.alice.generators")
loop = pytest.importorskip("alice_gym.alice.loop")

import gymnasium as gym  # noqa: E402

import agents  # noqa: E402,F401  (registers "sb3")
from agents import benchmark, train  # noqa: E402
from agents.sb3_generator import SB3Generator  # noqa: E402

HAVE_RAY = importlib.util.find_spec("ray") is not None


@pytest.fixture(scope="module")
def robots_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A (barely) trained SAC model zip with its config.json beside it."""
    out = tmp_path_factory.mktemp("sb3") / "run"
    argv = ["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--timesteps", "120", "--out", str(out),
            "--env-kwargs", json.dumps({"max_episode_steps": 40}), "--eval-freq", "0",
            "--final-eval-episodes", "1", "--no-progress", "--hyperparams", "learning_starts=60",
            "batch_size=16", "buffer_size=500", "policy_kwargs={net_arch: [16, 16]}"]
    assert train.main(argv) == 0
    return out / "model.zip"


def test_sb3_is_registered_and_restores_the_snapshot(robots_model: Path) -> None:
    assert "sb3" in generators.names()
    mech = generators.get("sb3", path=str(robots_model))
    assert isinstance(mech, SB3Generator) and mech.name == "sb3"
    env = gym.make("Jabberwocky-Robots-v0").unwrapped
    env.reset(seed=3)
    snapshot = env.get_state()
    before = env.embodiment.object_poses().copy()
    sit = generators.Situation(observation=env.observe(), snapshot=snapshot,
                               subgoal=env.subgoal_index, targets=env.targets,
                               rng=np.random.default_rng(0), max_steps=25)
    actions = mech.propose(env, sit)
    assert actions.dtype == np.float32 and actions.ndim == 2 and actions.shape[1] == 6
    assert 1 <= len(actions) <= 25
    assert np.all(actions >= -1) and np.all(actions <= 1)
    np.testing.assert_array_equal(env.embodiment.object_poses(), before)
    assert env.subgoal_index == sit.subgoal


def test_sb3_in_a_short_alice_loop(robots_model: Path) -> None:
    env = gym.make("Jabberwocky-Robots-v0")
    record = loop.run(env, generators.get("sb3", path=str(robots_model)), exposures=2,
                      history=True, seed=0, max_steps_per_subgoal=20, progress=False)
    assert len(record.rows) == 2
    assert record.rows[-1]["library_size"] >= 1 and record.rows[0]["generator_calls"] >= 1


def test_installed_sb3_mechanism_works_from_another_folder(tmp_path: Path) -> None:
    """The installed package serves ``sb3:NAME`` from any folder (the entry point of the
    ``alice_gym.generators`` group, no checkout on the path), and ``import agents`` alone
    imports neither torch nor stable-baselines3."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MUJOCO_GL"] = "egl"
    light = ("import sys, agents\n"
             "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules\n")
    res = subprocess.run([sys.executable, "-c", light], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    code = ("from alice_gym.cli import main\n"  # agents is not imported: the entry point loads it
            "raise SystemExit(main(['evaluate', 'sb3:robots-commands', '--env', 'robots', "
            "'--control', 'commands', '--granularity', 'fine', '--episodes', '1', '--quiet']))\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "| sb3:robots-commands | Jabberwocky-Robots-v0 |" in res.stdout, res.stdout


def test_sb3_loader_errors(tmp_path: Path) -> None:
    from alice_gym.core.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="no model file"):
        SB3Generator(tmp_path / "missing.zip")
    (tmp_path / "m.zip").write_bytes(b"")
    with pytest.raises(ConfigurationError, match="cannot tell the algorithm"):
        SB3Generator(tmp_path / "m.zip")


def test_benchmark_cli_writes_outputs_and_rejects_bad_generator(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--platforms", "robots", "--generators", "analytic", "--seeds", "1", "--exposures", "1",
            "--metrics", "relative_displacement;relative_displacement+rotation",
            "--backend", "serial", "--out", str(tmp_path)]
    assert benchmark.main(argv) == 0
    for name in ("results.csv", "results.md", "library_growth.png"):
        assert (tmp_path / name).is_file()
    md = (tmp_path / "results.md").read_text()
    assert ("| robots | report-run1 | default | low | relative_displacement | analytic | yes |"
            in md and "skipped" in md)
    with open(tmp_path / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 and {"library_size", "success", "env_steps"} <= set(rows[0])
    capsys.readouterr()
    assert benchmark.main([*argv[:2], "--generators", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown generating mechanism 'nope'" in err[0]


def test_benchmark_markdown_writes_the_header_and_the_tables(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """``--markdown PATH``: a BENCHMARK.md-style file, the command line, its date and grid, then
    results.md's tables; a bad path fails before any task runs."""
    argv = ["--platforms", "robots", "--generators", "analytic", "--seeds", "1", "--exposures", "1",
            "--backend", "serial", "--out", str(tmp_path / "out"),
            "--markdown", str(tmp_path / "BENCHMARK.md")]
    assert benchmark.main(argv) == 0
    text = (tmp_path / "BENCHMARK.md").read_text()
    results = (tmp_path / "out" / "results.md").read_text()
    head, body = text.split("\nGrid: ", 1)
    assert head.startswith("# The benchmark of generating mechanisms\n")
    assert f"python -m agents.benchmark {' '.join(argv)}" in head and " UTC:" in head
    grid, tables = body.split("\n\n", 1)
    assert "platforms `robots`" in grid and "generators `analytic`" in grid and "1 seeds" in grid
    assert tables == results.split("\n", 1)[1].lstrip("\n")
    capsys.readouterr()
    (tmp_path / "folder").mkdir()
    assert benchmark.main([*argv[:-4], "--out", str(tmp_path / "other"),
                           "--markdown", str(tmp_path / "folder")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'--markdown'" in err[0], err
    assert not (tmp_path / "other").exists()


SMALL = dict(platforms=["robots", "manipulator"], generators=["analytic", "random"], metrics=None,
             seeds=1, exposures=1)


def test_local_pool_equals_serial() -> None:
    tasks, _ = benchmark.build_tasks(**SMALL)
    serial = benchmark.run_benchmark(tasks, backend="serial")
    pooled = benchmark.run_benchmark(tasks, backend="local", workers=2)
    assert benchmark.deterministic_view(serial) == benchmark.deterministic_view(pooled)
    assert [r["platform"] for r in serial] == sorted(r["platform"] for r in serial)


def test_quick_grid_equal_on_both_backends(tmp_path: Path) -> None:
    """``agents.benchmark --quick`` locally and (when installed) on Ray: equal but for wall time."""
    results = {}
    for backend in ("local", "ray") if HAVE_RAY else ("local",):
        rows: list = []

        def runner(tasks, rows=rows, **kw):  # type: ignore[no-untyped-def]
            rows.extend(benchmark.run_benchmark(tasks, **kw))
            return rows

        assert benchmark.main(["--quick", "--backend", backend, "--workers", "2",
                               "--out", str(tmp_path / backend)], runner=runner) == 0
        assert (tmp_path / backend / "results.md").is_file()
        results[backend] = benchmark.deterministic_view(rows)
    assert {r["platform"] for r in results["local"]} == {"robots", "manipulator"}
    if not HAVE_RAY:
        pytest.skip("ray is not installed (pip install 'alice-gym[ray]'): local backend only")
    assert results["local"] == results["ray"]


def test_ray_missing_gives_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):  # type: ignore[no-untyped-def]
        if name == "ray":
            raise ImportError("no ray")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    tasks, _ = benchmark.build_tasks(["robots"], ["random"], None, 1, 1)
    with pytest.raises(benchmark.BenchmarkConfigurationError, match="needs Ray"):
        benchmark.run_benchmark(tasks, backend="ray")


def test_sb3_policy_drives_alice_gym_imitate(robots_model: Path, tmp_path: Path) -> None:
    """The trained policy is an alternative to the scripted controller in ``imitate``."""
    import json

    from alice_gym.cli.app import main

    out = tmp_path / "imitate-sb3"
    code = main(["imitate", "report-run1", "--platform", "robots", "--metrics",
                 "relative_displacement", "--granularity", "end", "--no-video",
                 "--controller", f"sb3:{robots_model}", "--out", str(out)])
    assert code in (0, 1)  # a barely trained policy may fall short; it must run cleanly
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == f"sb3:{robots_model}"
    assert summary["steps"] > 0


def test_benchmark_control_levels_learning_table_and_curves(tmp_path):
    from agents import benchmark

    out = tmp_path / "bench"
    code = benchmark.main(["--platforms", "robots", "--control", "commands,low",
                           "--generators", "analytic", "--seeds", "1", "--exposures", "2",
                           "--granularity", "coarse", "--backend", "serial", "--out", str(out)])
    assert code == 0
    assert {p.name for p in out.iterdir() if not p.name.startswith(".")} == {
        "results.csv", "results.md", "library_growth.png", "learning_curves.png",
        "benchmark.json", "tasks"}
    md = (out / "results.md").read_text()
    assert "| robots | report-run1 | default | commands | relative_displacement | analytic | yes |" in md
    assert "| robots | report-run1 | default | low | relative_displacement | analytic | yes |" in md
    assert "50% success at" in md and "area under success curve" in md and "sim steps" in md
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert "control" in header and "sim_steps" in header
    assert benchmark.main(["--platforms", "robots", "--control", "joint", "--generators",
                           "analytic", "--seeds", "1", "--exposures", "1", "--out",
                           str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


def test_learning_figures_from_rows():
    from agents.benchmark import first_reaching, summarise

    rows = [{"platform": "robots", "control": "commands", "metrics": "m", "generator": "g",
             "history": True, "seed": s, "exposure": e, "success": ok, "final_metric": 0.0,
             "mean_metric": 0.1 / (e + 1), "env_steps": 1, "sim_steps": 5, "wall_time": 0.0,
             "library_size": e}
            for s, oks in enumerate(([False, True, True, True], [False, False, True, True]))
            for e, ok in enumerate(oks)]
    (entry,) = summarise(rows)
    assert entry["first_50"] == 2 and entry["first_90"] == 3  # exposures count from 1
    assert entry["success_auc"] == pytest.approx((0 + 0.5 + 1 + 1) / 4)
    assert entry["metric_first"] == pytest.approx(0.1) and entry["metric_last"] == pytest.approx(0.025)
    assert first_reaching(np.array([0.2, 0.4]), 0.5) is None


def test_scenario_and_variant_sweep(tmp_path: Path) -> None:
    """``--scenarios`` and ``--variants`` multiply the grid; a family's default spec is its
    intended one (displacement terms on the robots); the rows carry both columns."""
    tasks, notes = benchmark.build_tasks(["robots", "manipulator"], ["analytic"], None, 1, 1,
                                         scenarios=["report-run1", "debug"],
                                         variants=[None, "TestJitter"], controls=["commands"])
    assert len(tasks) == 2 * 2 * 2 * 2 and not notes  # platforms x scenarios x variants x history
    assert {(t.scenario, t.variant) for t in tasks} == {
        ("report-run1", None), ("report-run1", "TestJitter"), ("debug", None), ("debug", "TestJitter")}
    assert {t.metrics for t in tasks if t.scenario == "debug"} == {"relative_displacement"}
    argv = ["--platforms", "robots", "--generators", "analytic", "--seeds", "1", "--exposures", "1",
            "--control", "commands", "--scenarios", "debug", "--variants", "TestJitter,TestDynamics",
            "--backend", "serial", "--out", str(tmp_path / "b")]
    assert benchmark.main(argv) == 0
    md = (tmp_path / "b" / "results.md").read_text()
    for variant in ("TestJitter", "TestDynamics"):
        assert f"| robots | debug | {variant} | commands | relative_displacement | analytic | yes |" in md
    rows = (tmp_path / "b" / "results.csv").read_text().splitlines()
    assert rows[0].startswith("platform,scenario,variant,control") and len(rows) == 1 + 4
    assert benchmark.main([*argv[:-2], "--variants", "Nope", "--out", str(tmp_path / "c")]) == 2
    assert not (tmp_path / "c").exists()


def test_benchmark_interrupted_then_resumed_gives_the_uninterrupted_results(tmp_path, capsys,
                                                                           monkeypatch):
    """Ctrl-C after the first task: one line, exit 130, that task's job file kept; --resume
    runs only the other and writes the results of an uninterrupted run."""
    import csv

    from agents import benchmark

    argv = ["--platforms", "robots", "--generators", "analytic,random", "--seeds", "1",
            "--exposures", "2", "--granularity", "end", "--backend", "serial"]
    whole = tmp_path / "whole"
    assert benchmark.main([*argv, "--out", str(whole)]) == 0
    real, calls = benchmark.run_task, []

    def interrupted_second(task):
        calls.append(task)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(benchmark, "run_task", interrupted_second)
    out = tmp_path / "stopped"
    capsys.readouterr()
    assert benchmark.main([*argv, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "--resume" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert len(list((out / "tasks").iterdir())) == 1
    monkeypatch.setattr(benchmark, "run_task", real)
    assert benchmark.main([*argv, "--out", str(out), "--resume"]) == 0

    def rows(folder):
        return [{k: v for k, v in r.items() if k != "wall_time"}
                for r in csv.DictReader((folder / "results.csv").open())]

    assert rows(out) == rows(whole)
