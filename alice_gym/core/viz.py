"""Figures in the report's style (matplotlib, headless Agg backend).

* :func:`plot_demonstration` -- figure 7 (left): footprint outlines at tenths of
  the trajectory, dotted initial and thick final outlines.
* :func:`plot_subgoals` -- figure 7 (right): the outlines at every critical point.
* :func:`plot_start_configurations` -- figure 8: demonstrator (dotted) versus
  imitator (solid) start configurations.
* :func:`plot_recipe` -- figures 9 and 11 (top rows): each object's path with its
  way-points from the imitator's start; orientation arrows where an angular
  metric is used; robots drawn as circles (their orientation is not matched).
* :func:`plot_tool_path` -- figures 10 and 12: the manipulator's closed path as
  a dotted line with a grey-to-black gradient.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from os import PathLike
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")

import io
from pathlib import Path

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.backend_bases import FigureCanvasBase  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.io import atomic_write_bytes
from alice_gym.core.metrics import ANGULAR_METRICS
from alice_gym.core.workspace import Workspace, default_footprint, footprint_corners  # noqa: E402

if TYPE_CHECKING:
    from alice_gym.core.demonstration import Demonstration
    from alice_gym.core.recipe import Recipe
    from alice_gym.core.types import Subgoals

__all__ = [
    "figure_suffixes",
    "object_color",
    "plot_demonstration",
    "plot_subgoals",
    "plot_start_configurations",
    "plot_recipe",
    "plot_tool_path",
    "save_figure",
    "check_figure_path",
    "new_axes",
    "grid_step",
    "compact_spec",
]

#: the generated families' block names (alice_gym.core.scenarios.OBJECT_NAMES) drawn in their own
#: colour, the same hue in both simulators (``sort`` orders blocks by colour)
_NAMED = {"red": "#d62728", "green": "#2ca02c", "blue": "#1f77b4", "yellow": "#e6c619",
          "orange": "#f07f0e", "purple": "#9050c0"}
_CYCLE = ["#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]


def compact_spec(text: str) -> str:
    """A metric spec for a title: one spec when all objects share it, else one line each."""
    parts = [p.split("=", 1) for p in text.split(",") if "=" in p]
    if parts and len({p[1] for p in parts}) == 1:
        return parts[0][1]
    return text.replace(",", "\n")


def object_color(name: str, index: int = 0) -> str:
    """Display colour of an object: its own name if it names a colour (red, green, blue,
    yellow, orange, purple), else a cycle."""
    return _NAMED.get(name, _CYCLE[index % len(_CYCLE)])


#: the most grid intervals along one side of the table (the report's 0.5 m table has 10)
MAX_GRID_INTERVALS = 12


def grid_step(extent: float, max_intervals: int = MAX_GRID_INTERVALS) -> float:
    """The grid spacing in metres for a table side of ``extent`` metres.

    5 cm (the report's grid) while that gives at most ``max_intervals``
    intervals, else the next coarser 1-2-2.5-5 step, so that a large table
    gets a dozen ticks rather than thousands (a 100 m table used to take a
    minute per figure).
    """
    step = 0.05
    ladder = (1.0, 2.0, 2.5, 5.0)
    if not math.isfinite(extent) or extent <= 0:
        return step
    while extent / step > max_intervals + 1e-9:
        decade = 10.0 ** math.floor(math.log10(step) + 1e-9)
        step = next((m * decade for m in ladder if m * decade > step * (1 + 1e-9)), 10 * decade)
    return step


def new_axes(workspace: Workspace, title: str = "", ax: Axes | None = None) -> Axes:
    """Axes showing the table as a grid in centimetres (5 cm, coarser on large tables)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(4.2, 4.2))
    margin = 0.02 * max(workspace.width, workspace.height, 0.5)
    ax.set_xlim(-margin, workspace.width + margin)
    ax.set_ylim(-margin, workspace.height + margin)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(0.0, workspace.width + 1e-9, grid_step(workspace.width)))
    ax.set_yticks(np.arange(0.0, workspace.height + 1e-9, grid_step(workspace.height)))
    ax.set_xticklabels([f"{v * 100:.0f}" for v in ax.get_xticks()], fontsize=6)
    ax.set_yticklabels([f"{v * 100:.0f}" for v in ax.get_yticks()], fontsize=6)
    ax.grid(True, linewidth=0.3, color="0.85")
    ax.add_patch(
        Polygon(
            np.array([[0.0, 0.0], [workspace.width, 0.0], [workspace.width, workspace.height],
                      [0.0, workspace.height]]),
            closed=True,
            fill=False,
            edgecolor="0.3",
            linewidth=0.8,
        )
    )
    if title:
        ax.set_title(title, fontsize=8)
    ax.set_xlabel("x [cm]", fontsize=7)
    ax.set_ylabel("y [cm]", fontsize=7)
    return ax


