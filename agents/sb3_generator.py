"""The ``sb3`` generating mechanism: a trained stable-baselines3 policy proposes the actions.

    from alice_gym.alice import generators
    mechanism = generators.get("sb3", path="runs/robots-sac-her/model.zip")

(``alice_gym`` loads this package through its ``alice_gym.generators`` entry
point, ``sb3 = "agents:register_sb3"``, on first use of the name.)

A name, ``generators.get("sb3", path="robots-commands")`` (``--generator
sb3:robots-commands``: no folder separator, not ending in ``.zip``), is only ever
a model shipped in the installed package's ``agents/trained/NAME/``
(:func:`shipped_models` lists them); a file or folder of that name in the working
directory is reported on one ``warning:`` line and not used.  Anything else is a
path (``sb3:./x/model.zip``).  ``docs/models.md`` has the rules.

**Security.** A stable-baselines3 model zip stores Python objects with
cloudpickle; loading one runs code from the file.  :class:`SB3Generator` loads
only the path its caller names, or a model shipped inside this repository
(never a path discovered or downloaded on its own): load only model files you
trust, such as those you trained yourself.
"""

from __future__ import annotations

import json
import math
import os
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from alice_gym.alice import generators
from alice_gym.core.errors import ConfigurationError, choices_text

__all__ = ["SB3Generator", "register_sb3", "load_model", "algorithm_class", "model_policy",
           "config_number", "shipped_models", "resolve_model_path", "is_model_name", "TRAINED_DIR",
           "ALGOS", "OFF_POLICY"]

#: the algorithms a model may be trained with (``agents.train --algo``) and loaded as
ALGOS = ("sac", "td3", "ppo", "tqc")
#: those of them that learn off-policy, from a replay buffer
OFF_POLICY = ("sac", "td3", "tqc")
#: The models shipped with the repository: ``agents/trained/<platform>-<control>/model.zip``.
TRAINED_DIR = Path(__file__).resolve().parent / "trained"


def shipped_models() -> list[str]:
    """The names of the models shipped in :data:`TRAINED_DIR`, sorted."""
    if not TRAINED_DIR.is_dir():
        return []
    return sorted(d.name for d in TRAINED_DIR.iterdir() if (d / "model.zip").is_file())


def is_model_name(spec: str | Path) -> bool:
    """Whether ``spec`` names a shipped model (``robots-commands``) rather than a path: a
    path has a folder separator or ends in ``.zip`` (``./x/model.zip``, ``model.zip``)."""
    text = str(spec)
    return not ("/" in text or "\\" in text or os.sep in text or text.lower().endswith(".zip"))


def resolve_model_path(path: str | Path) -> Path:
    """``path`` itself, or the shipped model's zip for a name such as ``robots-commands``.

    A name (no folder separator, not ending in ``.zip``: :func:`is_model_name`)
    is only ever a model shipped in :data:`TRAINED_DIR` of the installed
    package; a file or folder of that name in the working directory does not
    change that, and is reported on one ``warning:`` line on stderr (write
    ``./NAME/model.zip`` to load it).  Anything else is a path, taken as written.

    Raises:
        ConfigurationError: a name that no shipped model has (listing those there are).
    """
    if not is_model_name(path):
        return Path(path)
    name = str(path)
    names = shipped_models()
    if name not in names:
        hint = f" (for the local {name!r}, write ./{name}/model.zip)" if Path(name).exists() else ""
        raise ConfigurationError(f"no shipped model named {name!r}; shipped: "
                                 f"{choices_text(names)}, or give a path to a model zip{hint}",
                                 argument="path")
    if Path(name).exists():
        print(f"warning: sb3:{name} is the shipped model {str(TRAINED_DIR / name)!r}, not the "
              f"local {name!r} in the working directory (write ./{name}/model.zip for that one)",
              file=sys.stderr)
    return TRAINED_DIR / name / "model.zip"


