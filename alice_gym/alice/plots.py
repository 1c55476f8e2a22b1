"""Library growth curves (report section 5): entries and mean metric against exposures.

:func:`load_run` reads a run folder written by ``alice-gym alice run``
(``record.csv`` and ``config.json``); :func:`group_runs` groups runs whose
configurations agree except for the seed; :func:`plot_growth` draws, for each
group, the mean over seeds with a band from the minimum to the maximum.
"""

from __future__ import annotations

import csv
import io
import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray

from alice_gym.core.errors import InputError
from alice_gym.core.io import load_json_file, read_bounded_bytes
from alice_gym.core.numeric import parse_integer, parse_number
from alice_gym.core.viz import check_figure_path, save_figure  # (selects the Agg backend)

__all__ = ["Run", "load_run", "group_runs", "plot_growth", "run_label"]

_NUMERIC = ("exposure", "library_size", "mean_metric", "final_metric")


@dataclass(frozen=True)
class Run:
    """One run folder: its configuration and its record's columns."""

    path: Path
    config: dict[str, Any]
    columns: dict[str, NDArray[np.float64]]


#: The largest run ``config.json`` read (a run's configuration is a few kB).
_MAX_CONFIG_BYTES = 16 * 2**20
#: The largest ``record.csv`` read (one short line per exposure).
_MAX_RECORD_BYTES = 256 * 2**20
#: The ``format`` of a run's ``config.json`` (checked when the field is present).
RUN_FORMAT = "alice-gym/alice-run"
#: Columns that hold counts (non-negative integers); the other numeric ones are metric values.
_COUNTS = ("exposure", "library_size")


def _record_value(text: str, column: str, path: Path, line: int) -> float:
    """One cell of ``record.csv``: a count, or a metric value (``nan`` where none was finite)."""
    if column in _COUNTS:
        count = parse_integer(text, column, path=path, line=line)
        if count < 0:
            raise InputError(f"{column}: must be >= 0, got {count}", path=path, line=line)
        return float(count)
    if text.strip().lower() == "nan":  # written for a non-finite metric value
        return float("nan")
    value = parse_number(text, column, path=path, line=line)
    if value < 0:
        raise InputError(f"{column}: a metric value must be >= 0, got {value:.6g}",
                         path=path, line=line)
    return value


def _read_record(rec: Path) -> dict[str, NDArray[np.float64]]:
    """The numeric columns of a ``record.csv`` (every row checked, with its line)."""
    data = read_bounded_bytes(rec, max_bytes=_MAX_RECORD_BYTES, error=InputError,
                              what="run record.csv")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"is not UTF-8 text (byte {exc.start})", path=rec) from None
    if "\0" in text:
        raise InputError("binary data, not a record CSV (NUL byte)", path=rec)
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows:
        raise InputError("is empty: no header and no exposures", path=rec)
    header = [h.strip() for h in rows[0]]
    missing = [c for c in _NUMERIC if c not in header]
    if missing:
        raise InputError(f"malformed record (columns {', '.join(_NUMERIC)} needed): missing "
                         f"{', '.join(map(repr, missing))}", path=rec, line=1)
    index = {c: header.index(c) for c in _NUMERIC}
    columns: dict[str, list[float]] = {c: [] for c in _NUMERIC}
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise InputError(f"expected {len(header)} comma-separated fields, got {len(row)}",
                             path=rec, line=line)
        for c in _NUMERIC:
            columns[c].append(_record_value(row[index[c]], c, rec, line))
        exposures = columns["exposure"]
        if len(exposures) > 1 and exposures[-1] <= exposures[-2]:
            raise InputError(f"exposure {exposures[-1]:.0f} does not follow exposure "
                             f"{exposures[-2]:.0f}: exposures must increase", path=rec, line=line)
    return {c: np.array(v, dtype=np.float64) for c, v in columns.items()}


