"""Step 1 of :mod:`agents.train`: read and check the training configuration.

Everything here runs before anything is built or written: no environment, no model,
no run folder.  :func:`resolve_run` turns the parsed command line into the run's
configuration (the ``config.json`` entries and the algorithm's constructor
arguments); a bad value is a :class:`TrainConfigurationError` (exit status 2 on the
command line).  :mod:`agents.train` then builds the environments and the model and
learns.

The hyperparameters come from ``agents/hyperparams/<algo>.yml``, in the RL
Baselines3 Zoo's own form (``python -m rl_zoo3.train`` reads the same files): the
``default`` entry, updated by the entry of the environment id, updated by the
``--hyperparams`` overrides (:func:`resolve_hyperparams`).  An entry holds the
algorithm's constructor arguments (checked by :func:`check_algo_hyperparams`) and
the Zoo's own keys (:data:`ZOO_KEYS`).  The views are the Zoo's ``vec_env_wrapper``
/ ``env_wrapper`` / ``callback`` classes of ``agents/zoo.py``; each view's options
are one dataclass (:data:`VIEW_OPTIONS`: :class:`agents.per_block.PerBlockOptions`,
:class:`agents.per_robot.PerRobotOptions`,
:class:`agents.per_block_commands.PerBlockCommandOptions`), which documents and
checks them.  HER is on with ``--her``.

Overrides (``--hyperparams``, values parsed as YAML, applied in order):

``KEY=VALUE``
    sets an entry's key: ``learning_rate=0.001``,
    ``policy_kwargs={net_arch: [64, 64]}``, ``vec_env_wrapper=agents.zoo.PerBlockView``
    (the view with its default options), ``vec_env_wrapper=null`` (no view; the
    entry's ``agents.zoo.ScriptedPrefill`` callback lapses with it),
    ``env_wrapper=agents.zoo.FeasibleStarts``, ``callback=null``,
    ``vec_env_wrapper=[{agents.zoo.PerBlockView: {auto_place: 0}}]``.
``KEY.OPTION=VALUE``
    sets one option of the class that the entry's ``vec_env_wrapper``,
    ``env_wrapper`` or ``callback`` names (``vec_env_wrapper.auto_place=0``,
    ``vec_env_wrapper.scale=6.67``, ``callback.episodes=0``), or one entry of a
    mapping (:data:`DOTTED_MAPPINGS`: ``env_kwargs.granularity=fine``,
    ``replay_buffer_kwargs.n_sampled_goal=8``).

A removed option (:mod:`agents.removed`) is refused with one line naming where
its measurements are recorded.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import math
import re
import shlex
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml

import alice_gym  # noqa: F401  (registers the environment ids)
from agents.mixture import SuiteOptions
from agents.per_block import PerBlockOptions, PerBlockPolicy
from agents.per_block_commands import PerBlockCommandOptions, PerBlockCommandPolicy
from agents.per_robot import PerRobotOptions, PerRobotPolicy
from agents.removed import removed_option
from agents.sb3_generator import ALGOS, OFF_POLICY, algorithm_class
from alice_gym.bodies.registration import PLATFORM_ENV_IDS
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.io import parse_json_object

__all__ = ["TrainConfigurationError", "algo_class", "check_env_id", "load_yaml", "parse_overrides",
           "apply_overrides", "resolve_hyperparams", "check_number", "check_algo_hyperparams",
           "resolve_run", "HYPERPARAMS_DIR", "MAX_N_ENVS", "MAX_THREADS", "MAX_BUFFER_SIZE", "ALGOS",
           "OFF_POLICY",
           "ZOO_KEYS", "DOTTED_MAPPINGS", "RESERVED", "ALGO_NUMBERS", "ZOO_CLASSES",
           "VIEW_OPTIONS", "VIEW_ENVS"]

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
#: the most environments ``--n-envs`` (or ``n_envs``) and threads ``--threads`` accept
MAX_N_ENVS = 256
MAX_THREADS = 256
#: the largest replay buffer (``buffer_size``, transitions): ten times SB3's default, a few
#: GiB for the manipulator's observations; a larger one cannot be allocated on one machine
MAX_BUFFER_SIZE = 10_000_000
_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")
_EXPONENT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")
#: keys of a hyperparameter entry that are not constructor arguments of the algorithm: the
#: RL Baselines3 Zoo's own (rl_zoo3's ExperimentManager pops them; agents.train reads them too) ...
ZOO_KEYS = ("n_timesteps", "policy", "env_kwargs", "n_envs", "env_wrapper", "vec_env_wrapper",
            "callback", "frame_stack", "normalize", "noise_type", "noise_std",
            "replay_buffer_class", "replay_buffer_kwargs")
#: the keys whose single entries ``--hyperparams KEY.OPTION=VALUE`` sets (besides the options
#: of the classes named by ``env_wrapper``, ``vec_env_wrapper`` and ``callback``)
DOTTED_MAPPINGS = ("env_kwargs", "policy_kwargs", "replay_buffer_kwargs")


class TrainConfigurationError(ConfigurationError):
    """A bad training configuration (exit status 2 on the command line)."""


# --------------------------------------------------------------------------- configuration
def algo_class(algo: str) -> Any:
    """The stable-baselines3 class of ``algo`` (``sac``, ``td3``, ``ppo``; ``tqc`` from
    sb3-contrib, in the ``rl`` extra)."""
    if algo not in ALGOS:
        raise TrainConfigurationError(f"unknown algorithm {algo!r}; valid: {choices_text(ALGOS)}",
                                      argument="--algo")
    try:
        return algorithm_class(algo, "--algo")
    except ConfigurationError as exc:
        raise TrainConfigurationError(exc.reason, argument="--algo") from exc


def check_env_id(env_id: str) -> str:
    """``env_id`` as registered by alice-gym with Gymnasium (an ``alice_gym:`` prefix is
    accepted); any other id, even another suite's registered one, is an error."""
    bare = env_id.split(":", 1)[1] if env_id.startswith("alice_gym:") else env_id
    ours = sorted(k for k in gym.registry if k.startswith("Jabberwocky"))
    if bare not in ours:  # another suite's environment has none of the goal-conditioned API
        raise TrainConfigurationError(f"unknown environment {env_id!r}; valid: {choices_text(ours)}",
                                      argument="--env")
    return bare


