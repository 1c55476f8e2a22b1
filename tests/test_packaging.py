"""The wheel carries the package data, and a non-editable install works from anywhere."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    res = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(ROOT)],
        capture_output=True, text=True,
    )
    assert res.returncode == 0, res.stderr
    (path,) = out.glob("alice_gym-*.whl")
    return path


def test_wheel_contains_package_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in (
        "alice_gym/data/scenarios/report-run1.json",
        "alice_gym/data/scenarios/report-run1.csv",
        "alice_gym/data/scenarios/report-run2.json",
        "alice_gym/data/scenarios/report-run2.csv",
        "alice_gym/bodies/manipulator/assets/manipulator.xml",
        "alice_gym/py.typed",
    ):
        assert required in names, required
    assert not any(n.startswith("tests/") for n in names)


def test_wheel_contains_agents(wheel):
    """``agents`` ships in the wheel: its modules, the hyperparameter YAML and the trained models,
    and it registers the ``sb3`` generating mechanism in the ``alice_gym.generators`` group."""
    archive = zipfile.ZipFile(wheel)
    names = set(archive.namelist())
    modules = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "agents").glob("*.py"))
    yamls = sorted(p.relative_to(ROOT).as_posix()
                   for p in (ROOT / "agents" / "hyperparams").rglob("*.yml"))
    models = sorted(p.relative_to(ROOT).as_posix()
                    for d in (ROOT / "agents" / "trained").iterdir() if d.is_dir()
                    for p in (d / "model.zip", d / "config.json", d / "eval.json"))
    assert "agents/__init__.py" in modules and "agents/zoo.py" in modules
    assert any(y.startswith("agents/hyperparams/commands/") for y in yamls)
    assert len(models) >= 12
    for required in (*modules, *yamls, *models):
        assert required in names, required
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    text = archive.read(entry_points).decode()
    group = text.split("[alice_gym.generators]", 1)[1].split("[", 1)[0]
    assert [line.replace(" ", "") for line in group.splitlines() if line.strip()] == [
        "sb3=agents:register_sb3"]


def test_shipped_eval_records_repo_relative_model_paths():
    """Each shipped model's eval.json names its model relative to the repository."""
    import json

    shipped = sorted(d for d in (ROOT / "agents" / "trained").iterdir() if d.is_dir())
    assert shipped
    for folder in shipped:
        record = json.loads((folder / "eval.json").read_text())
        assert record["model"] == f"agents/trained/{folder.name}/model.zip", folder


def test_installed_wheel_works_from_another_directory(wheel, tmp_path):
    target = tmp_path / "site"
    res = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
         str(wheel)],
        capture_output=True, text=True,
    )
    assert res.returncode == 0, res.stderr
    code = (
        "import alice_gym, gymnasium as gym\n"
        f"assert alice_gym.__file__.startswith({str(target)!r}), alice_gym.__file__\n"
        "sc = alice_gym.scenarios.load('report-run1')\n"
        "env = gym.make('Jabberwocky-Manipulator-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "env2 = gym.make('alice_gym:Jabberwocky-Robots-v0')\n"
        "env2.reset(seed=0)\n"
        "print(len(sc.demonstration.times), info['n_subgoals'])\n"
    )
    env = dict(os.environ, PYTHONPATH=str(target), MUJOCO_GL="egl")
    work = tmp_path / "elsewhere"
    work.mkdir()
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=work,
                         env=env)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split()[0] == "841"
    code = (
        "import agents, agents.zoo, agents.sb3_generator as g\n"
        f"assert agents.__file__.startswith({str(target)!r}), agents.__file__\n"
        "assert 'robots-commands' in g.shipped_models(), g.shipped_models()\n"
        "assert g.resolve_model_path('robots-commands').is_file()\n"
        "assert (g.TRAINED_DIR.parent / 'hyperparams' / 'sac.yml').is_file()\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=work,
                         env=env)
    assert res.returncode == 0, res.stderr
