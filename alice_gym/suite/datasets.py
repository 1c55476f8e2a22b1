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

**Progress, resume and overwrite.**  The dataset's folder ``out/NAMESPACE/NAME-vN``
is an :class:`~alice_gym.core.outputs.OutputFolder`, locked while a run writes to
it.  The episodes are written there as they are collected, ``batch`` at a
time (default :data:`BATCH_EPISODES`), each batch atomically as a JSON file
and an ``.npz`` file of its arrays (never a pickle), beside ``progress.json``
(what the dataset is made of).  ``resume=True`` (``--resume``) continues an
unfinished run from its last complete batch; other options are refused,
naming the first that differs.  ``overwrite=True`` (``--overwrite``) replaces
an existing dataset or run of the id.  Without either, an existing dataset
is refused ("already exists"), and so is an unfinished run.  Every episode
depends on its seed alone, and the dataset is always built from the progress
files, so a resumed dataset equals an uninterrupted one.  The Minari files are
written by a child process into a hidden folder inside the dataset's folder
and moved into place; the progress files are then removed.  A failed write (a
full disk, a file-size limit) is one line naming the file; the hidden folder
is removed, and so is everything when no batch was complete yet.

Minari's own ``DataCollector`` wrapper needs ``jax`` (the ``minari[create]``
extra) to append steps; the episodes are therefore gathered here and written
with ``minari.create_dataset_from_buffers``, Minari's other way to create a
dataset, which writes the same storage.
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import os
import re
import shutil
import subprocess
import sys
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
from alice_gym.core.io import (
    atomic_write,
    atomic_write_text,
    check_output_path,
    load_json_file,
    read_npz,
)
from alice_gym.core.outputs import Interrupted, OutputFolder
from alice_gym.core.score import SCORE_VERSION, episode_score
from alice_gym.core.validate import check_range, resolve_options
from alice_gym.suite.evaluation import MAX_SEED, make_evaluation_env

__all__ = ["create_dataset", "DatasetRequest", "load_dataset", "parse_dataset_id", "dataset_path",
           "DATASET_FORMAT", "DATASET_VERSION", "MAX_EPISODES", "MAX_ATTEMPTS", "BATCH_EPISODES",
           "PROGRESS_FILE"]

#: ``format`` and ``version`` of the ``"alice_gym"`` metadata entry.
DATASET_FORMAT = "alice-gym/minari-dataset"
DATASET_VERSION = 1
#: Most episodes per generating mechanism.
MAX_EPISODES = 100_000
#: Most proposals per sub-goal before an episode is given up.
MAX_ATTEMPTS = 100
#: Episodes per progress file, the default of ``batch``.
BATCH_EPISODES = 10
#: The progress of an unfinished dataset, in its folder (removed once the dataset is written).
PROGRESS_FILE = "progress.json"
EPISODES_DIR = "episodes"
PROGRESS_FORMAT = "alice-gym/dataset-progress"
#: The most bytes of one progress file's arrays.
MAX_BATCH_BYTES = 1 << 33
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
    with _datasets_root(Path(os.path.abspath(os.fspath(root)))):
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
    (``progress`` aside, which changes nothing in the dataset).  ``batch`` (the
    episodes per progress file) changes nothing in the dataset either.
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
    batch: int = BATCH_EPISODES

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
        batch = check_range(self.batch, "batch", 1, MAX_EPISODES, integer=True)
        return replace(self, episodes=episodes, seed=seed, attempts=attempts, batch=batch)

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
class _Contents:
    """Everything :func:`_write_minari` stores."""

    buffers: list[Any]
    env_spec: Any
    metadata: dict[str, Any]
    description: str
    algorithm: str


# ------------------------------------------------------------------- progress files