def _outline(ax: Axes, pose: ArrayLike, size: ArrayLike, color: str, **kw: Any) -> None:
    ax.add_patch(Polygon(footprint_corners(pose, size), closed=True, fill=False, edgecolor=color, **kw))


def _circle(ax: Axes, pose: ArrayLike, radius: float, color: str, **kw: Any) -> None:
    p = np.asarray(pose, dtype=float)
    ax.add_patch(Circle((p[0], p[1]), radius, fill=False, edgecolor=color, **kw))


def _arrow(ax: Axes, pose: ArrayLike, length: float, color: str) -> None:
    p = np.asarray(pose, dtype=float)
    ax.annotate(
        "",
        xy=(p[0] + length * math.cos(p[2]), p[1] + length * math.sin(p[2])),
        xytext=(p[0], p[1]),
        arrowprops={"arrowstyle": "->", "color": color, "linewidth": 0.8},
    )


def _tenths(times: NDArray[np.float64], track: NDArray[np.float64], samples: int) -> list[int]:
    """Frames at tenths of one object's travel (position and rotation), ignoring sensor noise.

    Travel is accumulated over 0.1 s hops, counting only hops that move more
    than 3 mm or turn more than 2 degrees (well above the capture noise), so a
    still object has no intermediate outlines.
    """
    hop = max(1, int(round(0.1 / max(float(np.median(np.diff(times))), 1e-9))))
    idx = np.arange(0, len(track), hop)
    if idx[-1] != len(track) - 1:
        idx = np.append(idx, len(track) - 1)
    step = np.hypot(*np.diff(track[idx, :2], axis=0).T)
    turn = np.abs(np.angle(np.exp(1j * np.diff(track[idx, 2]))))
    travel = np.where((step > 0.003) | (turn > np.radians(2.0)), step + 0.05 * turn, 0.0)
    total = float(travel.sum())
    if total <= 0.0:
        return []
    cum = np.concatenate([[0.0], np.cumsum(travel)])
    marks = np.arange(1, samples) * total / samples
    return sorted({int(idx[min(np.searchsorted(cum, m), len(idx) - 1)]) for m in marks})


def plot_demonstration(
    demo: Demonstration, ax: Axes | None = None, *, title: str = "demonstration", samples: int = 10
) -> Axes:
    """Figure 7 (left): outlines at tenths of the trajectory, dotted start, thick final."""
    ax = new_axes(demo.workspace, title, ax)
    poses = demo.poses
    for i, name in enumerate(demo.objects):
        color = object_color(name, i)
        size = demo.footprints[i]
        ax.plot(poses[:, i, 0], poses[:, i, 1], color=color, linewidth=0.5, alpha=0.6)
        picks = _tenths(demo.times, poses[:, i], samples)
        for idx, t in enumerate(picks, start=1):
            _outline(ax, poses[t, i], size, color, linewidth=0.4,
                     alpha=0.25 + 0.5 * idx / (len(picks) + 1))
        _outline(ax, poses[0, i], size, color, linewidth=0.9, linestyle=":")
        _outline(ax, poses[-1, i], size, color, linewidth=1.8)
    return ax


def plot_subgoals(
    demo: Demonstration, subgoals: Subgoals, ax: Axes | None = None, *, title: str = ""
) -> Axes:
    """Figure 7 (right): each object's outline at every critical point."""
    ax = new_axes(demo.workspace, title or f"critical points ({len(subgoals)})", ax)
    k_count = len(subgoals)
    for i, name in enumerate(demo.objects):
        color = object_color(name, i)
        size = demo.footprints[i]
        ax.plot(subgoals.poses[:, i, 0], subgoals.poses[:, i, 1], "o", color=color, markersize=2)
        for k in range(k_count):
            style: dict[str, Any] = {"linewidth": 0.5, "alpha": 0.3 + 0.6 * k / max(1, k_count - 1)}
            if k == 0:
                style = {"linewidth": 0.9, "linestyle": ":"}
            elif k == k_count - 1:
                style = {"linewidth": 1.8}
            _outline(ax, subgoals.poses[k, i], size, color, **style)
    return ax


def plot_start_configurations(
    demo: Demonstration, imitator_start: ArrayLike, ax: Axes | None = None, *, title: str = ""
) -> Axes:
    """Figure 8: the demonstrator's initial configuration (dotted) and the imitator's (solid)."""
    ax = new_axes(demo.workspace, title or "demonstrator (dotted) vs imitator (solid) start", ax)
    start = np.asarray(imitator_start, dtype=float)
    for i, name in enumerate(demo.objects):
        color = object_color(name, i)
        _outline(ax, demo.poses[0, i], demo.footprints[i], color, linewidth=0.9, linestyle=":")
        _outline(ax, start[i], demo.footprints[i], color, linewidth=1.5)
    return ax


