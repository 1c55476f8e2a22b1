"""Reproducing the report's figures through the analytic path (no simulator).

:func:`write_core_figures` writes, for one demonstration and imitator start,
the figures of report section 10 that need only the core: the demonstration
(figure 7 left), its critical points (7 right), the start configurations (8)
and, per metric spec, the recipe's per-object paths (9 and 11, top rows), plus
the recipe JSON.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt

from alice_gym.core import viz
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.solver import solve
from alice_gym.core.subgoals import extract_subgoals

__all__ = ["write_core_figures", "check_core_figures", "slug"]


def slug(text: str) -> str:
    """A file-name-safe version of a metric spec (at most 100 characters).

    A longer one is cut to 91 characters and ends in 8 hex digits of a hash of
    the whole spec, so that two long specs that differ only at the end do not
    write the same files.
    """
    name = re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "metric"
    if len(name) > 100:
        digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:8]
        name = f"{name[:91].rstrip('-')}-{digest}"
    return name


def check_core_figures(source: Any, metrics: Sequence[str], *, argument: str = "metrics") -> None:
    """Check every metric spec for :func:`write_core_figures` before any figure is drawn.

    Raises:
        MetricSpecError: for a spec that does not parse for the source's objects.
        ConfigurationError: naming ``argument`` when two specs would write the
            same files (their :func:`slug` is equal), so one would silently
            replace the other.
    """
    seen: dict[str, tuple[str, str]] = {}
    for spec in metrics:
        meaning = parse_metrics(spec, source.demonstration.objects).to_string()
        name = slug(spec)
        if name in seen and seen[name][1] != meaning:
            raise ConfigurationError(
                f"specs {seen[name][0]!r} and {spec!r} would both write recipe-{name}.json; "
                "give them in separate runs", argument=argument)
        seen.setdefault(name, (spec, meaning))


def write_core_figures(
    source: Any,
    out: Path,
    *,
    metrics: Sequence[str],
    granularity: str = "fine",
    on_blocked: str = "stop",
    style: str = "blocks",
) -> list[Path]:
    """Write figures 7, 8 and one recipe figure + recipe JSON per metric spec into ``out``.

    Args:
        source: an object with ``name``, ``demonstration``, ``start`` and
            ``workspace`` (such as the command line's ``Source``).
        out: output directory (created).
        metrics: metric spec strings.
        granularity: sub-goal granularity preset.
        on_blocked: blocked-move policy for the solver.
        style: ``"blocks"`` or ``"robots"`` for the recipe figures.

    Returns:
        The paths written, in order.

    Every spec is checked (:func:`check_core_figures`) before anything is
    written.
    """
    check_core_figures(source, metrics)
    out.mkdir(parents=True, exist_ok=True)
    demo = source.demonstration
    subgoals = extract_subgoals(demo, granularity=granularity)
    written: list[Path] = []

    fig, axes = plt.subplots(1, 2, figsize=(8.4, 4.2))
    viz.plot_demonstration(demo, axes[0], title=f"{source.name}: demonstration")
    viz.plot_subgoals(demo, subgoals, axes[1], title=f"critical points ({granularity}, {len(subgoals)})")
    path = out / "demonstration.png"
    viz.save_figure(fig, path)
    written.append(path)

    fig, ax = plt.subplots(figsize=(4.2, 4.2))
    viz.plot_start_configurations(demo, source.start, ax)
    path = out / "start.png"
    viz.save_figure(fig, path)
    written.append(path)

    unique: dict[str, str] = {}  # a repeated spec (or the same spec spelt differently) once
    for spec in metrics:
        unique.setdefault(slug(spec), spec)
    for spec in unique.values():
        recipe = solve(subgoals, spec, source.start, source.workspace, on_blocked=on_blocked,
                       footprints=demo.footprints)
        name = slug(spec)
        recipe.to_json(out / f"recipe-{name}.json")
        written.append(out / f"recipe-{name}.json")
        fig, ax = plt.subplots(figsize=(4.2, 4.2))
        viz.plot_recipe(recipe, ax, workspace=source.workspace, footprints=demo.footprints,
                        style=style, title=viz.compact_spec(spec))
        path = out / f"recipe-{name}.png"
        viz.save_figure(fig, path)
        written.append(path)
    return written