def load_yaml(path: Path) -> dict[str, Any]:
    """A hyperparameter file as a dict of entries (an empty file: ``{}``).

    Raises:
        TrainConfigurationError: naming the file, when it is missing, unreadable,
            malformed YAML or not a mapping of entries to mappings.
    """
    if not path.is_file():
        raise TrainConfigurationError(f"no hyperparameter file {path.name} in {str(path.parent)!r}",
                                      argument="--hyperparams-dir")
    try:
        data = yaml.safe_load(path.read_bytes())
    except OSError as exc:
        raise TrainConfigurationError(f"cannot read it: {exc.strerror or exc}", path=path) from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise TrainConfigurationError(f"malformed YAML: {problem}", path=path, line=line) from exc
    except RecursionError as exc:
        raise TrainConfigurationError("malformed YAML: nested too deeply", path=path) from exc
    if data is None:
        return {}
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise TrainConfigurationError("expected a mapping of entries (env id or 'default') to "
                                      "mappings of hyperparameters", path=path)
    return data


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["a=1", "policy_kwargs={net_arch: [64, 64]}"]`` -> dict, values parsed as YAML, in
    the order given (``KEY.OPTION`` keys are kept as they are: :func:`apply_overrides`)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise TrainConfigurationError(f"expected KEY=VALUE, got {item!r}", argument="--hyperparams")
        out.pop(key.strip(), None)  # the last of repeated keys applies, in its place
        try:
            out[key.strip()] = yaml.safe_load(value)
        except (yaml.YAMLError, RecursionError) as exc:
            raise TrainConfigurationError(f"value of {key!r} is not valid YAML: {value!r:.80}",
                                          argument="--hyperparams") from exc
    return out


#: constructor arguments that agents.train sets itself (from the command line)
RESERVED = {"seed": "--seed", "verbose": None, "tensorboard_log": None, "env": "--env",
            "_init_setup_model": None}


