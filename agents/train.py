"""Train an SB3 agent (SAC, TD3, PPO; optionally with HER) on an alice-gym environment.

Read it top to bottom, CleanRL-style::

    python -m agents.train --env Jabberwocky-Robots-v0 --algo sac --her --seed 0 \\
        --timesteps 300000 --out runs/robots-sac-her \\
        --env-kwargs '{"granularity": "end", "imitator_start": "random"}' \\
        --hyperparams learning_rate=0.001 batch_size=256

1. The hyperparameters come from ``agents/hyperparams/<algo>.yml`` (RL Baselines3
   Zoo layout): the ``default`` entry, updated by the entry of the environment id,
   updated by ``--hyperparams KEY=VALUE`` (values parsed as YAML).
2. The run directory ``--out`` receives ``config.json`` (the resolved
   configuration), ``model.zip``, ``eval.csv`` (success rate, mean final metric,
   mean episode length at regular intervals, on fresh random imitator starts
   drawn from ``--eval-seed``), ``learning_curve.png``, ``final_eval.json``
   (the last evaluation, over ``--final-eval-episodes``) and TensorBoard logs in
   ``tb/`` when TensorBoard is importable.

Besides the success rate over every evaluation start, ``eval.csv`` gives
``feasible_fraction`` and ``success_rate_feasible``: with ``imitator_start="random"``
a start is *feasible* when the demonstrated displacements, replayed from it,
keep every target on the table (robots: at least half a robot from the edges,
within the position tolerance), and the success rate among feasible starts is
what a perfect policy could bring to 100%.

A bad configuration (unknown algorithm or environment, malformed YAML, unknown
hyperparameter) exits with status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import inspect
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import alice_gym  # noqa: F401  (registers the environment ids)
from alice_gym.errors import AliceGymError, ConfigurationError, choices_text
from alice_gym.io import atomic_write_text, parse_json_object

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ALGOS = ("sac", "td3", "ppo")
OFF_POLICY = ("sac", "td3")
#: keys of a hyperparameter entry that are not constructor arguments of the algorithm
SPECIAL_KEYS = ("n_timesteps", "policy", "env_kwargs", "her_kwargs", "n_envs", "feasible_starts",
                "per_robot", "per_robot_scale", "per_block", "per_block_scale", "per_block_reach",
                "per_block_disturb", "per_block_grip_offset", "per_block_success_bonus", "per_block_fine",
                "per_block_release_noise", "per_block_prefix_starts", "per_block_prefix_max",
                "per_block_suction", "per_block_success_truncates",
                "per_block_auto_release", "per_block_lift", "per_block_no_regrip", "per_block_select",
                "per_block_scripted_order", "per_block_auto_place", "per_block_fault_penalty",
                "per_block_auto_grip",
                "scripted_episodes",
                "bc_steps",
                "per_block_max_steps", "normalize", "frame_stack")


class TrainConfigurationError(ConfigurationError):
    """A bad training configuration (exit status 2 on the command line)."""


# --------------------------------------------------------------------------- configuration
def algo_class(algo: str) -> Any:
    """The stable-baselines3 class of ``algo`` (``sac``, ``td3``, ``ppo``)."""
    if algo not in ALGOS:
        raise TrainConfigurationError(f"unknown algorithm {algo!r}; valid: {choices_text(ALGOS)}",
                                      argument="--algo")
    import stable_baselines3 as sb3

    return {"sac": sb3.SAC, "td3": sb3.TD3, "ppo": sb3.PPO}[algo]


def check_env_id(env_id: str) -> str:
    """``env_id`` as registered with Gymnasium (an ``alice_gym:`` prefix is accepted)."""
    bare = env_id.split(":", 1)[1] if env_id.startswith("alice_gym:") else env_id
    if bare not in gym.registry:
        ours = sorted(k for k in gym.registry if k.startswith("Jabberwocky"))
        raise TrainConfigurationError(f"unknown environment {env_id!r}; valid: {choices_text(ours)}",
                                      argument="--env")
    return bare


def load_yaml(path: Path) -> dict[str, Any]:
    """A hyperparameter file as a dict of entries (``{}`` if the file does not exist)."""
    if not path.exists():
        return {}
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise TrainConfigurationError(f"malformed YAML: {problem}", path=path, line=line) from exc
    if data is None:
        return {}
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise TrainConfigurationError("expected a mapping of entries (env id or 'default') to "
                                      "mappings of hyperparameters", path=path)
    return data


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["a=1", "policy_kwargs={net_arch: [64, 64]}"]`` -> dict, values parsed as YAML."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise TrainConfigurationError(f"expected KEY=VALUE, got {item!r}", argument="--hyperparams")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise TrainConfigurationError(f"value of {key!r} is not valid YAML: {value!r}",
                                          argument="--hyperparams") from exc
    return out


def resolve_hyperparams(algo: str, env_id: str, overrides: dict[str, Any],
                        hyperparams_dir: Path = HYPERPARAMS_DIR) -> dict[str, Any]:
    """``default`` entry, then the env id's entry, then the overrides; validated against SB3."""
    path = hyperparams_dir / f"{algo}.yml"
    entries = load_yaml(path)
    params: dict[str, Any] = dict(entries.get("default", {}))
    params.update(entries.get(env_id, {}))
    params.update(overrides)
    accepted = set(inspect.signature(algo_class(algo).__init__).parameters) - {"self", "env"}
    unknown = sorted(set(params) - accepted - set(SPECIAL_KEYS))
    if unknown:
        raise TrainConfigurationError(
            f"unknown hyperparameter(s) {', '.join(map(repr, unknown))} for {algo}",
            argument="--hyperparams")
    return params


