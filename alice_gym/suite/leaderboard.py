"""The leaderboard: every generating mechanism over a named grid of the suite, one table.

::

    from alice_gym.suite.leaderboard import LeaderboardOptions, run_leaderboard
    options = LeaderboardOptions(mechanisms=("analytic", "random"), families=("debug",))
    rows = run_leaderboard(options, "runs/board", backend="local", workers=2)

**Grids.**  :data:`GRIDS` maps a grid name to the function listing its cells.
``suite-v1`` holds every :func:`alice_gym.suite.grid.canonical_grid` entry at
``control="commands"`` except the variant ``TestAll``, then every ``Demo``
entry at the ``low`` control level (the body's default low-level mode, the
first of its environment class's ``controls``: ``wheels``, ``cartesian``).
Each cell has a base seed derived from its definition alone (:func:`cell_seed`:
the same at both control levels, so that both levels see the same episodes;
episode ``i`` is reset with ``seed + i``) and a default episode count
(:data:`DEFAULT_EPISODES`: 10 for ``Demo`` and ``TestStart``, 5 for the other
variants).  The same grid name gives the same
cells, order and seeds on every machine; a change is a new grid name.

**Jobs.**  Each (cell, mechanism) is one job: one call of
:func:`alice_gym.suite.evaluation.evaluate`.  The bare mechanism ``sb3`` is
the shipped suite model ``sb3:{platform}-{control}-suite`` of the cell (one
count-free model across the families), else the single-task
``sb3:{platform}-{control}``; where none is
shipped or it does not fit the cell (``evaluate`` raises a
:class:`~alice_gym.core.errors.ConfigurationError`, e.g. another number of
objects), the row has status ``n/a`` and the reason.  Any other spec is passed
to ``evaluate`` as it is: built once before the run where it names a file
(:func:`check_builds`), and ``n/a`` on a cell it cannot act on.  Jobs run in this process
(``serial``), in a spawn-started process pool (``local``) or on a Ray cluster
(``ray``; Ray is imported only then).

**Resume.**  Each finished job is written at once, atomically, as one JSON
file in ``OUT/cells/``; ``OUT/run.json`` holds the run's options
(:meth:`LeaderboardOptions.to_dict`).  The folder is held by an
:class:`~alice_gym.core.outputs.OutputFolder` (a lock: a second writer is
refused) for the whole run.  ``out`` given as a path continues the run the
folder holds (``resume=True``); the command line passes an ``OutputFolder`` of
its own, which refuses a non-empty folder without ``--resume`` or
``--overwrite``.  A run started again on the same folder
skips the jobs already written, so a run killed even by SIGKILL loses only the
jobs that were running.  It may add mechanisms or change the filters
(e.g. a second pass with ``random_search`` over the cells of a first, or a
larger grid after a small one): each job file names its cell, seed, episodes
and mechanism, and only a matching file is reused.  A different ``grid`` or
``episodes`` stops before any work, naming the option.  The result files are
rebuilt at the end from the job files of the current options.

**Columns** of ``results.csv`` and of the rows of ``results.json``
(:data:`COLUMNS`), one row per cell and mechanism in grid order:

==================  ==========================================================
grid                the grid's name (``suite-v1``)
family              the task family
body                the platform (``robots``, ``manipulator``)
env_id              the environment id
variant             the variant (``Demo``, ``TestStart``, ...)
control             the control level (``commands``, ``low``)
metrics             the metric spec string
mechanism           the mechanism as given (``sb3`` for the shipped models)
agent               the spec evaluated (``sb3:robots-commands``)
status              ``ok`` or ``n/a``
reason              why a row is ``n/a`` (empty otherwise)
episodes            episodes evaluated
seed                the first episode's seed
successes           episodes in which every sub-goal was achieved
success_rate        successes / episodes
success_low/high    the Wilson 95% interval of the success rate
score               the mean episode score (:func:`~alice_gym.core.score.episode_score`)
final_metric        the mean final metric (empty where no episode has a finite one)
env_steps           actions executed, summed over episodes
sim_steps           their low-level control steps
search_env_steps    the mechanism's own rollout steps while proposing
search_sim_steps    their low-level control steps
wall_time           seconds the job took (varies between identical runs)
cpu_time            CPU seconds of the worker process (varies between runs)
==================  ==========================================================

An ``n/a`` row leaves the figures empty (``null`` in JSON).  Apart from
``wall_time`` and ``cpu_time`` the same run gives the same files.

**Tables** (``leaderboard.md``): per body and control level, a table of
mechanisms x families for ``Demo``, one for the test variants together, and
one of mechanisms x variants; each entry is the mean score over the table's
cells with the Wilson 95% interval of the success rate pooled over their
episodes.  A family where no mechanism but ``analytic`` has any success is
marked ``†``, as is the best other figure in it.  ``leaderboard.png`` is a heat
map of the mean score per mechanism x family, one panel per body and level.
"""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import io
import json
import math
import multiprocessing as mp
import os
import re
import signal
import time
import zlib
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import closing, contextmanager
from dataclasses import asdict, dataclass, field, replace
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from tqdm.auto import tqdm