def plot_recipe(
    recipe: Recipe,
    ax: Axes | None = None,
    *,
    workspace: Workspace | None = None,
    footprints: Sequence[Sequence[float]] | NDArray[np.float64] | None = None,
    style: str = "blocks",
    arrows: bool | None = None,
    title: str = "",
    robot_size: float = 0.04,
) -> Axes:
    """Figures 9 and 11 (top rows): per-object way-point paths from the imitator start.

    Args:
        recipe: the solved recipe.
        workspace: the table (default 0.5 m x 0.5 m).
        footprints: block sizes (default: the report's by name).
        style: ``"blocks"`` (footprint outlines) or ``"robots"`` (circles of the
            robots' size: their orientation is not matched, report figure 9).
        arrows: draw orientation arrows at the way-points; default: when the
            recipe's metric uses an angular term.
    """
    workspace = workspace or Workspace()
    ax = new_axes(workspace, title or compact_spec(recipe.metrics), ax)
    if footprints is None:
        footprints = [default_footprint(o) for o in recipe.objects]
    sizes = np.asarray(footprints, dtype=float)
    if arrows is None:
        arrows = any(name in recipe.metrics for name in ANGULAR_METRICS) and style == "blocks"
    for i, name in enumerate(recipe.objects):
        color = object_color(name, i)
        pts = [recipe.start[i]]
        for k in range(len(recipe)):
            pts.extend(recipe.paths[k][i][1:])
        way = np.asarray(pts)
        ax.plot(way[:, 0], way[:, 1], color=color, linewidth=0.7, linestyle="--")
        ax.plot(recipe.achieved[:, i, 0], recipe.achieved[:, i, 1], "o", color=color, markersize=2.5)
        if style == "robots":
            _circle(ax, recipe.start[i], robot_size / 2, color, linewidth=0.9, linestyle=":")
            _circle(ax, recipe.achieved[-1, i], robot_size / 2, color, linewidth=1.6)
        else:
            _outline(ax, recipe.start[i], sizes[i], color, linewidth=0.9, linestyle=":")
            _outline(ax, recipe.achieved[-1, i], sizes[i], color, linewidth=1.6)
        if arrows:
            for k in range(len(recipe)):
                _arrow(ax, recipe.achieved[k, i], 0.025, color)
    return ax


def plot_tool_path(
    xy: ArrayLike, ax: Axes, *, linewidth: float = 0.8, markers: ArrayLike | None = None
) -> Axes:
    """Figure 10/12: a closed tool path as a dotted line shaded grey to black."""
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = max(1, len(pts) - 1)
    for j in range(len(pts) - 1):
        shade = 0.75 * (1.0 - j / n)
        ax.plot(pts[j : j + 2, 0], pts[j : j + 2, 1], linestyle=":", color=str(shade), linewidth=linewidth)
    if markers is not None:
        m = np.asarray(markers, dtype=float).reshape(-1, 2)
        ax.plot(m[:, 0], m[:, 1], ".", color="k", markersize=3)
    return ax


def figure_suffixes() -> tuple[str, ...]:
    """The file suffixes (``".png"``, ``".pdf"``, ...) matplotlib can write a figure to.

    Pass them as ``suffixes=`` to :func:`alice_gym.core.io.check_output_path` to
    check a figure's ``--out`` before any work is done.
    """
    return tuple(sorted("." + s for s in FigureCanvasBase.get_supported_filetypes()))


def check_figure_path(path: str | PathLike[str], *, argument: str = "path") -> str:
    """The matplotlib format of a figure file by its suffix (``"png"``).

    Raises:
        ConfigurationError: naming ``argument``, for a suffix matplotlib cannot
            write (the message lists :func:`figure_suffixes`).
    """
    suffix = Path(path).suffix.lower()
    valid = figure_suffixes()
    if suffix not in valid:
        raise ConfigurationError(f"{str(path)!r} has suffix {suffix or '(none)'!r}; valid: "
                                 f"{choices_text(valid)}", argument=argument)
    return suffix[1:]


def save_figure(fig: Figure, path: str | PathLike[str], *, dpi: int = 150) -> None:
    """Save a figure atomically (format by suffix, see :func:`figure_suffixes`) and close it.

    A suffix matplotlib cannot write raises
    :class:`~alice_gym.core.errors.ConfigurationError` (and still closes the figure).
    """
    try:
        fmt = check_figure_path(path)
    except Exception:
        plt.close(fig)
        raise
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=dpi, bbox_inches="tight", format=fmt)
    plt.close(fig)

    atomic_write_bytes(path, buffer.getvalue())
