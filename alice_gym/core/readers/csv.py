"""The demonstration CSV reader and the start-configuration CSV reader.

The formats are described in :mod:`alice_gym.core.demonstration`.  The demonstration
reader returns the parsed fields (:class:`~alice_gym.core.readers.text.ParsedDemonstration`);
:mod:`alice_gym.core.demonstration` validates them as a demonstration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.core.errors import DemonstrationError, WorkspaceError, choices_text
from alice_gym.core.numeric import MAX_TIME, fmt, quote
from alice_gym.core.readers.text import (
    COMMENT_KEYS,
    CSV_HEADER,
    START_HEADER,
    ParsedDemonstration,
    PathArg,
    ReaderOptions,
    check_footprints_arg,
    check_names_known,
    check_workspace_arg,
    data_rows,
    parse_footprints,
    parse_workspace,
    pose_fields,
    ranged,
    read_lines,
    split_header,
    text_lines,
    unit_scales,
)
from alice_gym.core.types import check_poses_array
from alice_gym.core.workspace import (
    MAX_TABLE_SIZE,
    Workspace,
    configuration_problems,
    default_footprint,
)

__all__ = ["parse_csv_fields", "read_start_csv", "names_arg"]

_Row = tuple[float, float, float, int]


@dataclass
class _Frames:
    """The frames of a demonstration CSV as its rows are read (one frame open at a time)."""

    path: PathArg | None
    objects: list[str] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    rows: list[list[float]] = field(default_factory=list)  # per frame: N*3 values
    line_of: list[list[int]] = field(default_factory=list)
    cur_time: float | None = None
    cur: dict[str, _Row] = field(default_factory=dict)
    cur_first_line: int = 0

    def close(self) -> None:
        """Append the open frame (every object of the first frame must be in it)."""
        if self.cur_time is None:
            return
        cur = self.cur
        if not self.times:
            self.objects.extend(cur.keys())
        else:
            missing = [o for o in self.objects if o not in cur]
            if missing:
                last = max(v[3] for v in cur.values())
                raise DemonstrationError(
                    f"frame {len(self.times) + 1} (time {self.cur_time!r} s, lines "
                    f"{self.cur_first_line}-{last}) has no row for object(s) "
                    f"{choices_text(missing)}; every frame needs every object",
                    path=self.path, line=self.cur_first_line)
        self.times.append(self.cur_time)
        self.rows.append([v for o in self.objects for v in cur[o][:3]])
        self.line_of.append([cur[o][3] for o in self.objects])

    def add(self, t: float, time_text: str, name: str, pose: tuple[float, float, float],
            lineno: int) -> None:
        """Add one row ``(time, object, pose)`` read from line ``lineno``."""
        path = self.path
        if self.cur_time is None or t != self.cur_time:
            if self.cur_time is not None and t < self.cur_time:
                raise DemonstrationError(
                    f"time {time_text.strip()} goes backwards (the previous frame is at "
                    f"{self.cur_time!r} s, line {self.cur_first_line}); rows must be grouped by "
                    "frame in increasing time order", path=path, line=lineno)
            self.close()
            self.cur_time, self.cur, self.cur_first_line = t, {}, lineno
        if name in self.cur:
            raise DemonstrationError(
                f"object {name!r} appears twice at time {t!r} s (lines {self.cur[name][3]} and "
                f"{lineno})", path=path, line=lineno)
        if self.times and name not in self.objects:
            raise DemonstrationError(
                f"object {name!r} is not in the first frame (objects: "
                f"{choices_text(self.objects)})", path=path, line=lineno)
        self.cur[name] = (*pose, lineno)


def _comment_footprints(comments: dict[str, tuple[str, int]], path: PathArg | None
                        ) -> tuple[dict[str, tuple[float, float]], int | None]:
    """The ``# footprints:`` comment as ``({name: size}, its line)`` (empty and None if absent)."""
    if "footprints" not in comments:
        return {}, None
    value, fp_line = comments["footprints"]
    return parse_footprints(value, path, fp_line), fp_line


def _comment_workspace(comments: dict[str, tuple[str, int]], path: PathArg | None,
                       workspace: Workspace | None) -> Workspace:
    """The ``workspace`` argument, else the ``# workspace:`` comment, else the default table."""
    ws = workspace
    if ws is None and "workspace" in comments:
        value, ln = comments["workspace"]
        ws = parse_workspace(value, path, ln)
    return ws or Workspace()