def _flag(hp: dict[str, Any], key: str) -> bool:
    """Pop the on/off hyperparameter ``key`` (default off); anything but true/false is an error
    (so that a quoted ``"false"`` or a ``0.5`` is not silently read as on)."""
    value = hp.pop(key, False)
    if not isinstance(value, bool):
        raise TrainConfigurationError(f"{key} must be true or false, got {value!r}",
                                      argument="--hyperparams")
    return value


def _schedule(value: Any) -> Any:
    """Zoo-style ``"lin_3e-4"`` -> a linear schedule; numbers pass through."""
    if isinstance(value, str) and value.startswith("lin_"):
        start = float(value[4:])
        return lambda progress_remaining: progress_remaining * start
    return value


def _policy_kwargs(kwargs: dict[str, Any] | None) -> dict[str, Any] | None:
    """Turn ``activation_fn: relu`` (a name) into the torch class."""
    if not kwargs:
        return kwargs
    out = dict(kwargs)
    if isinstance(out.get("activation_fn"), str):
        import torch.nn as nn

        names = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        if out["activation_fn"] not in names:
            raise TrainConfigurationError(
                f"unknown activation_fn {out['activation_fn']!r}; valid: {choices_text(names)}",
                argument="policy_kwargs")
        out["activation_fn"] = names[out["activation_fn"]]
    return out


