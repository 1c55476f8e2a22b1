"""Benchmark generating mechanisms inside the ALICE loop, with and without the history mechanism.

    python -m agents.benchmark --platforms robots,manipulator --control commands,low \\
        --generators analytic,random,random_search,sb3:runs/NAME/model.zip \\
        --metrics "relative_displacement;relative_position" --seeds 5 --exposures 10 --out DIR

Each task is one :func:`alice_gym.alice.loop.run` of one generating mechanism on
one platform at one control level (``low``: the platform's default low-level
actions; ``commands``: its command layer; or a named mode such as ``joint``)
with one metric spec, history on or off, and one seed.  Tasks run
in parallel over the local cores (a spawn-started process pool) or on a Ray
cluster (``--backend ray --address ...``; Ray is optional and imported only
then).  Every task carries its own seed and the rows are sorted the same way
whatever ran them, so the results are identical across backends except for the
wall times.

Output in ``--out``:

* ``results.csv`` -- one row per task and exposure (the loop's record columns
  plus the task's platform, generator, metrics, history and seed);
* ``results.md`` -- a table in the style of the RL Baselines3 Zoo benchmark:
  per platform, control level, metrics, generator and history, mean +- std
  over seeds of the success rate (fraction of exposures imitating every
  sub-goal), its Wilson 95% interval over all the configuration's exposures and
  the mean score (``alice_gym.core.score.episode_score`` of each exposure: the
  evaluation protocol's definitions, :mod:`alice_gym.suite.evaluation`), the mean
  metric per sub-goal at the last exposure, environment steps,
  ``sim_steps`` (low-level control steps), wall time and library size; and a
  learning table: the first exposure at which the success rate over seeds
  reaches 50% and 90% (or "not reached"), the area under the success curve
  (the mean of the per-exposure success rate, in [0, 1]) and the mean metric
  at the first and the last exposure;
* ``library_growth.png`` -- library size against exposure, one panel per
  platform and level side by side, mean over seeds;
* ``learning_curves.png`` -- success rate (top row) and mean metric (bottom
  row) against exposure, one column per platform and level, one line per
  mechanism and history setting: the mean over seeds with a min-max band.

With ``--markdown PATH`` the command also writes a ``BENCHMARK.md``-style file
(``agents/ALICE_BENCHMARK.md`` is one): a short header saying what was run (the
command line, the date and the grid), then the tables of ``results.md``.

A metric spec that a platform cannot match (angular metrics on the robots) is
skipped for that platform and listed in ``results.md``.

``sb3:PATH`` loads a stable-baselines3 zip, which unpickles code: name only
model files you trust.  A bare ``sb3`` takes the model shipped in
``agents/trained/<platform>-<level>/`` for each platform and level (skipped,
with a note, where none is shipped).

Bad input prints one line ``error: ...`` and exits with status 2 before any task
runs: a bad ``--out``, an empty or repeated list item (``--generators ',,'``), a
count below 1 (``--seeds``, ``--exposures``, ``--max-steps-per-subgoal``,
``--workers``), options that do not go together (``--quick`` with the options
it sets, ``--address`` without ``--backend ray``, ``--workers`` with
``--backend serial``), a grid with no task, or an ``sb3:`` model that cannot be
loaded or does not fit a platform it is paired with.

Progress is kept as it is made: ``benchmark.json`` (the options) at the start and
``tasks/KEY.json`` as each task finishes, so that ``--resume`` runs only the tasks
not done and gives the results of an uninterrupted run (wall times aside); a
non-empty ``--out`` needs ``--resume`` or ``--overwrite``, and Ctrl-C or SIGTERM
prints one line with the command that resumes (``docs/runs.md``).
"""

from __future__ import annotations

import argparse
import csv
import datetime
import hashlib
import io
import json
import os
import shlex
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from contextlib import closing
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

import alice_gym  # noqa: F401  (registers the environment ids)
from agents import CliParser, cli_main
from agents.sb3_generator import shipped_models
from alice_gym.alice import generators, loop
from alice_gym.bodies.registration import PLATFORM_ENV_IDS, env_class
from alice_gym.bodies.variants import check_variant
from alice_gym.core import scenarios
from alice_gym.core.errors import AliceGymError, ConfigurationError, choices_text
from alice_gym.core.io import atomic_write_text, check_out
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.numeric import MAX_EXPOSURES, MAX_SEQUENCE_LENGTH, int_option
from alice_gym.core.outputs import OutputFolder, check_output_not_input, interruptible
from alice_gym.core.score import episode_score
from alice_gym.core.validate import check_int
from alice_gym.core.viz import save_figure
from alice_gym.suite.evaluation import wilson_interval
from alice_gym.suite.leaderboard import init_ray, pool_results

#: platform name -> environment id
PLATFORMS = PLATFORM_ENV_IDS
BACKENDS = ("local", "ray", "serial")
#: columns of results.csv: the task, then the loop's record (without wall time first)
TASK_COLUMNS = ("platform", "scenario", "variant", "control", "metrics", "generator", "history",
                "seed")
RECORD_COLUMNS = ("exposure", "library_size", "created", "modified", "history_updates", "hits",
                  "mean_metric", "final_metric", "actions", "generator_calls", "success",
                  "env_steps", "sim_steps", "score", "wall_time")
QUICK = {"platforms": ",".join(PLATFORMS), "generators": "analytic,random", "seeds": 2,
         "exposures": 2}


__all__ = ["Task", "Grid", "build_tasks", "run_benchmark", "run_task", "summarise", "main",
           "deterministic_view", "BenchmarkConfigurationError"]


