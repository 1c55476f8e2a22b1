"""Evaluate a trained model zip again, on fresh starts, as ``agents.train`` evaluates it.

::

    python -m agents.evaluate runs/NAME/best_model.zip --episodes 100 --seed 50000 \\
        [--env-kwargs '{"granularity": "fine"}'] [--stochastic] [--out runs/NAME/eval-50000.json]

The environment id, its constructor arguments and the policy's view
(``per_robot`` / ``per_block`` / ``per_block_commands``) come from the ``config.json`` that
``agents.train`` wrote beside the zip; ``--env-kwargs`` overrides single
arguments (e.g. another granularity).  Prints (and with ``--out`` writes
atomically) a JSON object: ``success_rate``, ``mean_final_metric``,
``mean_episode_length``, ``feasible_fraction``, ``success_rate_feasible``,
``mean_objects_within_tolerance``, plus the episodes, seed, model and wall time,
and the evaluation protocol's other figures (``success_interval``,
``median_final_metric``, ``subgoal_fraction``, ``score``, ``env_steps``,
``sim_steps``, ...).  Every figure comes from :func:`alice_gym.evaluate`'s
protocol (:func:`alice_gym.suite.evaluation.evaluate_env`): the same episodes, seeded
``seed + i``, the policy acting in the environment's own episodes.
The policy acts deterministically (its mean action, as in training's
evaluations); ``--stochastic`` samples its actions instead (SB3's
``deterministic=False``, torch seeded with ``--seed``), which can free a
policy stuck where its mean action is zero.

Loading a model zip unpickles code (stable-baselines3 uses cloudpickle): name
only files you trust.  Exit status 2 with one line on a bad argument.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym

import alice_gym  # noqa: F401  (registers the environment ids)
from agents import SEED_MAX, CliParser, cli_main
from agents.mixture import SuiteOptions
from agents.removed import removed_option
from agents.sb3_generator import _config, load_model, model_policy
from agents.train import start_is_feasible
from agents.train_config import check_env_id
from alice_gym.core.errors import AliceGymError, ConfigurationError
from alice_gym.core.io import atomic_write_text, check_out, parse_json_object
from alice_gym.core.numeric import int_option
from alice_gym.core.outputs import check_output_not_input
from alice_gym.core.scenarios import families as all_families
from alice_gym.core.validate import check_int
from alice_gym.suite.evaluation import evaluate_env

__all__ = ["evaluate_model", "evaluate_families", "trained_families", "load_run_policy",
           "model_parser", "check_model_args", "run_model_command", "main"]


#: the per-block view's options that act at evaluation (``--per-block-kwargs``)
POLICY_VIEW_KEYS = ("no_regrip", "select", "auto_place", "auto_grip")
#: the most torch threads ``--threads`` accepts
MAX_THREADS = 256
#: the checkout (or install prefix) holding the ``agents`` package
REPO = Path(__file__).resolve().parents[1]


def recorded_path(path: str | Path) -> str:
    """``path`` as recorded in a result: relative to the repository (``agents/trained/...``)
    when it lies inside it, else as given."""
    try:
        return Path(path).resolve().relative_to(REPO).as_posix()
    except (ValueError, OSError):
        return str(path)


def load_run_policy(path: str | Path, episodes: int,
                    env_kwargs: dict[str, Any] | None = None,
                    view_kwargs: dict[str, Any] | None = None) -> tuple[dict[str, Any], str,
                                                                        dict[str, Any], Any, Any,
                                                                        Any]:
    """A saved model with what its run's ``config.json`` says about it.

    Returns ``(config, env_id, env_kwargs, env, model, policy)``: the
    environment made with the run's kwargs updated by ``env_kwargs``, and the
    policy seen through the run's view (``per_robot`` / ``per_block``).
    ``episodes`` is checked here too (an integer of at least 1), so that a bad
    count fails before anything is loaded.  ``view_kwargs`` overrides the
    per-block policy's grip gate, primitives and selection rule (keys
    :data:`POLICY_VIEW_KEYS`) for a probe: how would this model do with
    another rule.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError(f"no model file at {str(p)!r}", argument="path")
    config = _config(p)
    if not config.get("env"):
        raise ConfigurationError(f"no config.json with an 'env' beside {str(p)!r} (written by "
                                 "agents.train)", argument="path")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigurationError(f"must be an integer >= 1, got {episodes!r}", argument="--episodes")
    view_kwargs = dict(view_kwargs or {})
    removed = removed_option(view_kwargs)
    if removed is not None:
        raise ConfigurationError(removed, argument="--per-block-kwargs")
    unknown = sorted(set(view_kwargs) - set(POLICY_VIEW_KEYS))
    if unknown:
        raise ConfigurationError(f"unknown key(s) {', '.join(map(repr, unknown))}; valid: "
                                 f"{', '.join(POLICY_VIEW_KEYS)}", argument="--per-block-kwargs")
    if view_kwargs and not config.get("per_block"):
        raise ConfigurationError(f"{str(p)!r} is not a per-block model (its config.json has no "
                                 "per_block: true)", argument="--per-block-kwargs")
    try:
        env_id = check_env_id(str(config["env"]))
    except ConfigurationError as exc:
        raise ConfigurationError(exc.reason, path=p.parent / "config.json") from exc
    run_kwargs = config.get("env_kwargs") or {}
    if not isinstance(run_kwargs, dict):
        raise ConfigurationError(f"env_kwargs must be an object, got {run_kwargs!r:.60}",
                                 path=p.parent / "config.json")
    kwargs = {**run_kwargs, **dict(env_kwargs or {})}
    model = load_model(p, config.get("algo"))  # before the environment: nothing to close
    try:
        env = gym.make(env_id, **kwargs)
    except (TypeError, ValueError) as exc:  # the project's own errors pass through as they are
        if isinstance(exc, AliceGymError):
            raise
        raise ConfigurationError(" ".join(str(exc).split()), argument="--env-kwargs") from exc
    try:
        policy = model_policy(model, p, env.unwrapped, config)  # the run's own view first
        if view_kwargs:
            probe = {**config, "per_block_kwargs": {**dict(config.get("per_block_kwargs") or {}),
                                                    **view_kwargs}}
            try:
                policy = model_policy(model, p, env.unwrapped, probe)
            except ConfigurationError as exc:
                raise ConfigurationError(exc.reason.removeprefix("bad per_block_kwargs: "),
                                         argument="--per-block-kwargs") from exc
    except BaseException:
        env.close()
        raise
    return config, env_id, kwargs, env, model, policy