def _config(path: Path) -> dict[str, Any]:
    """The ``config.json`` that agents.train wrote beside the zip (``{}`` if there is none);
    for a ``checkpoints/model-<steps>.zip`` (``agents.train --checkpoints``) the run's own.

    Raises:
        ConfigurationError: naming the file, when it exists but cannot be read
            or is not a JSON object (a corrupt file is not silently ignored: it
            says how the policy sees the environment).
    """
    config = path.parent / "config.json"
    if not config.is_file() and path.parent.name == "checkpoints":
        config = path.parent.parent / "config.json"
    if not config.is_file():
        return {}
    try:
        data = json.loads(config.read_bytes())
    except OSError as exc:
        raise ConfigurationError(f"cannot read it: {exc.strerror or exc}", path=config) from exc
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError
        reason = getattr(exc, "msg", None) or type(exc).__name__
        raise ConfigurationError(f"not valid JSON ({reason}); expected the config.json "
                                 "written by agents.train", path=config) from exc
    if not isinstance(data, dict):
        raise ConfigurationError("expected a JSON object (the config.json written by "
                                 "agents.train)", path=config)
    return data


def config_number(config: dict[str, Any], key: str, default: float, path: Path) -> float:
    """``config[key]`` (default ``default``) as a finite positive number, else a
    ConfigurationError naming the ``config.json`` beside ``path``."""
    value = config.get(key, default)
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not math.isfinite(value) or value <= 0):
        raise ConfigurationError(f"{key} must be a finite number > 0, got {value!r}",
                                 path=path.parent / "config.json")
    return float(value)


def config_dead_zone(config: dict[str, Any], default: float, path: Path) -> float:
    """``config["dead_zone"]`` (default ``default``) as a number in [0, 1] (0 allowed, as in
    training), else a ConfigurationError naming the ``config.json`` beside ``path``."""
    dead_zone = config.get("dead_zone", default)
    if (isinstance(dead_zone, bool) or not isinstance(dead_zone, (int, float))
            or not 0.0 <= dead_zone <= 1.0):
        raise ConfigurationError(f"dead_zone must be a number in [0, 1], got {dead_zone!r}",
                                 path=path.parent / "config.json")
    return float(dead_zone)


def _algo_from_config(path: Path) -> str | None:
    algo = _config(path).get("algo")
    return str(algo).lower() if algo else None


def algorithm_class(name: str, argument: str = "algo") -> Any:
    """The class of algorithm ``name`` (stable-baselines3's; ``tqc`` from sb3-contrib, in the
    ``rl`` extra), else a ConfigurationError naming ``argument``."""
    if name not in ALGOS:
        raise ConfigurationError(f"unknown algorithm {name!r}; valid: {choices_text(ALGOS)}",
                                 argument=argument)
    if name == "tqc":
        try:
            import sb3_contrib
        except ImportError as exc:
            raise ConfigurationError("tqc needs sb3-contrib (pip install -e '.[rl]')",
                                     argument=argument) from exc
        return sb3_contrib.TQC
    import stable_baselines3

    return getattr(stable_baselines3, name.upper())


