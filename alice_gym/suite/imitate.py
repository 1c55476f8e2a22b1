"""Imitating end to end: solve, command, execute in an environment, capture.

:func:`imitate` is what ``alice-gym imitate`` runs: it solves the recipe from
the imitator's start, turns it into the platform's action commands, executes
them with the scripted controller (the analytic generating mechanism) in the
platform's Gymnasium environment, and writes into a folder:

``commands.json``
    the target-specific action commands.
``imitation.csv``
    the captured imitation as a demonstration file at the capture rate
    (240 Hz by default), which ``alice-gym imitate`` accepts back as its
    input: cultural transmission (report 7.1, 7.3).
``summary.json``
    per sub-goal and object: the metric value when the sub-goal was achieved
    (or at the end, if never), and overall success.
``commands.png`` / ``behaviour.png``
    the commands (report figures 9, 10, 12 left) and the captured behaviour
    (figures 9, 10, 13 right).
``video.mp4``
    the execution (``video.gif`` where no MP4 encoder is available).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from alice_gym.alice.generators import MechanismPolicy, from_spec
from alice_gym.bodies.registration import PLATFORMS, env_class
from alice_gym.core import viz
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import ConfigurationError, InputError, choices_text
from alice_gym.core.io import atomic_write_text, check_output_path, staged_output_dir
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.reproduce import slug
from alice_gym.core.validate import resolve_options

__all__ = ["imitate", "ImitateOptions", "imitate_all", "PLATFORMS", "make_env", "resample", "check_env_kwargs",
           "OWN_ENV_KWARGS"]

CAPTURE_RATE_HZ = 240.0
#: zero-action steps allowed after the last command for the body to come to rest
SETTLE_STEPS = 25


def make_env(platform: str, **kwargs: Any) -> Any:
    """Construct the environment class of ``platform`` directly (no gym.make wrappers)."""
    if platform not in PLATFORMS:
        raise ConfigurationError(
            f"unknown platform {platform!r}; valid: {choices_text(PLATFORMS)}", argument="platform"
        )
    cls = env_class(platform)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # an unknown keyword argument
        raise ConfigurationError(f"{exc}", argument="env_kwargs") from exc


def resample(times: NDArray[np.float64], poses: NDArray[np.float64], rate_hz: float) -> tuple[
    NDArray[np.float64], NDArray[np.float64]
]:
    """Linearly resample a pose trajectory ``(T, N, 3)`` to ``rate_hz`` (angles unwrapped)."""
    new_t = np.arange(0.0, times[-1] + 0.5 / rate_hz, 1.0 / rate_hz)
    new_t = new_t[new_t <= times[-1] + 1e-12]
    flat = poses.reshape(len(times), -1, 3)
    out = np.empty((len(new_t), flat.shape[1], 3))
    for i in range(flat.shape[1]):
        out[:, i, 0] = np.interp(new_t, times, flat[:, i, 0])
        out[:, i, 1] = np.interp(new_t, times, flat[:, i, 1])
        out[:, i, 2] = np.interp(new_t, times, np.unwrap(flat[:, i, 2]))
    out[..., 2] = np.mod(out[..., 2] + math.pi, 2 * math.pi) - math.pi
    return new_t, out


class _MechanismController:
    """Drives an environment with a generating mechanism, one sub-goal at a time
    (:class:`alice_gym.alice.generators.MechanismPolicy` behind the controllers' ``act``)."""

    def __init__(self, env: Any, mechanism: Any, *, attempts: int = 3, seed: int = 0) -> None:
        self.policy = MechanismPolicy(env, mechanism, np.random.default_rng(seed), attempts)

    def act(self, embodiment: Any) -> NDArray[np.float32] | None:
        """The next action, or None when every sub-goal is done or attempts ran out."""
        return self.policy.next_action()


def _capture(objects: tuple[str, ...], times: NDArray[np.float64], poses: NDArray[np.float64],
             footprints: NDArray[np.float64], workspace: Any) -> tuple[Any, bool]:
    """The captured imitation as a :class:`~alice_gym.core.demonstration.Demonstration`.

    A body may leave a footprint slightly over an edge (a robot pressed against
    it) or push a block off the table (a fault): then the captured poses are
    clipped so that every footprint lies on the table, and the second value is
    True (recorded in the summary as ``capture_clipped_to_table``).
    """
    try:
        return Demonstration(objects=objects, times=times, poses=poses, footprints=footprints,
                             workspace=workspace), False
    except InputError:
        pass
    p = poses.copy()
    c, s = np.abs(np.cos(p[..., 2])), np.abs(np.sin(p[..., 2]))
    half_x = 0.5 * (footprints[:, 0] * c + footprints[:, 1] * s)
    half_y = 0.5 * (footprints[:, 0] * s + footprints[:, 1] * c)
    p[..., 0] = np.clip(p[..., 0], half_x, workspace.width - half_x)
    p[..., 1] = np.clip(p[..., 1], half_y, workspace.height - half_y)
    return Demonstration(objects=objects, times=times, poses=p, footprints=footprints,
                         workspace=workspace), True


def _write_video(frames: list[NDArray[np.uint8]], out: Path, fps: int) -> Path | None:
    if not frames:
        return None

    path = out / "video.mp4"
    try:
        imageio.mimsave(path, frames, fps=fps, macro_block_size=1)  # type: ignore[arg-type]
        return path
    except Exception:  # no ffmpeg: fall back to GIF
        path = out / "video.gif"
        imageio.mimsave(path, frames, duration=1.0 / fps)  # type: ignore[arg-type]
        return path


#: environment keyword arguments that :func:`imitate` sets from its own parameters
#: (the key -> the parameter): in ``env_kwargs`` they would be a second, conflicting value
OWN_ENV_KWARGS = {"scenario": "source", "metrics": "metrics", "granularity": "granularity",
                  "imitator_start": "start", "render_mode": "video"}


def check_env_kwargs(env_kwargs: dict[str, Any] | None, *, argument: str = "env_kwargs",
                     owners: dict[str, str] | None = None) -> dict[str, Any]:
    """Reject ``env_kwargs`` keys that another parameter (or option) already sets.

    ``owners`` maps each such key to the parameter or option that sets it
    (default :data:`OWN_ENV_KWARGS`).  A key there is an error even when the
    owning parameter is left at its default, so that each setting has one
    place: the value is never chosen silently between two.

    Returns:
        A copy of ``env_kwargs`` (``{}`` for None).

    Raises:
        ConfigurationError: naming ``argument``, the key and its owner.
    """
    owners = OWN_ENV_KWARGS if owners is None else owners
    kwargs = dict(env_kwargs or {})
    for key in kwargs:
        if key in owners:
            raise ConfigurationError(
                f"key {key!r} is set by {owners[key]}; give it there, not here", argument=argument
            )
    return kwargs


def _mechanism(controller: str, on_blocked: str, order: str) -> Any:
    """The generating mechanism ``NAME[:PATH]`` of ``controller`` (None for ``"scripted"``)."""
    if controller == "scripted":
        return None

    # the analytic mechanism solves with the same options as the scripted recipe
    solver_kwargs = ({"on_blocked": on_blocked, "order": order}
                     if controller.partition(":")[0] == "analytic" else {})
    return from_spec(controller, **solver_kwargs)


def _actor(env: Any, commands: Any, mechanism: Any) -> Any:
    """The scripted controller of ``commands``, or ``mechanism`` driving ``env``."""
    if mechanism is None:
        return env.embodiment.controller(commands)
    return _MechanismController(env, mechanism)


def _execute(env: Any, actor: Any, *, video: bool, video_fps: int) -> dict[str, Any]:
    """Run ``actor`` on ``env`` to the end; the captured times, poses, frames, steps and fault."""
    emb = env.embodiment
    dt = float(emb.control_dt)
    times = [0.0]
    poses = [emb.object_poses().copy()]
    frames: list[NDArray[np.uint8]] = []
    frame_every = max(1, round(1.0 / (video_fps * dt)))
    if video:
        frames.append(env.render())
    terminated = truncated = False
    fault = None
    steps = settle = 0
    while steps < env.max_episode_steps:
        action = actor.act(emb)
        if action is None:
            # commands done: hold still a little so that the body can settle
            # (a sub-goal counts only once the imitator is at rest)
            if terminated or truncated or settle >= SETTLE_STEPS:
                break
            settle += 1
            action = np.zeros(env.action_space.shape, dtype=np.float32)
        if not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(action)
            fault = info.get("fault")
            if truncated and fault is None:
                truncated = False  # the time limit does not stop the scripted commands
        else:  # all sub-goals achieved: finish the commands (return home) on the body
            emb.step(np.clip(action, env.action_space.low, env.action_space.high))
        steps += 1
        times.append(steps * dt)
        poses.append(emb.object_poses().copy())
        if video and steps % frame_every == 0:
            frames.append(env.render())
        if fault is not None:
            break
    return {"times": np.asarray(times), "poses": np.asarray(poses), "frames": frames,
            "steps": steps, "dt": dt, "fault": fault}


def _summary(env: Any, recipe: Any, run: dict[str, Any], **header: Any) -> dict[str, Any]:
    """The summary dictionary of an executed imitation (``header``: source, platform, ...)."""
    achievements = {a["k"]: a for a in env.achievements}
    final_poses = env.safe_poses()
    chain = env.target_chain
    n_sub = len(env.subgoals)
    per_subgoal = []
    for k in range(n_sub):
        rec = achievements.get(k)
        per_subgoal.append({
            "subgoal": k,
            "frame": int(env.subgoals.frames[k]),
            "achieved": rec is not None,
            "step": None if rec is None else int(rec["step"]),
            # the metric value when the sub-goal was achieved, else at the end
            "residuals": {o: float(v) for o, v in zip(env.objects, (
                rec["values"] if rec is not None else env.metric_spec.values(
                    final_poses, chain[k], angle_weight=env.angle_weight)))},
        })
    scripted = header["controller"] == "scripted"
    return {
        "format": "alice-gym/imitation-summary",
        "version": 1,
        "source": header["source"],
        "platform": header["platform"],
        "metrics": env.metric_spec.to_string(),
        "granularity": env.granularity,
        "on_blocked": header["on_blocked"],
        "order": (list(recipe.order) if scripted else None),
        "controller": header["controller"],
        "correspondence_class": int(env.correspondence_class),
        "success": bool(len(achievements) == n_sub and run["fault"] is None),
        "subgoals_achieved": len(achievements),
        "n_subgoals": n_sub,
        "steps": run["steps"],
        "simulated_seconds": run["steps"] * run["dt"],
        "fault": run["fault"],
        "final_error_to_recipe": {
            o: float(np.hypot(*(final_poses[i, :2] - recipe.achieved[-1, i, :2])))
            for i, o in enumerate(env.objects)
        },
        "per_subgoal": per_subgoal,
    }


def _write_outputs(out: Path, env: Any, recipe: Any, commands: Any, run: dict[str, Any],
                   summary: dict[str, Any], *, video: bool, video_fps: int) -> None:
    """Write commands.json, imitation.csv, the two figures, the video and summary.json."""
    import matplotlib.pyplot as plt

    platform = summary["platform"]
    emb = env.embodiment
    atomic_write_text(out / "commands.json", json.dumps(commands, indent=1) + "\n")
    t_arr, p_arr = resample(run["times"], run["poses"], CAPTURE_RATE_HZ)
    footprints = np.asarray(getattr(emb, "imitation_footprints", env.footprints))
    capture, clipped = _capture(env.objects, t_arr, p_arr, footprints, env.workspace)
    summary["capture_clipped_to_table"] = clipped
    capture.save(out / "imitation.csv")
    spec = viz.compact_spec(env.metric_spec.to_string())
    fig, ax = plt.subplots(figsize=(4.2, 4.2))
    viz.plot_recipe(recipe, ax, workspace=env.workspace, footprints=env.footprints, style=emb.plot_style,
                    title=f"{platform}: commands\n{spec}")
    tool_path = emb.tool_path(commands)
    if tool_path is not None:
        viz.plot_tool_path(tool_path, ax, markers=tool_path)
    viz.save_figure(fig, out / "commands.png")
    fig, ax = plt.subplots(figsize=(4.2, 4.2))
    viz.plot_demonstration(capture, ax, title=f"{platform}: imitative behaviour\n{spec}")
    viz.save_figure(fig, out / "behaviour.png")
    video_path = _write_video(run["frames"], out, video_fps) if video else None
    summary["video"] = None if video_path is None else video_path.name
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1) + "\n")


