"""Train an SB3 agent (SAC, TD3, PPO; optionally with HER) on an alice-gym environment.

Read it top to bottom, CleanRL-style::

    python -m agents.train --env Jabberwocky-Robots-v0 --algo sac --her --seed 0 \\
        --timesteps 300000 --out runs/robots-sac-her \\
        --env-kwargs '{"granularity": "end", "imitator_start": "random"}' \\
        --hyperparams learning_rate=0.001 batch_size=256

1. The configuration is read and checked first, by :mod:`agents.train_config`
   (:func:`~agents.train_config.resolve_run`): the hyperparameters of
   ``agents/hyperparams/<algo>.yml`` (the RL Baselines3 Zoo's form), the
   ``--hyperparams`` overrides, the Zoo keys and the views; its docstring tells
   where each value comes from.  HER is on with ``--her``.  An override is
   ``KEY=VALUE`` (an algorithm argument or a Zoo key:
   ``vec_env_wrapper=agents.zoo.PerBlockView``, ``vec_env_wrapper=null``) or
   ``KEY.OPTION=VALUE``, one option of the class the entry's ``vec_env_wrapper``,
   ``env_wrapper`` or ``callback`` names (``vec_env_wrapper.auto_place=0``,
   ``callback.episodes=0``) or one entry of ``env_kwargs``, ``policy_kwargs`` or
   ``replay_buffer_kwargs``.
2. The run directory ``--out`` receives ``config.json`` (the resolved
   configuration), ``model.zip``, ``eval.csv`` (success rate, mean final metric,
   mean episode length at regular intervals, on fresh random imitator starts
   drawn from ``--eval-seed``, against environment steps and against
   ``sim_steps``, the physics control steps of the learner's environment steps,
   from ``info["sim_steps"]``; with the ``wall_time`` and this process's
   ``cpu_time`` in seconds, which on a shared machine is the fairer clock, and
   ``cpu_time_excl_eval``, the same without these evaluations themselves: what training
   to that step costs with ``--eval-freq off``),
   ``learning_curve.png``, ``final_eval.json``
   (the last evaluation, over ``--final-eval-episodes``) and TensorBoard logs in
   ``tb/`` when TensorBoard is importable.

Besides the success rate over every evaluation start, ``eval.csv`` gives
``feasible_fraction`` and ``success_rate_feasible``: with ``imitator_start="random"``
a start is *feasible* when the demonstrated displacements, replayed from it,
keep every target on the table (robots: at least half a robot from the edges,
within the position tolerance), and the success rate among feasible starts is
what a perfect policy could bring to 100%.

The run folder is an :class:`~alice_gym.core.outputs.OutputFolder`, locked while
the run writes to it.  A non-empty ``--out`` is refused unless ``--overwrite``
(replace it whole: no model of an earlier run is left beside the new
``config.json``) or ``--resume``.  At the first rollout start after every
``--save-freq`` environment steps (the last rollout's transitions stored and
learnt from; PPO's rollout buffer empty) a resume checkpoint is written to
``OUT/resume/step-N/``: ``model.zip`` and the replay buffer as SB3 saves them,
``run_state.npz`` and then ``state.json``, which completes it.  These two
(:func:`capture_run_state`; JSON and npz, no pickle) hold the counters and
``eval.csv`` rows so far, torch's, NumPy's and Python's global random states,
the model's counters, last observations, episode-information buffers, action
space generator and action noise, the training VecEnv's own data attributes
(a view's counters, buffers and generators) and, for each environment under
it, every wrapper's data attributes (TimeLimit's elapsed steps, Monitor's
episode rewards), its ``get_state()`` snapshot and its ``np_random``.
``eval.csv`` is rewritten atomically at each evaluation.  ``--resume`` checks
that ``config.json`` holds the same configuration (naming the first option that
differs), loads the last complete checkpoint, restores all of the above after
SB3's load (which reseeds everything with the run's seed) and learns on, the
episode in progress included, to the same total steps; a complete run removes
``OUT/resume/``.  SIGINT or SIGTERM keeps the last checkpoint and prints one
line with the command that resumes (exit status 130 or 143).

A resumed run is the uninterrupted run with the same options (``--save-freq``
and ``--threads`` included): the same ``eval.csv`` and ``final_eval.json``
(timesteps and metrics), the same final model, tensor for tensor (tested with
SIGKILL for SAC with HER through the per-robot view and for PPO).  What still
differs: the wall and CPU times; the TensorBoard logs (the resumed process
writes its own event file, and PPO's logging iteration counts from zero
again); a run on a CUDA device, which resumes on the CPU (CUDA's generators are
not saved).  The evaluation environment's state is not saved: every
evaluation episode reseeds it.  With the robots, a checkpoint's snapshot
rebuilds the physics space (dropping pymunk's solver caches), so a run with
checkpoints at other steps may differ from this one by rounding while robots
touch.  A checkpoint of an earlier agents.train (``state.json`` version 1,
without ``run_state``) still resumes, reseeded as before and not identically.
SB3's logger writes TensorBoard logs to ``OUT/tb/`` when TensorBoard is
importable and nothing otherwise.

A bad configuration exits with status 2 and a one-line message, and leaves no run
folder behind: every option is checked, and the environments and the model are
built, before ``--out`` is created.  That covers an unknown algorithm or
environment, a missing ``--hyperparams-dir`` (or ``<algo>.yml`` in it), malformed
YAML, an unknown hyperparameter or one of the wrong type or range
(``gamma=abc``, ``vec_env_wrapper.scale=-1``, ``policy_kwargs=[64]``), ``--timesteps``,
``--n-envs`` (at most 256), ``--threads`` (at most 256), ``--eval-episodes`` and
``--final-eval-episodes`` below 1, a negative ``--eval-freq`` (``0`` or ``off``:
only the final evaluation), a seed outside ``[0, 2**31 - 1]``, a ``buffer_size``
above :data:`~agents.train_config.MAX_BUFFER_SIZE` (ten million transitions), an
``--init-model`` that is missing, not a zip or of other spaces, and environment
arguments whose observations the model or the view cannot take (one action is
tried on an evaluation start first).
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import io
import json
import math
import shlex
import shutil
import sys
import time
import zipfile
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from matplotlib.figure import Figure
from tqdm import tqdm

import alice_gym  # noqa: F401  (registers the environment ids)
from agents import SEED_MAX, CliParser, cli_main
from agents.mixture import suite_envs, suite_policy
from agents.per_block import PerBlockPolicy, PerBlockVecEnv, prefill_with_scripted
from agents.per_block_commands import PerBlockCommandPolicy, PerBlockCommandVecEnv
from agents.per_robot import PerRobotPolicy, PerRobotVecEnv
from agents.sets import MaskedHerReplayBuffer, SetExtractor
from agents.train_config import (
    ALGOS,
    HYPERPARAMS_DIR,
    MAX_N_ENVS,
    MAX_THREADS,
    TrainConfigurationError,
    algo_class,
    resolve_run,
)
from alice_gym.core.errors import AliceGymError
from alice_gym.core.io import atomic_write_text, check_out, load_json_file
from alice_gym.core.numeric import int_option
from alice_gym.core.outputs import LOCK_NAME, Interrupted, OutputFolder, interruptible
from alice_gym.core.solver import ideal_targets
from alice_gym.core.validate import check_int

__all__ = ["start_is_feasible", "FeasibleStarts", "make_env", "evaluate", "init_from_model",
           "make_callbacks", "plot_learning_curve", "build_parser", "check_args", "build_envs",
           "build_model", "train", "main", "capture_run_state", "restore_run_state"]


# --------------------------------------------------------------------------- environments
def start_is_feasible(env: gym.Env[Any, Any]) -> bool:
    """Whether the episode's targets, chained from its start, all stay reachable on the table.

    Replays the demonstrated effects with :func:`alice_gym.core.solver.ideal_targets`
    from the episode's start as if each sub-goal were met exactly, and checks that
    every target lies inside the table by at least half the object's footprint
    (within the position tolerance).  Call right after ``reset``.
    """
    u: Any = env.unwrapped
    poses = np.asarray(u.get_state()["start"], dtype=np.float64)
    half = 0.5 * np.max(u.footprints, axis=1)
    size = getattr(u.embodiment, "robot_size", None)
    if size is not None:
        half = np.full(u.n_objects, 0.5 * float(size))
    slack = u.position_tolerance
    sub = u.subgoals.poses
    for k in range(len(sub)):
        targets = ideal_targets(u.metric_spec, sub[k - 1] if k else sub[0], sub[k], poses)
        x, y = targets[:, 0], targets[:, 1]
        if (np.any(x < half - slack) or np.any(y < half - slack)
                or np.any(x > u.workspace.width - half + slack)
                or np.any(y > u.workspace.height - half + slack)):
            return False
        poses = targets
    return True


class FeasibleStarts(gym.Wrapper[Any, Any, Any, Any]):
    """Redraw random starts (up to 1000 times) until :func:`start_is_feasible` holds."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """Reset, redrawing the start until it is feasible."""
        obs, info = self.env.reset(seed=seed, options=options)
        for _ in range(1000):
            if start_is_feasible(self.env):
                break
            obs, info = self.env.reset(options=options)
        return obs, info


def make_env(env_id: str, env_kwargs: dict[str, Any], feasible_starts: bool = False) -> gym.Env[Any, Any]:
    """``gym.make`` with the given kwargs, monitored; optionally only feasible random starts."""
    from stable_baselines3.common.monitor import Monitor

    env = gym.make(env_id, **env_kwargs)
    if feasible_starts:
        env = FeasibleStarts(env)
    return Monitor(env, info_keywords=("is_success",))


# --------------------------------------------------------------------------- evaluation
def evaluate(model: Any, env: gym.Env[Any, Any], episodes: int, seed: int,
             deterministic: bool = True) -> dict[str, float]:
    """Episodes on starts drawn from ``seed, seed + 1, ...``: the policy's deterministic
    action, or with ``deterministic=False`` a sample from its action distribution (SB3's
    ``predict(deterministic=False)``; torch's generator is seeded with ``seed`` first, so a
    stochastic evaluation repeats too)."""
    if not deterministic:
        import torch

        torch.manual_seed(seed)
    successes, finals, lengths, feasible, feasible_successes = [], [], [], 0, 0
    placed: list[int] = []
    u: Any = env.unwrapped
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        ok_start = start_is_feasible(env)
        done, length = False, 0
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, _, terminated, truncated, info = env.step(action)
            length += 1
            done = terminated or truncated
        success = bool(info.get("is_success", False))
        successes.append(success)
        finals.append(float(sum(info["metric_values"].values())))
        placed.append(sum(
            p <= u.position_tolerance and a <= u.angle_tolerance
            for p, a in zip(info["position_errors"].values(), info["angle_errors"].values())))
        lengths.append(length)
        feasible += ok_start
        feasible_successes += ok_start and success
    return {
        "success_rate": float(np.mean(successes)),
        "mean_final_metric": float(np.mean(finals)),
        "mean_episode_length": float(np.mean(lengths)),
        "feasible_fraction": feasible / episodes,
        "success_rate_feasible": (feasible_successes / feasible) if feasible else float("nan"),
        "mean_objects_within_tolerance": float(np.mean(placed)),
    }


def init_from_model(model: Any, path: Path) -> None:
    """Start ``model`` from a saved model zip's parameters (``--init-model``).

    The network and optimiser states (``set_parameters``) and the other saved
    torch variables, SAC's learned entropy coefficient ``log_ent_coef`` among
    them.  ``set_parameters`` alone leaves that coefficient at its initial value
    (1.0 with ``ent_coef: auto``), hundreds of times the trained one, and the
    first gradient steps then push the trained policy towards maximum entropy.
    The replay buffer is not restored.  Like every model load, this unpickles
    the zip's data: pass only files you trust.
    """
    from stable_baselines3.common.save_util import load_from_zip_file
    from stable_baselines3.common.utils import get_device

    _, params, variables = load_from_zip_file(str(path), device=get_device("cpu"))
    if params is None:
        raise ValueError("the file holds no parameters")
    model.set_parameters(params, exact_match=True, device="cpu")
    for name, value in (variables or {}).items():
        if value is None:
            continue
        target = model
        *parents, leaf = name.split(".")
        for part in parents:
            target = getattr(target, part)
        current = getattr(target, leaf, None)
        if current is None or not hasattr(current, "data"):
            raise ValueError(f"the model has no torch variable {name!r} to restore")
        if tuple(current.shape) != tuple(value.shape):
            raise ValueError(f"torch variable {name!r} has shape {tuple(value.shape)}, the model "
                             f"{tuple(current.shape)}")
        current.data = value.data.to(current.device)


#: the columns of ``eval.csv``
EVAL_FIELDS = ("timesteps", "sim_steps", "success_rate", "mean_final_metric",
               "mean_episode_length", "feasible_fraction", "success_rate_feasible",
               "mean_objects_within_tolerance", "wall_time", "env_steps", "cpu_time",
               "cpu_time_excl_eval")


def _eval_line(row: dict[str, Any]) -> str:
    """The progress line printed after an evaluation."""
    return (f"[eval] {row['timesteps']} steps: success {row['success_rate']:.2f} "
            f"(feasible starts {row['success_rate_feasible']:.2f}), final metric "
            f"{row['mean_final_metric']:.4f} m, objects within tolerance "
            f"{row['mean_objects_within_tolerance']:.2f}, {row['wall_time']:.0f} s")


def make_callbacks(model_env_steps: int, args: argparse.Namespace, eval_env: gym.Env[Any, Any],
                   out: Path, factor: int = 1, wrap: Any = None, offset: int = 0,
                   unseen: Any = None) -> Any:
    """The progress-bar and periodic-evaluation callbacks.

    ``factor`` is the number of learner transitions per environment step (``N``
    with the per-robot view); ``wrap`` turns the model into the policy evaluated;
    ``offset`` environment steps were taken before learning (scripted episodes)
    and count in the reported timesteps.  ``unseen``, if given, returns the
    environment steps taken so far that the learner did not see (the per-block
    view's scripted prefixes); they count too, and learning stops once
    ``model_env_steps`` steps are reached in all.  The evaluator also writes the
    resume checkpoints, at the first rollout start after every ``--save-freq``
    environment steps (:func:`save_checkpoint`); :meth:`restore` before learning
    continues a checkpoint's counters and ``eval.csv`` rows.
    """
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    def hidden() -> int:
        return int(unseen()) if unseen is not None else 0

    class ProgressBar(BaseCallback):
        """A tqdm bar over environment steps (SB3's own needs ``rich``); stops learning at
        the budget when some steps are unseen by the learner."""

        def _on_training_start(self) -> None:
            self.shown = min(self.num_timesteps // factor + hidden(), model_env_steps)
            self.bar = tqdm(total=model_env_steps, initial=self.shown, unit="step",
                            dynamic_ncols=True, disable=args.no_progress)

        def _on_step(self) -> bool:
            taken = self.num_timesteps // factor + hidden()
            self.bar.update(min(taken, model_env_steps) - self.shown)
            self.shown = min(taken, model_env_steps)
            return unseen is None or taken < model_env_steps

        def _on_training_end(self) -> None:
            self.bar.close()

    class Evaluate(_Evaluations, BaseCallback):
        """The SB3 callback of :class:`_Evaluations`."""

        def _on_training_start(self) -> None:
            self.begin()

        def _on_step(self) -> bool:
            self.advance(self.locals.get("infos") or ())  # one per learner transition
            return True

        def _on_rollout_start(self) -> None:
            self.checkpoint()

    evaluator = Evaluate()
    evaluator.ctx = _EvalContext(args, eval_env, out, factor, wrap, offset, hidden,
                                 model_env_steps)
    return CallbackList([ProgressBar(), evaluator]), evaluator


@dataclass
class _EvalContext:
    """What the evaluations of a run need (see :func:`make_callbacks`)."""

    args: argparse.Namespace
    eval_env: Any
    out: Path
    factor: int
    wrap: Any
    offset: int
    hidden: Any
    budget: int


class _Evaluations:
    """Every ``--eval-freq`` environment steps: evaluate, add a row to eval.csv (rewritten
    atomically), keep the best and the latest model (and, with ``--checkpoints``, each
    one); at the first rollout start after every ``--save-freq`` steps: a resume checkpoint.  Mixed into an SB3 callback
    (``model`` and ``num_timesteps`` are the callback's)."""

    fields = EVAL_FIELDS
    ctx: _EvalContext
    model: Any
    num_timesteps: int
    restored: dict[str, Any] | None = None

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from a checkpoint's ``state.json`` (:func:`save_checkpoint`)."""
        self.restored = state

    def begin(self) -> None:
        """At the start of learning: the counters (a checkpoint's, on a resume), eval.csv."""
        state, args = self.restored or {}, self.ctx.args
        self.t0 = time.perf_counter() - float(state.get("wall_time", 0.0))
        # this process's CPU time (fair on a shared machine), the run's so far added
        self.cpu0 = time.process_time() - float(state.get("cpu_time", 0.0))
        self.eval_cpu = float(state.get("eval_cpu", 0.0))  # of which spent in evaluations
        self.sim_steps = float(state.get("sim_steps", 0.0))  # the learner's physics steps
        self.env_steps = float(state.get("env_steps", 0.0))  # the real environment's steps
        self.next_eval = int(state.get("next_eval", args.eval_freq))
        self.next_save = int(state.get("next_save", getattr(args, "save_freq", 0)))
        self.best = float(state.get("best", -1.0))
        self.rows: list[dict[str, Any]] = list(state.get("rows", []))
        _write_eval_csv(self.ctx.out, self.rows)

    def steps(self) -> int:
        """Environment steps so far, as the rows count them."""
        return self.num_timesteps // self.ctx.factor + self.ctx.offset + self.ctx.hidden()

    def record(self, episodes: int) -> dict[str, Any]:
        """Evaluate on ``episodes`` starts; the row (added to eval.csv), models saved."""
        ctx, out = self.ctx, self.ctx.out
        policy = ctx.wrap(self.model) if ctx.wrap is not None else self.model
        start = time.process_time()
        row = {"timesteps": self.steps(),
               "env_steps": int(round(self.env_steps)) + ctx.offset + ctx.hidden(),
               "sim_steps": int(round(self.sim_steps)),
               **evaluate(policy, ctx.eval_env, episodes, ctx.args.eval_seed)}
        end = time.process_time()
        self.eval_cpu += end - start
        row.update(wall_time=round(time.perf_counter() - self.t0, 1),
                   cpu_time=round(end - self.cpu0, 1),
                   cpu_time_excl_eval=round(end - self.cpu0 - self.eval_cpu, 1))
        self.rows.append({f: row[f] for f in self.fields})
        _write_eval_csv(out, self.rows)
        if row["success_rate"] > self.best:
            self.best = row["success_rate"]
            _save_model(self.model, out / "best_model.zip")
        _save_model(self.model, out / "model.zip")  # the latest, should the run stop early
        if ctx.args.checkpoints:
            (out / "checkpoints").mkdir(exist_ok=True)
            _save_model(self.model, out / "checkpoints" / f"model-{row['timesteps']}.zip")
        tqdm.write(_eval_line(row))
        return row

    def state(self) -> dict[str, Any]:
        """The counters a resume continues (``state.json`` of a checkpoint)."""
        return {"num_timesteps": int(self.num_timesteps), "prefix_steps": self.ctx.hidden(),
                "scripted_steps": self.ctx.offset, "rows": self.rows, "best": self.best,
                "next_eval": self.next_eval, "next_save": self.next_save,
                "sim_steps": self.sim_steps, "env_steps": self.env_steps,
                "eval_cpu": self.eval_cpu, "wall_time": time.perf_counter() - self.t0,
                "cpu_time": time.process_time() - self.cpu0}

    def advance(self, infos: Any) -> None:
        """After a learner step: count its steps, evaluate when due."""
        factor, args = self.ctx.factor, self.ctx.args
        self.sim_steps += sum(float(i.get("sim_steps", 1)) for i in infos) / factor
        self.env_steps += sum(float(i.get("env_steps", 1)) for i in infos) / factor
        if args.eval_freq > 0 and self.steps() >= self.next_eval:
            self.next_eval += args.eval_freq
            self.record(args.eval_episodes)

    def checkpoint(self) -> None:
        """At the start of a rollout (the last one's transitions stored and learnt from,
        PPO's rollout buffer empty): a resume checkpoint when ``--save-freq`` steps are due
        (none once the budget is reached: the run ends within this rollout)."""
        save_freq, ctx = getattr(self.ctx.args, "save_freq", 0), self.ctx
        if self.num_timesteps // ctx.factor + ctx.hidden() >= ctx.budget:
            return
        if save_freq > 0 and self.steps() >= self.next_save:
            while self.next_save <= self.steps():
                self.next_save += save_freq
            save_checkpoint(self.model, self.ctx.out, self.state())


def _write_eval_csv(out: Path, rows: list[dict[str, Any]]) -> None:
    """``eval.csv``: the header and ``rows``, written atomically."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\r\n")
    writer.writerow(EVAL_FIELDS)
    for row in rows:
        writer.writerow([row[f] for f in EVAL_FIELDS])
    atomic_write_text(out / "eval.csv", buffer.getvalue())


#: the resume checkpoints of a run folder: ``resume/step-<learner steps>/``
RESUME_DIR = "resume"
CHECKPOINT_FORMAT = "alice-gym-train-checkpoint"


def save_checkpoint(model: Any, out: Path, state: dict[str, Any]) -> Path:
    """A resume checkpoint in ``out/resume/step-N/``: ``model.zip`` and (off-policy)
    ``replay_buffer.pkl`` as SB3 saves them, ``run_state.npz`` (the arrays of
    :func:`capture_run_state`), then ``state.json`` (the counters, the ``eval.csv`` rows so
    far and the rest of the run state), which completes it; the older checkpoints are
    removed."""
    folder = out / RESUME_DIR / f"step-{int(state['num_timesteps']):012d}"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    _save_model(model, folder / "model.zip")
    if hasattr(model, "save_replay_buffer"):
        tmp = folder / "replay_buffer.partial.pkl"
        model.save_replay_buffer(tmp)
        tmp.replace(folder / "replay_buffer.pkl")
    run_state, arrays = capture_run_state(model, _base_vec_env(model.get_env()))
    with open(folder / "run_state.partial.npz", "wb") as handle:
        np.savez(handle, **arrays)  # type: ignore[arg-type]
    (folder / "run_state.partial.npz").replace(folder / "run_state.npz")
    _write_json(folder / "state.json", {"format": CHECKPOINT_FORMAT, "version": 2, **state,
                                        "run_state": run_state})
    for old in (out / RESUME_DIR).iterdir():
        if old != folder:
            shutil.rmtree(old, ignore_errors=True)
    return folder


def last_checkpoint(out: Path) -> Path | None:
    """The newest complete checkpoint of ``out`` (one with its ``state.json``), or None."""
    found = sorted(p for p in (out / RESUME_DIR).glob("step-*") if (p / "state.json").is_file())
    return found[-1] if found else None


# --------------------------------------------------------------------------- resume state
#: the model attributes a resume continues (SB3's load restores some of them, not all)
_MODEL_ATTRS = ("num_timesteps", "_episode_num", "_n_updates", "_current_progress_remaining",
                "_last_obs", "_last_original_obs", "_last_episode_starts", "ep_info_buffer",
                "ep_success_buffer")


def _encode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    """``value`` as JSON data, its NumPy arrays moved to ``arrays`` (saved as npz, no pickle).

    Numbers, strings, None, lists, tuples, dicts (any hashable encodable keys, order kept),
    deques, NumPy arrays and scalars and NumPy random generators; anything else is a
    TypeError."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (np.ndarray, np.generic)):
        if np.asarray(value).dtype.hasobject:
            raise TypeError("an object array")
        name = f"a{len(arrays)}"
        arrays[name] = np.asarray(value)
        return {"__array__": name, "scalar": isinstance(value, np.generic)}
    if isinstance(value, np.random.Generator):
        return {"__generator__": _encode(value.bit_generator.state, arrays)}
    if isinstance(value, (list, tuple)):
        items = [_encode(v, arrays) for v in value]
        return items if isinstance(value, list) else {"__tuple__": items}
    if isinstance(value, deque):
        return {"__deque__": [_encode(v, arrays) for v in value], "maxlen": value.maxlen}
    if isinstance(value, dict):
        return {"__dict__": [[_encode(k, arrays), _encode(v, arrays)] for k, v in value.items()]}
    raise TypeError(f"cannot save a {type(value).__name__}")


def _decode(value: Any, arrays: Any) -> Any:
    """The inverse of :func:`_encode` (``arrays``: the loaded npz)."""
    if isinstance(value, list):
        return [_decode(v, arrays) for v in value]
    if not isinstance(value, dict):
        return value
    if "__array__" in value:
        array = np.array(arrays[value["__array__"]])
        return array[()] if value["scalar"] else array
    if "__generator__" in value:
        state = _decode(value["__generator__"], arrays)
        generator = np.random.Generator(getattr(np.random, state["bit_generator"])())
        generator.bit_generator.state = state
        return generator
    if "__tuple__" in value:
        return tuple(_decode(v, arrays) for v in value["__tuple__"])
    if "__deque__" in value:
        return deque((_decode(v, arrays) for v in value["__deque__"]), maxlen=value["maxlen"])
    return {_decode(k, arrays): _decode(v, arrays) for k, v in value["__dict__"]}


def _data_attributes(obj: Any, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The attributes of ``obj`` that :func:`_encode` takes (its counters, buffers, arrays and
    random generators), encoded; the others (environments, spaces, options) are left out."""
    found: dict[str, Any] = {}
    for name, value in vars(obj).items():
        try:  # an array of a value that fails half-way stays unused in ``arrays``
            found[name] = _encode(value, arrays)
        except TypeError:
            continue
    return found


def _base_vec_env(venv: Any) -> Any:
    """The VecEnv under SB3's own VecEnv wrappers (``VecTransposeImage``: stateless)."""
    while hasattr(venv, "venv"):
        venv = venv.venv
    return venv


def _gym_envs(train_env: Any) -> list[Any]:
    """The gymnasium environments under the training VecEnv (a DummyVecEnv or a view)."""
    return list(train_env.envs) if hasattr(train_env, "envs") else [train_env.env]


def _env_state(env: Any, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """One training environment: each wrapper's data attributes (TimeLimit's elapsed steps,
    Monitor's episode rewards, ...), the environment's snapshot (``get_state``) and its
    ``np_random``."""
    layers = []
    while isinstance(env, gym.Wrapper):
        layers.append(_data_attributes(env, arrays))
        env = env.env
    rng = getattr(env, "_np_random", None)
    return {"wrappers": layers, "snapshot": _encode(env.get_state(), arrays),
            "needs_reset": bool(getattr(env, "_needs_reset", False)),
            "np_random": None if rng is None else _encode(rng, arrays)}


def _set_env_state(env: Any, saved: dict[str, Any], arrays: Any) -> None:
    """Restore :func:`_env_state` into ``env``."""
    for layer in saved["wrappers"]:
        for name, value in layer.items():
            setattr(env, name, _decode(value, arrays))
        env = env.env
    if saved["np_random"] is not None:
        env.np_random = _decode(saved["np_random"], arrays)
    env.set_state(_decode(saved["snapshot"], arrays))
    env._needs_reset = saved["needs_reset"]


def capture_run_state(model: Any, train_env: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Everything the rest of a run depends on besides SB3's model and replay buffer files:
    ``(JSON data, arrays for an npz)``.

    The global random states (torch's CPU generator, NumPy's, Python's), the model's counters,
    last observations and episode-information buffers, its action space's and action noise's
    state, the training VecEnv's own attributes and each of its environments
    (:func:`_env_state`).  Taken at a rollout boundary, where PPO's rollout buffer is empty."""
    import random

    import torch

    arrays: dict[str, np.ndarray] = {"torch_rng": torch.get_rng_state().numpy().astype(np.uint8)}
    space_rng = getattr(model.action_space, "_np_random", None)
    data = {
        "numpy_rng": _encode(np.random.get_state(), arrays),  # noqa: NPY002  (SB3 draws from it)
        "python_rng": _encode(random.getstate(), arrays),
        "model": {name: _encode(getattr(model, name), arrays) for name in _MODEL_ATTRS},
        "action_space_rng": None if space_rng is None else _encode(space_rng, arrays),
        "action_noise": (None if model.action_noise is None
                         else _data_attributes(model.action_noise, arrays)),
        "vec_env": _data_attributes(train_env, arrays),
        "envs": [_env_state(env, arrays) for env in _gym_envs(train_env)],
    }
    return data, arrays


def restore_run_state(model: Any, train_env: Any, data: dict[str, Any], arrays: Any) -> None:
    """Restore :func:`capture_run_state` after SB3's load (which reseeds everything): the
    training then continues exactly where the checkpoint was taken."""
    import random

    import torch

    for name, value in data["model"].items():
        setattr(model, name, _decode(value, arrays))
    if data["action_space_rng"] is not None:
        model.action_space._np_random = _decode(data["action_space_rng"], arrays)
    for name, value in (data["action_noise"] or {}).items():
        setattr(model.action_noise, name, _decode(value, arrays))
    for name, value in data["vec_env"].items():
        setattr(train_env, name, _decode(value, arrays))
    for env, saved in zip(_gym_envs(train_env), data["envs"], strict=True):
        _set_env_state(env, saved, arrays)
    torch.set_rng_state(torch.from_numpy(np.array(arrays["torch_rng"], dtype=np.uint8)))
    np.random.set_state(_decode(data["numpy_rng"], arrays))  # noqa: NPY002
    random.setstate(_decode(data["python_rng"], arrays))


def _save_model(model: Any, path: Path) -> None:
    """``model.save`` to a temporary name, then renamed: a reader never sees half a zip."""
    tmp = path.with_name(path.stem + ".partial.zip")
    model.save(tmp)
    tmp.replace(path)


def plot_learning_curve(out: Path, title: str) -> None:
    """``learning_curve.png`` from ``eval.csv`` (matplotlib, Agg backend)."""
    with open(out / "eval.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    steps = [int(r["timesteps"]) for r in rows]
    if all(r.get("env_steps") not in (None, "") for r in rows):  # older eval.csv files lack it
        steps = [int(r["env_steps"]) for r in rows]  # a view's step may take several
    fig = Figure(figsize=(14, 3.8))
    ax1, ax2, ax3 = fig.subplots(1, 3)
    ax1.plot(steps, [float(r["success_rate"]) for r in rows], "o-", label="all random starts")
    ax1.plot(steps, [float(r["success_rate_feasible"]) for r in rows], "s--", label="feasible starts")
    ax1.set(xlabel="environment steps", ylabel="success rate", ylim=(-0.02, 1.02))
    ax1.legend()
    ax2.plot(steps, [float(r["mean_final_metric"]) for r in rows], "o-")
    ax2.set(xlabel="environment steps", ylabel="mean final metric (m)", yscale="log")
    if all(r.get("sim_steps") not in (None, "") for r in rows):  # older eval.csv files lack it
        ax3.plot([int(r["sim_steps"]) for r in rows], [float(r["success_rate"]) for r in rows],
                 "o-")
    ax3.set(xlabel="physics control steps (sim_steps)", ylabel="success rate", ylim=(-0.02, 1.02))
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=110)


# --------------------------------------------------------------------------- main
def _eval_freq(text: str) -> int:
    """``--eval-freq``: an integer, or ``off`` (0: only the final evaluation)."""
    if text.strip().lower() == "off":
        return 0
    try:
        return int_option(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 or 'off', got {text!r:.40}") from None


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = CliParser(prog="python -m agents.train", description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Jabberwocky-Robots-v0")
    p.add_argument("--algo", default="sac", help=f"{', '.join(ALGOS)}")
    p.add_argument("--her", action="store_true", help="HerReplayBuffer (off-policy algorithms)")
    p.add_argument("--seed", type=int_option, default=0, help=f"in [0, {SEED_MAX}]")
    p.add_argument("--timesteps", type=int_option, default=None,
                   help="at least 1 (default: n_timesteps of the YAML)")
    p.add_argument("--out", required=True, help="the run folder")
    p.add_argument("--env-kwargs", default="{}", help="JSON object of constructor kwargs")
    p.add_argument("--scenario", default=None,
                   help="a scenario or task family spec (alice-gym scenarios lists them); "
                        "the same as --env-kwargs '{\"scenario\": ...}'")
    p.add_argument("--variant", default=None,
                   help="an environment variant (Demo, TestStart, TestFootprint, TestDynamics, "
                        "TestJitter, TestCount, TestAll); the same as --env-kwargs "
                        "'{\"variant\": ...}'")
    p.add_argument("--scenarios", default=None,
                   help="train on a mixture of task families (comma-separated, or 'all'), one "
                        "count-free per-object policy (agents/mixture.py); each episode draws "
                        "a family, a seed, a count and a variant, from random starts")
    p.add_argument("--n-objects", default=None, metavar="N|LOW-HIGH",
                   help="with --scenarios: the object counts drawn (within each family's range; "
                        "default: each family's own count)")
    p.add_argument("--variants", default=None,
                   help="with --scenarios: the variants drawn, comma-separated (Demo, "
                        "TestStart, TestFootprint, TestDynamics, TestJitter; default Demo)")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE",
                   help="override the YAML entry, values parsed as YAML, in order: KEY=VALUE sets "
                        "an algorithm argument or a Zoo key (learning_rate=0.001, "
                        "vec_env_wrapper=agents.zoo.PerBlockView, vec_env_wrapper=null); "
                        "KEY.OPTION=VALUE sets one option of the class the entry's "
                        "vec_env_wrapper, env_wrapper or callback names "
                        "(vec_env_wrapper.auto_place=0, callback.episodes=0) or one entry of "
                        "env_kwargs, policy_kwargs or replay_buffer_kwargs")
    p.add_argument("--hyperparams-dir", default=str(HYPERPARAMS_DIR),
                   help="a folder holding <algo>.yml")
    p.add_argument("--eval-freq", type=_eval_freq, default=10_000,
                   help="env steps between evaluations, at least 1 (0 or 'off': only the "
                        "final one)")
    p.add_argument("--eval-episodes", type=int_option, default=20, help="at least 1")
    p.add_argument("--final-eval-episodes", type=int_option, default=100, help="at least 1")
    p.add_argument("--eval-seed", type=int_option, default=10_000, help=f"in [0, {SEED_MAX}]")
    p.add_argument("--n-envs", type=int_option, default=None, help=f"in [1, {MAX_N_ENVS}]")
    p.add_argument("--threads", type=int_option, default=1, help=f"torch threads, in [1, {MAX_THREADS}]")
    p.add_argument("--init-model", default=None,
                   help="start from the parameters of this model zip (same algorithm and "
                        "spaces; its steps do not count here); unpickles code: trust the file")
    p.add_argument("--checkpoints", action="store_true",
                   help="also keep the model of every evaluation as checkpoints/model-<steps>.zip "
                        "(to evaluate it again on more starts)")
    p.add_argument("--save-freq", type=_eval_freq, default=10_000,
                   help="env steps between resume checkpoints in OUT/resume/ (model, replay "
                        "buffer, random and environment states, eval.csv rows; taken at the "
                        "next rollout start), at least 1 (0 or 'off': none)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint (same options)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out whole")
    p.add_argument("--no-progress", action="store_true")
    return p


def check_args(args: argparse.Namespace) -> Path:
    """Check the command line's own values before any work (``--out`` first); the run folder."""
    out = check_out(args.out, kind="dir")
    if args.timesteps is not None:
        check_int(args.timesteps, "--timesteps", 1)
    if args.n_envs is not None:
        check_int(args.n_envs, "--n-envs", 1, MAX_N_ENVS)
    check_int(args.threads, "--threads", 1, MAX_THREADS)
    if isinstance(args.eval_freq, bool) or not isinstance(args.eval_freq, int) or args.eval_freq < 0:
        raise TrainConfigurationError(f"must be an integer >= 1, or 0 or 'off' (only the final "
                                      f"evaluation), got {args.eval_freq!r}", argument="--eval-freq")
    save_freq = getattr(args, "save_freq", 0)
    if isinstance(save_freq, bool) or not isinstance(save_freq, int) or save_freq < 0:
        raise TrainConfigurationError(f"must be an integer >= 1, or 0 or 'off' (no resume "
                                      f"checkpoints), got {save_freq!r}", argument="--save-freq")
    check_int(args.eval_episodes, "--eval-episodes", 1)
    check_int(args.final_eval_episodes, "--final-eval-episodes", 1)
    check_int(args.seed, "--seed", 0, SEED_MAX)
    check_int(args.eval_seed, "--eval-seed", 0, SEED_MAX)
    if not str(args.hyperparams_dir).strip():
        raise TrainConfigurationError("is an empty path; give a folder holding <algo>.yml",
                                      argument="--hyperparams-dir")
    if args.init_model is not None:
        init = str(args.init_model)
        if not init.strip():
            raise TrainConfigurationError("is an empty path; give a model zip",
                                          argument="--init-model")
        if not Path(init).is_file():
            raise TrainConfigurationError(f"no model file at {init!r}", argument="--init-model")
        if not zipfile.is_zipfile(init):
            raise TrainConfigurationError(f"{init!r} is not a zip file (a model zip written by "
                                          "agents.train)", argument="--init-model")
    return out


def build_envs(run: dict[str, Any]) -> tuple[Any, gym.Env[Any, Any]]:
    """The training environment (vectorised, through the run's view) and the evaluation one.

    Raises:
        TrainConfigurationError: naming ``--env-kwargs`` when the environment rejects them.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    env_id, env_kwargs, feasible = run["env"], run["env_kwargs"], run["feasible_starts"]
    made: list[Any] = []
    if run.get("suite") is not None:
        return suite_envs(run)
    try:
        if run["per_robot"]:  # one environment seen as N single-robot environments
            made.append(make_env(env_id, env_kwargs, feasible))
            train_env: Any = PerRobotVecEnv(made[-1], run["per_robot_scale"])
        elif run["per_block"]:  # one block at a time (agents/per_block.py)
            made.append(make_env(env_id, env_kwargs, feasible))
            train_env = PerBlockVecEnv(made[-1], **run["per_block_kwargs"])
        elif run["per_block_commands"]:  # every block its own goal (agents/per_block_commands.py)
            made.append(make_env(env_id, env_kwargs, feasible))
            train_env = PerBlockCommandVecEnv(made[-1], **run["per_block_commands_kwargs"])
        else:
            train_env = DummyVecEnv([lambda: make_env(env_id, env_kwargs, feasible)] * run["n_envs"])
        made[:] = [train_env]
        made.append(gym.make(env_id, **env_kwargs))
    except BaseException as exc:
        for env in made:
            env.close()
        if isinstance(exc, (TypeError, ValueError)) and not isinstance(exc, AliceGymError):
            raise TrainConfigurationError(" ".join(str(exc).split()),
                                          argument="--env-kwargs") from exc
        raise
    return train_env, made[1]


def build_model(run: dict[str, Any], args: argparse.Namespace, train_env: Any, out: Path) -> Any:
    """The SB3 model (started from ``--init-model`` if given); nothing is written yet."""
    kwargs = dict(run["kwargs"])
    freq = kwargs.get("train_freq")
    if isinstance(freq, tuple) and freq[1] == "episode" and train_env.num_envs > 1:
        raise TrainConfigurationError(f"train_freq {list(freq)} (per episode) needs one "
                                      f"environment; this run has {train_env.num_envs} (n_envs or "
                                      "the per-robot view)", argument="--hyperparams")
    if kwargs.get("policy_kwargs") is None:
        kwargs.pop("policy_kwargs", None)
    dim = int(np.prod(train_env.action_space.shape or (1,)))
    if isinstance(kwargs.get("action_noise"), float):
        from stable_baselines3.common.noise import NormalActionNoise

        kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), kwargs["action_noise"] * np.ones(dim))
    if run.get("suite") is not None:
        kwargs["policy_kwargs"] = {**(kwargs.get("policy_kwargs") or {}),
                                   "features_extractor_class": SetExtractor}
    if args.her:
        from stable_baselines3 import HerReplayBuffer

        kwargs["replay_buffer_class"] = (MaskedHerReplayBuffer if run.get("suite") is not None
                                         else HerReplayBuffer)
        kwargs["replay_buffer_kwargs"] = dict(run["her_kwargs"])
    try:  # the logger (TensorBoard in out/tb) is set when the folder exists (_set_logger)
        model = algo_class(run["algo"])(run["policy"], train_env, seed=args.seed, verbose=0,
                                        **kwargs)
    except (TypeError, ValueError, AssertionError, KeyError, RuntimeError) as exc:
        text = " ".join(str(exc).split()) or repr(exc)
        raise TrainConfigurationError(text[:300], argument="--hyperparams") from exc
    if args.init_model is not None:
        try:
            init_from_model(model, Path(args.init_model))
        except Exception as exc:  # anything a corrupt or foreign zip makes SB3 or torch raise
            text = " ".join(str(exc).split()) or type(exc).__name__
            raise TrainConfigurationError(f"cannot start from {str(args.init_model)!r}: "
                                          f"{text[:240]}", argument="--init-model") from exc
    return model


def train(args: argparse.Namespace, resume_hint: str | None = None) -> dict[str, Any]:
    """Run one training (or continue one with ``--resume``); returns the final evaluation.

    Every option is checked, the environments and the model built, and the
    observations tried through the model, before the run folder is created: a bad
    configuration leaves nothing behind.  ``resume_hint`` is the line an
    interruption prints (default: this command with ``--resume``).
    """
    out = check_args(args)
    inputs = [p for p in (args.init_model, args.hyperparams_dir) if p]
    folder = OutputFolder(out, overwrite=getattr(args, "overwrite", False),
                          resume=getattr(args, "resume", False), inputs=inputs,
                          marker="config.json")
    run = resolve_run(args)
    import torch

    torch.set_num_threads(args.threads)
    train_env, eval_env = build_envs(run)
    try:
        model = build_model(run, args, train_env, out)
        probe_policy(run, model, train_env, eval_env)
        hint = resume_hint or f"resume with: {run['command']} --resume"
        with folder, interruptible(f"the last checkpoint is kept in {args.out}; {hint}"):
            try:
                return _learn(run, args, folder, model, train_env, eval_env)
            except AliceGymError:
                if not folder.resuming and last_checkpoint(folder.path) is None:
                    _empty(folder.path)  # everything in it is this run's
                raise
    finally:
        train_env.close()
        eval_env.close()


def _empty(folder: Path) -> None:
    """Remove a failed fresh run's files (the lock file stays with the lock)."""
    for entry in folder.iterdir():
        if entry.name == LOCK_NAME:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)


def _view_policy(run: dict[str, Any], train_env: Any, eval_env: gym.Env[Any, Any]
                 ) -> tuple[int, Any]:
    """``(learner transitions per environment step, model -> evaluated policy or None)``."""
    if run.get("suite") is not None:
        return suite_policy(run, train_env, eval_env)
    if run["per_robot"]:
        factor = train_env.num_envs
        return factor, lambda m: PerRobotPolicy(m, factor, run["per_robot_scale"])
    if run["per_block"]:
        return 1, lambda m: PerBlockPolicy.from_kwargs(m, eval_env, run["per_block_kwargs"])
    if run["per_block_commands"]:
        view = run["per_block_commands_kwargs"]
        return train_env.num_envs, lambda m: PerBlockCommandPolicy(m, eval_env, view["scale"],
                                                                   view["dead_zone"])
    return 1, None


def probe_policy(run: dict[str, Any], model: Any, train_env: Any,
                 eval_env: gym.Env[Any, Any]) -> None:
    """Act once on an evaluation start, through the run's view: an environment argument whose
    observations the view or the model cannot take (``obs_mode="pixels"`` with the per-robot
    view) is a :class:`TrainConfigurationError` naming ``--env-kwargs`` before any folder.

    The evaluations reseed the evaluation environment at each reset, and the action is the
    deterministic one, so this changes nothing in the run."""
    _, wrap = _view_policy(run, train_env, eval_env)
    policy = wrap(model) if wrap is not None else model
    try:
        obs, _ = eval_env.reset(seed=int(run["eval"]["seed"]))
        policy.predict(obs, deterministic=True)
    except (ValueError, TypeError, KeyError, IndexError, RuntimeError) as exc:
        if isinstance(exc, AliceGymError):
            raise
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise TrainConfigurationError(
            f"the environment's observations do not fit the {run['algo']} model "
            f"{run['policy']} and the run's view ({text[:200]}); valid: other env kwargs "
            "(obs_mode, match_orientation, ...) or another --hyperparams view",
            argument="--env-kwargs") from exc


def _set_logger(model: Any, out: Path) -> None:
    """SB3's logger: TensorBoard in ``out/tb/`` when importable, else none at all (SB3's
    own default would make an empty ``SB3-<time>`` folder in the system temp folder)."""
    from stable_baselines3.common.logger import Logger, configure

    if importlib.util.find_spec("tensorboard"):
        model.set_logger(configure(str(out / "tb" / f"{type(model).__name__}_1"),
                                   ["tensorboard"]))
    else:
        model.set_logger(Logger(folder=None, output_formats=[]))


#: ``config.json`` entries that may differ on a resume (the command line itself)
_RESUME_FREE = ("command", "scripted_steps")
#: a ``config.json`` entry -> the option that sets it
_CONFIG_OPTIONS = {"env": "--env", "algo": "--algo", "her": "--her", "seed": "--seed",
                   "timesteps": "--timesteps", "n_envs": "--n-envs", "env_kwargs": "--env-kwargs",
                   "eval": "--eval-freq", "init_model": "--init-model"}


def _resume_state(out: Path, config: dict[str, Any]) -> dict[str, Any] | None:
    """Check ``out/config.json`` against ``config``; the last checkpoint's state (with its
    folder as ``"path"``), or None when the run has none yet."""
    if (out / "final_eval.json").exists():
        raise TrainConfigurationError(f"the run in {str(out)!r} is complete (final_eval.json): "
                                      "nothing to resume; pass --overwrite to train again",
                                      argument="--resume")
    recorded = load_json_file(out / "config.json", error=TrainConfigurationError,
                              max_bytes=1 << 24, what="run configuration")
    now = json.loads(json.dumps(config, sort_keys=True, default=str))
    for key in sorted(set(now) | set(recorded) - set(_RESUME_FREE)):
        if key not in _RESUME_FREE and recorded.get(key) != now.get(key):
            raise TrainConfigurationError(
                f"differs from the run in {str(out)!r}: it was started with {key}="
                f"{json.dumps(recorded.get(key))[:80]}, now {json.dumps(now.get(key))[:80]}; "
                "resume with the same options or pass --overwrite",
                argument=_CONFIG_OPTIONS.get(key, "--hyperparams"))
    checkpoint = last_checkpoint(out)
    if checkpoint is None:
        return None
    state = load_json_file(checkpoint / "state.json", error=TrainConfigurationError,
                           max_bytes=1 << 28, what="checkpoint state")
    return {**state, "path": str(checkpoint)}


def _restore(run: dict[str, Any], state: dict[str, Any], train_env: Any) -> Any:
    """The model of a checkpoint, with its replay buffer, on ``train_env``; the view's
    counter of unseen steps too.  Like every model load, this unpickles SB3's data."""
    folder = Path(state["path"])
    model = algo_class(run["algo"]).load(folder / "model.zip", env=train_env, device="cpu")
    if (folder / "replay_buffer.pkl").is_file():
        model.load_replay_buffer(folder / "replay_buffer.pkl")
    if run["per_block"]:
        train_env.prefix_steps = int(state["prefix_steps"])
    if run.get("suite") is not None:  # the scenes start afresh: end the stored episodes there
        model.replay_buffer.truncate_last_trajectory()
        model._last_obs = train_env.reset()
        return model
    if "run_state" not in state:  # a checkpoint of an earlier agents.train (version 1)
        return model
    with np.load(folder / "run_state.npz", allow_pickle=False) as arrays:
        restore_run_state(model, _base_vec_env(train_env), state["run_state"], arrays)
    return model


def _learn(run: dict[str, Any], args: argparse.Namespace, folder: OutputFolder, model: Any,
           train_env: Any, eval_env: gym.Env[Any, Any]) -> dict[str, Any]:
    """Write config.json, learn (from the last checkpoint on a resume), save the model and
    the final evaluation (the run folder)."""
    out = folder.path
    config = {k: v for k, v in run.items() if k != "kwargs"}
    state = _resume_state(out, config) if folder.resuming else None
    if state is not None:
        model = _restore(run, state, train_env)
    elif not folder.resuming or not (out / "config.json").exists():
        _write_json(out / "config.json", config)
    _set_logger(model, out)
    factor, wrap = _view_policy(run, train_env, eval_env)
    t0, cpu0 = time.perf_counter(), time.process_time()
    scripted_steps = 0 if state is None else int(state["scripted_steps"])
    if run["scripted_episodes"] and state is None:  # the scripted controller's episodes
        scripted_steps = prefill_with_scripted(model, train_env, run["scripted_episodes"])
        _write_json(out / "config.json", {**config, "scripted_steps": scripted_steps})
    learn_steps = max(run["timesteps"] - scripted_steps, 1)
    unseen = (lambda: train_env.prefix_steps) if run["per_block"] else None  # noqa: E731
    callbacks, evaluator = make_callbacks(learn_steps, args, eval_env, out, factor, wrap,
                                          offset=scripted_steps, unseen=unseen)
    if state is not None:
        evaluator.restore(state)
    taken = model.num_timesteps // factor + (unseen() if unseen is not None else 0)
    if state is None or taken < learn_steps:
        model.learn(total_timesteps=learn_steps * factor - model.num_timesteps,
                    callback=callbacks, reset_num_timesteps=state is None)
    else:  # the checkpoint is at the budget: only the final evaluation is left
        callbacks.init_callback(model)
        callbacks.on_training_start(locals(), globals())
        callbacks.on_training_end()
    train_time, train_cpu = time.perf_counter() - t0, time.process_time() - cpu0
    _save_model(model, out / "model.zip")
    final = evaluator.record(args.final_eval_episodes)
    final.update({"episodes": args.final_eval_episodes, "train_wall_time": round(train_time, 1),
                  "train_cpu_time": round(train_cpu, 1),
                  "scripted_steps": scripted_steps,
                  "prefix_steps": int(train_env.prefix_steps) if run["per_block"] else 0,
                  "format": "alice-gym-final-eval", "version": 1})
    _write_json(out / "final_eval.json", final)
    her = "+her" if args.her else ""
    plot_learning_curve(out, f"{run['algo']}{her} on {run['env']} {run['env_kwargs']}")
    shutil.rmtree(out / RESUME_DIR, ignore_errors=True)  # complete: nothing to resume
    return final


def _write_json(path: Path, data: dict[str, Any]) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True, default=str) + "\n")


def main(argv: list[str] | None = None) -> int:
    """Entry point: 0 on success, 2 (after one line on stderr) on a bad configuration."""
    given = list(sys.argv[1:] if argv is None else argv)

    def command(args: argparse.Namespace) -> int:
        """Train, then print the final evaluation as one JSON line; an interruption prints
        one line, how to resume, and returns 130 (SIGINT) or 143 (SIGTERM)."""
        again = [a for a in given if a not in ("--overwrite", "--resume")]
        hint = f"resume with: {shlex.join(['python', '-m', 'agents.train', *again, '--resume'])}"
        try:
            final = train(args, resume_hint=hint)
        except Interrupted as exc:
            print(f"interrupted: {' '.join(exc.hint.split())}", file=sys.stderr)
            return exc.exit_code
        print(json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v)
                          for k, v in final.items()}))
        return 0

    return cli_main(build_parser(), argv, command)


if __name__ == "__main__":
    sys.exit(main())