def resolve_hyperparams(algo: str, env_id: str, overrides: dict[str, Any],
                        hyperparams_dir: Path = HYPERPARAMS_DIR) -> dict[str, Any]:
    """``default`` entry, then the env id's entry, then the overrides (:func:`apply_overrides`);
    validated against SB3.

    The Zoo reads the env id's entry alone (``default`` only for ids without one), so the
    shipped entries merge the default with YAML's ``<<: *default``; merging it again here
    changes nothing for them."""
    if not Path(hyperparams_dir).is_dir():
        what = "is not a folder" if Path(hyperparams_dir).exists() else "no such folder"
        raise TrainConfigurationError(f"{what}: {str(hyperparams_dir)!r}",
                                      argument="--hyperparams-dir")
    path = Path(hyperparams_dir) / f"{algo}.yml"
    entries = load_yaml(path)
    params: dict[str, Any] = dict(entries.get("default", {}))
    params.update(entries.get(env_id, {}))
    params = apply_overrides(params, overrides)
    reserved = sorted(str(k) for k in params if k in RESERVED)
    if reserved:
        by = RESERVED[reserved[0]]
        raise TrainConfigurationError(
            f"{reserved[0]!r} is set by agents.train{f' ({by})' if by else ''}, not a "
            "hyperparameter", argument="--hyperparams")
    accepted = set(inspect.signature(algo_class(algo).__init__).parameters) - {"self", "env"}
    removed = removed_option(params)
    if removed is not None:
        raise TrainConfigurationError(removed, argument="--hyperparams")
    unknown = sorted(str(k) for k in set(params) - accepted - set(ZOO_KEYS))
    if unknown:
        raise TrainConfigurationError(
            f"unknown hyperparameter(s) {', '.join(map(repr, unknown))} for {algo}",
            argument="--hyperparams")
    return params


def _as_number(value: Any) -> Any:
    """YAML 1.1 reads ``1e-3`` (no dot) as a string: such a string as the float it spells."""
    if isinstance(value, str) and _EXPONENT.fullmatch(value.strip()):
        return float(value)
    return value


def _range_text(integer: bool, low: float | None, high: float | None, positive: bool) -> str:
    kind = "an integer" if integer else "a number"
    if low is not None and high is not None:
        return f"in [{low:g}, {high:g}]" if not integer else f"{kind} in [{low}, {high}]"
    if positive:
        return f"{kind} > 0"
    return f"{kind} >= {low:g}" if low is not None else kind


def check_number(key: str, value: Any, *, integer: bool = False, low: float | None = None,
                 high: float | None = None, positive: bool = False,
                 argument: str = "--hyperparams", what: str | None = None) -> float:
    """``value`` (a hyperparameter ``key``) as a finite number in range, else a
    :class:`TrainConfigurationError` naming ``argument``: ``abc``, ``.nan``, ``true`` or a
    fractional integer are never read as some other value."""
    value = _as_number(value)
    ok = (not isinstance(value, bool) and isinstance(value, int if integer else (int, float))
          and math.isfinite(value))
    ok = ok and (low is None or value >= low) and (high is None or value <= high)
    ok = ok and (not positive or value > 0)
    if not ok:
        what = what or _range_text(integer, low, high, positive)
        raise TrainConfigurationError(f"{key} must be {what}, got {value!r}", argument=argument)
    return int(value) if integer else float(value)


def _number(hp: dict[str, Any], key: str, default: float, **limits: Any) -> Any:
    """Pop the numeric hyperparameter ``key`` (``default`` if absent), checked."""
    return check_number(key, hp.pop(key, default), **limits)


def _mapping(hp: dict[str, Any], key: str, default: dict[str, Any]) -> dict[str, Any]:
    """Pop the hyperparameter ``key`` (``default`` if absent): a mapping."""
    value = hp.pop(key, default)
    if value is None:
        return dict(default)
    if not isinstance(value, dict):
        raise TrainConfigurationError(f"{key} must be a mapping ({{key: value, ...}}), got "
                                      f"{value!r:.60}", argument="--hyperparams")
    return dict(value)


def _schedule(value: Any, key: str = "learning_rate") -> Any:
    """Zoo-style ``"lin_3e-4"`` -> a linear schedule; a positive number passes through."""
    if isinstance(value, str) and value.startswith("lin_"):
        text = value[4:].strip()
        start = check_number(key, float(text) if _FLOAT.fullmatch(text) else value, positive=True)
        return lambda progress_remaining: progress_remaining * start
    return check_number(key, value, positive=True)