class BenchmarkConfigurationError(ConfigurationError):
    """A bad benchmark configuration (exit status 2 on the command line)."""


@dataclass(frozen=True)
class Task:
    """One ALICE run: everything needed to reproduce it in any process."""

    platform: str
    metrics: str
    generator: str
    history: bool
    seed: int
    exposures: int
    scenario: str = "report-run1"
    granularity: str | None = None
    max_steps_per_subgoal: int | None = None
    random_starts: bool = False
    control: str = "low"
    variant: str | None = None

    def sort_key(self) -> tuple[Any, ...]:
        """The deterministic order of tasks and of their rows."""
        return (self.platform, self.scenario, self.variant or "", self.control, self.metrics,
                self.generator, not self.history, self.seed)


# --------------------------------------------------------------------------- one task
def make_generator(spec: str) -> Any:
    """``analytic`` / ``random`` / ``random_search`` / ``sb3:PATH`` -> a generating mechanism.

    Raises:
        BenchmarkConfigurationError: naming ``--generators``, for an unknown name, a
            missing path or a model zip that cannot be loaded (corrupt, not a zip).
    """
    name, sep, arg = spec.partition(":")
    if name == "sb3":
        if not sep or not arg.strip():
            raise BenchmarkConfigurationError("sb3 needs a model: sb3:PATH or sb3:NAME of a "
                                              "shipped model", argument="--generators")
        try:
            return generators.get("sb3", path=arg)
        except AliceGymError as exc:
            raise BenchmarkConfigurationError(f"{spec!r}: {exc}", argument="--generators") from exc
    if sep:
        raise BenchmarkConfigurationError(f"only sb3 takes an argument, got {spec!r}",
                                          argument="--generators")
    try:
        return generators.get(name)
    except AliceGymError as exc:
        reason = exc.reason if isinstance(exc, ConfigurationError) else str(exc)
        raise BenchmarkConfigurationError(reason, argument="--generators") from exc


def _controls(platform: str) -> tuple[str, ...]:
    """The ``--control`` levels of ``platform``: ``low`` (its default low-level mode), then
    its environment's control levels."""
    return ("low", *env_class(platform).controls)


def _env_control(platform: str, control: str) -> str:
    """The environment's ``control`` argument for a ``--control`` level."""
    return str(env_class(platform).controls[0]) if control == "low" else control


def _shipped(platform: str, control: str) -> str | None:
    """``sb3:NAME`` of the model shipped for a platform and level, or None."""
    name = f"{platform}-{'commands' if control == 'commands' else 'low'}"
    return f"sb3:{name}" if name in shipped_models() else None


def check_generators(tasks: list[Task]) -> None:
    """Build every task's generating mechanism once, in this process, before any task runs;
    a learned one is also checked against each platform it is paired with (its spaces)."""
    platforms: dict[str, set[tuple[str, str]]] = {}
    for t in tasks:
        platforms.setdefault(t.generator, set()).add((t.platform, t.control))
    for spec, names in sorted(platforms.items()):
        mechanism = make_generator(spec)
        check = getattr(mechanism, "check", None)
        if check is None:
            continue
        for platform, control in sorted(names):
            env = gym.make(PLATFORMS[platform], control=_env_control(platform, control))
            try:
                check(env)
            except AliceGymError as exc:
                raise BenchmarkConfigurationError(f"{spec!r} on {platform}: {exc}",
                                                  argument="--generators") from exc
            finally:
                env.close()


def run_task(task: Task) -> list[dict[str, Any]]:
    """Run one task in this process; its rows (task columns + record columns)."""
    if task.generator.startswith("sb3"):  # one torch thread per task: the tasks share the cores
        import torch

        torch.set_num_threads(1)
    kwargs: dict[str, Any] = {"scenario": task.scenario, "metrics": task.metrics,
                              "control": _env_control(task.platform, task.control)}
    if task.granularity is not None:
        kwargs["granularity"] = task.granularity
    if task.variant is not None:
        kwargs["variant"] = task.variant
    env = gym.make(PLATFORMS[task.platform], **kwargs)
    generator = make_generator(task.generator)
    record = loop.run(env, generator, exposures=task.exposures, history=task.history,
                      seed=task.seed, max_steps_per_subgoal=task.max_steps_per_subgoal,
                      random_starts=task.random_starts, progress=False)
    env.close()
    head = {"platform": task.platform, "scenario": task.scenario, "variant": task.variant or "",
            "control": task.control, "metrics": task.metrics,
            "generator": task.generator, "history": bool(task.history), "seed": task.seed}
    return [{**head, **{c: _plain(row[c]) for c in RECORD_COLUMNS if c != "score"},
             "score": episode_score(row["subgoals_achieved"], len(row["subgoal_success"]))}
            for row in record.rows]


