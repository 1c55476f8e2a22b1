"""Classes of correspondence problems (report section 4.1, Table 2, after Nehaniv 2003).

A correspondence problem's class is fixed by *which aspects* of the model's
behaviour the metrics measure (a subset of actions, states and effects) and the
*granularity* of sub-goals (end, coarse or fine). Table 2 numbers the 24 classes
in this row order of aspect sets, each with end/coarse/fine in turn::

    none 0-2, effects 3-5, states 6-8, actions 9-11, states+effects 12-14,
    actions+effects 15-17, actions+states 18-20, actions+states+effects 21-23

This library's metrics measure effects only (report section 8), so its specs fall
in classes 3-5, or 0-2 when every object's metric is ``none``.
"""

from __future__ import annotations

import operator
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from alice_gym.core.errors import MetricSpecError, choices_text

if TYPE_CHECKING:
    from alice_gym.core.metrics import MetricSpec

__all__ = [
    "ASPECTS",
    "GRANULARITIES",
    "CLASS_TABLE",
    "correspondence_class",
    "class_aspects",
    "classify",
]

ASPECTS: tuple[str, ...] = ("actions", "states", "effects")
GRANULARITIES: tuple[str, ...] = ("end", "coarse", "fine")

# Aspect sets in the row order of Table 2.
_ROWS: tuple[frozenset[str], ...] = (
    frozenset(),
    frozenset({"effects"}),
    frozenset({"states"}),
    frozenset({"actions"}),
    frozenset({"states", "effects"}),
    frozenset({"actions", "effects"}),
    frozenset({"actions", "states"}),
    frozenset({"actions", "states", "effects"}),
)

#: Table 2 itself: ``CLASS_TABLE[c] == (aspects, granularity)`` for class ``c`` in 0..23.
CLASS_TABLE: tuple[tuple[frozenset[str], str], ...] = tuple(
    (row, g) for row in _ROWS for g in GRANULARITIES
)


def _check_granularity(granularity: Any) -> int:
    if not isinstance(granularity, str) or granularity not in GRANULARITIES:
        extra = (
            " ('custom' thresholds are not a class of Table 2: map them to the nearest preset)"
            if granularity == "custom"
            else ""
        )
        raise MetricSpecError(
            f"unknown granularity {granularity!r}; expected {choices_text(GRANULARITIES)}{extra}",
            argument="granularity",
        )
    return GRANULARITIES.index(granularity)


def correspondence_class(aspects: Iterable[str], granularity: str) -> int:
    """The Table 2 class (0..23) of metrics measuring ``aspects`` at ``granularity``.

    Args:
        aspects: any subset of :data:`ASPECTS` (duplicates allowed; a single string
            is taken as one aspect, e.g. ``"effects"``).
        granularity: one of :data:`GRANULARITIES`.

    Raises:
        MetricSpecError: for an unknown aspect or granularity (``"custom"``
            included), listing the valid choices.
    """
    if isinstance(aspects, str):
        items = [aspects]
    elif isinstance(aspects, Iterable):
        items = list(aspects)
    else:
        raise MetricSpecError(f"must be aspect names from {choices_text(ASPECTS)}, got "
                              f"{aspects!r:.40}", argument="aspects")
    for a in items:
        if a not in ASPECTS:
            raise MetricSpecError(
                f"unknown aspect {a!r}; expected {choices_text(ASPECTS)}", argument="aspects"
            )
    g = _check_granularity(granularity)
    return 3 * _ROWS.index(frozenset(items)) + g


def class_aspects(cls: int) -> tuple[frozenset[str], str]:
    """Inverse of :func:`correspondence_class`: ``(aspects, granularity)`` of class ``cls``.

    Raises:
        MetricSpecError: if ``cls`` is not an integer in 0..23.
    """
    try:
        k = operator.index(cls)
    except TypeError as exc:
        raise MetricSpecError(f"class must be an integer 0..23, got {cls!r}",
                              argument="cls") from exc
    if isinstance(cls, bool) or not 0 <= k < len(CLASS_TABLE):
        raise MetricSpecError(f"class must be an integer 0..23, got {cls!r}", argument="cls")
    return CLASS_TABLE[k]


def classify(spec: MetricSpec, granularity: str) -> int:
    """The Table 2 class of a :class:`~alice_gym.core.metrics.MetricSpec` at ``granularity``.

    Uses ``spec.aspects``: a spec with any term measures effects (classes 3-5);
    an all-``none`` spec measures nothing (classes 0-2).
    """
    aspects = getattr(spec, "aspects", None)
    if aspects is None:
        raise MetricSpecError(f"expected a MetricSpec, got {spec!r:.60}", argument="spec")
    return correspondence_class(aspects, granularity)
