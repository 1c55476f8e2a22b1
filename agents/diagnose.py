"""Diagnose a per-block manipulator model: where does it grip, carry, hold and let go?

::

    python -m agents.diagnose runs/NAME/model.zip --episodes 5 --seed 50000 [--out FILE.json]

Runs the model (deterministically, as :mod:`agents.evaluate` does, with the
release rule of its run if it had one) on fresh starts and reports, per
episode and summed over them:

* ``objects_placed``: blocks within both tolerances and not held at the end;
* ``grips``: how often each block was picked up; ``releases``: each let-go
  with the block, step, the block's position error (m) and angle error (rad)
  just after it, and the cup face's height above a resting block's top (m);
* ``held_in_tolerance_steps``: steps on which the cup held a block that lay
  within both tolerances of its target (where releasing would place it), with
  the cup's height over those steps (``cup_lift``: min and median, m);
* for SAC models, on those steps: the actor's suction component before the
  squash (``suction_mean``, ``suction_std``: median over the steps) and the
  smaller critic's value of the policy's action with the suction set to hold
  (+1) or release (-1) (``q_hold``, ``q_release``: medians).

These are the measurements behind the manipulator entry of
``agents/hyperparams/sac.yml``: a policy that carries a block to its target
and then holds it shows ``held_in_tolerance_steps`` in the hundreds and no
releases; ``q_release`` below ``q_hold`` says the critic, not exploration,
keeps it holding.

A per-block *command* model (``per_block_commands``: the manipulator at
``control="commands"``) is asked where its commands go instead, per episode and
summed:

* ``commands`` (pick-and-places), ``noops`` (steps where it moves no block);
* ``on_target_moves``: commands for a block already within both tolerances of
  the target the command was chosen for, and ``knocked_out``: those that left
  it outside;
* for commands to a block outside the tolerances: the commanded place pose's
  position error (m) and angle error (rad) against the block's target
  (``command_position_error``, ``command_angle_error``: median and 90th
  percentile) and the share of them whose block then lay within both
  (``placed_within_tolerance``);
* at the end, every block's position and angle error (``final_errors``) and
  the sub-goal reached.

The commanded pose's error is the policy's own imprecision (an exact
correction places within a millimetre).  Loading a model
zip unpickles code: name only files you trust.  Exit status 2 with one line on
a bad argument.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

import alice_gym  # noqa: F401  (registers the environment ids)
from agents import cli_main
from agents.evaluate import load_run_policy, model_parser, run_model_command
from agents.per_block import select_block
from agents.sb3_generator import _config
from alice_gym.core.errors import ConfigurationError

__all__ = ["diagnose_model", "diagnose_commands", "main"]


def _actor_critic(model: Any, single: dict[str, Any], action: Any) -> tuple[float, float, float,
                                                                             float] | None:
    """Suction pre-squash mean and std, and min-critic Q with the suction at +1 and -1."""
    import torch

    actor = getattr(model, "actor", None)
    if actor is None or not hasattr(actor, "get_action_dist_params"):
        return None
    obs, _ = model.policy.obs_to_tensor(single)
    acts = np.repeat(np.asarray(action, np.float32)[None], 2, axis=0)
    acts[0, 4], acts[1, 4] = 1.0, -1.0
    with torch.no_grad():
        mean, log_std, _ = actor.get_action_dist_params(obs)
        batch = {k: v.repeat(2, *([1] * (v.dim() - 1))) for k, v in obs.items()}
        q = torch.min(*model.critic(batch, torch.as_tensor(acts))).numpy().ravel()
    return float(mean[0, 4]), float(log_std[0, 4].exp()), float(q[0]), float(q[1])


def diagnose_model(path: str | Path, episodes: int = 5, seed: int = 50_000,
                   env_kwargs: dict[str, Any] | None = None,
                   view_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """The per-episode and summed measurements of the module doc for the model at ``path``
    (``view_kwargs``: the release rule, grip gate and selection rule, as
    ``agents.evaluate``'s ``--per-block-kwargs``)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError(f"no model file at {str(p)!r}", argument="path")
    config = _config(p)
    if config.get("per_block_commands") and not view_kwargs:
        _, _, _, env, _, policy = load_run_policy(p, episodes, env_kwargs)
        try:
            return {"model": str(p), "seed": seed,
                    **diagnose_commands(policy, env, episodes, seed),
                    "format": "alice-gym-diagnose", "version": 1}
        finally:
            env.close()
    if not config.get("per_block"):
        raise ConfigurationError(f"{str(p)!r} is not a per-block manipulator model (no config.json "
                                 "with per_block: true or per_block_commands: true beside it; "
                                 "--per-block-kwargs needs per_block)", argument="path")
    _, _, _, env, model, policy = load_run_policy(p, episodes, env_kwargs, view_kwargs)
    view = policy.view
    rows = []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        grips = [0] * view.n
        releases: list[dict[str, Any]] = []
        lifts: list[float] = []
        probes: list[tuple[float, float, float, float]] = []
        held_before, done, t = -1, False, 0
        while not done:
            action, _ = policy.predict(obs)
            parts = view.parts(obs)
            held = parts["held"]
            if held >= 0 and view.done({**parts, "held": -1}, held):
                lifts.append(view.cup_lift(parts))
                probe = _actor_critic(model, view.observe(parts, select_block(view, parts)), action)
                if probe is not None:
                    probes.append(probe)
            obs, _, terminated, truncated, info = env.step(action)
            t += 1
            done = bool(terminated or truncated)
            after = view.parts(obs)
            if after["held"] != held_before:
                if after["held"] >= 0:
                    grips[after["held"]] += 1
                if held_before >= 0:
                    pos, ang = view.block_errors(after["achieved"], after["desired"], held_before)
                    releases.append({"block": held_before, "step": t, "position_error": pos,
                                     "angle_error": ang, "cup_lift": view.cup_lift(after)})
                held_before = after["held"]
        within = sum(1 for i in range(view.n) if view.done(after, i))
        row: dict[str, Any] = {"episode": ep, "seed": seed + ep,
                               "success": bool(info.get("is_success", False)),
                               "objects_placed": within, "length": t, "grips": grips,
                               "releases": releases, "held_in_tolerance_steps": len(lifts),
                               "cup_lift": ([min(lifts), float(np.median(lifts))] if lifts else None)}
        if probes:
            arr = np.array(probes)
            row.update({"suction_mean": float(np.median(arr[:, 0])),
                        "suction_std": float(np.median(arr[:, 1])),
                        "q_hold": float(np.median(arr[:, 2])),
                        "q_release": float(np.median(arr[:, 3]))})
        rows.append(row)
    env.close()
    summary = {"episodes": episodes, "successes": sum(r["success"] for r in rows),
               "mean_objects_placed": float(np.mean([r["objects_placed"] for r in rows])),
               "grips": int(sum(sum(r["grips"]) for r in rows)),
               "releases": int(sum(len(r["releases"]) for r in rows)),
               "held_in_tolerance_steps": int(sum(r["held_in_tolerance_steps"] for r in rows))}
    return {"model": str(p), "seed": seed, "summary": summary, "per_episode": rows,
            **({"per_block_kwargs": dict(view_kwargs)} if view_kwargs else {}),
            "format": "alice-gym-diagnose", "version": 1}


class _CommandTally:
    """What one episode's commands did (module doc, per-block command models)."""

    def __init__(self, view: Any) -> None:
        self.view, self.blocks, self.layer = view, view.blocks, view.layer
        self.commands = self.noops = self.on_target = self.knocked_out = 0
        self.errors: list[tuple[float, float]] = []  # commanded pose vs target, off-target blocks
        self.placed: list[bool] = []

    def within(self, achieved: Any, desired: Any, i: int) -> bool:
        """Block ``i`` within both tolerances (nothing is held between commands)."""
        return bool(self.blocks.done({"achieved": achieved, "desired": desired, "held": -1}, i))

    def add(self, command: Any, before: dict[str, Any], after: dict[str, Any]) -> None:
        """Count one command, given the block poses before and after it."""
        if not self.view.moves(command[1:]):  # the policy's no-op
            self.noops += 1
            return
        self.commands += 1
        i = self.layer.block(float(command[0]))
        ach, des = before["achieved"], before["desired"]
        if self.within(ach, des, i):
            self.on_target += 1
            self.knocked_out += not self.within(after["achieved"], des, i)
            return
        theta = math.atan2(ach[i, 3], ach[i, 2]) + float(command[3]) * math.pi
        aim = ach.copy()
        aim[i] = [ach[i, 0] + command[1] * self.layer.reach, ach[i, 1] + command[2] * self.layer.reach,
                  math.cos(theta), math.sin(theta)]
        self.errors.append(self.blocks.block_errors(aim, des, i))
        self.placed.append(self.within(after["achieved"], des, i))

    def merge(self, other: _CommandTally) -> None:
        """Add another episode's counts to these."""
        self.commands += other.commands
        self.noops += other.noops
        self.on_target += other.on_target
        self.knocked_out += other.knocked_out
        self.errors += other.errors
        self.placed += other.placed

    def row(self) -> dict[str, Any]:
        """The counts and error percentiles."""
        e = np.array(self.errors).reshape(-1, 2)

        def pct(col: int) -> list[float] | None:
            return [float(v) for v in np.percentile(e[:, col], [50, 90])] if len(e) else None

        return {"commands": self.commands, "noops": self.noops,
                "on_target_moves": self.on_target, "knocked_out": self.knocked_out,
                "off_target_moves": len(self.errors),
                "command_position_error": pct(0), "command_angle_error": pct(1),
                "placed_within_tolerance": (float(np.mean(self.placed)) if self.placed else None)}


def diagnose_commands(policy: Any, env: Any, episodes: int, seed: int) -> dict[str, Any]:
    """The module doc's measurements of a per-block command ``policy``
    (:class:`agents.per_block_commands.PerBlockCommandPolicy`) on ``episodes`` starts of
    ``env`` seeded ``seed, seed + 1, ...``: ``{"summary": ..., "per_episode": [...]}``."""
    view = policy.view
    rows, every = [], _CommandTally(view)
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        tally, done = _CommandTally(view), False
        parts = view.blocks.parts(obs)
        while not done:
            command, _ = policy.predict(obs)
            obs, _, terminated, truncated, info = env.step(command)
            done = bool(terminated or truncated)
            after = view.blocks.parts(obs)
            tally.add(np.asarray(command, np.float64), parts, after)
            parts = after
        errors = [view.blocks.block_errors(parts["achieved"], parts["desired"], i)
                  for i in range(view.n)]
        rows.append({"episode": ep, "seed": seed + ep,
                     "success": bool(info.get("is_success", False)),
                     "subgoal": int(info.get("subgoal", -1)), **tally.row(),
                     "final_errors": [[float(p), float(a)] for p, a in errors]})
        every.merge(tally)
    summary = {"episodes": episodes, "successes": sum(r["success"] for r in rows), **every.row()}
    return {"summary": summary, "per_episode": rows}


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    return model_parser("python -m agents.diagnose", __doc__.splitlines()[0], 5)


def main(argv: list[str] | None = None) -> int:
    """Entry point: 0 on success, 2 (after one line on stderr) on a bad argument."""
    return cli_main(build_parser(), argv, lambda args: run_model_command(args, diagnose_model))


if __name__ == "__main__":
    sys.exit(main())
