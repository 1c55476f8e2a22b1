"""Training options that were removed, and the one check that refuses them.

An option is removed when its runs measured no gain; the notes file named in
:data:`REMOVED_OPTIONS` records what it was, the runs and their figures.  A
configuration that still holds one (an entry of ``agents/hyperparams/<algo>.yml``,
a ``--hyperparams`` override, a run's ``config.json``, ``--per-block-kwargs``)
is refused by :func:`removed_option` with one line naming the option and that
file.  A run's ``config.json`` written before the removal may hold a removed
per-block option at the value that meant "off"; it still loads, read as
without it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

__all__ = ["Removed", "REMOVED_OPTIONS", "removed_option", "without_removed"]

_LOW_LEVEL = "docs/notes/2026-12-learned-low-level-manipulator.md"
_NO_OFF = object()  # the option had no "off" value that an old config.json could hold


class Removed(NamedTuple):
    """Where a removed option's measurements are recorded, and the value that meant "off"."""

    notes: str
    off: Any = _NO_OFF


#: each removed option (the per-block view's options by their ``agents.zoo.PerBlockView`` name;
#: ``bc_steps`` a hyperparameter of the entry) and where its measurements are recorded
REMOVED_OPTIONS: dict[str, Removed] = {
    "suction": Removed(_LOW_LEVEL, "threshold"),
    "release_noise": Removed(_LOW_LEVEL),
    "lift": Removed(_LOW_LEVEL, 0.0),
    "auto_release": Removed(_LOW_LEVEL, 0.0),
    "release_goal": Removed(_LOW_LEVEL, 0.0),
    "hold_cost": Removed(_LOW_LEVEL, 0.0),
    "bc_steps": Removed(_LOW_LEVEL),
}


def _lookup(key: str) -> Removed | None:
    """The table's row for ``key``, also under its old ``per_block_<option>`` spelling."""
    found = REMOVED_OPTIONS.get(key)
    if found is None and key.startswith("per_block_"):
        found = REMOVED_OPTIONS.get(key.removeprefix("per_block_"))
    return found


def removed_option(options: Mapping[Any, Any], *, allow_off: bool = False) -> str | None:
    """The one-line message for the first removed option among ``options``' keys, or None.

    With ``allow_off`` (a run's ``config.json``), a removed option held at its
    "off" value is not reported.
    """
    for key, value in sorted(((str(k), v) for k, v in options.items()), key=lambda kv: kv[0]):
        found = _lookup(key)
        if found is None or (allow_off and found.off is not _NO_OFF and value == found.off):
            continue
        return f"{key} was removed; its measurements are recorded in {found.notes}"
    return None


def without_removed(options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` without the removed ones held at their "off" values (call
    :func:`removed_option` with ``allow_off=True`` first)."""
    return {k: v for k, v in options.items() if _lookup(str(k)) is None}