def load_run(directory: str | PathLike[str]) -> Run:
    """Read ``record.csv`` and ``config.json`` from a run folder.

    ``record.csv`` needs the columns ``exposure`` and ``library_size``
    (non-negative integers, exposures increasing), ``mean_metric`` and
    ``final_metric`` (non-negative numbers or ``nan``), every row as wide as
    the header; numbers are read as everywhere else (:mod:`alice_gym.core.numeric`).
    ``config.json`` must be a JSON object (of format :data:`RUN_FORMAT`, version
    1, where it says).

    Raises:
        InputError: naming the file (and line) if one is missing or malformed.
    """
    d = Path(directory)
    rec, cfg = d / "record.csv", d / "config.json"
    for f in (rec, cfg):
        if not f.is_file():
            raise InputError("missing: not a run folder of 'alice-gym alice run'", path=f)
    config = load_json_file(cfg, error=InputError, max_bytes=_MAX_CONFIG_BYTES,
                            what="run config.json")
    if not isinstance(config, dict):
        raise InputError("must hold a JSON object", path=cfg)
    if "format" in config and config["format"] != RUN_FORMAT:
        raise InputError(f"'format' must be {RUN_FORMAT!r}, got {config['format']!r:.60}",
                         path=cfg)
    version = config.get("version", 1)
    if version != 1 or not isinstance(version, int) or isinstance(version, bool):
        raise InputError(f"unsupported version {version!r:.60} (this alice-gym reads version 1)",
                         path=cfg)
    columns = _read_record(rec)
    if not columns["exposure"].size:
        raise InputError("holds no exposures", path=rec)
    return Run(path=d, config=config, columns=columns)


def run_label(config: dict[str, Any]) -> str:
    """A short legend label: generator, history on or off, starts."""
    label = f"{config.get('generator', '?')}, {'history' if config.get('history') else 'no history'}"
    if config.get("random_starts"):
        label += ", random starts"
    return label


def group_runs(runs: Sequence[Run]) -> list[list[Run]]:
    """Group runs whose configurations are equal except for ``seed`` (first-seen order; the
    command line's ``arguments`` and the run's ``status`` are not compared)."""
    groups: dict[str, list[Run]] = {}
    for r in runs:
        key = json.dumps({k: v for k, v in r.config.items()
                          if k not in ("seed", "arguments", "status")}, sort_keys=True)
        groups.setdefault(key, []).append(r)
    return list(groups.values())


def _band(runs: list[Run], column: str) -> tuple[NDArray[np.float64], ...]:
    n = min(len(r.columns[column]) for r in runs)
    x = runs[0].columns["exposure"][:n]
    ys = np.stack([r.columns[column][:n] for r in runs])
    with warnings.catch_warnings():  # an all-nan exposure (no finite metric) stays nan, quietly
        warnings.simplefilter("ignore", RuntimeWarning)
        return x, np.nanmean(ys, axis=0), np.nanmin(ys, axis=0), np.nanmax(ys, axis=0)


def plot_growth(runs: Sequence[Run], out: str | PathLike[str]) -> list[list[Run]]:
    """Library size and mean metric against exposures, one line per group of seeds.

    Writes the figure to ``out`` (via :func:`alice_gym.core.viz.save_figure`) and
    returns the groups drawn.
    """
    if not runs:
        raise InputError("no runs to plot", argument="DIR")
    check_figure_path(out, argument="out")  # before drawing
    groups = group_runs(runs)
    fig, (ax_size, ax_metric) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for g in groups:
        seeds = len(g)
        label = run_label(g[0].config) + (f" ({seeds} seeds)" if seeds > 1 else "")
        for ax, column in ((ax_size, "library_size"), (ax_metric, "mean_metric")):
            x, mean, lo, hi = _band(g, column)
            (line,) = ax.plot(x, mean, label=label)
            if seeds > 1:
                ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
    ax_size.set_xlabel("exposure")
    ax_size.set_ylabel("library entries")
    ax_size.set_title("library growth")
    ax_metric.set_xlabel("exposure")
    for ax in (ax_size, ax_metric):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax_metric.set_ylabel("mean metric per sub-goal")
    ax_metric.set_title("imitation error")
    ax_metric.legend(fontsize="small")
    cfg = groups[0][0].config
    fig.suptitle(f"ALICE: {cfg.get('scenario', '')} on {cfg.get('platform', '')}, "
                 f"{cfg.get('metrics', '')}", fontsize="small")  # fmt: skip
    save_figure(fig, out)
    plt.close(fig)
    return groups