def load_model(path: str | Path, algo: str | None = None) -> Any:
    """Load the SB3 model zip at ``path`` (which runs pickled code: trust the file).

    The algorithm is ``algo`` if given, else the ``algo`` field of a
    ``config.json`` beside the zip (as :mod:`agents.train` writes it).

    Raises:
        ConfigurationError: a missing file, an unknown or undeterminable algorithm,
            a corrupt ``config.json`` beside it, a file that is not a zip, or a zip
            that stable-baselines3 cannot load as that algorithm's model.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError(f"no model file at {str(p)!r}", argument="path")
    name = (algo or _algo_from_config(p) or "").lower()
    if not name:
        raise ConfigurationError(
            f"cannot tell the algorithm of {str(p)!r}: pass algo= ({choices_text(ALGOS)}) "
            "or keep the config.json written by agents.train beside it",
            argument="algo",
        )
    if name not in ALGOS:
        raise ConfigurationError(f"unknown algorithm {name!r}; valid: {choices_text(ALGOS)}",
                                 argument="algo")
    if not zipfile.is_zipfile(p):
        raise ConfigurationError("not a zip file; expected a model zip written by agents.train "
                                 "(stable-baselines3)", path=p)
    cls = algorithm_class(name)
    custom: dict[str, Any] = {}
    if name in OFF_POLICY:
        # only the policy is used: no (HER) replay buffer, which would need the training env
        custom = {"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1}
    try:
        return cls.load(str(p), device="cpu", custom_objects=custom)
    except Exception as exc:  # anything a corrupt or foreign zip makes SB3 or torch raise
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigurationError(f"cannot load it as a {name} model ({type(exc).__name__}: "
                                 f"{reason[:160]})", path=p) from exc


def _require_platform(view: Any, what: str, platform: str, path: Path) -> None:
    """``platform`` (the environment's) must be the one the ``what`` view acts on
    (its ``platform``)."""
    if platform != view.platform:
        raise ConfigurationError(f"the {what} model {str(path)!r} acts on the {view.platform} "
                                 f"platform, not {platform!r}", argument="path")


def _require_view(model: Any, path: Path, view_space: Any, what: str, n: int) -> None:
    """The model's observation must be the per-robot / per-block view's for ``n`` objects."""
    if model.observation_space["observation"].shape != view_space["observation"].shape:
        raise ConfigurationError(
            f"the per-{what[:-1]} model {str(path)!r} was trained for another number of "
            f"{what} than the environment's {n}", argument="path")


def _require_observation(path: Path, env: Any, env_kwargs: dict[str, Any]) -> None:
    """The environment must observe as the model's training environment did (its
    ``config.json``'s ``env_kwargs``): the same ``obs_mode`` and ``match_orientation``."""
    body = getattr(env, "embodiment", None)
    seen = {"obs_mode": (getattr(env, "obs_mode", "state"), env_kwargs.get("obs_mode", "state")),
            "match_orientation": (bool(getattr(body, "match_orientation", False)),
                                  bool(env_kwargs.get("match_orientation", False)))}
    for key, (acting, trained) in seen.items():
        if acting != trained:
            raise ConfigurationError(f"the model {str(path)!r} was trained with {key}={trained!r}; "
                                     f"the environment has {key}={acting!r}", argument="path")
    obs = getattr(env.observation_space, "spaces", {}).get("observation")
    if obs is None or len(obs.shape or ()) != 1:
        raise ConfigurationError(f"the model {str(path)!r} takes a flat state 'observation'; the "
                                 f"environment gives shape {getattr(obs, 'shape', None)}",
                                 argument="path")


def _require_actions(policy: Any, path: Path, env: Any) -> Any:
    """``policy`` if its actions have the environment's action shape, else a
    ConfigurationError naming the model and both shapes."""
    shape = getattr(getattr(policy, "action_space", None), "shape", None)
    if shape is not None and shape != env.action_space.shape:
        raise ConfigurationError(f"the model {str(path)!r} acts in shape {shape}, the "
                                 f"environment in {env.action_space.shape}", argument="path")
    return policy


def model_policy(model: Any, path: Path, env: Any, config: dict[str, Any]) -> Any:
    """The policy that acts on ``env`` (unwrapped): ``model`` itself or seen through its run's
    per-robot / per-block view (``config``: the run's ``config.json``).

    Raises:
        ConfigurationError: when the model's spaces do not fit the environment's.
    """

    if not isinstance(getattr(model, "observation_space", None), spaces.Dict):
        raise ConfigurationError(f"the model {str(path)!r} does not take goal-conditioned "
                                 "(dict) observations", argument="path")
    n = int(env.n_objects)
    platform = getattr(getattr(env, "embodiment", None), "name", "?")
    env_kwargs: dict[str, Any] = (config["env_kwargs"] if isinstance(config.get("env_kwargs"), dict)
                                  else {})
    trained = "commands" if env_kwargs.get("control") == "commands" else "low"
    acting = "commands" if getattr(env, "command_layer", None) is not None else "low"
    if config and trained != acting:  # same shapes, other meaning: wheel speeds vs way-points
        raise ConfigurationError(f"the model {str(path)!r} was trained at the {trained} control "
                                 f"level; the environment is at the {acting} level "
                                 "(control='commands' or a low-level mode)", argument="path")
    if config:
        _require_observation(path, env, env_kwargs)
    # the views need stable-baselines3 (an optional dependency): imported when a model is used
    if config.get("suite") is not None:
        return _require_actions(_suite_policy(model, path, env, config, platform), path, env)
    if config.get("per_robot"):
        from agents.per_robot import PerRobotPolicy, robot_spaces

        _require_platform(PerRobotPolicy, "per-robot", platform, path)
        _require_view(model, path, robot_spaces(n)[0], "robots", n)
        return _require_actions(
            PerRobotPolicy(model, n, config_number(config, "per_robot_scale", 1.0, path)), path, env)
    if config.get("per_block"):
        from agents.per_block import PerBlockPolicy, block_spaces

        _require_platform(PerBlockPolicy, "per-block", platform, path)
        kwargs = config.get("per_block_kwargs") or {}
        if not isinstance(kwargs, dict):
            raise ConfigurationError(f"bad per_block_kwargs: must be an object, got {kwargs!r:.60}",
                                     path=path.parent / "config.json")
        _require_view(model, path, block_spaces(n, bool(kwargs.get("fine", False)))[0], "blocks", n)
        try:
            return _require_actions(PerBlockPolicy.from_kwargs(model, env, kwargs), path, env)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"bad per_block_kwargs: {exc}",
                                     path=path.parent / "config.json") from exc
    if config.get("per_block_commands"):
        from agents.per_block_commands import (
            DEFAULT_DEAD_ZONE,
            DEFAULT_SCALE,
            PerBlockCommandPolicy,
            command_block_spaces,
        )

        _require_platform(PerBlockCommandPolicy, "per-block command", platform, path)
        kwargs = config.get("per_block_commands_kwargs") or {}
        if not isinstance(kwargs, dict):
            raise ConfigurationError("bad per_block_commands_kwargs: must be an object, got "
                                     f"{kwargs!r:.60}", path=path.parent / "config.json")
        _require_view(model, path, command_block_spaces(n)[0], "blocks", n)
        scale = config_number(kwargs, "scale", DEFAULT_SCALE, path)
        dead_zone = config_dead_zone(kwargs, DEFAULT_DEAD_ZONE, path)
        return _require_actions(PerBlockCommandPolicy(model, env, scale, dead_zone), path, env)
    model_obs, env_obs = model.observation_space, env.observation_space
    for key, space in model_obs.spaces.items():
        if key not in env_obs.spaces or env_obs.spaces[key].shape != space.shape:
            raise ConfigurationError(
                f"the model {str(path)!r} was trained on observation {key!r} of shape "
                f"{space.shape}, the environment gives "
                f"{getattr(env_obs.spaces.get(key), 'shape', None)}", argument="path")
    if model.action_space.shape != env.action_space.shape:
        raise ConfigurationError(
            f"the model {str(path)!r} acts in shape {model.action_space.shape}, the "
            f"environment in {env.action_space.shape}", argument="path")
    return model