#: numeric constructor arguments of the algorithms: (integer, low, high, positive)
ALGO_NUMBERS: dict[str, tuple[bool, float | None, float | None, bool]] = {
    "buffer_size": (True, 1, MAX_BUFFER_SIZE, False), "learning_starts": (True, 0, None, False),
    "batch_size": (True, 1, None, False), "tau": (False, 0, 1, False),
    "gamma": (False, 0, 1, False), "gae_lambda": (False, 0, 1, False),
    "gradient_steps": (True, -1, None, False), "n_steps": (True, 1, None, False),
    "n_epochs": (True, 1, None, False), "vf_coef": (False, 0, None, False),
    "max_grad_norm": (False, None, None, True), "target_update_interval": (True, 1, None, False),
    "policy_delay": (True, 1, None, False), "target_policy_noise": (False, 0, None, False),
    "target_noise_clip": (False, 0, None, False), "sde_sample_freq": (True, -1, None, False),
    "stats_window_size": (True, 1, None, False), "action_noise": (False, 0, None, False),
}


def check_algo_hyperparams(algo: str, params: dict[str, Any]) -> dict[str, Any]:
    """The algorithm's constructor arguments among ``params``, type- and range-checked.

    Numbers must be finite and in range (:data:`ALGO_NUMBERS`), ``learning_rate`` and
    ``clip_range`` a positive number or ``lin_<number>``, ``train_freq`` an integer
    >= 1 or ``[n, step|episode]``, ``policy_kwargs`` a mapping; any other argument
    whose SB3 default is a bool, an integer or a float must be one too.
    """
    defaults = {k: v.default for k, v in
                inspect.signature(algo_class(algo).__init__).parameters.items()}
    out = dict(params)
    for key, value in params.items():
        if key in ("learning_rate", "clip_range") or (key == "clip_range_vf" and value is not None):
            out[key] = _schedule(value, key)
        elif key in ALGO_NUMBERS and not (value is None and defaults.get(key, 0) is None):
            integer, low, high, positive = ALGO_NUMBERS[key]
            out[key] = check_number(key, value, integer=integer, low=low, high=high,
                                    positive=positive)
        elif key == "train_freq":
            out[key] = _train_freq(value)
        elif key == "policy_kwargs":
            out[key] = _policy_kwargs(value)
        elif key in ("ent_coef", "target_entropy") and isinstance(value, str) and algo == "sac":
            _auto(key, value)
        elif key == "ent_coef":
            out[key] = check_number(key, value, low=0)
        elif key == "target_entropy":
            out[key] = check_number(key, value)
        elif key == "target_kl" and value is not None:
            out[key] = check_number(key, value, positive=True)
        elif key in defaults and isinstance(defaults[key], bool):
            if not isinstance(value, bool):
                raise TrainConfigurationError(f"{key} must be true or false, got {value!r}",
                                              argument="--hyperparams")
        elif key in defaults and isinstance(defaults[key], (int, float)):
            out[key] = check_number(key, value, integer=isinstance(defaults[key], int))
    return out


def _auto(key: str, value: str) -> None:
    """SAC's ``ent_coef`` (``auto`` or ``auto_<initial value>``) or ``target_entropy`` (``auto``)."""
    text = value[5:].strip() if key == "ent_coef" and value.startswith("auto_") else None
    if value == "auto" or (text is not None and _FLOAT.fullmatch(text) and float(text) > 0):
        return
    what = "a number >= 0, auto or auto_<initial value > 0>" if key == "ent_coef" else \
        "a number or auto"
    raise TrainConfigurationError(f"{key} must be {what}, got {value!r}", argument="--hyperparams")


def _train_freq(value: Any) -> Any:
    """``train_freq``: an integer >= 1, or ``[n, step|episode]`` (as a tuple for SB3)."""
    if isinstance(value, (list, tuple)):
        if len(value) != 2 or value[1] not in ("step", "episode"):
            raise TrainConfigurationError(f"train_freq must be an integer or [n, step|episode], "
                                          f"got {value!r}", argument="--hyperparams")
        return (check_number("train_freq", value[0], integer=True, low=1), value[1])
    return check_number("train_freq", value, integer=True, low=1)