def evaluate_model(path: str | Path, episodes: int = 100, seed: int = 50_000,
                   env_kwargs: dict[str, Any] | None = None,
                   view_kwargs: dict[str, Any] | None = None,
                   deterministic: bool = True) -> dict[str, Any]:
    """Episodes of the model at ``path`` on starts from ``seed, seed + 1, ...``
    (``view_kwargs``: see :func:`load_run_policy`; ``deterministic=False`` samples the
    policy's actions; torch is seeded with ``seed`` first).

    The figures are :func:`alice_gym.suite.evaluation.evaluate_env`'s (the protocol
    behind every reported figure), plus the feasibility of each episode's start
    (:func:`agents.train.start_is_feasible`): ``feasible_fraction`` and
    ``success_rate_feasible`` (NaN when no start was feasible).
    """
    p = Path(path)
    _, env_id, kwargs, env, _, policy = load_run_policy(p, episodes, env_kwargs, view_kwargs)
    feasible: list[tuple[bool, bool]] = []  # (start feasible, success) per episode
    t0 = time.perf_counter()
    try:
        report = evaluate_env(policy, env, episodes=episodes, seed=seed,
                              deterministic=deterministic,
                              on_episode_end=lambda e, r: feasible.append(
                                  (start_is_feasible(e), r.success)))
    finally:
        env.close()
    n_feasible = sum(f for f, _ in feasible)
    result = {
        **report.summary(),
        "feasible_fraction": n_feasible / episodes,
        "success_rate_feasible": (sum(f and s for f, s in feasible) / n_feasible
                                  if n_feasible else float("nan")),
    }
    return {**result, "episodes": episodes, "seed": seed, "deterministic": bool(deterministic),
            "model": recorded_path(p), "env": env_id,
            "env_kwargs": kwargs, **({"per_block_kwargs": view_kwargs} if view_kwargs else {}),
            "wall_time": round(time.perf_counter() - t0, 1),
            "format": "alice-gym-eval", "version": 1}


def trained_families(config: dict[str, Any]) -> list[str] | None:
    """The families a suite model trained on (its ``config.json``'s ``suite``), or None for a
    single-task model."""
    suite = config.get("suite")
    if not isinstance(suite, dict):
        return None
    return list(SuiteOptions.from_mapping(suite).mixture().scenarios)


def evaluate_families(path: str | Path, families: list[str], episodes: int = 100,
                      seed: int = 50_000, env_kwargs: dict[str, Any] | None = None,
                      deterministic: bool = True) -> dict[str, Any]:
    """:func:`evaluate_model` once per family: family ``F`` at demonstration seed ``seed``
    (no training episode drew it: training seeds lie below
    :data:`agents.mixture.TRAIN_SEEDS`), random starts from ``seed, seed + 1, ...``, each
    result marked ``seen`` when the model trained on ``F`` (a single-task model: its own
    scenario's family); then the mean success over the seen and the unseen families."""
    known = all_families()
    names = [n for n in known if n != "debug"] if families == ["all"] else families
    for name in names:
        if name not in known:
            raise ConfigurationError(f"unknown family {name!r:.40}; valid: "
                                     f"{', '.join(known)}", argument="--families")
    config = _config(Path(path))
    trained = trained_families(config)
    if trained is None:
        own = str((config.get("env_kwargs") or {}).get("scenario") or "report-run1")
        trained = [own.partition(":")[0]]
    rows: dict[str, Any] = {}
    for name in names:
        kwargs = {**dict(env_kwargs or {}), "scenario": f"{name}:seed={seed}",
                  "imitator_start": "random"}
        rows[name] = {**evaluate_model(path, episodes, seed, kwargs, deterministic=deterministic),
                      "seen": name in trained}
    rates = {seen: [r["success_rate"] for r in rows.values() if r["seen"] == seen]
             for seen in (True, False)}
    return {"families": rows, "episodes": episodes, "seed": seed, "model": recorded_path(path),
            "seen_success": sum(rates[True]) / len(rates[True]) if rates[True] else float("nan"),
            "unseen_success": (sum(rates[False]) / len(rates[False]) if rates[False]
                               else float("nan")),
            "format": "alice-gym-eval-families", "version": 1}


