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
        "alice_gym/bodies/assets/manipulator.xml",
        "alice_gym/py.typed",
    ):
        assert required in names, required
    assert not any(n.startswith(("tests/", "agents/")) for n in names)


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
        "sc = alice_gym.core.scenarios.load('report-run1')\n"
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