from alice_gym.alice import generators
from alice_gym.bodies.registration import BODIES, ENV_IDS, load
from alice_gym.core.errors import ConfigurationError, LibraryFileError, choices_text
from alice_gym.core.io import atomic_write_text, load_json_file
from alice_gym.core.outputs import OutputFolder
from alice_gym.core.viz import save_figure
from alice_gym.suite.evaluation import MAX_EPISODES, evaluate, wilson_interval
from alice_gym.suite.grid import canonical_grid

__all__ = ["Cell", "Job", "LeaderboardOptions", "GRIDS", "COLUMNS", "BACKENDS", "CONTROLS",
           "DEFAULT_EPISODES", "SB3", "cell_seed", "check_builds", "grid_cells", "select_cells", "plan_jobs",
           "run_job", "run_leaderboard", "rebuild_tables", "build_outputs", "markdown_tables",
           "OPEN_MARK", "NOT_RUN", "init_ray", "model_inputs", "pool_results"]

#: ``format`` of the files this module writes (``run.json``, the job files, ``results.json``)
RUN_FORMAT = "alice-gym/leaderboard-run"
JOB_FORMAT = "alice-gym/leaderboard-job"
RESULTS_FORMAT = "alice-gym/leaderboard"
FORMAT_VERSION = 1
#: the job runners
BACKENDS = ("local", "serial", "ray")
#: the control levels of the grids
CONTROLS = ("commands", "low")
#: the bare mechanism that stands for the shipped model of each cell
SB3 = "sb3"
#: the shipped model of a cell for :data:`SB3`: the body's suite model (every family and count)
#: where one is shipped for the control level, else its single-task model
SB3_SHIPPED = "sb3:{platform}-{control}"
SB3_SUITE = "sb3:{platform}-{control}-suite"
#: default episodes per variant (others: :data:`OTHER_EPISODES`)
DEFAULT_EPISODES = {"Demo": 10, "TestStart": 10}
OTHER_EPISODES = 5
#: the marker of a family no mechanism but the analytic reference solves
OPEN_MARK = "†"
#: a table entry of a mechanism not (yet) run on the entry's cells (``--tables-only``)
NOT_RUN = "-"
OPEN_NOTE = (f"{OPEN_MARK} open: no mechanism but the analytic reference solves it; best "
             "non-analytic figure shown.")
#: the columns of results.csv and of the rows of results.json (see the module docs)
COLUMNS = ("grid", "family", "body", "env_id", "variant", "control", "metrics", "mechanism",
           "agent", "status", "reason", "episodes", "seed", "successes", "success_rate",
           "success_low", "success_high", "score", "final_metric", "env_steps", "sim_steps",
           "search_env_steps", "search_sim_steps", "wall_time", "cpu_time")
#: the columns that vary between identical runs
TIMING_COLUMNS = ("wall_time", "cpu_time")
#: environment id -> platform name
BODY_OF = {b.env_id: b.platform for b in BODIES}


# ------------------------------------------------------------------------- the grids


@dataclass(frozen=True)
class Cell:
    """One cell of a leaderboard grid: an environment, its arguments, seed and episodes.

    Attributes:
        family: the task family (the environment's ``scenario``).
        env_id: the environment id.
        variant: the variant.
        metrics: the metric spec string.
        control: the control level (``commands`` or ``low``).
        seed: the first episode's seed (:func:`cell_seed`).
        episodes: the episodes evaluated.
    """

    family: str
    env_id: str
    variant: str
    metrics: str
    control: str
    seed: int
    episodes: int

    @property
    def body(self) -> str:
        """The platform name of :attr:`env_id` (``robots``, ``manipulator``)."""
        return BODY_OF[self.env_id]

    def env_kwargs(self) -> dict[str, Any]:
        """The environment's keyword arguments for :func:`~alice_gym.suite.evaluation.evaluate`."""
        control = self.control
        if control == "low":  # the body's default low-level mode (its first control)
            control = str(load(ENV_IDS[self.env_id]).controls[0])
        return {"scenario": self.family, "variant": self.variant, "metrics": self.metrics,
                "control": control}

    def key(self) -> dict[str, Any]:
        """The cell as a JSON-ready dict."""
        return asdict(self)


def cell_seed(family: str, env_id: str, variant: str, metrics: str) -> int:
    """The base seed of a cell, from its definition alone (not its control level or index)."""
    text = f"{family}|{env_id}|{variant}|{metrics}"
    return 100_000 + (zlib.crc32(text.encode()) % 100_000) * 100


def _suite_v1() -> list[Cell]:
    """The cells of ``suite-v1`` (see the module docs)."""
    grid = canonical_grid()

    def cell(e: Any, control: str) -> Cell:
        return Cell(e.family, e.env_id, e.variant, e.metrics, control,
                    cell_seed(e.family, e.env_id, e.variant, e.metrics),
                    DEFAULT_EPISODES.get(e.variant, OTHER_EPISODES))

    return ([cell(e, "commands") for e in grid if e.variant != "TestAll"]
            + [cell(e, "low") for e in grid if e.variant == "Demo"])


