"""Minari datasets of imitations, written locally (``alice-gym dataset create``).

::

    from alice_gym.suite.datasets import create_dataset, load_dataset
    path = create_dataset("alice-gym/robots-run1-v0", "datasets", scenario="report-run1",
                          platform="robots", control="commands", episodes=50)
    dataset = load_dataset("alice-gym/robots-run1-v0", "datasets")   # a minari.MinariDataset
    env = dataset.recover_environment()

``out`` is the datasets root, what ``MINARI_DATASETS_PATH`` points at: the
dataset lands in ``out/NAMESPACE/NAME-vN/data`` (Minari's layout), so that
``MINARI_DATASETS_PATH=out`` makes ``minari.load_dataset(ID)`` find it.
Nothing is uploaded anywhere.

**Episodes.**  Each generating mechanism (``generators``, default
``("analytic",)``; any :func:`alice_gym.alice.generators.from_spec` spec)
contributes ``episodes`` episodes, episode ``i`` reset with ``seed + i``
(the same starts for every mechanism).  The environment is made with
``imitator_start="random"`` (random feasible starts) unless a ``variant`` or
an ``imitator_start`` is given.  The mechanism drives the environment's own
episode: at each step, if no proposed action is pending, it proposes a
sequence for the environment's current sub-goal from the current state
(``env.targets``, a snapshot it restores); a sub-goal passed mid-sequence
drops the rest of the sequence.  After ``attempts`` proposals for one
sub-goal without passing it, the collection gives up on the episode, which
is then recorded as truncated.  Because only ``env.step`` changes the
episode, replaying the recorded actions from ``reset(seed=episode seed)`` of
``dataset.recover_environment()`` reproduces the recorded observations.

**What is stored.**  Observations (the Dict of ``observation``,
``achieved_goal``, ``desired_goal``, and whatever else the environment's
observation holds), actions, rewards, terminations, truncations and infos,
stored losslessly (no JPEG encoding), with each episode's seed.  The dataset
metadata holds, under ``"alice_gym"``: the demonstration (as the project's CSV
text, :func:`alice_gym.core.demonstration.format_csv`, readable with
:func:`alice_gym.core.demonstration.parse_csv_text`), the configuration, and per
episode its seed, generator, start poses, the analytic solver's recipe from
that start (:meth:`alice_gym.core.recipe.Recipe.to_dict`), success and score.

**Infos.**  Minari stores an info key as one column per episode, so every
step must have the same keys and types.  Keys are collected over the whole
dataset; booleans, integers, floats, strings, fixed-shape numeric arrays and
dicts of those are stored.  A key missing at some steps is filled: ``NaN``
for floats (``score``, written only at an episode's end), ``0`` for
integers (``sim_steps`` at reset), ``False`` for booleans
(``invalid_action`` at reset) and ``""`` for strings (``fault`` when there
was none).  Integers mixed with floats are stored as floats.  Anything else
(None, lists, objects, arrays whose shape changes) is dropped, and the
dropped keys are listed in the metadata's ``dropped_info_keys``.

Minari's own ``DataCollector`` wrapper needs ``jax`` (the ``minari[create]``
extra) to append steps; the episodes are therefore gathered here and written
with ``minari.create_dataset_from_buffers``, Minari's other way to create a
dataset, which writes the same storage.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from alice_gym import __version__
from alice_gym.alice.generators import MechanismPolicy, from_spec
from alice_gym.bodies.registration import PLATFORMS
from alice_gym.core import scenarios
from alice_gym.core.demonstration import format_csv
from alice_gym.core.errors import AliceGymError, ConfigurationError, choices_text
from alice_gym.core.io import check_output_path
from alice_gym.core.score import SCORE_VERSION, episode_score
from alice_gym.core.validate import check_range, resolve_options
from alice_gym.suite.evaluation import MAX_SEED, make_evaluation_env

__all__ = ["create_dataset", "DatasetRequest", "load_dataset", "parse_dataset_id", "dataset_path",
           "DATASET_FORMAT", "DATASET_VERSION", "MAX_EPISODES", "MAX_ATTEMPTS"]

#: ``format`` and ``version`` of the ``"alice_gym"`` metadata entry.
DATASET_FORMAT = "alice-gym/minari-dataset"
DATASET_VERSION = 1
#: Most episodes per generating mechanism.
MAX_EPISODES = 100_000
#: Most proposals per sub-goal before an episode is given up.
MAX_ATTEMPTS = 100
_SEGMENT = r"[A-Za-z0-9_][-A-Za-z0-9_]*"
_DATASET_ID = re.compile(rf"(?P<namespace>{_SEGMENT}(?:/{_SEGMENT})*)/(?P<name>{_SEGMENT}?)"
                         r"-v(?P<version>0|[1-9][0-9]{0,8})", re.ASCII)
_ID_FORM = "NAMESPACE/NAME-vN (e.g. 'alice-gym/robots-run1-v0'; letters, digits, '-' and '_')"


def parse_dataset_id(dataset_id: str) -> tuple[str, str, int]:
    """``(namespace, name, version)`` of an id ``NAMESPACE/NAME-vN`` (Minari's convention).

    The namespace (one or more ``/``-separated parts, at least two characters
    in all, as Minari requires) and the name are ASCII letters, digits, ``-``
    and ``_``; the version is a non-negative integer without leading zeros.

    Raises:
        ConfigurationError: any other id (argument ``dataset_id``).
    """
    if not isinstance(dataset_id, str):
        raise ConfigurationError(f"must be a string {_ID_FORM}, got {type(dataset_id).__name__}",
                                 argument="dataset_id")
    match = _DATASET_ID.fullmatch(dataset_id)
    if match is None or len(match["namespace"]) < 2 or not match["name"]:
        raise ConfigurationError(f"{dataset_id!r:.80} is not a dataset id of the form {_ID_FORM}",
                                 argument="dataset_id")
    return match["namespace"], match["name"], int(match["version"])


def dataset_path(dataset_id: str, root: str | PathLike[str]) -> Path:
    """Where the dataset ``dataset_id`` lives under the datasets root ``root``."""
    parse_dataset_id(dataset_id)
    return Path(root) / dataset_id


def _minari() -> Any:
    try:
        import minari
    except ImportError as exc:
        raise ConfigurationError(
            "writing or reading a Minari dataset needs the 'datasets' extra "
            "(pip install 'alice-gym[datasets]', i.e. minari[hdf5])") from exc
    return minari


@contextlib.contextmanager
def _datasets_root(root: Path) -> Iterator[None]:
    """``MINARI_DATASETS_PATH`` set to ``root`` for the block (restored after)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def load_dataset(dataset_id: str, root: str | PathLike[str]) -> Any:
    """``minari.load_dataset(dataset_id)`` with the datasets root ``root`` (never downloads).

    Raises:
        ConfigurationError: a malformed id, or no such dataset under ``root``.
    """
    minari = _minari()
    path = dataset_path(dataset_id, root)
    if not (path / "data").is_dir():
        raise ConfigurationError(f"no dataset {dataset_id!r} under {str(root)!r} "
                                 f"(expected {str(path / 'data')!r})", argument="dataset_id")
    with _datasets_root(Path(root)):
        return minari.load_dataset(dataset_id, download=False)


# --------------------------------------------------------------------- infos


def _kind(value: Any) -> Any:
    """The storable kind of one info value, or None (dropped)."""
    if isinstance(value, (bool, np.bool_)):
        return "bool"
    if isinstance(value, (int, np.integer)):
        return "int"
    if isinstance(value, (float, np.floating)):
        return "float"
    if isinstance(value, str):
        return "str"
    if isinstance(value, dict):
        return {str(k): _kind(v) for k, v in value.items()}
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf" and value.size:
        return ("array", value.shape, value.dtype.str)
    return None


def _merge(a: Any, b: Any) -> Any:
    """The kind that stores both ``a`` and ``b`` (None: neither can stay)."""
    if a == "missing":
        return b
    if b == "missing":
        return a
    if isinstance(a, dict) and isinstance(b, dict):
        return {k: _merge(a.get(k, "missing"), b.get(k, "missing")) for k in {**a, **b}}
    if a == b:
        return a
    if {a, b} <= {"int", "float"}:
        return "float"
    if {a, b} <= {"bool", "int"}:
        return "int"
    return None


def _schema(infos: Sequence[dict[str, Any]]) -> dict[str, Any]:
    schema: dict[str, Any] = {}
    for info in infos:
        kinds = {str(k): _kind(v) for k, v in info.items()}
        schema = {k: _merge(schema.get(k, "missing"), kinds.get(k, "missing"))
                  for k in {**schema, **kinds}}
    return schema


def _dropped(schema: dict[str, Any], prefix: str = "") -> list[str]:
    out: list[str] = []
    for k, kind in schema.items():
        if kind is None or kind == "missing":
            out.append(prefix + k)
        elif isinstance(kind, dict):
            out += _dropped(kind, f"{prefix}{k}/")
    return out


_FILL = {"float": math.nan, "int": 0, "bool": False, "str": ""}


def _columns(infos: Sequence[dict[str, Any]], schema: dict[str, Any]) -> dict[str, Any]:
    """One column per stored key (arrays; lists of str for strings), missing values filled."""
    out: dict[str, Any] = {}
    for key in sorted(schema):
        kind = schema[key]
        if kind is None or kind == "missing":
            continue
        values = [info.get(key) for info in infos]
        if isinstance(kind, dict):
            sub = _columns([v if isinstance(v, dict) else {} for v in values], kind)
            if sub:
                out[key] = sub
        elif kind == "str":
            out[key] = ["" if v is None else str(v) for v in values]
        elif isinstance(kind, tuple):
            shape, dtype = kind[1], np.dtype(kind[2])
            fill = np.full(shape, np.nan if dtype.kind == "f" else 0, dtype=dtype)
            out[key] = np.stack([fill if v is None else np.asarray(v, dtype=dtype)
                                 for v in values])
        else:
            scalar = {"float": np.float64, "int": np.int64, "bool": np.bool_}[kind]
            out[key] = np.array([_FILL[kind] if v is None else v for v in values], dtype=scalar)
    return out


# ------------------------------------------------------------------- episodes


def _episode(env: Any, mechanism: Any, seed: int, attempts: int) -> dict[str, Any]:
    """Collect one episode: the step data and what the metadata records of it."""
    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    start = np.asarray(u.get_state()["start"], dtype=np.float64)
    try:
        recipe: Any = u.solve_recipe().to_dict()
    except AliceGymError:  # no unobstructed plan from this start: recorded as None
        recipe = None
    observations = [obs]
    infos = [info]
    actions, rewards, terminations, truncations = [], [], [], []
    proposer = MechanismPolicy(u, mechanism, np.random.default_rng(seed), attempts)
    gave_up = False
    while True:
        action = proposer.next_action()
        if action is None:
            gave_up = True
            break
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        infos.append(info)
        actions.append(np.asarray(action, dtype=np.float32))
        rewards.append(float(reward))
        terminations.append(bool(terminated))
        truncations.append(bool(truncated))
        if terminated or truncated:
            break
    if gave_up:  # the mechanism gave up: the episode ends outside the MDP
        truncations[-1] = True
    last = infos[-1]
    k, n = int(last["subgoal"]), int(last["n_subgoals"])
    return {
        "observations": observations, "infos": infos, "actions": np.stack(actions),
        "rewards": rewards, "terminations": terminations, "truncations": truncations,
        "record": {"seed": seed, "start": start.tolist(), "recipe": recipe,
                   "success": bool(last["is_success"]), "subgoals_achieved": k,
                   "n_subgoals": n, "score": episode_score(k, n), "steps": len(actions),
                   "gave_up": gave_up, "fault": last.get("fault")},
    }  # fmt: skip


def _stack_observations(observations: list[Any]) -> Any:
    first = observations[0]
    if isinstance(first, dict):
        return {key: _stack_observations([o[key] for o in observations]) for key in first}
    return np.stack([np.asarray(o) for o in observations])


# ------------------------------------------------------------------- create




@dataclass(frozen=True)
class DatasetRequest:
    """What a dataset is made of: the keyword arguments of :func:`create_dataset`.

    The fields are :func:`create_dataset`'s arguments of the same names
    (``progress`` aside, which changes nothing in the dataset).
    """

    scenario: str = "report-run1"
    platform: str = "robots"
    control: str | None = None
    episodes: int = 10
    generators: Sequence[str] = ("analytic",)
    seed: int = 0
    metrics: str | None = None
    granularity: str | None = None
    variant: str | None = None
    attempts: int = 3
    env_kwargs: dict[str, Any] | None = None
    description: str | None = None

    def checked(self) -> DatasetRequest:
        """This request with its platform, scenario and counts checked (ConfigurationError)."""
        if self.platform not in PLATFORMS:
            raise ConfigurationError(f"unknown platform {self.platform!r}; valid: "
                                     f"{choices_text(PLATFORMS)}", argument="platform")
        if not isinstance(self.scenario, str) or not scenarios.is_spec(self.scenario):
            raise ConfigurationError(f"unknown scenario {self.scenario!r:.80}; valid: "
                                     f"{choices_text(scenarios.names())}", argument="scenario")
        episodes = check_range(self.episodes, "episodes", 1, MAX_EPISODES, integer=True)
        seed = check_range(self.seed, "seed", 0, MAX_SEED - episodes + 1, integer=True)
        attempts = check_range(self.attempts, "attempts", 1, MAX_ATTEMPTS, integer=True)
        return replace(self, episodes=episodes, seed=seed, attempts=attempts)

    def mechanisms(self) -> list[Any]:
        """The generating mechanisms of ``generators`` (ConfigurationError if bad)."""
        if isinstance(self.generators, str) or not self.generators:
            raise ConfigurationError("must be a non-empty list of generating mechanism specs",
                                     argument="generators")
        mechanisms = []
        for spec in self.generators:
            if not isinstance(spec, str) or not spec.strip():
                raise ConfigurationError(f"must be a generating mechanism spec, got {spec!r:.60}",
                                         argument="generators")
            mechanisms.append(from_spec(spec))
        return mechanisms

    def make_env_kwargs(self) -> dict[str, Any]:
        """The environment's constructor arguments (checked to be JSON values)."""
        kwargs: dict[str, Any] = dict(self.env_kwargs or {})
        for key, value in (("control", self.control), ("metrics", self.metrics),
                           ("granularity", self.granularity)):
            if value is not None:
                kwargs[key] = value
        if self.variant is None and "imitator_start" not in kwargs:
            kwargs["imitator_start"] = "random"
        try:
            json.dumps(kwargs, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"must hold JSON values only (they are stored in the "
                                     f"dataset's environment spec): {exc}",
                                     argument="env_kwargs") from exc
        return kwargs


@dataclass(frozen=True)
class _Collection:
    """The collected episodes and what the environment tells of the dataset."""

    episodes: list[dict[str, Any]]
    env_spec: Any
    demonstration_csv: str
    config: dict[str, Any]


@dataclass(frozen=True)
class _Contents:
    """Everything :func:`_write` stores."""

    buffers: list[Any]
    env_spec: Any
    metadata: dict[str, Any]
    description: str
    algorithm: str


def _check_target(dataset_id: str, out: str | PathLike[str]) -> tuple[Path, Path]:
    """The checked datasets root and the dataset's folder under it (which must not exist)."""
    parse_dataset_id(dataset_id)
    root = check_output_path(out, argument="out", kind="dir")
    target = root / dataset_id
    if target.exists() or target.is_symlink():
        raise ConfigurationError(f"a dataset {dataset_id!r} already exists under {str(out)!r} "
                                 "(Minari datasets are never overwritten: use another version)",
                                 argument="dataset_id")
    return root, target


def _run(request: DatasetRequest, mechanisms: list[Any], kwargs: dict[str, Any],
         progress: bool) -> _Collection:
    """Make the environment, collect every mechanism's episodes in it, and close it."""
    env = make_evaluation_env(request.platform, scenario=request.scenario,
                              variant=request.variant, **kwargs)
    try:
        u = env.unwrapped
        for mechanism in mechanisms:
            check = getattr(mechanism, "check", None)
            if check is not None:
                check(u)
        collected = _collect(env, mechanisms, list(request.generators), request.episodes,
                             request.seed, request.attempts, progress)
        env_spec = env.spec
        demo_csv = _demonstration_csv(u.demonstration)
        config = {
            "format": DATASET_FORMAT, "version": DATASET_VERSION,
            "scenario": request.scenario, "platform": request.platform,
            "control": getattr(u, "control", request.control),
            "env_id": env_spec.id if env_spec is not None else None, "env_kwargs": kwargs,
            "variant": request.variant, "metrics": u.metric_spec.to_string(),
            "granularity": u.granularity, "generators": list(request.generators),
            "episodes_per_generator": request.episodes, "seed": request.seed,
            "attempts": request.attempts,
        }  # fmt: skip
    finally:
        env.close()
    return _Collection(collected, env_spec, demo_csv, config)


def _contents(request: DatasetRequest, collection: _Collection) -> _Contents:
    """The episode buffers, metadata and description of the collected episodes."""
    from minari.data_collector import EpisodeBuffer

    collected, config = collection.episodes, collection.config
    infos_all = [info for ep in collected for info in ep["infos"]]
    schema = _schema(infos_all)
    dropped = sorted(_dropped(schema))
    metadata = {**config, "score_version": SCORE_VERSION, "dropped_info_keys": dropped,
                "demonstration_csv": collection.demonstration_csv,
                "episodes": [ep["record"] for ep in collected]}
    buffers = [EpisodeBuffer(
        id=j, seed=ep["record"]["seed"], observations=_stack_observations(ep["observations"]),
        actions=ep["actions"], rewards=ep["rewards"], terminations=ep["terminations"],
        truncations=ep["truncations"], infos=_columns(ep["infos"], schema),
    ) for j, ep in enumerate(collected)]  # fmt: skip
    generators = request.generators
    text = request.description or (
        f"alice-gym: {', '.join(generators)} imitating {request.scenario!r} on the "
        f"{request.platform} platform ({config['control']} control), "
        f"{request.episodes} episodes each")
    return _Contents(buffers, collection.env_spec, metadata, text, "+".join(generators))


def create_dataset(
    dataset_id: str,
    out: str | PathLike[str],
    *,
    request: DatasetRequest | None = None,
    progress: bool = False,
    **overrides: Any,
) -> Path:
    """Write a Minari dataset of imitations under the datasets root ``out``; its folder.

    The keywords from ``scenario`` to ``description`` are the fields of
    :class:`DatasetRequest`: give them one by one, or as ``request`` (a keyword given
    as well overrides its field).

    Args:
        dataset_id: ``NAMESPACE/NAME-vN`` (:func:`parse_dataset_id`); must not
            exist under ``out`` yet.
        out: the datasets root (what ``MINARI_DATASETS_PATH`` points at);
            created if missing.
        scenario: a bundled scenario name (stored in the environment's spec,
            so that ``recover_environment()`` can remake it).
        platform: ``"robots"`` or ``"manipulator"``.
        control: the environment's control level (default: the environment's).
        episodes: episodes per generating mechanism, ``1..MAX_EPISODES``.
        generators: generating mechanism specs (:func:`alice_gym.alice.generators.
            from_spec`), each contributing ``episodes`` episodes.
        seed: episode ``i`` of each mechanism is reset with ``seed + i``.
        metrics, granularity, variant: the environment's (when given).
        attempts: proposals per sub-goal before an episode is given up
            (``1..MAX_ATTEMPTS``).
        env_kwargs: further constructor arguments (JSON values only: they go
            into the environment spec stored with the dataset).
        description: the dataset's description (default: one made up from
            the arguments).
        progress: show a tqdm progress bar.

    Returns:
        The dataset's folder, ``out/NAMESPACE/NAME-vN``.

    Raises:
        ConfigurationError: a bad argument (named; checked before any episode),
            an existing dataset of that id, or Minari not installed.  Nothing is
            left under ``out`` on any error: the dataset is built in a hidden
            staging folder there and moved into place when complete.
    """
    request = resolve_options("create_dataset", DatasetRequest, request, overrides)
    root, target = _check_target(dataset_id, out)
    minari = _minari()
    request = request.checked()
    mechanisms = request.mechanisms()
    kwargs = request.make_env_kwargs()
    collection = _run(request, mechanisms, kwargs, progress)
    return _write(minari, dataset_id, root, target, _contents(request, collection))


def _demonstration_csv(demo: Any) -> str:
    return format_csv(demo)


def _collect(env: Any, mechanisms: list[Any], names: list[str], episodes: int, seed: int,
             attempts: int, progress: bool) -> list[dict[str, Any]]:
    bar = None
    if progress:

        bar = tqdm(total=episodes * len(mechanisms), desc="dataset", unit="episode")
    collected = []
    for mechanism, name in zip(mechanisms, names):
        for i in range(episodes):
            ep = _episode(env, mechanism, seed + i, attempts)
            ep["record"]["generator"] = name
            collected.append(ep)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return collected


def _write(minari: Any, dataset_id: str, root: Path, target: Path, contents: _Contents) -> Path:
    """Write the dataset in a hidden staging root under ``root``, then move it into place."""
    root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".alice-gym-dataset-", dir=root))
    try:
        with _datasets_root(staging), warnings.catch_warnings():
            # (author, e-mail, code permalink and eval_env are left unset on purpose)
            warnings.filterwarnings("ignore", module=r"minari(\..*)?")
            dataset = minari.create_dataset_from_buffers(
                dataset_id, contents.buffers, env=contents.env_spec,
                algorithm_name=contents.algorithm, description=contents.description,
                requirements=[f"alice-gym>={__version__}"], jpeg_encoding=False)
            dataset.storage.update_metadata({"alice_gym": contents.metadata})
        target.parent.mkdir(parents=True, exist_ok=True)
        os.rename(staging / dataset_id, target)  # fails rather than merge into an existing one
        parts = parse_dataset_id(dataset_id)[0].split("/")
        for i in range(1, len(parts) + 1):  # the namespace metadata Minari lists namespaces by
            level = "/".join(parts[:i])
            src = staging / level / "namespace_metadata.json"
            dst = root / level / "namespace_metadata.json"
            if src.is_file() and not dst.exists():
                shutil.copyfile(src, dst)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target