def _policy_kwargs(kwargs: Any) -> dict[str, Any] | None:
    """A mapping (or nothing); turn ``activation_fn: relu`` (a name) into the torch class."""
    if kwargs is None:
        return None
    if not isinstance(kwargs, dict):
        raise TrainConfigurationError(f"policy_kwargs must be a mapping ({{net_arch: [64, 64]}}), "
                                      f"got {kwargs!r:.60}", argument="--hyperparams")
    out = dict(kwargs)
    if isinstance(out.get("activation_fn"), str):
        import torch.nn as nn

        names = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        if out["activation_fn"] not in names:
            raise TrainConfigurationError(
                f"unknown activation_fn {out['activation_fn']!r}; valid: {choices_text(names)}",
                argument="policy_kwargs")
        out["activation_fn"] = names[out["activation_fn"]]
    return out or None


# --------------------------------------------------------------------------- the views (Zoo form)
#: the classes agents.train understands in an entry's Zoo keys (agents/zoo.py), per key
ZOO_CLASSES = {"env_wrapper": ("agents.zoo.FeasibleStarts",),
               "vec_env_wrapper": ("agents.zoo.PerRobotView", "agents.zoo.PerBlockView",
                                   "agents.zoo.PerBlockCommandView", "agents.zoo.SuiteView"),
               "callback": ("agents.zoo.ScriptedPrefill",)}
#: each view's table of options (its dataclass: defaults, checks and documentation)
VIEW_OPTIONS: dict[str, Any] = {"agents.zoo.PerRobotView": PerRobotOptions,
                                "agents.zoo.PerBlockView": PerBlockOptions,
                                "agents.zoo.PerBlockCommandView": PerBlockCommandOptions,
                                "agents.zoo.SuiteView": SuiteOptions}
#: the environment each view applies to (its policy's platform, in the table of bodies)
VIEW_ENVS = {view: PLATFORM_ENV_IDS[policy.platform]
             for view, policy in (("agents.zoo.PerRobotView", PerRobotPolicy),
                                  ("agents.zoo.PerBlockView", PerBlockPolicy),
                                  ("agents.zoo.PerBlockCommandView", PerBlockCommandPolicy))}


def _zoo_specs(value: Any, key: str) -> list[tuple[str, dict[str, Any]]]:
    """An entry's ``env_wrapper`` / ``vec_env_wrapper`` / ``callback`` in the Zoo's form (a dotted
    name, ``{name: kwargs}``, or a list of them) as ``[(name, kwargs), ...]``, each name one of
    :data:`ZOO_CLASSES`."""
    valid = ZOO_CLASSES[key]
    items = [] if value is None else value if isinstance(value, list) else [value]
    out: list[tuple[str, dict[str, Any]]] = []
    for item in items:
        name, kwargs = item, {}  # type: tuple[Any, Any]
        if isinstance(item, dict) and len(item) == 1:
            name, kwargs = next(iter(item.items()))
            kwargs = {} if kwargs is None else kwargs
        if name not in valid or not isinstance(kwargs, dict):
            raise TrainConfigurationError(
                f"{key} must name one of {choices_text(valid)} (a dotted name, or "
                f"{{name: {{kwargs}}}}), got {item!r:.80}", argument="--hyperparams")
        out.append((str(name), dict(kwargs)))
    return out


def _set_option(params: dict[str, Any], key: str, value: Any) -> None:
    """Apply one dotted override ``KEY.OPTION=VALUE`` to ``params`` (in place): an entry of a
    mapping (:data:`DOTTED_MAPPINGS`) or an option of the entry's one class of a Zoo key
    (:data:`ZOO_CLASSES`)."""
    base, _, option = key.partition(".")
    if base not in (*DOTTED_MAPPINGS, *ZOO_CLASSES) or not option.isidentifier():
        raise TrainConfigurationError(
            f"expected KEY=VALUE or KEY.OPTION=VALUE with KEY one of "
            f"{choices_text((*DOTTED_MAPPINGS, *ZOO_CLASSES))}, got {key!r:.80}",
            argument="--hyperparams")
    current = params.get(base)
    if base in DOTTED_MAPPINGS:
        if current is not None and not isinstance(current, dict):
            raise TrainConfigurationError(f"{base} must be a mapping ({{key: value, ...}}), got "
                                          f"{current!r:.60}", argument="--hyperparams")
        params[base] = {**(current or {}), option: value}
        return
    specs = _zoo_specs(current, base)
    if len(specs) != 1:
        raise TrainConfigurationError(
            f"{key} sets an option of the entry's {base}, which names "
            f"{'no class' if not specs else f'{len(specs)} classes'}; give {base}=NAME first",
            argument="--hyperparams")
    name, kwargs = specs[0]
    params[base] = [{name: {**kwargs, option: value}}]