#: grid name -> the function listing its cells
GRIDS: dict[str, Callable[[], list[Cell]]] = {"suite-v1": _suite_v1}


def grid_cells(name: str) -> list[Cell]:
    """Every cell of the grid ``name``, in its order.

    Raises:
        ConfigurationError: an unknown name (argument ``grid``, listing :data:`GRIDS`).
    """
    if name not in GRIDS:
        raise ConfigurationError(f"unknown grid {name!r}; valid: {choices_text(GRIDS)}",
                                 argument="grid")
    return GRIDS[name]()


# ------------------------------------------------------------------------- options


@dataclass(frozen=True)
class LeaderboardOptions:
    """What a leaderboard run evaluates: a grid, mechanisms, episodes and filters.

    Attributes:
        grid: a name of :data:`GRIDS`.
        mechanisms: mechanism specs (:data:`SB3` for the shipped models).
        episodes: episodes of every cell (None: each cell's default).
        families, bodies, variants, controls: keep only the cells with one of
            these (empty: every one).
    """

    grid: str = "suite-v1"
    mechanisms: tuple[str, ...] = ("analytic", "random", "random_search", SB3)
    episodes: int | None = None
    families: tuple[str, ...] = ()
    bodies: tuple[str, ...] = ()
    variants: tuple[str, ...] = ()
    controls: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The options as a JSON-ready dict (what ``run.json`` records)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


#: a filter's argument -> what one of its items is
_SINGULAR = {"families": "family", "bodies": "body", "variants": "variant", "controls": "control"}


def _check_names(values: Sequence[str], argument: str, valid: Sequence[str]) -> None:
    """Every value a non-empty, unrepeated member of ``valid``."""
    seen: set[str] = set()
    for value in values:
        if not isinstance(value, str) or not value.strip():
            raise ConfigurationError(f"has an empty item; valid: {choices_text(valid)}",
                                     argument=argument)
        if value in seen:
            raise ConfigurationError(f"repeats {value!r}", argument=argument)
        seen.add(value)
        if value not in valid:
            raise ConfigurationError(f"unknown {_SINGULAR.get(argument, 'name')} {value!r}; valid: "
                                     f"{choices_text(valid)}", argument=argument)


def _check_mechanisms(mechanisms: Sequence[str]) -> None:
    """Mechanism specs: at least one, none empty or repeated, each a known name."""
    if isinstance(mechanisms, str) or not mechanisms:
        raise ConfigurationError("needs at least one mechanism", argument="mechanisms")
    known = generators.available_names()
    seen: set[str] = set()
    for spec in mechanisms:
        if not isinstance(spec, str) or not spec.strip():
            raise ConfigurationError(f"has an empty item; valid: {choices_text(known)}[:PATH]",
                                     argument="mechanisms")
        if spec in seen:
            raise ConfigurationError(f"repeats {spec!r}", argument="mechanisms")
        seen.add(spec)
        if spec.partition(":")[0] not in known:
            raise ConfigurationError(f"unknown generating mechanism {spec!r}; valid: "
                                     f"{choices_text(known)}[:PATH]", argument="mechanisms")


def select_cells(options: LeaderboardOptions) -> list[Cell]:
    """The cells of ``options.grid`` its filters keep, with ``options.episodes`` applied.

    Raises:
        ConfigurationError: a bad option, named (``families``, ``bodies``,
            ``variants``, ``controls``, ``episodes``, ``grid``), with the valid
            choices; or filters that keep no cell.
    """
    cells = grid_cells(options.grid)
    filters = {"families": (options.families, lambda c: c.family),
               "bodies": (options.bodies, lambda c: c.body),
               "variants": (options.variants, lambda c: c.variant),
               "controls": (options.controls, lambda c: c.control)}
    for argument, (values, of) in filters.items():
        if isinstance(values, str):
            raise ConfigurationError("must be a sequence of names, not a string",
                                     argument=argument)
        _check_names(values, argument, list(dict.fromkeys(of(c) for c in cells)))
    for values, of in filters.values():
        if values:
            cells = [c for c in cells if of(c) in values]
    if not cells:
        raise ConfigurationError(f"no cell of the grid {options.grid!r} matches every filter "
                                 "(families, bodies, variants, controls) at once")
    if options.episodes is not None:
        episodes = options.episodes
        if (isinstance(episodes, bool) or not isinstance(episodes, int)
                or not 1 <= episodes <= MAX_EPISODES):
            raise ConfigurationError(f"must be an integer in 1..{MAX_EPISODES}, got "
                                     f"{episodes!r}", argument="episodes")
        cells = [replace(c, episodes=episodes) for c in cells]
    return cells


# ---------------------------------------------------------------------------- jobs


def shipped_model_exists(spec: str) -> bool:
    """Whether ``sb3:NAME`` names a model shipped with the installed ``agents`` package
    (``agents/trained/NAME/model.zip``), found without importing it."""
    found = importlib.util.find_spec("agents")
    if found is None or not found.submodule_search_locations:
        return False
    name = spec.removeprefix("sb3:")
    return any((Path(folder) / "trained" / name / "model.zip").is_file()
               for folder in found.submodule_search_locations)


