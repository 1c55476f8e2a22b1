"""Evaluate a trained model zip again, on fresh starts, as ``agents.train`` evaluates it.

::

    python -m agents.evaluate runs/NAME/best_model.zip --episodes 100 --seed 50000 \\
        [--env-kwargs '{"granularity": "fine"}'] [--out runs/NAME/eval-50000.json]

The environment id, its constructor arguments and the policy's view
(``per_robot`` / ``per_block``) come from the ``config.json`` that
``agents.train`` wrote beside the zip; ``--env-kwargs`` overrides single
arguments (e.g. another granularity).  Prints (and with ``--out`` writes
atomically) a JSON object: ``success_rate``, ``mean_final_metric``,
``mean_episode_length``, ``feasible_fraction``, ``success_rate_feasible``,
``mean_objects_within_tolerance``, plus the episodes, seed, model and wall time.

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
from alice_gym.errors import AliceGymError, ConfigurationError
from alice_gym.io import atomic_write_text, parse_json_object

__all__ = ["evaluate_model", "main"]


def evaluate_model(path: str | Path, episodes: int = 100, seed: int = 50_000,
                   env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Deterministic episodes of the model at ``path`` on starts from ``seed, seed + 1, ...``."""
    from agents.sb3_generator import _config, load_model
    from agents.train import check_env_id, evaluate

    p = Path(path)
    config = _config(p)
    if not config.get("env"):
        raise ConfigurationError(f"no config.json with an 'env' beside {str(p)!r} (written by "
                                 "agents.train)", argument="path")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigurationError(f"must be an integer >= 1, got {episodes!r}", argument="--episodes")
    env_id = check_env_id(str(config["env"]))
    kwargs = {**dict(config.get("env_kwargs") or {}), **dict(env_kwargs or {})}
    try:
        env = gym.make(env_id, **kwargs)
    except TypeError as exc:
        raise ConfigurationError(str(exc).splitlines()[0], argument="--env-kwargs") from exc
    model = load_model(p, config.get("algo"))
    policy: Any = model
    if config.get("per_robot"):
        from agents.per_robot import PerRobotPolicy

        policy = PerRobotPolicy(model, int(env.unwrapped.n_objects),
                                float(config.get("per_robot_scale", 1.0)))
    elif config.get("per_block"):
        from agents.per_block import PerBlockPolicy

        view = config.get("per_block_kwargs") or {}
        policy = PerBlockPolicy(model, env, float(view.get("scale", 6.67)),
                                bool(view.get("fine", False)), float(view.get("auto_release", 0.0)))
    t0 = time.perf_counter()
    result = evaluate(policy, env, episodes, seed)
    env.close()
    return {**result, "episodes": episodes, "seed": seed, "model": str(p), "env": env_id,
            "env_kwargs": kwargs, "wall_time": round(time.perf_counter() - t0, 1),
            "format": "alice-gym-eval", "version": 1}


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(prog="python -m agents.evaluate",
                                description=__doc__.splitlines()[0])
    p.add_argument("model", type=Path, help="a model zip written by agents.train")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=50_000, help="first start's seed")
    p.add_argument("--env-kwargs", default="{}", help="JSON object overriding the run's kwargs")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: several evaluations share the cores)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point: 0 on success, 2 on a bad argument."""
    args = build_parser().parse_args(argv)
    if args.threads < 1:
        print(f"error: --threads: must be an integer >= 1, got {args.threads}", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(args.threads)
    try:
        result = evaluate_model(args.model, args.episodes, args.seed,
                                parse_json_object(args.env_kwargs, "--env-kwargs"))
    except AliceGymError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v)
                       for k, v in result.items()}, indent=2, sort_keys=True)
    if args.out is not None:
        atomic_write_text(args.out, text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