def apply_overrides(params: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``params`` (an entry) updated by the ``--hyperparams`` overrides, in their order:
    ``KEY=VALUE`` sets the key, ``KEY.OPTION=VALUE`` one option of it (module doc)."""
    out = dict(params)
    options_set: dict[str, str] = {}  # a key -> the first of its options set so far
    for key, value in overrides.items():
        if "." in key:
            _set_option(out, key, value)
            options_set.setdefault(key.partition(".")[0], key)
        elif key in options_set:  # would silently drop the options given before it
            raise TrainConfigurationError(
                f"{key}={value!r:.60} replaces the {key} whose option {options_set[key]} is set "
                f"before it; give {key} first, then its options", argument="--hyperparams")
        else:
            out[key] = value
    return out


def _view_options(name: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    """The options ``kwargs`` of view ``name`` checked by its table (:data:`VIEW_OPTIONS`), as
    ``config.json`` records them; a removed option or a bad value is one line."""
    removed = removed_option(kwargs)
    if removed is not None:
        raise TrainConfigurationError(removed, argument="--hyperparams")
    try:
        options = VIEW_OPTIONS[name].from_mapping({k: _as_number(v) for k, v in kwargs.items()})
    except (TypeError, ValueError) as exc:
        raise TrainConfigurationError(f"{name}: {exc}", argument="--hyperparams") from exc
    return dataclasses.asdict(options)


def _scripted_episodes(prefill: dict[str, dict[str, Any]], per_block: bool,
                       overridden: set[str]) -> int:
    """The scripted episodes of the entry's ``agents.zoo.ScriptedPrefill`` callback (0 without
    it).  It needs the per-block view; when ``--hyperparams`` turned the view off and left the
    entry's callback, the callback lapses with the view."""
    kwargs = prefill.get("agents.zoo.ScriptedPrefill")
    if kwargs is None:
        return 0
    try:
        episodes = check_number("episodes", kwargs.get("episodes", 0), integer=True, low=0)
    except TrainConfigurationError as exc:
        raise TrainConfigurationError(f"agents.zoo.ScriptedPrefill: {exc.reason}",
                                      argument="--hyperparams") from exc
    if episodes and not per_block:
        if "vec_env_wrapper" in overridden and "callback" not in overridden:
            return 0
        raise TrainConfigurationError("agents.zoo.ScriptedPrefill needs the per-block view "
                                      "(vec_env_wrapper: agents.zoo.PerBlockView)",
                                      argument="--hyperparams")
    return int(episodes) if per_block else 0


def _read_views(hp: dict[str, Any], overrides: dict[str, Any], env_id: str) -> dict[str, Any]:
    """Pop the entry's views from ``hp``: its Zoo keys ``env_wrapper``, ``vec_env_wrapper`` and
    ``callback`` (agents/zoo.py), as the ``config.json`` entries ``feasible_starts``,
    ``per_robot`` / ``per_robot_scale``, ``per_block`` / ``per_block_kwargs`` /
    ``scripted_episodes`` and ``per_block_commands`` / ``per_block_commands_kwargs``."""
    removed = removed_option(hp)
    if removed is not None:
        raise TrainConfigurationError(removed, argument="--hyperparams")
    overridden = {key.partition(".")[0] for key in overrides}
    feasible = bool(_zoo_specs(hp.pop("env_wrapper", None), "env_wrapper"))
    views = dict(_zoo_specs(hp.pop("vec_env_wrapper", None), "vec_env_wrapper"))
    if len(views) > 1:
        raise TrainConfigurationError("vec_env_wrapper: one view at a time (per-robot, per-block "
                                      "or per-block command)", argument="--hyperparams")
    options = {name: _view_options(name, kwargs) for name, kwargs in views.items()}
    prefill = dict(_zoo_specs(hp.pop("callback", None), "callback"))
    scripted = _scripted_episodes(prefill, "agents.zoo.PerBlockView" in views, overridden)
    for name in views:
        if name != SUITE_VIEW and env_id != VIEW_ENVS[name]:
            raise TrainConfigurationError(f"{name} applies to {VIEW_ENVS[name]} only",
                                          argument="--hyperparams")
    robot = options.get("agents.zoo.PerRobotView")
    block = options.get("agents.zoo.PerBlockView")
    commands = options.get("agents.zoo.PerBlockCommandView")
    suite = options.get(SUITE_VIEW)
    if suite is not None:
        robot, commands = suite_views(suite, env_id)
    return {"suite": suite, "feasible_starts": feasible, **_body_views(robot, commands),
            "per_block": block is not None, "per_block_kwargs": block, "scripted_episodes": scripted}


