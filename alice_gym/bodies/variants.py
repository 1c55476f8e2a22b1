"""Named test variants of the environments (MAGICAL-style Demo and Test contexts).

A variant fixes what changes from episode to episode beyond the
demonstration: the imitator's start, the blocks' (or robots') sizes, their
masses and frictions, or the number of blocks.  Every per-episode draw comes
from the environment's ``np_random`` (seeded by ``reset(seed=...)``) and is
part of :meth:`~alice_gym.bodies.env.JabberwockyEnv.get_state`.

| variant | what changes | range |
|---|---|---|
| ``"Demo"`` | nothing: the demonstration's imitator start (the default) | - |
| ``"TestStart"`` | a random collision-free, feasible start per episode (``imitator_start="random"``) | the table, :data:`~alice_gym.bodies.env.JabberwockyEnv.start_margin` from its edges |
| ``"TestFootprint"`` | block sizes per episode (manipulator: each side of each block; robots: the side of all robots) | sides x :data:`~alice_gym.bodies.manipulator.variants.FOOTPRINT_SCALE` (manipulator), :data:`~alice_gym.bodies.robots.variants.ROBOT_SIZE` m (robots) |
| ``"TestDynamics"`` | masses and frictions per episode (manipulator: block masses and sliding frictions, the table's friction; robots: masses, wheel grip and body friction) | masses x :data:`MASS_SCALE` (log-uniform); see each body's ``DYNAMICS_RANGES`` (:mod:`alice_gym.bodies.manipulator.variants`, :mod:`alice_gym.bodies.robots.variants`) |
| ``"TestJitter"`` | the demonstration's imitator start perturbed per episode | each of x, y, theta by at most :data:`JITTER_FRACTION` (5%) of its range (table width, height, 2 pi) |
| ``"TestCount"`` | another number of blocks: the scenario's family at N + 1 blocks (N - 1 at the family's maximum), fixed at construction | the family's ``n_objects`` range |
| ``"TestAll"`` | TestStart (which subsumes TestJitter), TestFootprint, TestDynamics, and TestCount where the family allows it | as above |

Each body's folder holds its ranges and its draw (``variants.py``:
``draw_properties``); this module holds what the variants share.

Draw order within one ``reset``: footprints, then dynamics, then the start,
so that a start is always checked against the footprints of its episode.
"""

from __future__ import annotations

import math
from typing import Any

from alice_gym.core.errors import ConfigurationError, choices_text

__all__ = [
    "VARIANTS",
    "VARIANT_ASPECTS",
    "MASS_SCALE",
    "JITTER_FRACTION",
    "START_VARIANTS",
    "check_variant",
    "variant_start_mode",
    "jitter_bounds",
]

#: Every variant name, the default first.
VARIANTS = ("Demo", "TestStart", "TestFootprint", "TestDynamics", "TestJitter", "TestCount",
            "TestAll")
#: What each variant changes: ``start`` (random start), ``jitter`` (perturbed start),
#: ``footprint``, ``dynamics``, ``count``.
VARIANT_ASPECTS: dict[str, frozenset[str]] = {
    "Demo": frozenset(),
    "TestStart": frozenset({"start"}),
    "TestFootprint": frozenset({"footprint"}),
    "TestDynamics": frozenset({"dynamics"}),
    "TestJitter": frozenset({"jitter"}),
    "TestCount": frozenset({"count"}),
    "TestAll": frozenset({"start", "footprint", "dynamics", "count"}),
}
#: Variants that decide the imitator start, and the ``imitator_start`` they mean.
START_VARIANTS = {"Demo": "scenario", "TestStart": "random", "TestJitter": "scenario",
                  "TestAll": "random"}

#: TestDynamics: every block's (robot's) mass is its default times a factor drawn
#: log-uniformly from this range.
MASS_SCALE = (0.5, 2.0)
#: TestJitter: the largest perturbation of each start coordinate, as a fraction of
#: its range (x: the table's width, y: its height, theta: 2 pi).
JITTER_FRACTION = 0.05


def check_variant(variant: Any) -> str | None:
    """``variant`` checked: None or one of :data:`VARIANTS`.

    Raises:
        ConfigurationError: naming ``variant`` and the valid choices.
    """
    if variant is None or (isinstance(variant, str) and variant in VARIANTS):
        return variant
    raise ConfigurationError(f"unknown variant {variant!r:.60}; valid: {choices_text(VARIANTS)} "
                             "or None (Demo)", argument="variant")


def variant_start_mode(variant: str | None, imitator_start: Any) -> Any:
    """The effective ``imitator_start`` of a ``(variant, imitator_start)`` pair.

    ``imitator_start=None`` means "the variant's" (``"scenario"`` without a
    variant).  A variant that decides the start (:data:`START_VARIANTS`)
    returns ``"random"``, ``"scenario"`` or ``"jitter"``; the others keep the
    given ``imitator_start``.

    Raises:
        ConfigurationError: ``imitator_start`` contradicts a variant that
            decides the start (the message names both arguments).
    """
    if variant not in START_VARIANTS:
        return "scenario" if imitator_start is None else imitator_start
    own = START_VARIANTS[variant]
    if imitator_start is not None and not (isinstance(imitator_start, str)
                                           and imitator_start == own):
        shown = (repr(imitator_start) if isinstance(imitator_start, str)
                 else f"an array {getattr(imitator_start, 'shape', '')}")
        raise ConfigurationError(
            f"variant={variant!r} sets the imitator start (imitator_start={own!r}"
            f"{', perturbed' if variant == 'TestJitter' else ''}); it conflicts with "
            f"imitator_start={shown}: give one of the two arguments (variants that leave the "
            f"start to imitator_start: "
            f"{choices_text(v for v in VARIANTS if v not in START_VARIANTS)})",
            argument="variant")
    return "jitter" if variant == "TestJitter" else own


def jitter_bounds(width: float, height: float) -> tuple[float, float, float]:
    """The largest TestJitter offsets ``(dx [m], dy [m], dtheta [rad])`` on a table."""
    return (JITTER_FRACTION * width, JITTER_FRACTION * height, JITTER_FRACTION * 2.0 * math.pi)