def _suite_policy(model: Any, path: Path, env: Any, config: dict[str, Any], platform: str) -> Any:
    """A count-free suite model (:mod:`agents.set_views`) on ``env``: any number of objects up
    to the set's padding."""
    from agents.set_views import SetBlockCommandPolicy, SetRobotPolicy, check_count

    n = int(env.n_objects)
    try:
        check_count(n)
    except ValueError as exc:
        raise ConfigurationError(f"the model {str(path)!r}: {exc}", argument="path") from None
    suite = config["suite"] if isinstance(config["suite"], dict) else {}
    scale = config_number(suite, "scale", 6.67, path)
    if config.get("per_robot"):
        _require_platform(SetRobotPolicy, "suite", platform, path)
        return SetRobotPolicy(model, n, scale)
    _require_platform(SetBlockCommandPolicy, "suite", platform, path)
    return SetBlockCommandPolicy(model, env, scale, config_dead_zone(suite, 0.5, path))


class SB3Generator:
    """Propose by rolling a trained policy out from the snapshot until the sub-goal passes.

    The policy acts on ``env.observe()`` and then on each step's observation
    (a model trained with ``per_robot: true`` -- see :mod:`agents.per_robot` --
    acts per robot, one trained with ``per_block: true`` -- :mod:`agents.per_block`
    -- one block at a time, one trained with ``per_block_commands: true`` --
    :mod:`agents.per_block_commands` -- one pick-and-place of the first block it
    would move, as recorded in the ``config.json`` beside it);
    the rollout stops when ``env.subgoal_index`` passes ``situation.subgoal``,
    the episode ends (termination, truncation or a fault), or after
    ``situation.max_steps`` actions.  The snapshot is restored before returning.

    Args:
        path: the model zip, e.g. ``runs/NAME/model.zip`` -- loading it unpickles
            code (cloudpickle), so name only files you trust -- or the name of a
            shipped model (``robots-commands``; :func:`shipped_models`).
        deterministic: use the policy's mean action (default) rather than sampling.
        algo: the SB3 algorithm (one of :data:`ALGOS`); default read from
            ``config.json`` beside ``path``.
    """

    name = "sb3"

    def __init__(self, path: str | Path, deterministic: bool = True, algo: str | None = None) -> None:
        self.path = resolve_model_path(path)
        if not isinstance(deterministic, (bool, np.bool_)):
            raise ConfigurationError("the sb3 mechanism's deterministic must be a JSON boolean, "
                                     f"true or false, got {deterministic!r:.60}",
                                     argument="deterministic")
        self.deterministic = bool(deterministic)
        self.config = _config(self.path)
        self.model = load_model(self.path, algo)
        self.per_robot = bool(self.config.get("per_robot", False))
        self.per_robot_scale = config_number(self.config, "per_robot_scale", 1.0, self.path)
        self.per_block = bool(self.config.get("per_block", False))
        kwargs = self.config.get("per_block_kwargs") or {}
        if not isinstance(kwargs, dict):
            raise ConfigurationError(f"bad per_block_kwargs: must be an object, got {kwargs!r:.60}",
                                     path=self.path.parent / "config.json")
        self.per_block_kwargs = dict(kwargs)
        self.policy: Any = self.model

    def _check_spaces(self, env: Any) -> None:
        self.policy = model_policy(self.model, self.path, env, self.config)

    def check(self, env: Any) -> None:
        """Raise :class:`~alice_gym.core.errors.ConfigurationError` now if the model cannot act
        on ``env`` (another number of objects, another platform, other spaces): call it
        before a loop starts, so that the error is not raised from inside it."""
        self._check_spaces(getattr(env, "unwrapped", env))

    def propose(self, env: Any, situation: Any) -> NDArray[np.float32]:
        """The policy's actions from the snapshot until the sub-goal is passed (restores it)."""
        env = getattr(env, "unwrapped", env)
        self._check_spaces(env)
        low = np.asarray(env.action_space.low, dtype=np.float32)
        high = np.asarray(env.action_space.high, dtype=np.float32)
        env.set_state(situation.snapshot)
        actions: list[NDArray[np.float32]] = []
        try:
            obs = env.observe()
            while len(actions) < situation.max_steps:
                action, _ = self.policy.predict(obs, deterministic=self.deterministic)
                a = np.clip(np.asarray(action, dtype=np.float32).reshape(low.shape), low, high)
                actions.append(a)
                obs, _, terminated, truncated, info = env.step(a)
                if env.subgoal_index > situation.subgoal or terminated or truncated or "fault" in info:
                    break
        finally:
            env.set_state(situation.snapshot)
        return np.ascontiguousarray(np.stack(actions), dtype=np.float32)


def register_sb3() -> None:
    """Register :class:`SB3Generator` as ``"sb3"`` with :mod:`alice_gym.alice.generators`
    (the ``alice_gym.generators`` entry point)."""
    generators.register("sb3", SB3Generator, replace=True)