def _body_views(robot: dict[str, Any] | None, commands: dict[str, Any] | None) -> dict[str, Any]:
    """The ``config.json`` entries of the per-robot and per-block command views' options."""
    return {"per_robot": robot is not None, "per_robot_scale": (robot or {}).get("scale", 1.0),
            "per_block_commands": commands is not None, "per_block_commands_kwargs": commands}


#: the task-mixture view (agents/mixture.py): the per-robot or per-block command view with set
#: observations, over tasks drawn across the suite
SUITE_VIEW = "agents.zoo.SuiteView"


def suite_views(suite: dict[str, Any], env_id: str) -> tuple[dict[str, Any] | None,
                                                             dict[str, Any] | None]:
    """``(per-robot options, per-block command options)`` of a suite view on ``env_id``:
    the robots' per-robot view, or the command-level manipulator's per-block command view."""
    if env_id == VIEW_ENVS["agents.zoo.PerRobotView"]:
        return {"scale": suite["scale"]}, None
    if env_id == VIEW_ENVS["agents.zoo.PerBlockCommandView"]:
        return None, {"scale": suite["scale"], "dead_zone": suite["dead_zone"]}
    raise TrainConfigurationError(f"{SUITE_VIEW} applies to {', '.join(sorted(set(VIEW_ENVS.values())))}",
                                  argument="--hyperparams")


def apply_suite_options(views: dict[str, Any], args: Any, env_id: str) -> dict[str, Any]:
    """``views`` with ``--scenarios``, ``--n-objects`` and ``--variants`` applied: they make
    a suite view from the entry's per-robot or per-block command view (its scale and dead
    zone kept), or change the entry's suite view."""
    given = {k: getattr(args, k, None) for k in ("scenarios", "n_objects", "variants")}
    given = {k: v for k, v in given.items() if v is not None}
    if not given:
        return views
    if views.get("suite") is not None:
        base = dict(views["suite"])
    elif views.get("per_robot"):
        base = {"scale": views["per_robot_scale"]}
    elif views.get("per_block_commands"):
        base = dict(views["per_block_commands_kwargs"])
    else:
        raise TrainConfigurationError("a task mixture needs the per-robot view (robots) or the "
                                      "per-block command view (manipulator, control: commands) in "
                                      "the entry", argument="--scenarios")
    base.update(given)
    suite = _view_options(SUITE_VIEW, base)
    return {**views, "suite": suite, **_body_views(*suite_views(suite, env_id))}