class _Codec:
    """Episodes as JSON plus numpy arrays (an ``.npz`` file), exactly and without pickle.

    Every array goes to the ``.npz`` file; JSON holds the rest: booleans,
    integers, strings, finite floats (and ``{"float": "nan"}`` for the others),
    tagged dicts and lists, and null for what no file can hold (an info the
    dataset drops anyway, see :func:`_kind`).
    """

    def __init__(self, arrays: dict[str, Any] | None = None) -> None:
        self.arrays: dict[str, Any] = {} if arrays is None else arrays

    def encode(self, value: Any) -> Any:
        """``value`` as JSON, its arrays added to :attr:`arrays`."""
        if value is None or isinstance(value, (bool, np.bool_, str)):
            return value if not isinstance(value, np.bool_) else bool(value)
        if isinstance(value, (int, np.integer)):
            return int(value)
        if isinstance(value, (float, np.floating)):
            number = float(value)
            return number if math.isfinite(number) else {"float": repr(number)}
        if isinstance(value, dict):
            return {"dict": {str(k): self.encode(v) for k, v in value.items()}}
        if isinstance(value, (list, tuple)):
            return {"list": [self.encode(v) for v in value]}
        if isinstance(value, np.ndarray) and value.dtype.kind in "biufc":
            name = f"a{len(self.arrays)}"
            self.arrays[name] = value
            return {"array": name}
        return None

    def decode(self, value: Any) -> Any:
        """The value :meth:`encode` was given (tuples come back as lists)."""
        if not isinstance(value, dict):
            return value
        if "dict" in value:
            return {k: self.decode(v) for k, v in value["dict"].items()}
        if "list" in value:
            return [self.decode(v) for v in value["list"]]
        if "float" in value:
            return float(value["float"])
        return self.arrays[value["array"]]


def _encode_episode(codec: _Codec, ep: dict[str, Any]) -> dict[str, Any]:
    return {"observations": codec.encode(_stack_observations(ep["observations"])),
            "actions": codec.encode(np.asarray(ep["actions"])),
            "rewards": codec.encode(np.asarray(ep["rewards"], dtype=np.float64)),
            "terminations": codec.encode(np.asarray(ep["terminations"], dtype=np.bool_)),
            "truncations": codec.encode(np.asarray(ep["truncations"], dtype=np.bool_)),
            "infos": codec.encode(list(ep["infos"])), "record": codec.encode(ep["record"])}


def _decode_episode(codec: _Codec, data: dict[str, Any]) -> dict[str, Any]:
    """An episode as :func:`_contents` takes it: observations already stacked."""
    ep = {key: codec.decode(value) for key, value in data.items()}
    for key in ("rewards", "terminations", "truncations"):
        ep[key] = ep[key].tolist()
    return ep


#: a config entry -> the argument that sets it (named when a resume differs)
_CONFIG_ARGUMENTS = {"episodes_per_generator": "episodes", "env_id": "platform",
                     "format": "dataset_id", "version": "dataset_id"}


