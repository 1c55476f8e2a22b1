"""The manipulator's variant ranges and draws (the variants: :mod:`alice_gym.bodies.variants`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.manipulator.embodiment import MAX_BLOCK_SIZE
from alice_gym.bodies.variants import MASS_SCALE

__all__ = ["FOOTPRINT_SCALE", "DYNAMICS_RANGES", "draw_properties"]

#: TestFootprint: each side of each block is scaled by a factor drawn uniformly from this
#: range (its mass follows, at the same density).
FOOTPRINT_SCALE = (0.75, 1.25)
#: TestDynamics: the other drawn quantities (uniform): name -> (low, high).
#: ``block_friction`` (per block) and ``table_friction`` are MuJoCo sliding friction
#: coefficients (a contact uses the larger of its two geoms'; defaults 0.45 and 0.5).
DYNAMICS_RANGES: dict[str, tuple[float, float]] = {
    "block_friction": (0.3, 0.9),
    "table_friction": (0.3, 0.9),
}


def draw_properties(rng: np.random.Generator, n: int, defaults: dict[str, NDArray[np.float64]],
                    footprint: bool, dynamics: bool) -> dict[str, NDArray[np.float64]]:
    """One episode's physical properties of ``n`` blocks, drawn from ``rng`` around ``defaults``
    (the embodiment's ``physical_properties``, new arrays that this function may change).

    TestFootprint (``footprint``): each side of each block times a uniform factor in
    :data:`FOOTPRINT_SCALE` (the mass follows at the same density); TestDynamics
    (``dynamics``): each mass times a log-uniform factor in
    :data:`~alice_gym.bodies.variants.MASS_SCALE`, block and table frictions of
    :data:`DYNAMICS_RANGES` (uniform).
    """
    props = defaults
    demo_footprints = defaults["footprints"]
    if footprint:
        scale = rng.uniform(*FOOTPRINT_SCALE, (n, 2))
        props["footprints"] = np.minimum(props["footprints"] * scale, MAX_BLOCK_SIZE)
        props["masses"] = props["masses"] * (props["footprints"].prod(axis=1)
                                             / demo_footprints.prod(axis=1))
    if dynamics:
        lo, hi = MASS_SCALE
        props["masses"] = props["masses"] * np.exp(rng.uniform(math.log(lo), math.log(hi), n))
        props["block_friction"] = rng.uniform(*DYNAMICS_RANGES["block_friction"], n)
        props["table_friction"] = np.array(rng.uniform(*DYNAMICS_RANGES["table_friction"]))
    return props