@dataclass(frozen=True)
class Job:
    """One evaluation of the leaderboard: a cell and a mechanism.

    Attributes:
        grid: the grid's name.
        cell: the :class:`Cell`.
        mechanism: the mechanism as given (:data:`SB3` for the cell's shipped model).
    """

    grid: str
    cell: Cell
    mechanism: str

    @property
    def agent(self) -> str:
        """The spec passed to ``evaluate`` (the shipped model for :data:`SB3`)."""
        if self.mechanism == SB3:
            names = {"platform": self.cell.body, "control": self.cell.control}
            suite = SB3_SUITE.format(**names)
            return suite if shipped_model_exists(suite) else SB3_SHIPPED.format(**names)
        return self.mechanism

    def key(self) -> dict[str, Any]:
        """The job as a JSON-ready dict (stored in its file, compared on resume)."""
        return {"grid": self.grid, "cell": self.cell.key(), "mechanism": self.mechanism}

    def file_name(self) -> str:
        """The name of the job's file in ``OUT/cells/``: readable, and unique per job."""
        c = self.cell
        text = json.dumps(self.key(), sort_keys=True)
        digest = hashlib.sha256(text.encode()).hexdigest()[:12]
        slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{c.family}-{c.body}-{c.variant}-{c.control}-"
                                                f"{self.mechanism}")[:100]
        return f"{slug}-{digest}.json"

    def label(self) -> str:
        """A short description for the progress bar."""
        c = self.cell
        return f"{c.family}/{c.body}/{c.variant}/{c.control}/{self.mechanism}"


def check_builds(mechanisms: Sequence[str]) -> None:
    """Build every spec with a path (``sb3:MODEL.zip``) once, so that a missing or
    corrupt model stops the run before any job (the bare :data:`SB3` is per cell).

    Raises:
        ConfigurationError: a spec that cannot be built (argument ``mechanisms``).
    """
    for spec in mechanisms:
        if ":" in spec:
            try:
                generators.from_spec(spec)
            except ConfigurationError as exc:
                why = str(exc) if exc.path is not None else exc.reason
                raise ConfigurationError(f"{spec!r}: {why}", argument="mechanisms") from exc


def plan_jobs(options: LeaderboardOptions) -> list[Job]:
    """Every job of ``options``: the selected cells in grid order, each with every mechanism.

    Raises:
        ConfigurationError: a bad option (see :func:`select_cells`; ``mechanisms``).
    """
    _check_mechanisms(options.mechanisms)
    cells = select_cells(options)
    return [Job(options.grid, c, m) for c in cells for m in options.mechanisms]


def _base_row(job: Job) -> dict[str, Any]:
    """The job's row with its description filled in and its figures empty."""
    c = job.cell
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(grid=job.grid, family=c.family, body=c.body, env_id=c.env_id, variant=c.variant,
               control=c.control, metrics=c.metrics, mechanism=job.mechanism, agent=job.agent,
               episodes=c.episodes, seed=c.seed, reason="")
    return row


def run_job(job: Job) -> dict[str, Any]:
    """Evaluate one job (in whichever process runs it): its row of :data:`COLUMNS`.

    A :data:`SB3` job whose shipped model is missing or does not fit the cell,
    or a mechanism that cannot act on the cell's environment (its ``check``
    fails: another number of objects, another body), gives an ``n/a`` row with
    the reason; any other error propagates.
    """
    row = _base_row(job)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        report = evaluate(job.agent, job.cell.env_id, episodes=job.cell.episodes,
                          seed=job.cell.seed, **job.cell.env_kwargs())
    except ConfigurationError as exc:
        if job.mechanism != SB3 and exc.argument != "agent":  # "agent": does not fit the cell
            raise
        row.update(status="n/a", reason=" ".join(str(exc).split()))
    else:
        lo, hi = report.success_interval
        final = report.mean_final_metric
        row.update(status="ok", successes=report.successes, success_rate=report.success_rate,
                   success_low=lo, success_high=hi, score=report.score,
                   final_metric=final if math.isfinite(final) else None,
                   env_steps=report.env_steps, sim_steps=report.sim_steps,
                   search_env_steps=report.proposal_env_steps,
                   search_sim_steps=report.proposal_sim_steps)
    row.update(wall_time=round(time.perf_counter() - wall0, 3),
               cpu_time=round(time.process_time() - cpu0, 3))
    return row


# ------------------------------------------------------------------------ runners

#: a runner: ``runner(jobs, workers, address)`` yields ``(job, row)`` as each job finishes
Runner = Callable[[list[Job], int, "str | None"], Iterator[tuple[Job, dict[str, Any]]]]