class _Progress:
    """The progress of an unfinished dataset in its folder: ``progress.json`` (what the
    dataset is made of) and ``episodes/batch-START-STOP.{json,npz}`` (episodes
    ``START..STOP-1`` of the run's order: generator by generator, seed by seed)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.header_path = folder / PROGRESS_FILE
        self.episodes = folder / EPISODES_DIR

    def begin(self, header: dict[str, Any]) -> None:
        """Record ``header``, or check it against the one recorded (a resume)."""
        if self.header_path.exists():
            old = load_json_file(self.header_path, error=ConfigurationError,
                                 max_bytes=1 << 26, what="dataset progress file")
            if not isinstance(old, dict) or old.get("format") != PROGRESS_FORMAT:
                raise ConfigurationError("is not a dataset progress file; pass --overwrite",
                                         path=self.header_path)
            for key in sorted({*header["config"], *old.get("config", {})}):
                was, now = old.get("config", {}).get(key), header["config"].get(key)
                if was != now:
                    raise ConfigurationError(
                        f"differs from the run in {str(self.folder)!r}: it was started with "
                        f"{key}={json.dumps(was)[:80]}, now {json.dumps(now)[:80]}; resume with "
                        "the same options or pass --overwrite",
                        argument=_CONFIG_ARGUMENTS.get(key, key))
            if old.get("description") != header["description"]:
                raise ConfigurationError(f"differs from the run in {str(self.folder)!r}",
                                         argument="description")
            return
        self.episodes.mkdir(exist_ok=True)
        text = json.dumps(header, indent=1, allow_nan=False) + "\n"
        _os_error_names(self.header_path, lambda: atomic_write_text(self.header_path, text))

    def header(self) -> dict[str, Any]:
        """The recorded header."""
        data: dict[str, Any] = load_json_file(self.header_path, error=ConfigurationError,
                                              max_bytes=1 << 26, what="dataset progress file")
        return data

    def batches(self) -> list[tuple[int, int]]:
        """The complete batches, in order, as long as they follow on from episode 0."""
        found: dict[int, int] = {}
        if self.episodes.is_dir():
            for path in self.episodes.glob("batch-*-*.json"):
                parts = path.stem.split("-")
                if len(parts) == 3 and parts[1].isdigit() and parts[2].isdigit():
                    found.setdefault(int(parts[1]), int(parts[2]))
        chain, start = [], 0
        while start in found and found[start] > start:
            chain.append((start, found[start]))
            start = found[start]
        return chain

    def done(self) -> int:
        """How many episodes the complete batches hold."""
        chain = self.batches()
        return chain[-1][1] if chain else 0

    def _name(self, start: int, stop: int) -> Path:
        return self.episodes / f"batch-{start:07d}-{stop:07d}"

    def write(self, start: int, episodes: list[dict[str, Any]]) -> None:
        """Write one batch atomically: its arrays first, then the JSON that completes it."""
        codec = _Codec()
        data = [_encode_episode(codec, ep) for ep in episodes]
        base = self._name(start, start + len(episodes))
        kinds = {name: array.dtype.kind for name, array in codec.arrays.items()}
        arrays = base.with_suffix(".npz")
        _os_error_names(arrays, lambda: atomic_write(
            arrays, lambda handle: np.savez(handle, **codec.arrays)))
        text = json.dumps({"format": PROGRESS_FORMAT, "version": DATASET_VERSION,
                           "start": start, "stop": start + len(episodes), "kinds": kinds,
                           "episodes": data}, allow_nan=False)
        meta = base.with_suffix(".json")
        _os_error_names(meta, lambda: atomic_write_text(meta, text + "\n"))

    def read(self) -> list[dict[str, Any]]:
        """Every episode of the complete batches, in order."""
        out: list[dict[str, Any]] = []
        for start, stop in self.batches():
            base = self._name(start, stop)
            meta = load_json_file(base.with_suffix(".json"), error=ConfigurationError,
                                  max_bytes=MAX_BATCH_BYTES, what="dataset progress file")
            arrays = read_npz(base.with_suffix(".npz"), kinds=meta["kinds"],
                              max_bytes=MAX_BATCH_BYTES, error=ConfigurationError)
            codec = _Codec(dict(arrays))
            episodes = [_decode_episode(codec, ep) for ep in meta["episodes"]]
            if len(episodes) != stop - start:
                raise ConfigurationError(f"holds {len(episodes)} episodes, expected "
                                         f"{stop - start}", path=base.with_suffix(".json"))
            out += episodes
        return out

    def clear(self) -> None:
        """Remove the progress (the header first: without it the folder is no run)."""
        with contextlib.suppress(FileNotFoundError):
            self.header_path.unlink()
        shutil.rmtree(self.episodes, ignore_errors=True)


def _os_error_names(path: Path, write: Any) -> None:
    """Run ``write()``; an OSError without a file name (a full disk, a size limit) names
    ``path``."""
    try:
        write()
    except OSError as exc:
        if exc.filename is not None or exc.errno is None:
            raise
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None


# ------------------------------------------------------------------- collection


def _config(request: DatasetRequest, u: Any, env_spec: Any, kwargs: dict[str, Any]
            ) -> dict[str, Any]:
    """The ``config`` of the dataset's metadata (what a resume must share)."""
    return {
        "format": DATASET_FORMAT, "version": DATASET_VERSION,
        "scenario": request.scenario, "platform": request.platform,
        "control": getattr(u, "control", request.control),
        "env_id": env_spec.id if env_spec is not None else None, "env_kwargs": kwargs,
        "variant": request.variant, "metrics": u.metric_spec.to_string(),
        "granularity": u.granularity, "generators": list(request.generators),
        "episodes_per_generator": request.episodes, "seed": request.seed,
        "attempts": request.attempts,
    }  # fmt: skip