def _plain(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


# --------------------------------------------------------------------------- backends
OnResult = Callable[[Task, list[dict[str, Any]]], None] | None


def run_local(tasks: list[Task], workers: int, on_result: OnResult = None
              ) -> list[list[dict[str, Any]]]:
    """A spawn-started process pool over the local cores; ``on_result(task, rows)`` as each
    task finishes.  When stopped early (an error or an interruption), the tasks not started
    are cancelled and the running ones ended at once
    (:func:`alice_gym.suite.leaderboard.pool_results`)."""
    results: dict[int, list[dict[str, Any]]] = {}
    with closing(pool_results(run_task, tasks, workers)) as finished:
        for i, rows in finished:
            results[i] = rows
            if on_result is not None:
                on_result(tasks[i], rows)
    return [results[i] for i in range(len(tasks))]


def run_serial(tasks: list[Task], on_result: OnResult = None) -> list[list[dict[str, Any]]]:
    """In this process, one after another (debugging); ``on_result`` after each."""
    out = []
    for task in tasks:
        out.append(run_task(task))
        if on_result is not None:
            on_result(task, out[-1])
    return out


def run_ray(tasks: list[Task], address: str | None,
            num_cpus: int | None = None) -> list[list[dict[str, Any]]]:
    """On a Ray cluster at ``address`` (``None``: start a local one)."""
    try:
        import ray
    except ImportError as exc:
        raise BenchmarkConfigurationError(
            "the ray backend needs Ray: pip install 'alice-gym[ray]' (or pip install ray)",
            argument="--backend") from exc
    started = not ray.is_initialized()
    if started:
        init_ray(ray, address, num_cpus)
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        return list(ray.get([remote.remote(t) for t in tasks]))
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class Grid:
    """The benchmark's grid: every combination of its lists is one :class:`Task` per seed.

    ``metrics=None`` takes one spec per platform and scenario: its environment's
    ``default_metrics`` for the report's runs, the scenario's ``intended_metrics`` for a task family.
    ``variants`` holds ``None`` for the environments' default (the scenario's start,
    or random starts with ``random_starts``).
    """

    platforms: tuple[str, ...]
    generators: tuple[str, ...]
    metrics: tuple[str, ...] | None = None
    seeds: int = 1
    exposures: int = 1
    granularity: str | None = None
    max_steps_per_subgoal: int | None = None
    random_starts: bool = False
    controls: tuple[str, ...] = ("low",)
    scenarios: tuple[str, ...] = ("report-run1",)
    variants: tuple[str | None, ...] = (None,)

    def tasks(self) -> tuple[list[Task], list[str]]:
        """The grid's tasks, sorted; also the notes on what was skipped and why."""
        self._check_scenarios_and_variants()
        tasks: list[Task] = []
        notes: list[str] = []
        for platform in self.platforms:
            if platform not in PLATFORMS:
                raise BenchmarkConfigurationError(
                    f"unknown platform {platform!r}; valid: {choices_text(PLATFORMS)}",
                    argument="--platforms")
            for scenario in self.scenarios:
                for spec in self._specs(platform, scenario, notes):
                    tasks += self._cell(platform, scenario, spec, notes)
        return sorted(tasks, key=Task.sort_key), notes

    def _check_scenarios_and_variants(self) -> None:
        """Every scenario names a bundled run or a family, every variant is one the
        environments know: checked here, before any task runs."""
        for scenario in self.scenarios:
            if not scenarios.is_spec(scenario):
                raise BenchmarkConfigurationError(
                    f"unknown scenario {scenario!r}; valid: {choices_text(list(scenarios.families()))} "
                    "(alice-gym scenarios lists the families and their parameters)",
                    argument="--scenarios")
        for variant in self.variants:
            try:
                check_variant(variant)
            except AliceGymError as exc:
                reason = exc.reason if isinstance(exc, ConfigurationError) else str(exc)
                raise BenchmarkConfigurationError(reason, argument="--variants") from exc

    def _specs(self, platform: str, scenario: str, notes: list[str]) -> list[str]:
        """The metric specs to run on ``platform`` for ``scenario`` (unmatchable ones noted)."""
        specs = list(self.metrics) if self.metrics is not None else [
            _default_metrics(platform, scenario)]
        kept = []
        for spec in specs:
            try:
                parsed = parse_metrics(spec, ("red", "green", "blue"))
            except AliceGymError as exc:
                raise BenchmarkConfigurationError(f"bad metric spec {spec!r}: {exc}",
                                                  argument="--metrics") from exc
            if parsed.uses_angle and \
                    "orientation" not in env_class(platform).embodiment_class.aspects:
                notes.append(f"{platform}, {scenario}: skipped {spec!r} (the {platform} cannot "
                             "match orientation)")
                continue
            kept.append(spec)
        return kept

    def _cell(self, platform: str, scenario: str, spec: str, notes: list[str]) -> list[Task]:
        """Every control level, generator, history setting, variant and seed of one cell."""
        out = []
        for control in self.controls:
            if control not in _controls(platform):
                raise BenchmarkConfigurationError(
                    f"{platform} has no control level {control!r}; valid: "
                    f"{choices_text(_controls(platform))}", argument="--control")
            for gen in self.generators:
                if gen == "sb3":  # the model shipped for this platform and level
                    shipped = _shipped(platform, control)
                    if shipped is None:
                        note = (f"{platform}, {control}: skipped sb3 (no model shipped in "
                                "agents/trained; name one with sb3:PATH)")
                        if note not in notes:
                            notes.append(note)
                        continue
                    gen = shipped
                for variant in self.variants:
                    for history in (True, False):
                        out += [Task(platform, spec, gen, history, seed, self.exposures,
                                     scenario=scenario, granularity=self.granularity,
                                     max_steps_per_subgoal=self.max_steps_per_subgoal,
                                     random_starts=self.random_starts, control=control,
                                     variant=variant)
                                for seed in range(self.seeds)]
        return out


def _default_metrics(platform: str, scenario: str) -> str:
    """The report's spec per platform for its runs; a family's intended spec otherwise."""
    if scenario in ("report-run1", "report-run2"):
        return str(env_class(platform).default_metrics)
    try:
        sc = scenarios.load(scenario)
    except AliceGymError as exc:
        raise BenchmarkConfigurationError(str(exc), argument="--scenarios") from exc
    return str(getattr(sc, "intended_metrics", "") or env_class(platform).default_metrics)


def build_tasks(platforms: Iterable[str], generators: Iterable[str],
                metrics: list[str] | None = None, seeds: int = 1, exposures: int = 1,
                **options: Any) -> tuple[list[Task], list[str]]:
    """The tasks of a :class:`Grid` (``options``: its other fields), sorted, and the notes."""
    for key in ("controls", "scenarios", "variants"):
        if key in options:
            options[key] = tuple(options[key])
    return Grid(tuple(platforms), tuple(generators), None if metrics is None else tuple(metrics),
                seeds, exposures, **options).tasks()


def run_benchmark(tasks: list[Task], backend: str = "local", workers: int | None = None,
                  address: str | None = None, ray_num_cpus: int | None = None,
                  on_result: OnResult = None) -> list[dict[str, Any]]:
    """Run every task on ``backend``; the rows, sorted deterministically.  ``on_result(task,
    rows)`` is called as each task finishes (on Ray: when all have)."""
    if backend not in BACKENDS:
        raise BenchmarkConfigurationError(f"unknown backend {backend!r}; valid: "
                                          f"{choices_text(BACKENDS)}", argument="--backend")
    check_generators(tasks)  # fail early, in this process, on a bad generator
    if backend == "serial" or not tasks:
        results = run_serial(tasks, on_result)
    elif backend == "local":
        results = run_local(tasks, workers or os.cpu_count() or 1, on_result)
    else:
        results = run_ray(tasks, address, num_cpus=ray_num_cpus or workers)
        for task, rows in zip(tasks, results):
            if on_result is not None:
                on_result(task, rows)
    order = {id(t): i for i, t in enumerate(tasks)}
    pairs = sorted(zip(tasks, results), key=lambda p: (p[0].sort_key(), order[id(p[0])]))
    return [row for _, rows in pairs for row in sorted(rows, key=lambda r: r["exposure"])]


def deterministic_view(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without wall time: what must be equal across backends."""
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


# --------------------------------------------------------------------------- outputs
GROUP_COLUMNS = ("platform", "scenario", "variant", "control", "metrics", "generator", "history")
#: the value of a column that rows of an older results.csv lack
GROUP_DEFAULTS = {"control": "low", "scenario": "report-run1", "variant": ""}


def _groups(rows: list[dict[str, Any]]) -> dict[tuple[Any, ...], dict[int, list[dict[str, Any]]]]:
    """Rows by configuration (:data:`GROUP_COLUMNS`), then by seed, each sorted by exposure."""
    groups: dict[tuple[Any, ...], dict[int, list[dict[str, Any]]]] = {}
    for r in rows:
        key = tuple(r.get(c, GROUP_DEFAULTS.get(c)) for c in GROUP_COLUMNS)
        groups.setdefault(key, {}).setdefault(r["seed"], []).append(r)
    for seeds in groups.values():
        for seed_rows in seeds.values():
            seed_rows.sort(key=lambda r: r["exposure"])
    return groups


def learning_curve(seeds: dict[int, list[dict[str, Any]]], column: str) -> NDArray[np.float64]:
    """``(seeds, exposures)`` values of ``column`` (exposures the seeds share)."""
    n = min(len(v) for v in seeds.values())
    return np.array([[float(r[column]) for r in v[:n]] for v in seeds.values()])


def first_reaching(curve: NDArray[np.float64], level: float) -> int | None:
    """The first exposure (1-based) at which ``curve`` reaches ``level``, or None."""
    hit = np.flatnonzero(curve >= level - 1e-12)
    return int(hit[0]) + 1 if hit.size else None


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per configuration: per-seed figures (mean and std over seeds) and the learning figures.

    The success curve is the fraction of seeds whose exposure succeeded, per
    exposure; ``success_auc`` is its mean (the normalised area under it);
    ``first_50`` and ``first_90`` the first exposure (1-based) at which it
    reaches 50% and 90% (None: not reached).
    """
    out = []
    for key, seeds in _groups(rows).items():
        per_seed: dict[str, list[float]] = {"success_rate": [], "last_metric": [],
                                            "env_steps": [], "sim_steps": [], "wall_time": [],
                                            "library_size": []}
        for seed_rows in seeds.values():
            per_seed["success_rate"].append(float(np.mean([bool(r["success"]) for r in seed_rows])))
            per_seed["last_metric"].append(float(seed_rows[-1]["mean_metric"]))
            per_seed["env_steps"].append(float(sum(r["env_steps"] for r in seed_rows)))
            per_seed["sim_steps"].append(float(sum(r.get("sim_steps", r["env_steps"])
                                                   for r in seed_rows)))
            per_seed["wall_time"].append(float(sum(r["wall_time"] for r in seed_rows)))
            per_seed["library_size"].append(float(seed_rows[-1]["library_size"]))
        entry: dict[str, Any] = dict(zip(GROUP_COLUMNS, key))
        entry["seeds"] = len(seeds)
        outcomes = [bool(r["success"]) for v in seeds.values() for r in v]
        entry["success_ci"] = wilson_interval(sum(outcomes), len(outcomes))
        scores = [float(r["score"]) for v in seeds.values() for r in v if "score" in r]
        entry["score_mean"] = float(np.mean(scores)) if scores else float("nan")
        for name, values in per_seed.items():
            entry[f"{name}_mean"] = float(np.mean(values))
            entry[f"{name}_std"] = float(np.std(values))
        success = learning_curve(seeds, "success").mean(axis=0)
        metric = learning_curve(seeds, "mean_metric").mean(axis=0)
        entry.update(first_50=first_reaching(success, 0.5), first_90=first_reaching(success, 0.9),
                     success_auc=float(np.mean(success)), exposures=int(len(success)),
                     metric_first=float(metric[0]), metric_last=float(metric[-1]))
        out.append(entry)
    return out


def markdown_table(summary: list[dict[str, Any]], notes: list[str], header: str) -> str:
    """The RL-Zoo-style Markdown tables of :func:`summarise`: results, then learning."""
    lines = [f"# ALICE generating mechanisms benchmark\n\n{header}\n",
             "| platform | scenario | variant | control | metrics | generator | history "
             "| success rate | 95% interval | score | last exposure's mean metric (m) | env steps | sim steps | wall time (s) "
             "| library size | seeds |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in summary:
        lines.append(
            f"| {_cells(e)} | {e['metrics']} | {e['generator']} | "
            f"{'yes' if e['history'] else 'no'} | "
            f"{e['success_rate_mean']:.2f} +/- {e['success_rate_std']:.2f} | "
            f"[{e['success_ci'][0]:.2f}, {e['success_ci'][1]:.2f}] | {e['score_mean']:.3f} | "
            f"{e['last_metric_mean']:.4f} +/- {e['last_metric_std']:.4f} | "
            f"{e['env_steps_mean']:.0f} +/- {e['env_steps_std']:.0f} | "
            f"{e['sim_steps_mean']:.0f} +/- {e['sim_steps_std']:.0f} | "
            f"{e['wall_time_mean']:.1f} +/- {e['wall_time_std']:.1f} | "
            f"{e['library_size_mean']:.1f} +/- {e['library_size_std']:.1f} | {e['seeds']} |")
    lines += ["", "## Learning over exposures", "",
              "Success curve = fraction of seeds succeeding at each exposure; exposures count "
              "from 1.", "",
              "| platform | scenario | variant | control | metrics | generator | history "
              "| 50% success at | 90% success at | area under success curve "
              "| mean metric, first -> last (m) |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in summary:
        def at(v: int | None) -> str:
            return "not reached" if v is None else f"exposure {v}"
        lines.append(
            f"| {_cells(e)} | {e['metrics']} | {e['generator']} | "
            f"{'yes' if e['history'] else 'no'} | {at(e['first_50'])} | {at(e['first_90'])} | "
            f"{e['success_auc']:.3f} | {e['metric_first']:.4f} -> {e['metric_last']:.4f} |")
    if notes:
        lines += ["", *[f"- {n}" for n in notes]]
    return "\n".join(lines) + "\n"


def grid_text(grid: Grid) -> str:
    """One line naming the grid's lists and counts (the header of :func:`benchmark_markdown`)."""
    def items(values: Iterable[Any]) -> str:
        return ", ".join(f"`{v}`" if v is not None else "default" for v in values)

    metrics = "one per platform" if grid.metrics is None else items(grid.metrics)
    steps = grid.max_steps_per_subgoal or "the environment's default"
    return (f"platforms {items(grid.platforms)}; control {items(grid.controls)}; generators "
            f"{items(grid.generators)}; metrics {metrics}; scenarios {items(grid.scenarios)}; "
            f"variants {items(grid.variants)}; granularity "
            f"{items([grid.granularity])}; {'random' if grid.random_starts else 'the scenario'}"
            f"'s imitator starts; {grid.seeds} seeds (0-{grid.seeds - 1}), {grid.exposures} "
            f"exposures; at most {steps} steps per sub-goal.")


def benchmark_markdown(tables: str, command: str, grid: str, when: str) -> str:
    """A ``BENCHMARK.md``-style file: what was run (the command line, its date and grid), then
    the results tables of :func:`markdown_table` (``tables``, its title dropped)."""
    body = tables.split("\n", 1)[1].lstrip("\n") if tables.startswith("# ") else tables
    return (f"# The benchmark of generating mechanisms\n\nWritten by `python -m agents.benchmark` "
            f"on {when}:\n\n```sh\n{command}\n```\n\nGrid: {grid}\n\n{body}")


def _cells(e: dict[str, Any]) -> str:
    """The platform, scenario, variant and control cells of a summary row."""
    return " | ".join(str(e[c] or "default") for c in ("platform", "scenario", "variant",
                                                         "control"))


def rows_csv_text(rows: list[dict[str, Any]]) -> str:
    """results.csv: task columns then the loop's record columns."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    cols = TASK_COLUMNS + RECORD_COLUMNS
    writer.writerow(cols)
    for r in rows:
        writer.writerow([int(r[c]) if isinstance(r[c], bool) else
                         (repr(r[c]) if isinstance(r[c], float) else r[c]) for c in cols])
    return buf.getvalue()


#: what one figure panel shows: a platform, scenario, variant and control level
PANEL_COLUMNS = ("platform", "scenario", "variant", "control")


def _panels(rows: list[dict[str, Any]]) -> list[tuple[str, ...]]:
    """The panels of a figure: one per platform, scenario, variant and level in ``rows``."""
    return sorted({tuple(str(r.get(c, GROUP_DEFAULTS.get(c, ""))) for c in PANEL_COLUMNS)
                   for r in rows})


def _panel_title(panel: tuple[str, ...], panels: list[tuple[str, ...]]) -> str:
    """``platform, level``, with the scenario and variant where the panels differ in them."""
    platform, scenario, variant, control = panel
    parts = [platform]
    if len({p[1] for p in panels}) > 1 or scenario != "report-run1":
        parts.append(scenario)
    if variant:
        parts.append(variant)
    return ", ".join([*parts, control])


def _label(spec: str, gen: str, hist: bool, specs: int) -> str:
    return f"{gen}{' +history' if hist else ''}" + (f" [{spec}]" if specs > 1 else "")


def plot_growth(rows: list[dict[str, Any]], path: Path) -> None:
    """Library size against exposure, one panel per platform and level, mean over seeds."""
    panels = _panels(rows)
    fig = Figure(figsize=(5.5 * max(1, len(panels)), 4))
    axes = fig.subplots(1, max(1, len(panels)), squeeze=False)
    groups = _groups(rows)
    specs = len({k[4] for k in groups})
    for ax, panel in zip(axes[0], panels):
        for (*where, spec, gen, hist), seeds in sorted(groups.items()):
            if tuple(where) != panel:
                continue
            size = learning_curve(seeds, "library_size").mean(axis=0)
            ax.plot(np.arange(1, len(size) + 1), size, "-" if hist else "--", marker="o",
                    markersize=3, label=_label(spec, gen, hist, specs))
        ax.set(title=_panel_title(panel, panels), xlabel="exposure",
               ylabel="library size (entries)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def plot_learning(rows: list[dict[str, Any]], path: Path) -> None:
    """Success rate (top) and mean metric (bottom) against exposure, one column per platform
    and level, one line per mechanism and history setting: mean over seeds, min-max band."""
    panels = _panels(rows)
    cols = max(1, len(panels))
    fig = Figure(figsize=(5.0 * cols, 7))
    axes = fig.subplots(2, cols, squeeze=False, sharex="col")
    groups = _groups(rows)
    specs = len({k[4] for k in groups})
    for c, panel in enumerate(panels):
        for (*where, spec, gen, hist), seeds in sorted(groups.items()):
            if tuple(where) != panel:
                continue
            label = _label(spec, gen, hist, specs)
            for r, column in enumerate(("success", "mean_metric")):
                values = learning_curve(seeds, column)
                x = np.arange(1, values.shape[1] + 1)
                line = axes[r][c].plot(x, values.mean(axis=0), "-" if hist else "--",
                                       label=label)[0]
                if values.shape[0] > 1:
                    axes[r][c].fill_between(x, values.min(axis=0), values.max(axis=0),
                                            color=line.get_color(), alpha=0.15, linewidth=0)
        axes[0][c].set(title=_panel_title(panel, panels), ylabel="success rate",
                       ylim=(-0.05, 1.05))
        axes[1][c].set(xlabel="exposure", ylabel="mean metric per sub-goal (m)", yscale="log")
        axes[0][c].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def write_outputs(rows: list[dict[str, Any]], notes: list[str], out: Path, header: str) -> None:
    """results.csv, results.md, library_growth.png (written to temporary files, then renamed)."""
    out.mkdir(parents=True, exist_ok=True)
    for name, text in (("results.csv", rows_csv_text(rows)),
                       ("results.md", markdown_table(summarise(rows), notes, header))):
        atomic_write_text(out / name, text)
    if rows:
        plot_growth(rows, out / "library_growth.png")
        plot_learning(rows, out / "learning_curves.png")


# --------------------------------------------------------------------------- CLI
def _split(text: str, sep: str, flag: str) -> list[str]:
    """The non-empty items of ``text``; an empty list or a repeated item is an error."""
    items = [s.strip() for s in text.split(sep) if s.strip()]
    if not items:
        raise BenchmarkConfigurationError(f"names nothing ({text!r}); give a {sep!r}-separated "
                                          "list", argument=flag)
    repeated = sorted({i for i in items if items.count(i) > 1})
    if repeated:
        raise BenchmarkConfigurationError(f"lists {', '.join(map(repr, repeated))} more than once",
                                          argument=flag)
    return items


def split_scenarios(text: str) -> list[str]:
    """The scenario specs of ``--scenarios``: comma-separated, where a ``key=value`` field
    without ``:`` belongs to the spec before it (``'line-up:seed=3,n_objects=4,report-run1'``
    is ``line-up:seed=3,n_objects=4`` and ``report-run1``); then as :func:`_split`."""
    specs: list[str] = []
    for token in text.split(","):
        if ":" not in token and "=" in token:
            if not specs:
                raise BenchmarkConfigurationError(f"{token.strip()!r:.40} comes before any "
                                                  "scenario name", argument="--scenarios")
            specs[-1] += "," + token.strip()
        else:
            specs.append(token.strip())
    items = [spec for spec in specs if spec]
    if not items:
        raise BenchmarkConfigurationError(f"names nothing ({text!r}); give a ','-separated "
                                          "list", argument="--scenarios")
    repeated = sorted({i for i in items if items.count(i) > 1})
    if repeated:
        raise BenchmarkConfigurationError(f"lists {', '.join(map(repr, repeated))} more than once",
                                          argument="--scenarios")
    return items


#: the most processes ``--workers`` and seeds ``--seeds`` accept (``--exposures``:
#: :data:`alice_gym.core.numeric.MAX_EXPOSURES`)
MAX_WORKERS = 1024
MAX_SEEDS = 10_000

#: the defaults of the options that ``--quick`` sets
FULL = {"platforms": ",".join(PLATFORMS), "generators": "analytic,random,random_search",
        "seeds": 5, "exposures": 10}


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = CliParser(prog="python -m agents.benchmark", description=__doc__.splitlines()[0])
    p.add_argument("--platforms", default=None,
                   help=f"comma-separated, of {', '.join(PLATFORMS)} (default: {FULL['platforms']})")
    p.add_argument("--generators", default=None,
                   help="comma-separated; sb3:PATH loads a model zip (trusted files only) "
                        f"(default: {FULL['generators']})")
    p.add_argument("--metrics", default=None,
                   help="semicolon-separated metric specs (default: one per platform)")
    p.add_argument("--seeds", type=int_option, default=None,
                   help=f"in [1, {MAX_SEEDS}] (default {FULL['seeds']})")
    p.add_argument("--exposures", type=int_option, default=None,
                   help=f"in [1, {MAX_EXPOSURES}] (default {FULL['exposures']})")
    p.add_argument("--granularity", default=None, choices=("fine", "coarse", "end"))
    p.add_argument("--scenarios", default="report-run1",
                   help="comma-separated scenarios or task families, a spec's own key=value "
                        "fields included ('line-up:seed=3,n_objects=4,report-run1' is two; "
                        "alice-gym scenarios lists them; default: report-run1)")
    p.add_argument("--variants", default=None,
                   help="comma-separated environment variants (Demo, TestStart, TestFootprint, "
                        "TestDynamics, TestJitter, TestCount, TestAll; default: the "
                        "environments' default)")
    p.add_argument("--control", default="low",
                   help="comma-separated control levels: low (each platform's default low-level "
                        "actions), commands (its command layer), or a named mode (wheels; "
                        "cartesian, joint) (default: low)")
    p.add_argument("--max-steps-per-subgoal", type=int_option, default=None,
                   help=f"in [1, {MAX_SEQUENCE_LENGTH}] (default: the environment's "
                        "default_sequence_length for its platform and level)")
    p.add_argument("--random-starts", action="store_true",
                   help="a new random imitator start each exposure (else the scenario's)")
    p.add_argument("--out", required=True, help="the output folder")
    p.add_argument("--markdown", default=None, metavar="PATH",
                   help="also write a BENCHMARK.md-style file here: the command line, its date "
                        "and grid, then the results tables")
    p.add_argument("--backend", default="local", help=f"{', '.join(BACKENDS)}")
    p.add_argument("--address", default=None, help="Ray cluster address (--backend ray)")
    p.add_argument("--workers", type=int_option, default=None,
                   help=f"processes, in [1, {MAX_WORKERS}] (default: cores)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a non-empty --out whole")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out: tasks whose files OUT/tasks/*.json exist "
                        "are not run again")
    p.add_argument("--quick", action="store_true",
                   help="a small grid (about a minute), instead of the four options: "
                        + json.dumps(QUICK))
    return p




def check_args(args: argparse.Namespace) -> Path:
    """Validate the command line before any work (``--out`` first); fills in the defaults
    of the options ``--quick`` sets, and returns the output folder."""
    out = check_out(args.out, kind="dir")
    if args.overwrite and args.resume:
        raise BenchmarkConfigurationError("--overwrite and --resume cannot be given together",
                                          argument="--resume")
    if args.markdown is not None:
        check_out(args.markdown, kind="file", argument="--markdown")
    given = [f"--{k}" for k in QUICK if getattr(args, k) is not None]
    if args.quick and given:
        raise BenchmarkConfigurationError(f"sets {', '.join(given)}; give --quick or "
                                          f"{'them' if len(given) > 1 else 'it'}",
                                          argument="--quick")
    for key in QUICK:
        if getattr(args, key) is None:
            setattr(args, key, (QUICK if args.quick else FULL)[key])
    check_int(args.seeds, "--seeds", 1, MAX_SEEDS)
    check_int(args.exposures, "--exposures", 1, MAX_EXPOSURES)
    if args.max_steps_per_subgoal is not None:
        check_int(args.max_steps_per_subgoal, "--max-steps-per-subgoal", 1, MAX_SEQUENCE_LENGTH)
    if args.backend not in BACKENDS:
        raise BenchmarkConfigurationError(f"unknown backend {args.backend!r}; valid: "
                                          f"{choices_text(BACKENDS)}", argument="--backend")
    if args.workers is not None:
        check_int(args.workers, "--workers", 1, MAX_WORKERS)
        if args.backend == "serial" and args.workers != 1:
            raise BenchmarkConfigurationError("the serial backend runs one task at a time "
                                              f"(--workers 1), got {args.workers}",
                                              argument="--workers")
    if args.address is not None and args.backend != "ray":
        raise BenchmarkConfigurationError("needs --backend ray", argument="--address")
    return out


#: The options that do not change what a benchmark computes (a resume may give them anew).
_VOLATILE = ("backend", "address", "workers", "markdown", "overwrite", "resume", "out")


def task_key(task: Task) -> str:
    """The name of a task's job file: a hash of everything that defines it."""
    text = json.dumps(asdict(task), sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


class _Jobs:
    """The job files of a benchmark folder: one ``tasks/KEY.json`` per finished task."""

    def __init__(self, out: Path) -> None:
        self.dir = out / "tasks"

    def load(self, tasks: list[Task]) -> dict[str, list[dict[str, Any]]]:
        """The rows of the tasks whose job files exist (unreadable ones are run again)."""
        found = {}
        for task in tasks:
            path = self.dir / f"{task_key(task)}.json"
            try:
                found[task_key(task)] = json.loads(path.read_text(encoding="utf-8"))["rows"]
            except (OSError, ValueError, KeyError, TypeError):
                continue
        return found

    def save(self, task: Task, rows: list[dict[str, Any]]) -> None:
        """Write one task's rows atomically."""
        self.dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.dir / f"{task_key(task)}.json",
                          json.dumps({"task": asdict(task), "rows": rows}, default=str) + "\n")


def _grouped(tasks: list[Task], rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Rows of a runner that returns them flat, per task (by the task columns of each row)."""
    by_head: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        head = (row["platform"], row["scenario"], row["variant"], row["control"],
                row["metrics"], row["generator"], bool(row["history"]), row["seed"])
        by_head.setdefault(head, []).append(row)
    return {task_key(t): by_head.get((t.platform, t.scenario, t.variant or "", t.control,
                                      t.metrics, t.generator, bool(t.history), t.seed), [])
            for t in tasks}  # fmt: skip


def _ordered(tasks: list[Task], results: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The rows of every task in :func:`run_benchmark`'s deterministic order."""
    order = sorted(range(len(tasks)), key=lambda i: (tasks[i].sort_key(), i))
    return [row for i in order
            for row in sorted(results[task_key(tasks[i])], key=lambda r: r["exposure"])]


def _check_resumed(out: Path, options: dict[str, Any]) -> None:
    """The resumed folder's ``benchmark.json`` must hold the same options."""
    try:
        before = json.loads((out / "benchmark.json").read_text(encoding="utf-8"))["options"]
    except (OSError, ValueError, KeyError, TypeError):
        raise BenchmarkConfigurationError(f"{out} holds no resumable benchmark (no readable "
                                          "benchmark.json); pass --overwrite to replace it",
                                          argument="--resume") from None
    diff = sorted(k for k in set(before) | set(options) if before.get(k) != options.get(k))
    if diff:
        raise BenchmarkConfigurationError(f"the benchmark in {out} was started with other "
                                          f"options ({', '.join(diff)}); give the same ones",
                                          argument="--resume")


def _run_grid(args: argparse.Namespace, folder: OutputFolder, tasks: list[Task],
              runner: Callable[..., list[dict[str, Any]]] | None) -> list[dict[str, Any]]:
    """Run the tasks without a job file in ``folder`` (each written as it finishes); every
    task's rows, in order."""
    out = folder.path
    options = json.loads(json.dumps({k: v for k, v in sorted(vars(args).items())
                                     if k not in _VOLATILE}, default=str))
    if folder.resuming:
        _check_resumed(out, options)
    else:
        atomic_write_text(out / "benchmark.json", json.dumps({"options": options}) + "\n")
    jobs = _Jobs(out)
    done = jobs.load(tasks) if folder.resuming else {}
    todo = [t for t in tasks if task_key(t) not in done]
    if todo:
        fresh = (runner or run_benchmark)(todo, backend=args.backend, workers=args.workers,
                                          address=args.address, on_result=jobs.save)
        for key, rows in _grouped(todo, fresh).items():
            if key not in done:
                done[key] = rows
        for task in todo:  # (a runner that does not call on_result)
            if not (jobs.dir / f"{task_key(task)}.json").exists():
                jobs.save(task, done[task_key(task)])
    return _ordered(tasks, done)


def benchmark_command(args: argparse.Namespace,
                      runner: Callable[..., list[dict[str, Any]]] | None = None,
                      argv: Sequence[str] | None = None) -> int:
    """Run the parsed command line (``argv``, as given): the grid (each task's rows written to
    ``OUT/tasks/`` as it finishes, so ``--resume`` continues a stopped run), then its
    outputs, and with ``--markdown`` the BENCHMARK.md-style file."""
    check_args(args)
    grid = Grid(tuple(_split(args.platforms, ",", "--platforms")),
                tuple(_split(args.generators, ",", "--generators")),
                None if args.metrics is None else tuple(_split(args.metrics, ";", "--metrics")),
                args.seeds, args.exposures, args.granularity, args.max_steps_per_subgoal,
                args.random_starts, tuple(_split(args.control, ",", "--control")),
                tuple(split_scenarios(args.scenarios)),
                (None,) if args.variants is None else tuple(_split(args.variants, ",",
                                                                   "--variants")))
    tasks, notes = grid.tasks()
    if not tasks:
        raise BenchmarkConfigurationError(f"nothing to run: {'; '.join(notes)}", argument="--metrics")
    check_generators(tasks)  # fail early, before --out is touched, on a bad generator
    models = [g.partition(":")[2] for g in grid.generators if g.partition(":")[2]]
    folder = OutputFolder(args.out, overwrite=args.overwrite, resume=args.resume, inputs=models)
    if args.markdown is not None:
        check_output_not_input(args.markdown, models, argument="--markdown")
    command = shlex.join(["python", "-m", "agents.benchmark",
                          *(sys.argv[1:] if argv is None else argv)])
    hint = f"resume with: {command.replace(' --overwrite', '')} --resume".replace(
        " --resume --resume", " --resume")
    t0 = time.perf_counter()
    with folder, interruptible(hint):
        rows = _run_grid(args, folder, tasks, runner)
        elapsed = time.perf_counter() - t0
        header = (f"{len(tasks)} tasks ({args.seeds} seeds x {args.exposures} exposures), "
                  f"backend {args.backend}, {elapsed:.1f} s in total; success rate = fraction of "
                  "exposures imitating every sub-goal; last exposure's mean metric = its metric "
                  "per sub-goal, averaged over sub-goals.")
        tables = markdown_table(summarise(rows), notes, header)
        write_outputs(rows, notes, folder.path, header)
    if args.markdown is not None:
        when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        atomic_write_text(Path(args.markdown), benchmark_markdown(tables, command,
                                                                  grid_text(grid), when))
    print(tables)
    return 0


def main(argv: list[str] | None = None,
         runner: Callable[..., list[dict[str, Any]]] | None = None) -> int:
    """Entry point: 0 on success, 2 (after one line on stderr) on a bad configuration."""
    return cli_main(build_parser(), argv, lambda args: benchmark_command(args, runner, argv))


if __name__ == "__main__":
    sys.exit(main())

