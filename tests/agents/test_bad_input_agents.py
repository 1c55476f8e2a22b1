"""Bad input to every ``agents`` command line: one line ``error: ...``, exit status 2, no output.

Each table row is a hostile argument list; the test runs the command's ``main`` in
process and checks the exit status, that stderr holds exactly one line naming the
argument (or file) at fault, that no output file or folder was created and that
no RuntimeWarning was raised on the way.  The output-path test runs every command
that takes ``--out`` over the bad path cases (a directory where a file is
expected and the reverse, a parent that is a file, an empty string, an unwritable
location, a FIFO, a device); ``--out`` is checked before anything else.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from agents import benchmark, diagnose, evaluate, train, train_config  # noqa: E402
from agents.sb3_generator import SB3Generator, load_model  # noqa: E402
from alice_gym.core.errors import ConfigurationError  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MAINS: dict[str, Callable[[list[str]], int]] = {
    "train": train.main, "benchmark": benchmark.main, "evaluate": evaluate.main,
    "diagnose": diagnose.main}
TINY = ["learning_starts=20", "batch_size=8", "buffer_size=200", "policy_kwargs={net_arch: [8]}"]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny trained robots model (per-robot view, config.json beside it) and broken files."""
    root = tmp_path_factory.mktemp("agents-bad-input")
    run = root / "run"
    argv = ["--out", str(run), "--timesteps", "40", "--eval-freq", "off",
            "--final-eval-episodes", "1", "--no-progress",
            "--env-kwargs", json.dumps({"max_episode_steps": 10}), "--hyperparams", *TINY]
    assert train.main(argv) == 0
    good = (run / "model.zip").read_bytes()
    config = json.loads((run / "config.json").read_text())
    out: dict[str, Path] = {"root": root, "model": run / "model.zip"}

    def beside(name: str, data: bytes, cfg: object = config, text: str | None = None) -> Path:
        folder = root / name
        folder.mkdir()
        (folder / "model.zip").write_bytes(data)
        (folder / "config.json").write_text(text if text is not None else json.dumps(cfg))
        return folder / "model.zip"

    out["junk"] = beside("junk", b"this is not a zip")
    out["truncated"] = beside("truncated", good[: len(good) // 2])
    empty = root / "empty.zip"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("data", "{}")
    out["no_spaces"] = beside("no_spaces", empty.read_bytes())
    out["list_config"] = beside("list_config", good, text="[1, 2]")
    out["bad_json_config"] = beside("bad_json_config", good, text='{"env": ')
    out["unknown_env"] = beside("unknown_env", good, {**config, "env": "Nope-v0"})
    out["other_platform"] = beside("other_platform", good,
                                   {**config, "env": "Jabberwocky-Manipulator-v0"})
    out["bad_scale"] = beside("bad_scale", good, {**config, "per_robot_scale": "abc"})
    (root / "lonely").mkdir()
    out["lonely"] = root / "lonely" / "model.zip"
    out["lonely"].write_bytes(good)
    out["file"] = root / "a-file"
    out["file"].write_text("x")
    out["dir"] = root / "a-dir"
    out["dir"].mkdir()
    return out


def _run(cli: str, argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    """Run ``cli`` in process: the exit status and the stderr lines; no RuntimeWarning."""
    capsys.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        status = MAINS[cli](argv)
    runtime = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not runtime, runtime
    return status, capsys.readouterr().err.strip().splitlines()


def _fill(args: list[str], files: dict[str, Path]) -> list[str]:
    """Replace the ``{name}`` placeholders of the table rows by the fixture's paths."""
    out = []
    for a in args:
        for key, path in files.items():
            a = a.replace("{" + key + "}", str(path))
        out.append(a)
    return out


def _one_line(status: int, err: list[str], needle: str) -> None:
    assert status == 2, err
    assert len(err) == 1 and err[0].startswith("error:") and needle in err[0], err


# --------------------------------------------------------------------------- agents.train
HP = "--hyperparams"
TRAIN_CASES = [
    (["--timesteps", "-5"], "'--timesteps'"),
    (["--timesteps", "0"], "'--timesteps'"),
    (["--timesteps", "nan"], "--timesteps"),
    (["--n-envs", "0"], "'--n-envs'"),
    (["--n-envs", "100000"], "'--n-envs'"),
    (["--threads", "0"], "'--threads'"),
    (["--threads", "-2"], "'--threads'"),
    (["--eval-freq", "-1"], "'--eval-freq'"),
    (["--eval-freq", "sometimes"], "--eval-freq"),
    (["--eval-episodes", "0"], "'--eval-episodes'"),
    (["--final-eval-episodes", "-1"], "'--final-eval-episodes'"),
    (["--seed", "-1"], "'--seed'"),
    (["--eval-seed", str(2**40)], "'--eval-seed'"),
    (["--algo", ""], "'--algo'"),
    (["--algo", "a3c"], "unknown algorithm"),
    (["--env", ""], "'--env'"),
    (["--env", "CartPole-v1"], "unknown environment"),
    (["--env-kwargs", "[1, 2]"], "'--env-kwargs'"),
    (["--env-kwargs", '{"bogus": 1}'], "'--env-kwargs'"),
    (["--algo", "ppo", "--her"], "'--her'"),
    (["--n-envs", "2"], "per-robot view runs one environment"),
    (["--hyperparams-dir", "{root}/missing"], "'--hyperparams-dir'"),
    (["--hyperparams-dir", "{dir}"], "sac.yml"),
    (["--hyperparams-dir", ""], "'--hyperparams-dir'"),
    (["--init-model", "{root}/missing.zip"], "'--init-model'"),
    (["--init-model", "{junk}"], "not a zip file"),
    (["--init-model", ""], "'--init-model'"),
    (["--init-model", "{model}", HP, "vec_env_wrapper=null"], "cannot start from"),
    ([HP, "vec_env_wrapper={agents.zoo.PerBlockView: {scale: abc}}"],
     "agents.zoo.PerBlockView: scale must be a number > 0, got 'abc'"),
    ([HP, "per_block_release_goal=0.05"], "per_block_release_goal was removed"),
    ([HP, "per_block_hold_cost=1.0"], "per_block_hold_cost was removed"),
    ([HP, "per_block_lift=0.2"],
     "per_block_lift was removed; its measurements are recorded in docs/notes/"),
    ([HP, "vec_env_wrapper.lift=0.2"],
     "lift was removed; its measurements are recorded in docs/notes/"),
    ([HP, "bc_steps=100"], "bc_steps was removed"),
    ([HP, "vec_env_wrapper.bogus=1"], "agents.zoo.PerRobotView: unknown per-robot option"),
    ([HP, "callback.episodes=1"], "callback.episodes sets an option of the entry's callback"),
    ([HP, "nope.x=1"], "expected KEY=VALUE or KEY.OPTION=VALUE"),
    ([HP, "env_kwargs=3", "env_kwargs.x=1"], "env_kwargs must be a mapping"),
    ([HP, "policy_kwargs={net_arch: [64"], "value of 'policy_kwargs' is not valid YAML"),
    ([HP, 'policy_kwargs="{net_arch: [64]'], "value of 'policy_kwargs' is not valid YAML"),
    ([HP, "policy_kwargs=[64, 64]"], "policy_kwargs must be a mapping"),
    ([HP, "policy_kwargs={net_arch: abc}"], "net_arch"),
    ([HP, "env_kwargs=[1]"], "env_kwargs must be a mapping"),
    ([HP, "replay_buffer_kwargs=3", "--her"], "replay_buffer_kwargs must be a mapping"),
    ([HP, "learning_rate=abc"], "learning_rate must be a number > 0"),
    ([HP, "learning_rate=lin_abc"], "learning_rate must be a number > 0"),
    ([HP, "learning_rate=-0.1"], "learning_rate must be a number > 0"),
    ([HP, "gamma=abc"], "gamma must be in [0, 1]"),
    ([HP, "gamma=.nan"], "gamma must be in [0, 1]"),
    ([HP, "gamma="], "gamma must be in [0, 1], got None"),
    ([HP, "tau=2"], "tau must be in [0, 1]"),
    ([HP, "batch_size=-1"], "batch_size must be an integer >= 1"),
    ([HP, "batch_size=8.5"], "batch_size must be an integer >= 1"),
    ([HP, "train_freq=[1, week]"], "train_freq must be"),
    ([HP, "train_freq=[1, episode]"], "needs one environment"),
    ([HP, "ent_coef=auto_x"], "ent_coef must be"),
    ([HP, "use_sde=3"], "use_sde must be true or false"),
    ([HP, "vec_env_wrapper.scale=0"], "agents.zoo.PerRobotView: scale must be a number > 0"),
    ([HP, "n_envs=abc"], "n_envs must be an integer"),
    ([HP, "n_timesteps=-3"], "n_timesteps must be an integer >= 1"),
    ([HP, "callback={agents.zoo.ScriptedPrefill: {episodes: abc}}"],
     "agents.zoo.ScriptedPrefill: episodes must be an integer >= 0"),
    ([HP, "action_noise=abc"], "action_noise must be a number >= 0"),
    ([HP, "seed=3"], "set by agents.train"),
    ([HP, "normalize=true"], "normalize is not supported"),
    ([HP, "policy=3"], "policy must be a policy name"),
    ([HP, "policy=NoSuchPolicy"], "'--hyperparams'"),
    ([HP, "device=nowhere"], "'--hyperparams'"),
    ([HP, "=3"], "expected KEY=VALUE"),
    (["--no-such-option"], "unrecognized arguments"),
    # integers of options are read as in files: '1_0' is not 10, '٣' is not 3
    (["--timesteps", "1_0"], "argument --timesteps: expected an integer"),
    (["--seed", "٣"], "argument --seed: expected an integer"),
    (["--eval-freq", "1_0"], "expected an integer >= 1 or 'off', got '1_0'"),
    (["--hyperparams-dir", "{junk}"], "'--hyperparams-dir': is not a folder"),
]


@pytest.mark.parametrize(("args", "needle"), TRAIN_CASES,
                         ids=[" ".join(a)[:60] for a, _ in TRAIN_CASES])
def test_train_bad_input_is_one_line_and_leaves_nothing(
        files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        args: list[str], needle: str) -> None:
    out = tmp_path / "run"
    argv = ["--out", str(out), "--timesteps", "10", "--no-progress",
            *_fill(args, files)]
    status, err = _run("train", argv, capsys)
    _one_line(status, err, needle)
    assert not out.exists() and os.listdir(tmp_path) == []


@pytest.mark.parametrize(("args", "line"), [
    (["--timesteps", "-5"], "error: argument '--timesteps': must be an integer >= 1, got -5"),
    # after the environments were built: nothing more at interpreter exit (pymunk's ffi.gc)
    (["--timesteps", "5", "--hyperparams", "policy=NoSuchPolicy"],
     "error: argument '--hyperparams': Policy NoSuchPolicy unknown"),
], ids=["before-any-work", "after-the-environments"])
def test_train_subprocess_exit_status_and_a_single_line(tmp_path: Path, args: list[str],
                                                        line: str) -> None:
    """Through the interpreter: exit status 2, one stderr line, no folder, no warning."""
    res = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", "agents.train",
                          *args, "--out", str(tmp_path / "run")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.strip().splitlines() == [line]
    assert not (tmp_path / "run").exists()


def test_train_checks_hyperparameter_values_it_accepts() -> None:
    """The checks read YAML's ``1e-3`` string as the number it spells, keep ``lin_`` schedules
    and ``[n, episode]`` frequencies, and accept ``--eval-freq off`` (0)."""
    hp = train_config.check_algo_hyperparams("sac", {"learning_rate": "1e-3", "gamma": 1,
                                              "train_freq": [2, "episode"], "ent_coef": "auto_0.1"})
    assert hp["learning_rate"] == 0.001 and hp["gamma"] == 1.0
    assert hp["train_freq"] == (2, "episode") and hp["ent_coef"] == "auto_0.1"
    schedule = train_config.check_algo_hyperparams("ppo", {"clip_range": "lin_0.2"})["clip_range"]
    assert schedule(0.5) == pytest.approx(0.1)
    args = train.build_parser().parse_args(["--out", "x", "--eval-freq", "off"])
    assert args.eval_freq == 0


# --------------------------------------------------------------------------- agents.benchmark
BENCH_CASES = [
    (["--generators", ",,"], "'--generators'"),
    (["--generators", ""], "'--generators'"),
    (["--generators", "analytic,analytic"], "more than once"),
    (["--generators", "nope"], "unknown generating mechanism 'nope'"),
    (["--generators", "random:3"], "only sb3 takes an argument"),
    (["--generators", "sb3:"], "sb3 needs a model: sb3:PATH or sb3:NAME"),
    (["--generators", "sb3:{root}/missing.zip"], "no model file"),
    (["--generators", "sb3:{junk}"], "not a zip file"),
    (["--generators", "sb3:{truncated}"], "cannot load it as a sac model"),
    (["--generators", "sb3:{no_spaces}"], "cannot load it as a sac model"),
    (["--generators", "sb3:{bad_json_config}"], "not valid JSON"),
    (["--generators", "sb3:{model}", "--platforms", "manipulator"], "robots platform"),
    (["--platforms", ","], "'--platforms'"),
    (["--platforms", "mars"], "unknown platform 'mars'"),
    (["--platforms", "robots,robots"], "more than once"),
    (["--metrics", ";"], "'--metrics'"),
    (["--metrics", ""], "'--metrics'"),
    (["--metrics", "rotaton"], "'--metrics'"),
    (["--platforms", "robots", "--metrics", "rotation"], "nothing to run"),
    (["--seeds", "0"], "'--seeds'"),
    (["--seeds", "nan"], "--seeds"),
    (["--exposures", "0"], "'--exposures'"),
    (["--exposures", "-3"], "'--exposures'"),
    (["--seeds", str(10**9)], "'--seeds'"),  # a billion tasks: a range error, not a hang
    (["--exposures", str(10**9)], "'--exposures'"),
    (["--max-steps-per-subgoal", "0"], "'--max-steps-per-subgoal'"),
    (["--workers", "0"], "'--workers'"),
    (["--workers", "-1"], "'--workers'"),
    (["--workers", "2"], "'--workers'"),  # with the serial backend
    (["--address", "ray://x:1"], "'--address'"),
    (["--backend", "nope"], "'--backend'"),
    (["--granularity", "nope"], "--granularity"),
    (["--quick", "--seeds", "3"], "'--quick'"),
    (["--exposures", str(10**5 + 1)], "'--exposures': must be an integer in [1, 100000]"),
    (["--max-steps-per-subgoal", "99999999999999999999"],
     "'--max-steps-per-subgoal': must be an integer in [1, 100000], got 99999999999999999999"),
    (["--max-steps-per-subgoal", "100000000"], "'--max-steps-per-subgoal'"),
    (["--scenarios", "seed=3,line-up"], "'seed=3' comes before any scenario name"),
    (["--scenarios", "line-up:seed=3,n_objects=4,line-up:seed=3,n_objects=4"],
     "lists 'line-up:seed=3,n_objects=4' more than once"),
    (["--scenarios", "line-up:seed=3,n_objects=99"], "'--scenarios'"),
]


@pytest.mark.parametrize(("args", "needle"), BENCH_CASES,
                         ids=[" ".join(a)[:60] for a, _ in BENCH_CASES])
def test_benchmark_bad_input_is_one_line_and_leaves_nothing(
        files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        args: list[str], needle: str) -> None:
    out = tmp_path / "bench"
    argv = ["--out", str(out), "--platforms", "robots", "--generators", "analytic",
            "--seeds", "1", "--exposures", "1", "--backend", "serial",
            *_fill(args, files)]
    if "--quick" in args:  # --quick sets these itself
        argv = ["--out", str(out), "--backend", "serial", *args]
    if "--address" in args or "--backend" in args:
        argv.remove("serial")
        argv.remove("--backend")
    status, err = _run("benchmark", argv, capsys)
    _one_line(status, err, needle)
    assert not out.exists() and os.listdir(tmp_path) == []


def test_benchmark_keeps_its_progress_when_the_outputs_fail(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """The figure fails after the tasks ran: their job files stay (no figure claims a
    result), a plain re-run is refused, and --resume writes every output without running
    the tasks again."""
    out = tmp_path / "bench"
    argv = ["--out", str(out), "--platforms", "robots", "--generators", "analytic",
            "--seeds", "1", "--exposures", "1", "--backend", "serial"]
    rows = benchmark.run_benchmark(benchmark.build_tasks(["robots"], ["analytic"], None, 1, 1)[0],
                                   backend="serial")
    calls: list[int] = []

    def runner(*a: object, **k: object) -> list[dict[str, object]]:
        calls.append(1)
        return rows

    def failing_figure(*a: object, **k: object) -> None:
        raise ConfigurationError("the figure failed", argument="--out")

    monkeypatch.setattr(benchmark, "plot_growth", failing_figure)
    capsys.readouterr()
    assert benchmark.main(argv, runner=runner) == 2
    _one_line(2, capsys.readouterr().err.strip().splitlines(), "the figure failed")
    assert (out / "tasks").is_dir() and not (out / "library_growth.png").exists()
    monkeypatch.undo()
    assert benchmark.main(argv, runner=runner) == 2  # a non-empty folder: --resume or not
    assert "--resume" in capsys.readouterr().err
    assert benchmark.main([*argv, "--resume"], runner=runner) == 0
    assert calls == [1]  # the resume ran nothing again
    assert {"learning_curves.png", "library_growth.png", "results.csv", "results.md",
            "benchmark.json", "tasks"} <= {p.name for p in out.iterdir()}
    assert [p.name for p in tmp_path.iterdir()] == ["bench"]  # no staging folder left


@pytest.mark.parametrize(("args", "scenarios", "workers"), [
    (["--scenarios", "line-up:seed=3,n_objects=4"], {"line-up:seed=3,n_objects=4"}, None),
    (["--scenarios", "line-up:seed=3,n_objects=4,report-run1"],
     {"line-up:seed=3,n_objects=4", "report-run1"}, None),
    (["--workers", "1"], {"report-run1"}, 1),
], ids=["a-spec-with-its-comma", "a-spec-then-another", "serial-with-one-worker"])
def test_benchmark_takes_what_the_user_wrote(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             args: list[str], scenarios: set[str],
                                             workers: int | None) -> None:
    """A scenario spec's own comma is not a list separator; ``--backend serial --workers 1``
    is what the serial backend does, not an error."""
    seen: dict[str, object] = {}

    def runner(tasks: list[benchmark.Task], **kwargs: object) -> list[dict[str, object]]:
        seen.update(kwargs, scenarios={t.scenario for t in tasks})
        return []

    argv = ["--out", str(tmp_path / "bench"), "--platforms", "robots", "--generators",
            "analytic", "--metrics", "relative_displacement", "--seeds", "1", "--exposures", "1",
            "--backend", "serial", *args]
    assert benchmark.main(argv, runner=runner) == 0, capsys.readouterr().err
    assert seen["scenarios"] == scenarios and seen["workers"] == workers


# --------------------------------------------------------------------------- evaluate, diagnose
MODEL_CASES = [
    (["{model}", "--episodes", "0"], "'--episodes'"),
    (["{model}", "--episodes", "-3"], "'--episodes'"),
    (["{model}", "--episodes", "nan"], "--episodes"),
    (["{model}", "--seed", "-1"], "'--seed'"),
    (["{model}", "--seed", str(2**64)], "'--seed'"),
    (["{model}", "--threads", "0"], "'--threads'"),
    (["{model}", "--threads", "1000000"], "'--threads'"),
    (["{model}", "--episodes", "1_0"], "argument --episodes: expected an integer"),
    (["{model}", "--seed", "٣"], "argument --seed: expected an integer"),
    (["{model}", "--env-kwargs", "[1]"], "'--env-kwargs'"),
    (["{model}", "--env-kwargs", "{not json"], "'--env-kwargs'"),
    (["{model}", "--per-block-kwargs", "[1]"], "'--per-block-kwargs'"),
    (["", "--episodes", "1"], "'model'"),
    (["{root}/missing.zip"], "no model file"),
    (["{dir}"], "no model file"),
    (["--episodes", "1"], "required"),
]
EVALUATE_ONLY = [
    (["{model}", "--env-kwargs", '{"bogus": 1}'], "'--env-kwargs'"),
    (["{model}", "--env-kwargs", '{"granularity": "nope"}'], "granularity"),
    (["{model}", "--per-block-kwargs", '{"select": "x"}'], "not a per-block model"),
    (["{lonely}"], "config.json"),
    (["{junk}"], "not a zip file"),
    (["{truncated}"], "cannot load it as a sac model"),
    (["{no_spaces}"], "cannot load it as a sac model"),
    (["{list_config}"], "expected a JSON object"),
    (["{bad_json_config}"], "not valid JSON"),
    (["{unknown_env}"], "unknown environment 'Nope-v0'"),
    (["{other_platform}"], "robots platform"),
    (["{bad_scale}"], "per_robot_scale must be a finite number > 0"),
]
DIAGNOSE_ONLY = [(["{model}"], "not a per-block manipulator model"),
                 (["{bad_json_config}"], "not valid JSON")]
CASES = ([("evaluate", a, n) for a, n in MODEL_CASES + EVALUATE_ONLY]
         + [("diagnose", a, n) for a, n in MODEL_CASES + DIAGNOSE_ONLY])


@pytest.mark.parametrize(("cli", "args", "needle"), CASES,
                         ids=[f"{c}:{' '.join(a)[:50]}" for c, a, _ in CASES])
def test_model_commands_bad_input_is_one_line_and_leaves_nothing(
        files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        cli: str, args: list[str], needle: str) -> None:
    out = tmp_path / "result.json"
    status, err = _run(cli, [*_fill(args, files), "--out", str(out)], capsys)
    _one_line(status, err, needle)
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- output paths
OUT_KIND = {"train": "dir", "benchmark": "dir", "evaluate": "file", "diagnose": "file"}


def _argv(cli: str, out: str, files: dict[str, Path]) -> list[str]:
    """Arguments that would run (briefly) but for ``--out``, plus one that is also bad: the
    message must still be about ``--out``, checked first."""
    if cli == "train":
        return ["--out", out, "--timesteps", "10", "--algo", "a3c"]
    if cli == "benchmark":
        return ["--out", out, "--generators", ",,", "--backend", "serial"]
    return [str(files["root"] / "missing.zip"), "--out", out]


def _path_cases(tmp: Path, kind: str) -> list[tuple[str, str]]:
    a_file, a_dir = tmp / "a-file.json", tmp / "a-dir"
    a_file.write_text("{}")
    a_dir.mkdir()
    fifo = tmp / "fifo"
    os.mkfifo(fifo)
    cases = [("", "empty path"), (str(a_file / "x"), "is a file, not a directory"),
             (str(fifo), "is a FIFO"), (os.devnull, "is a device")]
    cases.append((str(a_dir), "is a directory") if kind == "file" else
                 (str(a_file), "is a file; expected a directory"))
    if Path("/proc").is_dir():  # unwritable even for root
        cases.append(("/proc/alice-gym-agents/out", "cannot write"))
    if os.geteuid() != 0:
        locked = tmp / "locked"
        locked.mkdir(mode=0o500)
        cases.append((str(locked / "out"), "cannot write"))
    return cases


@pytest.mark.parametrize("cli", sorted(OUT_KIND))
def test_every_out_is_checked_first_and_never_replaced(
        files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        cli: str) -> None:
    for out, needle in _path_cases(tmp_path, OUT_KIND[cli]):
        before = sorted(os.listdir(tmp_path))
        status, err = _run(cli, _argv(cli, out, files), capsys)
        _one_line(status, err, "'--out'")
        assert needle in err[0], (out, err)
        assert sorted(os.listdir(tmp_path)) == before, out
    assert stat.S_ISFIFO(os.stat(tmp_path / "fifo").st_mode)
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)
    assert (tmp_path / "a-file.json").read_text() == "{}"
    assert os.listdir(tmp_path / "a-dir") == []
    locked = tmp_path / "locked"
    if locked.exists():
        locked.chmod(0o700)
        shutil.rmtree(locked)


def test_model_output_is_written_through_a_symlink(files: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert evaluate.main([str(files["model"]), "--episodes", "1", "--out", str(link),
                          "--env-kwargs", '{"max_episode_steps": 5}']) == 0
    assert link.is_symlink() and json.loads(target.read_text())["episodes"] == 1


# --------------------------------------------------------------------------- the sb3 mechanism
@pytest.mark.parametrize("name", ["junk", "truncated", "no_spaces", "bad_json_config",
                                  "bad_scale"])
def test_sb3_mechanism_rejects_a_broken_model_when_it_is_built(files: dict[str, Path],
                                                               name: str) -> None:
    """``sb3:FILE`` (alice run, benchmark) fails with the project's error when the mechanism
    is built, before any loop starts."""
    from alice_gym.alice import generators

    with pytest.raises(ConfigurationError) as info:
        generators.from_spec(f"sb3:{files[name]}")
    assert "\n" not in str(info.value) and str(files[name].parent) in str(info.value)
    if name in ("junk", "truncated", "no_spaces"):  # the zip itself: load_model says so too
        with pytest.raises(ConfigurationError, match="zip|cannot load"):
            load_model(files[name], "sac")


def test_sb3_check_rejects_another_platform_before_the_loop(files: dict[str, Path]) -> None:
    import gymnasium as gym

    mechanism = SB3Generator(files["model"])
    env = gym.make("Jabberwocky-Manipulator-v0")
    with pytest.raises(ConfigurationError, match="robots platform"):
        mechanism.check(env)
    env.close()
    robots = gym.make("Jabberwocky-Robots-v0")
    mechanism.check(robots)  # the platform it was trained on
    robots.close()


def test_tqc_without_sb3_contrib_names_the_extra_for_training_and_loading(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """One helper (sb3_generator.algorithm_class) serves agents.train and load_model: without
    sb3-contrib, tqc is a configuration error that names the argument and the extra."""
    from agents.sb3_generator import algorithm_class

    monkeypatch.setitem(sys.modules, "sb3_contrib", None)  # import fails
    with pytest.raises(train_config.TrainConfigurationError, match=r"sb3-contrib.*\[rl\]") as exc:
        train_config.algo_class("tqc")
    assert exc.value.argument == "--algo"
    with pytest.raises(ConfigurationError, match="sb3-contrib") as exc2:
        algorithm_class("tqc")
    assert exc2.value.argument == "algo"
    with pytest.raises(ConfigurationError, match="unknown algorithm 'her'; valid: 'sac'"):
        algorithm_class("her")
    assert algorithm_class("sac").__name__ == "SAC"


SHIPPED_MISFITS = [
    ({"obs_mode": "pixels"}, "trained with obs_mode='state'; the environment has "
                             "obs_mode='pixels'"),
    ({"match_orientation": True}, "trained with match_orientation=False; the environment has "
                                  "match_orientation=True"),
]


@pytest.mark.parametrize(("env_kwargs", "needle"), SHIPPED_MISFITS,
                         ids=[next(iter(k)) for k, _ in SHIPPED_MISFITS])
def test_sb3_shipped_model_on_an_environment_that_does_not_fit(env_kwargs: dict[str, object],
                                                               needle: str) -> None:
    """``sb3:robots-commands`` where the observation or actions do not fit: one line naming
    the model and the mismatch, from ``check`` and from ``propose`` (not a reshape error)."""
    from alice_gym.suite.imitate import make_env

    mechanism = SB3Generator("robots-commands")
    env = make_env("robots", control="commands", **env_kwargs)
    try:
        for call in (lambda: mechanism.check(env), lambda: mechanism.propose(env, None)):
            with pytest.raises(ConfigurationError) as info:
                call()
            text = str(info.value)
            assert "\n" not in text and "robots-commands/model.zip" in text and needle in text
    finally:
        env.close()


@pytest.mark.parametrize("value", ["false", "true", 0, 1, None, [True]])
def test_sb3_deterministic_must_be_a_json_boolean(value: object) -> None:
    """``--generator-kwargs '{"deterministic": "false"}'`` was taken as True."""
    from alice_gym.alice import generators

    with pytest.raises(ConfigurationError, match="deterministic.*JSON boolean, true or false"):
        generators.from_spec("sb3:robots-commands", deterministic=value)
    assert generators.from_spec("sb3:robots-commands", deterministic=False).deterministic is False