def run_serial(jobs: list[Job], workers: int = 1, address: str | None = None
               ) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run the jobs in this process, one after another (``workers``, ``address`` unused)."""
    for job in jobs:
        yield job, run_job(job)


def _ignore_sigint() -> None:
    """A pool worker's initializer: Ctrl-C (sent to the whole process group) is the main
    process's to handle; it ends the workers itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def pool_results(fn: Callable[[Any], Any], items: Sequence[Any], workers: int
                 ) -> Generator[tuple[int, Any], None, None]:
    """``(index, fn(items[index]))`` as each finishes, in a spawn-started process pool of
    ``workers`` processes that ignore Ctrl-C (among results ready together, the lower index
    first).

    When the caller stops early (an error or an interruption), the items not started are
    cancelled and the running ones are ended at once; close the generator
    (``contextlib.closing``) to have that happen when the caller leaves.
    """
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_ignore_sigint)
    finished = False
    try:
        pending = {pool.submit(fn, item): i for i, item in enumerate(items)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: pending[f]):
                i = pending.pop(future)
                yield i, future.result()
        finished = True
    finally:
        running = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=finished, cancel_futures=True)
        if not finished:
            for process in running:
                process.terminate()


def run_local(jobs: list[Job], workers: int = 1, address: str | None = None
              ) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run the jobs in a spawn-started process pool of ``workers`` processes
    (:func:`pool_results`: when the caller stops early, the pool's work ends at once)."""
    with closing(pool_results(run_job, jobs, workers)) as results:
        for i, row in results:
            yield jobs[i], row


def init_ray(ray: Any, address: str | None, workers: int | None = None) -> None:
    """Start (``address=None``: a local one of ``workers`` CPUs, all if None) or join a Ray
    cluster whose workers can import this checkout (``alice_gym`` and ``agents``)."""
    root = str(Path(__file__).resolve().parents[2])
    init: dict[str, Any] = {"address": address, "ignore_reinit_error": True,
                            "include_dashboard": False, "log_to_driver": False}
    if address is None:  # a local Ray inherits this environment: make the checkout importable
        paths = os.environ.get("PYTHONPATH", "").split(os.pathsep)
        if root not in paths:
            os.environ["PYTHONPATH"] = os.pathsep.join([root, *filter(None, paths)])
        if workers is not None:
            init["num_cpus"] = workers
    else:  # a cluster: ship the path with the job
        init["runtime_env"] = {"env_vars": {"PYTHONPATH": root}}
    ray.init(**init)


def run_ray(jobs: list[Job], workers: int = 1, address: str | None = None
            ) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run the jobs on a Ray cluster at ``address`` (None: a local one of ``workers`` CPUs).

    Raises:
        ConfigurationError: Ray is not installed (argument ``backend``).
    """
    try:
        import ray
    except ImportError as exc:
        raise ConfigurationError("the ray backend needs Ray: pip install ray",
                                 argument="backend") from exc
    started = not ray.is_initialized()
    if started:
        init_ray(ray, address, workers)
    try:
        remote = ray.remote(num_cpus=1)(run_job)
        pending = {remote.remote(job): job for job in jobs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                yield pending.pop(ref), ray.get(ref)
    finally:
        if started:
            ray.shutdown()


#: backend name -> runner
RUNNERS: dict[str, Runner] = {"local": run_local, "serial": run_serial, "ray": run_ray}


# ------------------------------------------------------------------------- resume


#: the options a resumed run must share with the folder's run (the others may change)
_RESUME_KEYS = ("grid", "episodes")


def _check_run_file(out: Path, options: LeaderboardOptions, command: str | None = None) -> None:
    """Compare ``out/run.json`` with ``options`` on :data:`_RESUME_KEYS`, then record
    ``options`` there, with ``command`` appended to its ``passes`` (the command lines that
    ran in the folder, in order, each once).

    Raises:
        ConfigurationError: the folder holds a run of another grid or episode count
            (argument: the option that differs), or an unreadable ``run.json``.
    """
    path = out / "run.json"
    wanted = options.to_dict()
    passes: list[str] = []
    if path.exists():
        try:
            recorded = load_json_file(path, error=LibraryFileError, max_bytes=1 << 20,
                                      what="leaderboard run file")
        except LibraryFileError as exc:
            raise ConfigurationError(f"{exc}; give another folder", argument="out") from exc
        old = recorded.get("options") if isinstance(recorded, dict) else None
        if not isinstance(old, dict) or recorded.get("format") != RUN_FORMAT:
            raise ConfigurationError(f"{path} is not a leaderboard run file; give another "
                                     "folder", argument="out")
        for key in _RESUME_KEYS:
            value = wanted[key]
            if old.get(key) != value:
                raise ConfigurationError(
                    f"differs from the run in {str(out)!r}: it was started with {key}="
                    f"{_show(old.get(key))}, now {_show(value)}; resume with the same options "
                    "or give another --out", argument=key)
        passes = [p for p in recorded.get("passes", []) if isinstance(p, str)]
    if command is not None and command not in passes:
        passes.append(command)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps({"format": RUN_FORMAT, "version": FORMAT_VERSION,
                                        "options": wanted, "passes": passes}, indent=1,
                                       sort_keys=True) + "\n")


def _show(value: Any) -> str:
    """An option's value as the command line gives it."""
    if isinstance(value, list):
        return ",".join(map(str, value)) or "(all)"
    return "(default)" if value is None else str(value)


def _load_job_file(path: Path, job: Job) -> dict[str, Any] | None:
    """The row stored for ``job`` at ``path``, or None (missing, unreadable, another job)."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("job") != job.key():
        return None
    row = data.get("row")
    return row if isinstance(row, dict) and set(row) == set(COLUMNS) else None


def _write_job_file(path: Path, job: Job, row: dict[str, Any]) -> None:
    """Write one finished job atomically (its key and its row)."""
    text = json.dumps({"format": JOB_FORMAT, "version": FORMAT_VERSION, "job": job.key(),
                       "row": row}, indent=1, sort_keys=True, allow_nan=False)
    atomic_write_text(path, text + "\n")


# ---------------------------------------------------------------------------- run


def run_leaderboard(options: LeaderboardOptions, out: str | PathLike[str] | OutputFolder, *,
                    backend: str = "local", workers: int = 1, address: str | None = None,
                    progress: bool = True, runner: Runner | None = None,
                    command: str | None = None) -> list[dict[str, Any]]:
    """Run (or resume) the leaderboard of ``options`` into the folder ``out``.

    Args:
        options: the grid, mechanisms, episodes and filters.
        out: the output folder: a path (created; a folder of an earlier run is
            resumed) or an :class:`~alice_gym.core.outputs.OutputFolder` (its
            overwrite and resume rules apply; entered here unless it is held).
        backend: one of :data:`BACKENDS`.
        workers: processes of the ``local`` pool (CPUs of a local Ray), at least 1.
        address: the Ray cluster (``ray`` only; None starts a local one).
        progress: show a tqdm progress bar (jobs done / total, ETA, the last job).
        runner: run the jobs with this instead of the backend's runner (tests).
        command: the command line of this pass, recorded in ``run.json``'s ``passes``.

    Returns:
        The rows of :data:`COLUMNS`, one per job, in grid order.

    Raises:
        ConfigurationError: a bad option, named, before any job runs; the
            folder holds a run of other options, another process is writing
            to it, or it holds one of the mechanisms' model files.
    """
    if backend not in BACKENDS:
        raise ConfigurationError(f"unknown backend {backend!r}; valid: {choices_text(BACKENDS)}",
                                 argument="backend")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigurationError(f"must be an integer >= 1, got {workers!r}", argument="workers")
    if address is not None and backend != "ray":
        raise ConfigurationError("needs the ray backend", argument="address")
    with _held(out, options) as folder:
        jobs, rows = _open_folder(options, folder, command)
        cells = folder / "cells"
        todo = [job for job in jobs if rows[job] is None]
        bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="job",
                   desc="leaderboard", disable=not progress)
        try:
            if todo:
                for job, row in (runner or RUNNERS[backend])(todo, workers, address):
                    _write_job_file(cells / job.file_name(), job, row)
                    rows[job] = row
                    bar.set_postfix_str(job.label(), refresh=False)
                    bar.update(1)
        finally:
            bar.close()
        return _finish(jobs, folder, options)


def rebuild_tables(options: LeaderboardOptions, out: str | PathLike[str] | OutputFolder
                   ) -> list[dict[str, Any]]:
    """Run nothing: rebuild the result files of ``options`` in ``out`` from the jobs written
    so far (a partial board: a job not yet run is missing from the rows, and its table
    entries show :data:`NOT_RUN`).  Same checks and returns as :func:`run_leaderboard`."""
    with _held(out, options) as folder:
        jobs, rows = _open_folder(options, folder, None)
        return _finish([job for job in jobs if rows[job] is not None], folder, options)


def model_inputs(mechanisms: Sequence[str]) -> list[str]:
    """The files the mechanism specs name (``sb3:PATH.zip``, any spec with a slash or
    ``.zip``): inputs no output may replace (a shipped name such as ``sb3:robots-commands``
    is not a path)."""
    paths = [spec.partition(":")[2] for spec in mechanisms]
    return [p for p in paths if "/" in p or p.endswith(".zip")]


@contextmanager
def _held(out: str | PathLike[str] | OutputFolder, options: LeaderboardOptions
          ) -> Iterator[Path]:
    """The run folder, locked for the block (a path: resumed, ``run.json`` its marker).

    Every option is checked first (:func:`plan_jobs`, :func:`check_builds`), so that
    bad input creates no folder.
    """
    plan_jobs(options)
    check_builds(options.mechanisms)
    if isinstance(out, OutputFolder):
        folder = out
    else:
        folder = OutputFolder(out, resume=True, inputs=model_inputs(options.mechanisms),
                              argument="out", marker="run.json")
    if folder.held:
        yield folder.path
        return
    with folder:
        yield folder.path


def _open_folder(options: LeaderboardOptions, folder: Path, command: str | None
                 ) -> tuple[list[Job], dict[Job, dict[str, Any] | None]]:
    """Check the folder's run against the options; ``(jobs, the rows written so far)``."""
    jobs = plan_jobs(options)
    _check_run_file(folder, options, command)
    cells = folder / "cells"
    cells.mkdir(exist_ok=True)
    return jobs, {job: _load_job_file(cells / job.file_name(), job) for job in jobs}


def _finish(jobs: list[Job], folder: Path, options: LeaderboardOptions) -> list[dict[str, Any]]:
    """The rows of ``jobs``, read back from their files, and the result files built from them."""
    cells = folder / "cells"
    final = [_load_job_file(cells / job.file_name(), job) for job in jobs]  # from the files
    missing = [job.label() for job, row in zip(jobs, final) if row is None]
    if missing:
        raise OSError(f"the job files of {', '.join(missing[:3])} vanished from {cells} "
                      "during the run")
    rows_out = [row for row in final if row is not None]
    build_outputs(rows_out, folder, options)
    return rows_out


# ------------------------------------------------------------------------ outputs


def build_outputs(rows: list[dict[str, Any]], out: Path, options: LeaderboardOptions) -> None:
    """Write ``results.csv``, ``results.json``, ``leaderboard.md`` and ``leaderboard.png``."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row[k] is None else row[k]) for k in COLUMNS})
    atomic_write_text(out / "results.csv", buffer.getvalue())
    data = {"format": RESULTS_FORMAT, "version": FORMAT_VERSION, "options": options.to_dict(),
            "columns": list(COLUMNS), "rows": rows}
    atomic_write_text(out / "results.json",
                      json.dumps(data, indent=1, sort_keys=True, allow_nan=False) + "\n")
    atomic_write_text(out / "leaderboard.md",
                      markdown_tables(rows, options.grid, options.mechanisms))
    save_figure(heat_map(rows), out / "leaderboard.png")


@dataclass
class _Aggregate:
    """Rows pooled into one table entry."""

    scores: list[float] = field(default_factory=list)
    successes: int = 0
    episodes: int = 0
    rows: int = 0

    def add(self, row: dict[str, Any]) -> None:
        """Pool one row (an ``n/a`` row adds nothing but its count)."""
        self.rows += 1
        if row["status"] == "ok":
            self.scores.append(float(row["score"]))
            self.successes += int(row["successes"])
            self.episodes += int(row["episodes"])

    @property
    def score(self) -> float:
        """The mean score of the pooled rows (NaN if none is ``ok``)."""
        return float(np.mean(self.scores)) if self.scores else math.nan

    def text(self) -> str:
        """``0.97 [0.72, 1.00]``: the mean score and the pooled success interval, ``n/a``
        (no result: the mechanism does not apply), or ``-`` (not run)."""
        if not self.rows:
            return NOT_RUN
        if not self.scores:
            return "n/a"
        lo, hi = wilson_interval(self.successes, self.episodes)
        return f"{self.score:.2f} [{lo:.2f}, {hi:.2f}]"


def _ordered(values: Iterable[Any]) -> list[Any]:
    """The distinct values in their first order."""
    return list(dict.fromkeys(values))


def _pool(rows: list[dict[str, Any]], **match: Any) -> _Aggregate:
    """The rows whose columns equal ``match`` (a list: one of its values), pooled."""
    agg = _Aggregate()
    for row in rows:
        if all(row[k] in v if isinstance(v, (list, tuple, set)) else row[k] == v
               for k, v in match.items()):
            agg.add(row)
    return agg


def _open_columns(rows: list[dict[str, Any]], mechanisms: list[str], families: list[str]
                  ) -> set[str]:
    """Families where no mechanism but ``analytic`` succeeds, with another mechanism shown."""
    others = [m for m in mechanisms if m != "analytic"]
    return {f for f in families if others
            and any(_pool(rows, family=f, mechanism=m).scores for m in others)
            and not any(_pool(rows, family=f, mechanism=m).successes for m in others)}


def _family_table(rows: list[dict[str, Any]], variants: list[str], mechanisms: list[str]
                  ) -> tuple[list[str], bool]:
    """The ``mechanisms`` x families table of ``rows`` (one body and level) over ``variants``."""
    rows = [r for r in rows if r["variant"] in variants]
    families = _ordered(r["family"] for r in rows)
    open_ = _open_columns(rows, mechanisms, families)
    header = [f + (f" {OPEN_MARK}" if f in open_ else "") for f in families]
    lines = ["| mechanism | " + " | ".join(header) + " | mean |",
             "|---|" + "---|" * (len(families) + 1)]
    best = {f: max((m for m in mechanisms if m != "analytic"),
                   key=lambda m: np.nan_to_num(_pool(rows, family=f, mechanism=m).score, nan=-1))
            for f in open_}
    for m in mechanisms:
        entries = []
        for f in families:
            agg = _pool(rows, family=f, mechanism=m)
            entries.append(agg.text() + (f" {OPEN_MARK}" if best.get(f) == m else ""))
        scores = [s for s in (_pool(rows, family=f, mechanism=m).score for f in families)
                  if math.isfinite(s)]
        total = _pool(rows, mechanism=m)
        mean = (NOT_RUN if not total.rows else "n/a" if not scores
                else f"{np.mean(scores):.2f} " + total.text().split(" ", 1)[1])
        lines.append(f"| {m} | " + " | ".join(entries) + f" | {mean} |")
    return lines, bool(open_)


def _variant_table(rows: list[dict[str, Any]], mechanisms: list[str]) -> list[str]:
    """The ``mechanisms`` x variants table of ``rows`` (one body and level), mean over
    families."""
    variants = _ordered(r["variant"] for r in rows)
    lines = ["| mechanism | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    for m in mechanisms:
        entries = []
        for v in variants:
            per_family = [_pool(rows, mechanism=m, variant=v, family=f).score
                          for f in _ordered(r["family"] for r in rows if r["variant"] == v)]
            per_family = [s for s in per_family if math.isfinite(s)]
            agg = _pool(rows, mechanism=m, variant=v)
            entries.append(NOT_RUN if not agg.rows else "n/a" if not per_family else
                           f"{np.mean(per_family):.2f} " + agg.text().split(" ", 1)[1])
        lines.append(f"| {m} | " + " | ".join(entries) + " |")
    return lines


def _panels(rows: list[dict[str, Any]]) -> list[tuple[str, str, list[dict[str, Any]]]]:
    """``(body, control, rows)`` per body and control level, in grid order."""
    keys = _ordered((r["body"], r["control"]) for r in rows)
    return [(b, c, [r for r in rows if r["body"] == b and r["control"] == c]) for b, c in keys]


def markdown_tables(rows: list[dict[str, Any]], grid: str = "suite-v1",
                    mechanisms: Sequence[str] = ()) -> str:
    """``leaderboard.md``: per body and control level, the family and variant tables; one row
    per mechanism of ``mechanisms`` (default: those of ``rows``), ``-`` where one was not run."""
    out = [f"# Leaderboard: {grid}", "",
           "Each entry: the mean score over the table's cells, with the Wilson 95% interval "
           "of the success rate pooled over their episodes (`n/a`: the mechanism does not apply; "
           f"`{NOT_RUN}`: not run); the mean is over the families with a result.", ""]
    any_open = False
    for body, control, panel in _panels(rows):
        names = _ordered([*mechanisms, *(r["mechanism"] for r in panel)])
        variants = _ordered(r["variant"] for r in panel)
        tests = [v for v in variants if v != "Demo"]
        out += [f"## {body}, control {control}", ""]
        for title, chosen in (("Demo", ["Demo"]), ("test variants (" + ", ".join(tests) + ")",
                                                      tests)):
            if not any(r["variant"] in chosen for r in panel):
                continue
            lines, is_open = _family_table(panel, chosen, names)
            any_open |= is_open
            out += [f"### Families, {title}", "", *lines, ""]
        out += ["### Variants (mean over families)", "", *_variant_table(panel, names), ""]
    if any_open:
        out += [OPEN_NOTE, ""]
    out += ["## Cost", "", "Per mechanism, body and control level: the episodes run, their wall "
            "and CPU time summed over the jobs (each job in one process), and the wall time per "
            "episode.", "", *_cost_table(rows), ""]
    return "\n".join(out)


def _cost_table(rows: list[dict[str, Any]]) -> list[str]:
    """Episodes, summed wall and CPU time, and wall seconds per episode, per mechanism x panel."""
    lines = ["| mechanism | body | control | episodes | wall [s] | CPU [s] | s / episode |",
             "|---|---|---|---|---|---|---|"]
    for m in _ordered(r["mechanism"] for r in rows):
        for body, control, panel in _panels(rows):
            mine = [r for r in panel if r["mechanism"] == m and r["status"] == "ok"]
            if not mine:
                continue
            episodes = sum(int(r["episodes"]) for r in mine)
            wall = sum(float(r["wall_time"]) for r in mine)
            cpu = sum(float(r["cpu_time"]) for r in mine)
            lines.append(f"| {m} | {body} | {control} | {episodes} | {wall:.0f} | {cpu:.0f} | "
                         f"{wall / episodes:.2f} |")
    return lines


def heat_map(rows: list[dict[str, Any]]) -> Figure:
    """The mean score per mechanism x family, one panel per body and control level."""
    panels = _panels(rows)
    fig = Figure(figsize=(max(4.0, 4.5 * len(panels)), 3.5), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    image = None
    for ax, (body, control, panel) in zip(axes, panels):
        mechanisms = _ordered(r["mechanism"] for r in panel)
        families = _ordered(r["family"] for r in panel)
        grid = np.array([[_pool(panel, mechanism=m, family=f).score for f in families]
                         for m in mechanisms])
        image = ax.imshow(np.ma.masked_invalid(grid), vmin=0.0, vmax=1.0, cmap="viridis",
                          aspect="auto")
        ax.set_facecolor("0.85")
        ax.set_xticks(range(len(families)), families, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(mechanisms)), mechanisms, fontsize=7)
        ax.set_title(f"{body}, {control}", fontsize=9)
        for (i, j), value in np.ndenumerate(grid):
            ax.text(j, i, "n/a" if not math.isfinite(value) else f"{value:.2f}", ha="center",
                    va="center", fontsize=6, color="white" if value < 0.6 else "black")
    if image is not None:
        fig.colorbar(image, ax=list(axes), label="mean score", shrink=0.8)
    return fig