def _header(dataset_id: str, request: DatasetRequest, env: Any, kwargs: dict[str, Any]
            ) -> dict[str, Any]:
    """``progress.json``: the config, description, algorithm, demonstration and env spec."""
    u = env.unwrapped
    config = _config(request, u, env.spec, kwargs)
    generators = request.generators
    text = request.description or (
        f"alice-gym: {', '.join(generators)} imitating {request.scenario!r} on the "
        f"{request.platform} platform ({config['control']} control), "
        f"{request.episodes} episodes each")
    return {"format": PROGRESS_FORMAT, "version": DATASET_VERSION, "dataset_id": dataset_id,
            "config": config, "description": text, "algorithm": "+".join(generators),
            "demonstration_csv": _demonstration_csv(u.demonstration),
            "env_spec": env.spec.to_json() if env.spec is not None else None}


def _collect(dataset_id: str, request: DatasetRequest, mechanisms: list[Any],
             kwargs: dict[str, Any], store: _Progress, progress: bool) -> None:
    """Make the environment, check the mechanisms, and collect the episodes the folder
    does not hold yet, a batch at a time, each batch written when complete."""
    env = make_evaluation_env(request.platform, scenario=request.scenario,
                              variant=request.variant, **kwargs)
    try:
        for mechanism in mechanisms:
            check = getattr(mechanism, "check", None)
            if check is not None:
                check(env.unwrapped)
        store.begin(_header(dataset_id, request, env, kwargs))
        order = [(m, i) for m in range(len(mechanisms)) for i in range(request.episodes)]
        done = store.done()
        bar = tqdm(total=len(order), initial=min(done, len(order)), desc="dataset",
                   unit="episode", disable=not progress)
        try:
            for start in range(done, len(order), request.batch):
                batch = []
                for m, i in order[start:start + request.batch]:
                    ep = _episode(env, mechanisms[m], request.seed + i, request.attempts)
                    ep["record"]["generator"] = request.generators[m]
                    batch.append(ep)
                    bar.update(1)
                store.write(start, batch)
        finally:
            bar.close()
    finally:
        env.close()


def _contents(store: _Progress) -> _Contents:
    """The episode buffers, metadata and description, from the progress files alone."""
    from gymnasium.envs.registration import EnvSpec
    from minari.data_collector import EpisodeBuffer

    header = store.header()
    collected = store.read()
    config = header["config"]
    total = len(config["generators"]) * int(config["episodes_per_generator"])
    if len(collected) != total:
        raise ConfigurationError(f"holds {len(collected)} of the {total} episodes",
                                 path=store.episodes)
    schema = _schema([info for ep in collected for info in ep["infos"]])
    metadata = {**config, "score_version": SCORE_VERSION, "dropped_info_keys":
                sorted(_dropped(schema)), "demonstration_csv": header["demonstration_csv"],
                "episodes": [ep["record"] for ep in collected]}
    buffers = [EpisodeBuffer(
        id=j, seed=ep["record"]["seed"], observations=ep["observations"],
        actions=ep["actions"], rewards=ep["rewards"], terminations=ep["terminations"],
        truncations=ep["truncations"], infos=_columns(ep["infos"], schema),
    ) for j, ep in enumerate(collected)]  # fmt: skip
    spec = None if header["env_spec"] is None else EnvSpec.from_json(header["env_spec"])
    return _Contents(buffers, spec, metadata, header["description"], header["algorithm"])


# ------------------------------------------------------------------- create