# --------------------------------------------------------------------------- environments
def start_is_feasible(env: gym.Env[Any, Any]) -> bool:
    """Whether the episode's targets, chained from its start, all stay reachable on the table.

    Replays the demonstrated effects with :func:`alice_gym.solver.ideal_targets`
    from the episode's start as if each sub-goal were met exactly, and checks that
    every target lies inside the table by at least half the object's footprint
    (within the position tolerance).  Call right after ``reset``.
    """
    from alice_gym.solver import ideal_targets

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
    ``model_env_steps`` steps are reached in all.
    """
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from tqdm import tqdm

    def hidden() -> int:
        return int(unseen()) if unseen is not None else 0

    class ProgressBar(BaseCallback):
        """A tqdm bar over environment steps (SB3's own needs ``rich``); stops learning at
        the budget when some steps are unseen by the learner."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=model_env_steps, unit="step", dynamic_ncols=True,
                            disable=args.no_progress)
            self.shown = 0

        def _on_step(self) -> bool:
            taken = self.num_timesteps // factor + hidden()
            self.bar.update(min(taken, model_env_steps) - self.shown)
            self.shown = min(taken, model_env_steps)
            return unseen is None or taken < model_env_steps

        def _on_training_end(self) -> None:
            self.bar.close()

    class Evaluate(BaseCallback):
        """Every ``--eval-freq`` environment steps: evaluate and append a row to eval.csv."""

        fields = ("timesteps", "success_rate", "mean_final_metric", "mean_episode_length",
                  "feasible_fraction", "success_rate_feasible", "mean_objects_within_tolerance",
                  "wall_time")

        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()
            self.next_eval = args.eval_freq
            self.best = -1.0
            with open(out / "eval.csv", "w", newline="") as fh:
                csv.writer(fh).writerow(self.fields)

        def record(self, episodes: int) -> dict[str, float]:
            policy = wrap(self.model) if wrap is not None else self.model
            row = {"timesteps": self.num_timesteps // factor + offset + hidden(),
                   **evaluate(policy, eval_env, episodes, args.eval_seed),
                   "wall_time": round(time.perf_counter() - self.t0, 1)}
            with open(out / "eval.csv", "a", newline="") as fh:
                csv.writer(fh).writerow([row[f] for f in self.fields])
            if row["success_rate"] > self.best:
                self.best = row["success_rate"]
                _save_model(self.model, out / "best_model.zip")
            _save_model(self.model, out / "model.zip")  # the latest, should the run stop early
            tqdm.write(f"[eval] {row['timesteps']} steps: success {row['success_rate']:.2f} "
                       f"(feasible starts {row['success_rate_feasible']:.2f}), final metric "
                       f"{row['mean_final_metric']:.4f} m, objects within tolerance "
                       f"{row['mean_objects_within_tolerance']:.2f}, {row['wall_time']:.0f} s")
            return row

        def _on_step(self) -> bool:
            if (args.eval_freq > 0
                    and self.num_timesteps // factor + offset + hidden() >= self.next_eval):
                self.next_eval += args.eval_freq
                self.record(args.eval_episodes)
            return True

    evaluator = Evaluate()
    return CallbackList([ProgressBar(), evaluator]), evaluator


def tqdm_write(text: str) -> None:
    """A line that does not break a progress bar."""
    from tqdm import tqdm

    tqdm.write(text)


def _save_model(model: Any, path: Path) -> None:
    """``model.save`` to a temporary name, then renamed: a reader never sees half a zip."""
    tmp = path.with_name(path.stem + ".partial.zip")
    model.save(tmp)
    tmp.replace(path)


def plot_learning_curve(out: Path, title: str) -> None:
    """``learning_curve.png`` from ``eval.csv`` (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(out / "eval.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    steps = [int(r["timesteps"]) for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax1.plot(steps, [float(r["success_rate"]) for r in rows], "o-", label="all random starts")
    ax1.plot(steps, [float(r["success_rate_feasible"]) for r in rows], "s--", label="feasible starts")
    ax1.set(xlabel="environment steps", ylabel="success rate", ylim=(-0.02, 1.02))
    ax1.legend()
    ax2.plot(steps, [float(r["mean_final_metric"]) for r in rows], "o-")
    ax2.set(xlabel="environment steps", ylabel="mean final metric (m)", yscale="log")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Jabberwocky-Robots-v0")
    p.add_argument("--algo", default="sac")
    p.add_argument("--her", action="store_true", help="HerReplayBuffer (off-policy algorithms)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", type=int, default=None, help="default: n_timesteps of the YAML")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--env-kwargs", default="{}", help="JSON object of constructor kwargs")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--hyperparams-dir", type=Path, default=HYPERPARAMS_DIR)
    p.add_argument("--eval-freq", type=int, default=10_000,
                   help="env steps between evaluations (0: only the final one)")
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--final-eval-episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--n-envs", type=int, default=None)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--init-model", type=Path, default=None,
                   help="start from the parameters of this model zip (same algorithm and "
                        "spaces; its steps do not count here); unpickles code: trust the file")
    p.add_argument("--no-progress", action="store_true")
    return p


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Run one training; returns the final evaluation."""
    import torch

    torch.set_num_threads(args.threads)
    env_id = check_env_id(args.env)
    algo = args.algo.lower()
    cls = algo_class(algo)
    cli_env_kwargs = parse_json_object(args.env_kwargs, "--env-kwargs")
    if args.her and algo not in OFF_POLICY:
        raise TrainConfigurationError(f"--her needs an off-policy algorithm ({choices_text(OFF_POLICY)})",
                                      argument="--her")
    for flag, value in (("--eval-episodes", args.eval_episodes),
                        ("--final-eval-episodes", args.final_eval_episodes)):
        if value < 1:
            raise TrainConfigurationError(f"must be an integer >= 1, got {value}", argument=flag)

    overrides = parse_overrides(args.hyperparams)
    hp = resolve_hyperparams(algo, env_id, overrides, args.hyperparams_dir)
    timesteps = int(args.timesteps if args.timesteps is not None else hp.get("n_timesteps", 100_000))
    env_kwargs = {**hp.pop("env_kwargs", {}), **cli_env_kwargs}
    her_kwargs = hp.pop("her_kwargs", {"n_sampled_goal": 4, "goal_selection_strategy": "future"})
    n_envs = int(args.n_envs or hp.pop("n_envs", 1))
    hp.pop("n_envs", None)
    feasible = _flag(hp, "feasible_starts")
    per_robot = _flag(hp, "per_robot")
    per_robot_scale = float(hp.pop("per_robot_scale", 1.0))
    if per_robot and env_id != "Jabberwocky-Robots-v0":
        raise TrainConfigurationError("per_robot applies to Jabberwocky-Robots-v0 only",
                                      argument="--hyperparams")
    per_block = _flag(hp, "per_block")
    per_block_kwargs = {"scale": float(hp.pop("per_block_scale", 6.67)),
                        "reach": float(hp.pop("per_block_reach", 0.5)),
                        "disturb": float(hp.pop("per_block_disturb", 0.0)),
                        "grip_offset": float(hp.pop("per_block_grip_offset", 0.0)),
                        "success_bonus": float(hp.pop("per_block_success_bonus", 0.0)),
                        "max_steps": int(hp.pop("per_block_max_steps", 150)),
                        "fine": _flag(hp, "per_block_fine"),
                        "prefix_starts": float(hp.pop("per_block_prefix_starts", 0.0)),
                        "prefix_max": int(hp.pop("per_block_prefix_max", 400)),
                        "suction": str(hp.pop("per_block_suction", "threshold")),
                        "success_truncates": _flag(hp, "per_block_success_truncates"),
                        "auto_release": float(hp.pop("per_block_auto_release", 0.0)),
                        "lift": float(hp.pop("per_block_lift", 0.0)),
                        "no_regrip": _flag(hp, "per_block_no_regrip"),
                        "select": str(hp.pop("per_block_select", "furthest")),
                        "scripted_order": str(hp.pop("per_block_scripted_order", "dependency")),
                        "auto_place": float(hp.pop("per_block_auto_place", 0.0)),
                        "fault_penalty": float(hp.pop("per_block_fault_penalty", 0.0)),
                        "auto_grip": _flag(hp, "per_block_auto_grip")}
    release_noise = float(hp.pop("per_block_release_noise", 0.0))
    if release_noise and not per_block:
        raise TrainConfigurationError("per_block_release_noise needs per_block=true",
                                      argument="--hyperparams")
    if release_noise and algo == "ppo":
        raise TrainConfigurationError("per_block_release_noise needs an off-policy algorithm "
                                      "(sac, td3)", argument="--hyperparams")
    if not 0.0 <= release_noise <= 1.0:
        raise TrainConfigurationError(f"per_block_release_noise must be in [0, 1], got "
                                      f"{release_noise}", argument="--hyperparams")
    if not 0.0 <= per_block_kwargs["prefix_starts"] <= 1.0:
        raise TrainConfigurationError(f"per_block_prefix_starts must be in [0, 1], got "
                                      f"{per_block_kwargs['prefix_starts']}", argument="--hyperparams")
    if per_block_kwargs["prefix_max"] < 1:
        raise TrainConfigurationError(f"per_block_prefix_max must be at least 1, got "
                                      f"{per_block_kwargs['prefix_max']}", argument="--hyperparams")
    from agents.per_block import SELECT_RULES, SUCTION_MODES
    from alice_gym.solver import SOLVE_ORDERS

    if per_block_kwargs["scripted_order"] not in SOLVE_ORDERS:
        raise TrainConfigurationError(f"per_block_scripted_order must be one of "
                                      f"{', '.join(SOLVE_ORDERS)}, got "
                                      f"{per_block_kwargs['scripted_order']!r}",
                                      argument="--hyperparams")
    if per_block_kwargs["select"] not in SELECT_RULES:
        raise TrainConfigurationError(f"per_block_select must be one of {', '.join(SELECT_RULES)}"
                                      f", got {per_block_kwargs['select']!r}",
                                      argument="--hyperparams")

    if per_block_kwargs["suction"] not in SUCTION_MODES:
        raise TrainConfigurationError(f"per_block_suction must be one of {', '.join(SUCTION_MODES)}"
                                      f", got {per_block_kwargs['suction']!r}",
                                      argument="--hyperparams")
    for key in ("auto_release", "auto_place"):
        if not 0.0 <= per_block_kwargs[key] <= 0.2:
            raise TrainConfigurationError(f"per_block_{key} must be a height in [0, 0.2] m, got "
                                          f"{per_block_kwargs[key]}", argument="--hyperparams")
    if not 0.0 <= per_block_kwargs["fault_penalty"] <= 100.0:
        raise TrainConfigurationError(f"per_block_fault_penalty must be in [0, 100], got "
                                      f"{per_block_kwargs['fault_penalty']}", argument="--hyperparams")
    # options that change the per-block view's behaviour: given on the command line without
    # the view, an error; from the YAML entry (whose view the command line turned off) they
    # lapse with it
    for key, default in (("prefix_starts", 0.0), ("suction", "threshold"),
                         ("success_truncates", False), ("auto_release", 0.0), ("lift", 0.0),
                         ("no_regrip", False), ("select", "furthest"),
                         ("scripted_order", "dependency"), ("auto_place", 0.0),
                         ("fault_penalty", 0.0), ("auto_grip", False)):
        if (not per_block and per_block_kwargs[key] != default
                and f"per_block_{key}" in overrides):
            raise TrainConfigurationError(f"per_block_{key} needs per_block=true",
                                          argument="--hyperparams")
    scripted_episodes = int(hp.pop("scripted_episodes", 0))
    bc_steps = int(hp.pop("bc_steps", 0))
    if bc_steps and (not scripted_episodes or algo != "sac"):
        raise TrainConfigurationError("bc_steps needs scripted_episodes and --algo sac",
                                      argument="--hyperparams")
    if scripted_episodes and not per_block:
        raise TrainConfigurationError("scripted_episodes needs per_block=true",
                                      argument="--hyperparams")
    if per_block and env_id != "Jabberwocky-Manipulator-v0":
        raise TrainConfigurationError("per_block applies to Jabberwocky-Manipulator-v0 only",
                                      argument="--hyperparams")
    for key in ("n_timesteps", "normalize", "frame_stack"):
        hp.pop(key, None)
    policy = hp.pop("policy", "MultiInputPolicy")

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    config = {"format": "alice-gym-train-config", "version": 1, "env": env_id, "algo": algo,
              "her": bool(args.her), "seed": args.seed, "timesteps": timesteps, "n_envs": n_envs,
              "env_kwargs": env_kwargs, "policy": policy, "hyperparams": hp,
              "her_kwargs": her_kwargs if args.her else None, "feasible_starts": feasible,
              "per_robot": per_robot, "per_robot_scale": per_robot_scale,
              "per_block": per_block, "per_block_kwargs": per_block_kwargs if per_block else None,
              "per_block_release_noise": release_noise,
              "scripted_episodes": scripted_episodes, "bc_steps": bc_steps,
              "eval": {"freq": args.eval_freq, "episodes": args.eval_episodes,
                       "final_episodes": args.final_eval_episodes, "seed": args.eval_seed},
              "init_model": None if args.init_model is None else str(args.init_model),
              "command": " ".join(sys.argv)}
    _write_json(out / "config.json", config)

    # environments: training (vectorised) and evaluation (a separate, seeded instance)
    from stable_baselines3.common.vec_env import DummyVecEnv

    train_env: Any
    try:
        if per_robot:  # one environment seen as N single-robot environments (agents/per_robot.py)
            from agents.per_robot import PerRobotVecEnv

            train_env = PerRobotVecEnv(make_env(env_id, env_kwargs, feasible), per_robot_scale)
        elif per_block:  # one block at a time (agents/per_block.py)
            from agents.per_block import PerBlockVecEnv

            try:
                train_env = PerBlockVecEnv(make_env(env_id, env_kwargs, feasible), **per_block_kwargs)
            except ValueError as exc:
                raise TrainConfigurationError(str(exc), argument="--env-kwargs") from exc
        else:
            train_env = DummyVecEnv([lambda: make_env(env_id, env_kwargs, feasible)] * n_envs)
        eval_env = gym.make(env_id, **env_kwargs)
    except TypeError as exc:
        raise TrainConfigurationError(str(exc).splitlines()[0], argument="--env-kwargs") from exc
    train_env.seed(args.seed)

    kwargs = dict(hp)
    for key in ("learning_rate", "clip_range"):
        if key in kwargs:
            kwargs[key] = _schedule(kwargs[key])
    kwargs["policy_kwargs"] = _policy_kwargs(kwargs.get("policy_kwargs"))
    if kwargs["policy_kwargs"] is None:
        kwargs.pop("policy_kwargs")
    if "action_noise" in kwargs and isinstance(kwargs["action_noise"], (int, float)):
        from stable_baselines3.common.noise import NormalActionNoise

        dim = int(np.prod(train_env.action_space.shape or (1,)))
        kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), float(kwargs["action_noise"]) * np.ones(dim))
    if release_noise:  # exploration of the suction switch (agents/per_block.py)
        from agents.per_block import SuctionReleaseNoise

        dim = int(np.prod(train_env.action_space.shape or (1,)))
        kwargs["action_noise"] = SuctionReleaseNoise(dim, release_noise, seed=args.seed,
                                                     base=kwargs.get("action_noise"))
    if args.her:
        from stable_baselines3 import HerReplayBuffer

        kwargs["replay_buffer_class"] = HerReplayBuffer
        kwargs["replay_buffer_kwargs"] = dict(her_kwargs)
    tb = str(out / "tb") if importlib.util.find_spec("tensorboard") else None
    try:
        model = cls(policy, train_env, seed=args.seed, verbose=0, tensorboard_log=tb, **kwargs)
    except (TypeError, ValueError, AssertionError) as exc:
        raise TrainConfigurationError(str(exc).splitlines()[0] if str(exc) else repr(exc),
                                      argument="--hyperparams") from exc

    if args.init_model is not None:
        if not args.init_model.is_file():
            raise TrainConfigurationError(f"no model file at {str(args.init_model)!r}",
                                          argument="--init-model")
        try:
            init_from_model(model, args.init_model)
        except (ValueError, KeyError, RuntimeError) as exc:
            raise TrainConfigurationError(f"cannot start from {str(args.init_model)!r}: "
                                          f"{str(exc).splitlines()[0]}",
                                          argument="--init-model") from exc
    factor, wrap = 1, None
    if per_robot:
        from agents.per_robot import PerRobotPolicy

        factor = train_env.num_envs
        wrap = lambda m: PerRobotPolicy(m, factor, per_robot_scale)  # noqa: E731
    elif per_block:
        from agents.per_block import PerBlockPolicy

        wrap = lambda m: PerBlockPolicy.from_kwargs(m, eval_env, per_block_kwargs)  # noqa: E731
    t0 = time.perf_counter()
    scripted_steps = 0
    if scripted_episodes:  # demonstrations of the scripted controller in the replay buffer
        from agents.per_block import behaviour_clone, prefill_with_scripted

        pairs: list[Any] | None = [] if bc_steps else None
        scripted_steps = prefill_with_scripted(model, train_env, scripted_episodes, collect=pairs)
        extra: dict[str, Any] = {"scripted_steps": scripted_steps}
        if bc_steps and pairs:
            extra["bc_final_loss"] = behaviour_clone(model, pairs, bc_steps, seed=args.seed)
            tqdm_write(f"[bc] {bc_steps} steps on {len(pairs)} pairs, final loss "
                       f"{extra['bc_final_loss']:.4f}")
        _write_json(out / "config.json", {**config, **extra})
    learn_steps = max(timesteps - scripted_steps, 1)
    unseen = (lambda: train_env.prefix_steps) if per_block else None  # noqa: E731
    callbacks, evaluator = make_callbacks(learn_steps, args, eval_env, out, factor, wrap,
                                          offset=scripted_steps, unseen=unseen)
    model.learn(total_timesteps=learn_steps * factor, callback=callbacks)
    train_time = time.perf_counter() - t0
    _save_model(model, out / "model.zip")

    final = evaluator.record(args.final_eval_episodes)
    final.update({"episodes": args.final_eval_episodes, "train_wall_time": round(train_time, 1),
                  "scripted_steps": scripted_steps,
                  "prefix_steps": int(train_env.prefix_steps) if per_block else 0,
                  "format": "alice-gym-final-eval", "version": 1})
    _write_json(out / "final_eval.json", final)
    plot_learning_curve(out, f"{algo}{'+her' if args.her else ''} on {env_id} {env_kwargs}")
    train_env.close()
    eval_env.close()
    return final


def _write_json(path: Path, data: dict[str, Any]) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True, default=str) + "\n")


def main(argv: list[str] | None = None) -> int:
    """Entry point: 0 on success, 2 on a bad configuration."""
    args = build_parser().parse_args(argv)
    try:
        final = train(args)
    except AliceGymError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v)
                      for k, v in final.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