def parse_csv_fields(text: str | list[str], source: str | None,
                     options: ReaderOptions) -> ParsedDemonstration:
    """Parse demonstration-CSV text into its fields; ``source`` names it in errors.

    ``options.units``, ``options.workspace`` and ``options.footprints`` override the file's
    ``# units:``, ``# workspace:`` and (per object) ``# footprints:`` comments.
    """
    path = source
    lines = text_lines(text)
    fp_arg = check_footprints_arg(options.footprints)
    check_workspace_arg(options.workspace)
    if not any(line.strip() for line in lines):
        raise DemonstrationError("empty file", path=path)
    comments, header_idx = split_header(lines, path, CSV_HEADER, COMMENT_KEYS)
    lscale, ascale = unit_scales(options.units, comments, path)
    fp_map, fp_line = _comment_footprints(comments.values, path)
    ws = _comment_workspace(comments.values, path, options.workspace)
    frames = _Frames(path)
    for lineno, fields in data_rows(lines, header_idx, CSV_HEADER, path):
        t = ranged(fields[0], "time", 1.0, MAX_TIME, "s", path, lineno)
        name = fields[1].strip()
        if not name:
            raise DemonstrationError("empty object name", path=path, line=lineno)
        frames.add(t, fields[0], name, pose_fields(fields[2:5], lscale, ascale, path, lineno),
                   lineno)
    if frames.cur_time is None:
        raise DemonstrationError("no data rows after the header", path=path,
                                 line=header_idx + 1)
    frames.close()
    objects = frames.objects
    if len(frames.times) < 2:
        raise DemonstrationError(f"needs at least 2 frames (distinct times), got "
                                 f"{len(frames.times)}", path=path)
    unknown = sorted(set(fp_map) - set(objects)) if fp_line is not None else []
    if unknown:
        raise DemonstrationError(f"footprints given for unknown object(s) {unknown}; objects "
                                 f"are {choices_text(objects)}", path=path, line=fp_line)
    fp_map.update(check_names_known(fp_arg, objects, "footprints"))
    fps = np.array([fp_map.get(o, default_footprint(o)) for o in objects], dtype=np.float64)
    poses = np.array(frames.rows, dtype=np.float64).reshape(len(frames.times), len(objects), 3)
    return ParsedDemonstration(tuple(objects), np.array(frames.times), poses, fps, ws,
                               None if path is None else str(path),
                               np.array(frames.line_of, dtype=np.int64))


# --------------------------------------------------------------------------- start files


def read_start_csv(
    path: PathArg,
    objects: Sequence[str] | None = None,
    *,
    units: str | None = None,
    workspace: Workspace | None = None,
    footprints: ArrayLike | Mapping[str, tuple[float, float]] | None = None,
) -> tuple[tuple[str, ...], NDArray[np.float64]]:
    """Read a start-configuration CSV (header ``object,x,y,theta``).

    Args:
        path: the file.
        objects: if given, the result follows this order and the file must name
            exactly these objects.
        units: overrides the file's ``# units:`` comment.
        workspace: if given, the configuration is validated against it (footprints
            on the table, no overlap) with ``footprints`` (``(N, 2)`` in the
            result's order, or a mapping by name; default by name).

    Returns:
        ``(objects, poses)`` with poses ``(N, 3)`` in metres and radians.
    """
    order_arg = names_arg(objects, "objects")
    check_workspace_arg(workspace)
    lines = read_lines(path)
    comments, header_idx = split_header(lines, path, START_HEADER, ("units",))
    lscale, ascale = unit_scales(units, comments, path)
    found: dict[str, tuple[list[float], int]] = {}
    for lineno, fields in data_rows(lines, header_idx, START_HEADER, path):
        name = fields[0].strip()
        if not name:
            raise DemonstrationError("empty object name", path=path, line=lineno)
        if name in found:
            raise DemonstrationError(f"object {quote(name)} given twice (lines "
                                     f"{found[name][1]} and {lineno})", path=path, line=lineno)
        found[name] = (list(pose_fields(fields[1:4], lscale, ascale, path, lineno)), lineno)
    if not found:
        raise DemonstrationError("no rows after the header", path=path, line=header_idx + 1)
    order = _start_order(found, order_arg, path)
    poses = check_poses_array([found[o][0] for o in order], len(order), ndim=2,
                              argument=str(path))
    if workspace is not None:
        fps = _start_footprints(footprints, order)
        problems = configuration_problems(poses, fps, order, workspace)
        if problems:
            raise WorkspaceError("start configuration: " + "; ".join(problems), path=path)
    return order, poses


def _start_order(found: dict[str, tuple[list[float], int]], order_arg: tuple[str, ...] | None,
                 path: PathArg) -> tuple[str, ...]:
    """The start file's objects in the ``objects`` argument's order (which must match them)."""
    if order_arg is None:
        return tuple(found)
    missing = [o for o in order_arg if o not in found]
    extra = [o for o in found if o not in order_arg]
    if missing:
        raise DemonstrationError(f"no row for object(s) {choices_text(missing)}", path=path)
    if extra:
        raise DemonstrationError(
            f"unknown object {quote(extra[0])}; expected {choices_text(order_arg)}", path=path,
            line=found[extra[0]][1])
    return order_arg


def names_arg(objects: object, argument: str) -> tuple[str, ...] | None:
    """``objects`` as a tuple of names (or None), or a DemonstrationError naming ``argument``."""
    if objects is None:
        return None
    if isinstance(objects, str) or not isinstance(objects, Sequence) or \
            not all(isinstance(o, str) for o in objects):
        raise DemonstrationError(f"must be a sequence of object names, got {objects!r:.60}",
                                 argument=argument)
    return tuple(objects)


def _start_footprints(footprints: object, order: tuple[str, ...]) -> NDArray[np.float64]:
    """The ``(N, 2)`` footprints of a start file's objects from the ``footprints`` argument."""
    if footprints is None or isinstance(footprints, Mapping):
        fp_map = check_names_known(check_footprints_arg(footprints), order, "footprints")
        return np.array([fp_map.get(o, default_footprint(o)) for o in order], dtype=np.float64)
    try:
        fps = np.asarray(footprints, dtype=np.float64)
    except (TypeError, ValueError):
        fps = np.zeros(0)
    if fps.shape != (len(order), 2) or not np.all(np.isfinite(fps)) or np.any(fps <= 0) \
            or np.any(fps > MAX_TABLE_SIZE):
        raise DemonstrationError(
            f"must be a mapping by name or ({len(order)}, 2) positive lengths of at most "
            f"{fmt(MAX_TABLE_SIZE)} m, got {footprints!r:.40}", argument="footprints")
    return fps