def create_dataset(
    dataset_id: str,
    out: str | PathLike[str],
    *,
    request: DatasetRequest | None = None,
    progress: bool = False,
    overwrite: bool = False,
    resume: bool = False,
    **overrides: Any,
) -> Path:
    """Write a Minari dataset of imitations under the datasets root ``out``; its folder.

    The keywords from ``scenario`` to ``batch`` are the fields of
    :class:`DatasetRequest`: give them one by one, or as ``request`` (a keyword given
    as well overrides its field).

    Args:
        dataset_id: ``NAMESPACE/NAME-vN`` (:func:`parse_dataset_id`).
        out: the datasets root (what ``MINARI_DATASETS_PATH`` points at);
            created if missing.  A relative root is resolved once, here.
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
        batch: episodes per progress file (default :data:`BATCH_EPISODES`).
        progress: show a tqdm progress bar.
        overwrite: replace an existing dataset (or unfinished run) of that id.
        resume: continue the unfinished run of that id in its folder (the same
            options; the batches written are kept).

    Returns:
        The dataset's folder, ``out/NAMESPACE/NAME-vN``.

    Raises:
        ConfigurationError: a bad argument (named; checked before any episode),
            an existing dataset of that id (without ``overwrite``), a resume
            with other options, another process writing to the folder, or
            Minari not installed.
        OSError: a write failed (a full disk, a size limit), naming the file.

    The episodes are written to the dataset's folder as they are collected,
    ``batch`` at a time (:class:`_Progress`); the Minari files are then written
    in a child process (an HDF5 failure there, even a crash, costs one line)
    into a hidden folder inside it, moved into place, and the progress removed.
    An error before the first batch is complete leaves nothing under ``out``.
    """
    request = resolve_options("create_dataset", DatasetRequest, request, overrides)
    root, target = _check_target(dataset_id, out, overwrite=overwrite, resume=resume)
    _minari()
    request = request.checked()
    mechanisms = request.mechanisms()
    kwargs = request.make_env_kwargs()
    folder = OutputFolder(target, overwrite=overwrite, resume=resume, argument="dataset_id",
                          marker=PROGRESS_FILE)
    made = _missing_parents(target, root)
    try:
        with folder:
            store = _Progress(folder.path)
            try:
                _collect(dataset_id, request, mechanisms, kwargs, store, progress)
                _write(dataset_id, root, store)
            except Interrupted:
                raise
            except BaseException:
                if not store.batches():  # nothing worth resuming: leave nothing
                    store.clear()
                raise
    finally:
        for parent in made:  # the namespace folders made for a run that left nothing
            with contextlib.suppress(OSError):
                parent.rmdir()
    return Path(out) / dataset_id


def _check_target(dataset_id: str, out: str | PathLike[str], *, overwrite: bool,
                  resume: bool) -> tuple[Path, Path]:
    """The checked datasets root (absolute) and the dataset's folder under it.

    A complete dataset there is refused unless ``overwrite`` (a resume has
    nothing left to do).
    """
    parse_dataset_id(dataset_id)
    check_output_path(out, argument="out", kind="dir")
    root = Path(os.path.abspath(os.fspath(out)))
    target = root / dataset_id
    complete = (target / "data").is_dir() and not (target / PROGRESS_FILE).exists()
    if complete and not overwrite:
        what = ("is complete: nothing to resume; pass --overwrite to replace it" if resume else
                "already exists; pass --overwrite to replace it, or use another version")
        raise ConfigurationError(f"a dataset {dataset_id!r} under {str(out)!r} {what}",
                                 argument="dataset_id")
    if target.is_symlink() or (target.exists() and not target.is_dir()):
        raise ConfigurationError(f"{str(target)!r} exists and is not a dataset folder",
                                 argument="dataset_id")
    return root, target


def _missing_parents(target: Path, root: Path) -> list[Path]:
    """The folders from ``root`` down to ``target``'s parent that do not exist yet, deepest
    first (removed again if a failed run leaves them empty)."""
    missing = []
    for parent in target.parents:
        if parent.exists() or len(parent.parts) < len(root.parts):
            break
        missing.append(parent)
    return missing


def _demonstration_csv(demo: Any) -> str:
    return format_csv(demo)


#: the child process that writes the Minari files: ``FOLDER STAGING DATASET_ID``
_CHILD = ("import sys; from alice_gym.suite.datasets import _child_main; "
          "sys.exit(_child_main(sys.argv[1:]))")