@dataclass(frozen=True)
class ImitateOptions:
    """The keyword options of :func:`imitate` (see it for their meaning)."""

    start: NDArray[np.float64] | None = None
    granularity: str | None = None
    on_blocked: str = "stop"
    order: str = "dependency"
    video: bool = True
    video_fps: int = 25
    max_steps: int | None = None
    env_kwargs: dict[str, Any] | None = None
    controller: str = "scripted"


def imitate(
    source: str | Path,
    platform: str,
    metrics: str,
    out: str | Path,
    *,
    options: ImitateOptions | None = None,
    **overrides: Any,
) -> dict[str, Any]:
    """Imitate ``source`` (scenario name or demonstration file) on ``platform``.

    The keywords (``start``, ``granularity``, ``on_blocked``, ``order``, ``video``,
    ``video_fps``, ``max_steps``, ``env_kwargs``, ``controller``) are the fields of
    :class:`ImitateOptions`: give them one by one, or as ``options`` (a keyword given
    as well overrides its field).

    ``controller`` is ``"scripted"`` (the platform's scripted controller
    executing the recipe's commands) or a generating mechanism ``NAME[:PATH]``
    (e.g. ``"sb3:runs/robots/model.zip"``, ``"random_search"``), asked for an
    action sequence at every sub-goal (up to three times while it falls short).
    ``on_blocked`` and ``order`` are the solver's (:func:`alice_gym.core.solver.solve`).
    ``env_kwargs`` are further arguments of the environment; a key that a
    parameter here sets (:data:`OWN_ENV_KWARGS`, and ``max_episode_steps``
    when ``max_steps`` is given) is a
    :class:`~alice_gym.core.errors.ConfigurationError`.

    ``out`` is checked before the environment is built
    (:func:`alice_gym.core.io.check_output_path`), and filled only when everything
    has been written (:func:`alice_gym.core.io.staged_output_dir`): an error leaves
    no output.

    Returns the summary dictionary (also written to ``summary.json``); its
    ``"success"`` is True when every sub-goal was achieved within tolerance.
    """
    opts = resolve_options("imitate", ImitateOptions, options, overrides)
    on_blocked, order, video, video_fps = opts.on_blocked, opts.order, opts.video, opts.video_fps
    max_steps, controller = opts.max_steps, opts.controller
    out = check_output_path(out, argument="out", kind="dir")
    owners = dict(OWN_ENV_KWARGS)
    if max_steps is not None:
        owners["max_episode_steps"] = "max_steps"
    kwargs = check_env_kwargs(opts.env_kwargs, owners=owners)
    kwargs.update(scenario=source, metrics=metrics, granularity=opts.granularity,
                  render_mode="rgb_array" if video else None)
    if opts.start is not None:
        kwargs["imitator_start"] = opts.start
    mechanism = _mechanism(controller, on_blocked, order)  # a bad name fails before the env
    env = make_env(platform, **kwargs)
    if max_steps is not None:
        env.max_episode_steps = max_steps
    try:
        env.reset(seed=0)
        recipe = env.solve_recipe(on_blocked=on_blocked, order=order)
        commands = env.embodiment.commands(recipe)
        actor = _actor(env, commands, mechanism)
        run = _execute(env, actor, video=video, video_fps=video_fps)
        summary = _summary(env, recipe, run, source=str(source), platform=platform,
                           on_blocked=on_blocked, controller=controller)
        with staged_output_dir(out, argument="out") as scratch:
            _write_outputs(scratch, env, recipe, commands, run, summary, video=video,
                           video_fps=video_fps)
        return summary
    finally:
        env.close()


