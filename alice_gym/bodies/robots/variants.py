"""The robots' variant ranges and draws (the variants: :mod:`alice_gym.bodies.variants`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.variants import MASS_SCALE

__all__ = ["ROBOT_SIZE", "DYNAMICS_RANGES", "draw_properties"]

#: TestFootprint: the side of the (square) robots in metres, uniform.  At most 5 cm, so
#: that a robot always lies within its block's footprint (at least 5 cm wide), against
#: which starts and targets are checked.
ROBOT_SIZE = (0.03, 0.05)
#: TestDynamics: the other drawn quantities (uniform): name -> (low, high).
#: ``wheel_friction`` (per robot; traction ``mu m g``, default 0.8) and ``body_friction``
#: (per robot, robot-robot and robot-edge contacts, default 0.3).
DYNAMICS_RANGES: dict[str, tuple[float, float]] = {
    "wheel_friction": (0.5, 1.0),
    "body_friction": (0.1, 0.6),
}


def draw_properties(rng: np.random.Generator, n: int, defaults: dict[str, NDArray[np.float64]],
                    footprint: bool, dynamics: bool) -> dict[str, NDArray[np.float64]]:
    """One episode's physical properties of ``n`` robots, drawn from ``rng`` around ``defaults``
    (the embodiment's ``physical_properties``, new arrays that this function may change).

    TestFootprint (``footprint``): one robot side for all robots, uniform in
    :data:`ROBOT_SIZE`; TestDynamics (``dynamics``): per robot the mass times a
    log-uniform factor in :data:`~alice_gym.bodies.variants.MASS_SCALE`, and the wheel
    and body frictions of :data:`DYNAMICS_RANGES` (uniform).
    """
    props = defaults
    if footprint:
        props["size"] = np.array(rng.uniform(*ROBOT_SIZE))
    if dynamics:
        lo, hi = MASS_SCALE
        props["masses"] = props["masses"] * np.exp(rng.uniform(math.log(lo), math.log(hi), n))
        props["wheel_friction"] = rng.uniform(*DYNAMICS_RANGES["wheel_friction"], n)
        props["body_friction"] = rng.uniform(*DYNAMICS_RANGES["body_friction"], n)
    return props
