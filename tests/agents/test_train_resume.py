"""agents.train: resume checkpoints (SIGKILL, SIGINT) continue to exactly the run of an
uninterrupted training (SAC with HER through the per-robot view, PPO on two environments),
the output-folder rules, SB3's logger, and configurations that fail before a run folder
exists."""

from __future__ import annotations

import csv
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from agents import train  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ENV_KWARGS = {"granularity": "end", "imitator_start": "random", "max_episode_steps": 40}
#: a tiny SAC run of the robots (sac.yml: the per-robot view; with --her, HER): an evaluation
#: and a checkpoint every 200 environment steps, 1000 in all
TOTAL = 1000
#: a tiny PPO run of the robots (ppo.yml: two environments), rollouts of 2 x 64 steps
PPO_TOTAL = 768
PPO = ["--algo", "ppo", "--timesteps", str(PPO_TOTAL), "--hyperparams", "n_steps=64",
       "batch_size=32", "n_epochs=2", "policy_kwargs={net_arch: [16, 16]}"]


def _argv(out: Path, *extra: str) -> list[str]:
    return ["--env", "Jabberwocky-Robots-v0", "--algo", "sac", "--seed", "0",
            "--timesteps", str(TOTAL), "--out", str(out), "--env-kwargs", json.dumps(ENV_KWARGS),
            "--eval-freq", "200", "--save-freq", "200", "--eval-episodes", "1",
            "--final-eval-episodes", "1", "--no-progress", "--hyperparams",
            "buffer_size=2000", "batch_size=16", "policy_kwargs={net_arch: [16, 16]}",
            "learning_starts=150", *extra]


def _env(tmp: Path) -> dict[str, str]:
    tmp.mkdir(exist_ok=True)
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "TMPDIR": str(tmp)}


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "eval.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def _untimed(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if "time" not in k} for r in rows]