def _write(dataset_id: str, root: Path, store: _Progress) -> None:
    """Write the Minari files from the progress files (in a child process), move them into
    the dataset's folder, add the namespace metadata Minari lists namespaces by, and remove
    the progress."""
    target = store.folder
    for stale in target.glob(".staging-*"):  # left by a killed run (the lock is ours)
        shutil.rmtree(stale, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=target))
    try:
        child = subprocess.run([sys.executable, "-P", "-c", _CHILD, str(target), str(staging),
                                dataset_id], capture_output=True, text=True, check=False)
        if child.returncode != 0:
            raise _child_failure(child, staging / dataset_id, target)
        data = target / "data"
        if data.exists():  # a run stopped after the move, before the progress was removed
            shutil.rmtree(data)
        os.rename(staging / dataset_id / "data", data)
        parts = parse_dataset_id(dataset_id)[0].split("/")
        for i in range(1, len(parts) + 1):
            level = "/".join(parts[:i])
            src = staging / level / "namespace_metadata.json"
            dst = root / level / "namespace_metadata.json"
            if src.is_file() and not dst.exists():
                shutil.copyfile(src, dst)
        store.clear()
    finally:
        shutil.rmtree(staging, ignore_errors=True)


#: what HDF5 says of a failed write: the file, the errno and the system's message
_HDF5_FAILURE = re.compile(r"(?:file)?name = '(?P<file>[^']*)'.*?errno = (?P<errno>\d+), "
                           r"error message = '(?P<message>[^']*)'", re.DOTALL)


def _child_failure(child: subprocess.CompletedProcess[str], written: Path, target: Path
                   ) -> Exception:
    """The one-line error of a failed Minari write, naming the file (at its final place)."""
    kept = f"; the episodes are kept in {str(target)!r}: run again with --resume"
    report: Any = None
    with contextlib.suppress(ValueError, IndexError):
        report = json.loads(child.stdout.strip().splitlines()[-1])
    if not isinstance(report, dict):
        match = _HDF5_FAILURE.search(child.stderr)
        report = None if match is None else {"errno": int(match["errno"]),
                                             "message": match["message"], "file": match["file"]}
    if isinstance(report, dict) and report.get("file"):
        name = str(report["file"]).replace(str(written), str(target))
        return OSError(report.get("errno") or 0, f"{report.get('message')}{kept}", name)
    lines = [line for line in child.stderr.splitlines() if line.strip()]
    last = lines[-1].strip() if lines else f"exit status {child.returncode}"
    return OSError(f"writing the Minari files failed ({last[:200]}){kept}")


def _newest_file(folder: Path) -> Path | None:
    """The file under ``folder`` written last (the one a failed write was writing)."""
    files = [p for p in folder.rglob("*") if p.is_file()]
    return max(files, key=lambda p: p.stat().st_mtime_ns) if files else None


def _child_main(argv: list[str]) -> int:
    """The child process of :func:`_write`: write the Minari dataset of the progress in
    ``argv[0]`` under the datasets root ``argv[1]`` as ``argv[2]``.

    A failed write prints ``{"errno", "message", "file"}`` as JSON on stdout and exits 3
    at once (HDF5 reports a failed write only when the file is freed, and may then crash).
    """
    folder, staging, dataset_id = Path(argv[0]), Path(argv[1]), argv[2]
    failures: list[str] = []
    sys.unraisablehook = lambda hook: failures.append(f"{hook.exc_value}")
    try:
        _write_minari(_minari(), dataset_id, staging, _contents(_Progress(folder)))
    except OSError as exc:
        name = exc.filename or _newest_file(staging)
        print(json.dumps({"errno": exc.errno, "message": exc.strerror or str(exc),
                          "file": None if name is None else str(name)}), flush=True)
        os._exit(3)
    if failures:
        sys.stderr.write(failures[0] + "\n")
        sys.stderr.flush()
        os._exit(3)
    return 0


def _write_minari(minari: Any, dataset_id: str, staging: Path, contents: _Contents) -> None:
    """``minari.create_dataset_from_buffers`` with the datasets root ``staging``."""
    with _datasets_root(staging), warnings.catch_warnings():
        # (author, e-mail, code permalink and eval_env are left unset on purpose)
        warnings.filterwarnings("ignore", module=r"minari(\..*)?")
        dataset = minari.create_dataset_from_buffers(
            dataset_id, contents.buffers, env=contents.env_spec,
            algorithm_name=contents.algorithm, description=contents.description,
            requirements=[f"alice-gym>={__version__}"], jpeg_encoding=False)
        dataset.storage.update_metadata({"alice_gym": contents.metadata})
        del dataset
        gc.collect()  # close the HDF5 file here, so that a failed flush is seen