def _read_her(hp: dict[str, Any], overrides: dict[str, Any], her: bool) -> dict[str, Any] | None:
    """Pop the replay-buffer keys: the Zoo's ``replay_buffer_class: HerReplayBuffer`` and
    ``replay_buffer_kwargs``.  HER is on with ``--her``; without it these keys are dropped.
    Returns HER's kwargs, or None."""
    cls = hp.pop("replay_buffer_class", None)
    if cls not in (None, "HerReplayBuffer", "stable_baselines3.HerReplayBuffer"):
        raise TrainConfigurationError(f"replay_buffer_class must be HerReplayBuffer (or absent), "
                                      f"got {cls!r:.60}", argument="--hyperparams")
    if "replay_buffer_class" in overrides and cls is not None and not her:
        raise TrainConfigurationError("agents.train turns HER on with --her",
                                      argument="--hyperparams")
    default = {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    kwargs = _mapping(hp, "replay_buffer_kwargs", default)
    return kwargs if her else None


def _read_noise(hp: dict[str, Any]) -> None:
    """The Zoo's ``noise_type: normal`` and ``noise_std`` as ``action_noise`` (the std, as a
    fraction of the action range), in place."""
    kind, std = hp.pop("noise_type", None), hp.pop("noise_std", None)
    if kind is None and std is None:
        return
    if kind != "normal":
        raise TrainConfigurationError(f"noise_type must be normal (with noise_std), got {kind!r}",
                                      argument="--hyperparams")
    hp["action_noise"] = check_number("noise_std", std, low=0)


# --------------------------------------------------------------------------- the run
def resolve_run(args: argparse.Namespace) -> dict[str, Any]:
    """Everything the run needs, resolved and checked before anything is built or written:
    the ``config.json`` entries, plus ``"kwargs"`` (the algorithm's constructor arguments)."""
    env_id = check_env_id(args.env)
    algo = str(args.algo).lower()
    algo_class(algo)
    cli_env_kwargs = parse_json_object(args.env_kwargs, "--env-kwargs")
    for flag in ("scenario", "variant"):
        value = getattr(args, flag, None)
        if value is None:
            continue
        if flag in cli_env_kwargs and cli_env_kwargs[flag] != value:
            raise TrainConfigurationError(f"--{flag} {value!r} contradicts --env-kwargs' "
                                          f"{flag!r}: {cli_env_kwargs[flag]!r}; give one",
                                          argument=f"--{flag}")
        cli_env_kwargs[flag] = value
    if args.her and algo not in OFF_POLICY:
        raise TrainConfigurationError(f"--her needs an off-policy algorithm ({choices_text(OFF_POLICY)})",
                                      argument="--her")
    overrides = parse_overrides(args.hyperparams)
    hp = resolve_hyperparams(algo, env_id, overrides, Path(args.hyperparams_dir))
    n_timesteps = _number(hp, "n_timesteps", 100_000, integer=True, low=1)
    yaml_env_kwargs = _mapping(hp, "env_kwargs", {})
    if "variant" in cli_env_kwargs:  # a variant chosen here sets the start, not the YAML's default
        yaml_env_kwargs = {k: v for k, v in yaml_env_kwargs.items() if k != "imitator_start"}
    env_kwargs = {**yaml_env_kwargs, **cli_env_kwargs}
    her_kwargs = _read_her(hp, overrides, bool(args.her))
    n_envs = _number(hp, "n_envs", 1, integer=True, low=1, high=MAX_N_ENVS)
    views = apply_suite_options(_read_views(hp, overrides, env_id), args, env_id)
    if views["per_robot"] or views["per_block"] or views["per_block_commands"]:
        if args.n_envs not in (None, 1) or overrides.get("n_envs", 1) != 1:
            raise TrainConfigurationError(f"the {'per-robot' if views['per_robot'] else 'per-block'}"
                                          " view runs one environment", argument="--n-envs")
        n_envs = 1
    elif args.n_envs is not None:
        n_envs = args.n_envs
    _read_noise(hp)
    for key in ("normalize", "frame_stack"):
        if hp.pop(key, None) not in (None, False):
            raise TrainConfigurationError(f"{key} is not supported by agents.train",
                                          argument="--hyperparams")
    policy = hp.pop("policy", "MultiInputPolicy")
    if not isinstance(policy, str) or not policy:
        raise TrainConfigurationError(f"policy must be a policy name, got {policy!r:.60}",
                                      argument="--hyperparams")
    kwargs = check_algo_hyperparams(algo, hp)
    recorded = {k: (v if callable(kwargs[k]) or k == "policy_kwargs" else kwargs[k])
                for k, v in hp.items()}
    return {"format": "alice-gym-train-config", "version": 1, "env": env_id, "algo": algo,
            "her": bool(args.her), "seed": args.seed,
            "timesteps": args.timesteps if args.timesteps is not None else n_timesteps,
            "n_envs": n_envs, "env_kwargs": env_kwargs, "policy": policy, "hyperparams": recorded,
            "her_kwargs": her_kwargs, **views,
            "eval": {"freq": args.eval_freq, "episodes": args.eval_episodes,
                     "final_episodes": args.final_eval_episodes, "seed": args.eval_seed},
            "init_model": None if args.init_model is None else str(args.init_model),
            "command": shlex.join(["python", "-m", "agents.train", *sys.argv[1:]]), "kwargs": kwargs}