def _start_and_stop(out: Path, signum: int, tmp: Path, *extra: str
                    ) -> subprocess.CompletedProcess[str]:
    """Start a training, send ``signum`` once its first checkpoint is complete, and wait."""
    proc = subprocess.Popen([sys.executable, "-m", "agents.train", *_argv(out, *extra)], cwd=ROOT,
                            env=_env(tmp), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    while proc.poll() is None and not any((out / "resume").glob("*/state.json")):
        time.sleep(0.02)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "run"
    assert train.main(_argv(out, "--her")) == 0
    assert not (out / "resume").exists()  # a complete run keeps no resume checkpoint
    return out


def _check_complete(out: Path, reference: Path, kept: int, total: int = TOTAL) -> None:
    """A resumed run is the uninterrupted one: every file of a complete run, no checkpoint
    left, the same eval.csv and final_eval.json (wall and CPU times aside; ``kept`` rows of
    them from before the interruption, the others after), the same final model (every
    tensor of the policy, and the counters), the same config.json."""
    import torch
    from stable_baselines3.common.save_util import load_from_zip_file

    names = {"config.json", "model.zip", "best_model.zip", "eval.csv", "final_eval.json",
             "learning_curve.png"}
    assert names <= {p.name for p in out.iterdir()} and not (out / "resume").exists()
    rows, ref = _rows(out), _rows(reference)
    assert 1 <= kept < len(ref) and int(ref[-1]["timesteps"]) == total
    assert _untimed(rows) == _untimed(ref)
    final, expected_final = (json.loads((p / "final_eval.json").read_text())
                             for p in (out, reference))
    assert {k: v for k, v in final.items() if "time" not in k} == \
        {k: v for k, v in expected_final.items() if "time" not in k}
    # the zips' own contents (a HER model loads only with an environment)
    (data, params, variables), (data0, params0, variables0) = (
        load_from_zip_file(str(p / "model.zip"), device="cpu") for p in (out, reference))
    for name in ("num_timesteps", "_episode_num", "_n_updates"):
        assert data[name] == data0[name], name
    policy, policy0 = params["policy"], params0["policy"]
    assert policy.keys() == policy0.keys() and variables.keys() == variables0.keys()
    unequal = [k for k in policy if not torch.equal(policy[k], policy0[k])]
    unequal += [k for k in variables if not torch.equal(variables[k], variables0[k])]
    assert not unequal, unequal
    config, expected_config = (json.loads((p / "config.json").read_text()) for p in (out, reference))
    assert {**config, "command": ""} == {**expected_config, "command": ""}


def test_sigkill_then_resume_reaches_the_budget(reference, tmp_path, capsys):
    out, tmp = tmp_path / "run", tmp_path / "tmp"
    killed = _start_and_stop(out, signal.SIGKILL, tmp, "--her")
    assert killed.returncode == -signal.SIGKILL
    state = json.loads(next((out / "resume").glob("*/state.json")).read_text())
    kept = len(state["rows"])
    assert kept >= 1 and not (out / "final_eval.json").exists()
    capsys.readouterr()
    assert train.main(_argv(out, "--her")) == 2  # neither flag: refused
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not empty" in err[0] and "--resume" in err[0]
    assert train.main(_argv(out, "--her", "--resume")) == 0
    _check_complete(out, reference, kept)
    assert not list(tmp.glob("SB3-*"))  # SB3's logger made no folder in the temp folder
    assert train.main(_argv(out, "--her", "--resume")) == 2  # complete: nothing to resume
    assert "is complete (final_eval.json): nothing to resume" in capsys.readouterr().err


def test_sigint_is_one_line_exit_130_and_its_hint_resumes(reference, tmp_path):
    out, tmp = tmp_path / "run", tmp_path / "tmp"
    stopped = _start_and_stop(out, signal.SIGINT, tmp, "--her")
    assert stopped.returncode == 130 and "Traceback" not in stopped.stderr
    lines = [line for line in stopped.stderr.splitlines() if not line.startswith("[eval]")]
    assert len(lines) == 1 and lines[0].startswith(f"interrupted: the last checkpoint is kept in "
                                                   f"{out}; resume with: python -m agents.train ")
    hint = shlex.split(lines[0].split("resume with: ", 1)[1])
    assert hint[-1] == "--resume"
    kept = len(json.loads(next((out / "resume").glob("*/state.json")).read_text())["rows"])
    resumed = subprocess.run([sys.executable, *hint[1:]], cwd=ROOT, env=_env(tmp),
                             capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    _check_complete(out, reference, kept)
    assert not list(tmp.glob("SB3-*"))


@pytest.fixture(scope="module")
def ppo_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ppo-reference") / "run"
    assert train.main(_argv(out, *PPO)) == 0
    return out


def test_ppo_sigkill_then_resume_is_the_uninterrupted_run(ppo_reference, tmp_path):
    """PPO's checkpoints are at rollout starts (an empty rollout buffer): two environments'
    episodes, the global random states and the optimiser continue exactly."""
    out, tmp = tmp_path / "run", tmp_path / "tmp"
    killed = _start_and_stop(out, signal.SIGKILL, tmp, *PPO)
    assert killed.returncode == -signal.SIGKILL
    checkpoint = next((out / "resume").glob("*/state.json")).parent
    assert int(checkpoint.name.split("-")[1]) % 128 == 0  # a rollout boundary (2 x 64 steps)
    assert not (checkpoint / "replay_buffer.pkl").exists()
    kept = len(json.loads((checkpoint / "state.json").read_text())["rows"])
    assert train.main(_argv(out, *PPO, "--resume")) == 0
    _check_complete(out, ppo_reference, kept, PPO_TOTAL)


def test_the_output_folder_rules(reference, tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "stale.txt").write_text("from another run")
    assert train.main(_argv(out, "--overwrite", "--resume")) == 2
    assert "--overwrite and --resume cannot be given together" in capsys.readouterr().err
    assert train.main(_argv(out, "--resume")) == 2  # not a run folder (no config.json)
    assert "not a run folder of this command" in capsys.readouterr().err
    # another algorithm over a folder of this run: refused on --resume, replaced whole with
    # --overwrite (no file of the earlier run is left to pair with the new config.json)
    done = tmp_path / "done"
    assert train.main([*_argv(done), "--timesteps", "200"]) == 0
    other = [*_argv(done, "--resume"), "--algo", "td3"]
    (done / "final_eval.json").unlink()
    assert train.main(other) == 2
    assert "argument '--algo': differs from the run in" in capsys.readouterr().err
    (done / "stale.txt").write_text("x")
    assert train.main([a for a in other if a != "--resume"] + ["--overwrite"]) == 0
    assert not (done / "stale.txt").exists()
    assert json.loads((done / "config.json").read_text())["algo"] == "td3"


@pytest.mark.parametrize(("extra", "needle"), [
    (["--hyperparams", "buffer_size=1000000000000000"],
     "argument '--hyperparams': buffer_size must be an integer in [1, 10000000], got "
     "1000000000000000"),
    (["--env-kwargs", json.dumps({**ENV_KWARGS, "obs_mode": "pixels"})],
     "argument '--env-kwargs': the environment's observations do not fit the sac model"),
    (["--save-freq", "-3"], "argument '--save-freq': must be an integer >= 1, or 0 or 'off'"),
])
def test_a_bad_configuration_is_one_line_and_leaves_no_folder(tmp_path, capsys, extra, needle):
    out = tmp_path / "run"
    assert train.main([*_argv(out), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()


def test_a_second_writer_is_refused(tmp_path, capsys):
    from alice_gym.core.outputs import OutputFolder

    out = tmp_path / "run"
    with OutputFolder(out, resume=True):
        assert train.main(_argv(out, "--resume")) == 2
    assert "another run is writing to" in capsys.readouterr().err