def model_parser(prog: str, description: str, episodes: int) -> argparse.ArgumentParser:
    """The command line shared by ``agents.evaluate`` and ``agents.diagnose``."""
    p = CliParser(prog=prog, description=description)
    p.add_argument("model", help="a model zip written by agents.train")
    p.add_argument("--episodes", type=int_option, default=episodes, help="at least 1")
    p.add_argument("--seed", type=int_option, default=50_000,
                   help=f"first start's seed, in [0, {SEED_MAX}]")
    p.add_argument("--env-kwargs", default="{}", help="JSON object overriding the run's kwargs")
    p.add_argument("--per-block-kwargs", default="{}",
                   help="JSON object overriding a per-block model's release rule, grip gate "
                        "and block selection "
                        f"(keys: {', '.join(POLICY_VIEW_KEYS)})")
    p.add_argument("--out", default=None, help="also write the JSON here (a file)")
    p.add_argument("--threads", type=int_option, default=1,
                   help=f"torch threads, in [1, {MAX_THREADS}] (default 1: several evaluations "
                        "share the cores)")
    return p


def check_model_args(args: argparse.Namespace) -> Path | None:
    """Check the options of :func:`model_parser` before any work; the ``--out`` path (or None)."""
    out = None if args.out is None else check_out(args.out, kind="file")
    if out is not None:  # the report never replaces the model it reports on
        check_output_not_input(out, [args.model], argument="--out")
    if not str(args.model).strip():
        raise ConfigurationError("is an empty path; give a model zip written by agents.train",
                                 argument="model")
    check_int(args.episodes, "--episodes", 1)
    check_int(args.seed, "--seed", 0, SEED_MAX)
    check_int(args.threads, "--threads", 1, MAX_THREADS)
    return out


def _no_nan(value: Any) -> Any:
    """``value`` with every NaN (at any depth) as None: strict JSON."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_no_nan(v) for v in value]
    return value


def run_model_command(args: argparse.Namespace, run: Any) -> int:
    """Call ``run(model, episodes, seed, env_kwargs, view_kwargs)`` with the parsed ``args`` and
    print (with ``--out`` also write, atomically) its JSON result.

    Returns 0; raises :class:`~alice_gym.core.errors.AliceGymError` on a bad argument
    (checked, ``--out`` first, before anything is loaded).
    """
    out = check_model_args(args)
    env_kwargs = parse_json_object(args.env_kwargs, "--env-kwargs")
    view_kwargs = parse_json_object(args.per_block_kwargs, "--per-block-kwargs")
    import torch

    torch.set_num_threads(args.threads)
    try:
        result = run(args.model, args.episodes, args.seed, env_kwargs, view_kwargs)
    except ConfigurationError as exc:
        if exc.path is None and exc.argument == "path":  # the API's name of the positional
            raise ConfigurationError(exc.reason, argument="model") from exc
        raise
    text = json.dumps(_no_nan(result), indent=2, sort_keys=True)
    if out is not None:
        atomic_write_text(out, text + "\n")
    print(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = model_parser("python -m agents.evaluate", __doc__.splitlines()[0], 100)
    p.add_argument("--stochastic", action="store_true",
                   help="sample the policy's actions instead of taking its mean action")
    p.add_argument("--families", default=None,
                   help="evaluate per task family (comma-separated, or 'all'): each at "
                        "demonstration seed --seed from random starts, marked seen or unseen "
                        "by the model's training")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point: 0 on success, 2 (after one line on stderr) on a bad argument."""
    def command(args: argparse.Namespace) -> int:
        """Evaluate, deterministically unless ``--stochastic``."""

        def run(path: str, episodes: int, seed: int, env_kwargs: dict[str, Any],
                view_kwargs: dict[str, Any]) -> dict[str, Any]:
            """:func:`evaluate_model` (per family with ``--families``) with the command's
            ``--stochastic``."""
            if args.families is not None:
                if view_kwargs:
                    raise ConfigurationError("--per-block-kwargs cannot be combined with "
                                             "--families", argument="--families")
                names = [f.strip() for f in args.families.split(",") if f.strip()]
                return evaluate_families(path, names, episodes, seed, env_kwargs,
                                         deterministic=not args.stochastic)
            return evaluate_model(path, episodes, seed, env_kwargs, view_kwargs,
                                  deterministic=not args.stochastic)

        return run_model_command(args, run)

    return cli_main(build_parser(), argv, command)


if __name__ == "__main__":
    sys.exit(main())