def imitate_all(run: str, scenario: Any, platforms: list[str], folder: Path, *,
                video: bool = True) -> list[str]:
    """Imitate every report metric spec of ``scenario`` on every platform (for ``make demo``).

    Writes one video per run and platform (the first spec's) and returns
    Markdown lines for the index.
    """

    lines: list[str] = []
    for platform in platforms:
        lines += [f"### {run} on the {platform} platform", "",
                  "| metrics | success | commands | behaviour |", "|---|---|---|---|"]
        specs = list(scenario.metrics)
        if "orientation" not in env_class(platform).embodiment_class.aspects:
            specs = list(dict.fromkeys(_displacement_only(s, scenario) for s in specs))
        first = True
        for spec in tqdm(specs, desc=f"{run}/{platform}", leave=False):
            parse_metrics(spec, scenario.demonstration.objects)
            sub = folder / platform / slug(spec)
            summary = imitate(run, platform, spec, sub, video=video and first)
            rel = f"{run}/{platform}/{slug(spec)}"
            lines.append(f"| `{spec}` | {'yes' if summary['success'] else 'NO'} "
                         f"({summary['subgoals_achieved']}/{summary['n_subgoals']}) | "
                         f"![]({rel}/commands.png) | ![]({rel}/behaviour.png) |")
            if first and summary.get("video"):
                lines.append(f"| video | | [{summary['video']}]({rel}/{summary['video']}) | |")
            first = False
        lines.append("")
    return lines


def _displacement_only(spec: str, scenario: Any) -> str:
    parsed = parse_metrics(spec, scenario.demonstration.objects)
    parts = []
    for name, om in zip(parsed.objects, parsed.per_object):
        terms = [t.to_string() for t in om.displacement_terms] or ["none"]
        parts.append(f"{name}={'+'.join(terms)}")
    texts = {p.split("=", 1)[1] for p in parts}
    return texts.pop() if len(texts) == 1 else ",".join(parts)
