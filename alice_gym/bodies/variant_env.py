"""The variants' per-episode handling: drawn physical properties, perturbed starts, another
block count (the variants themselves: :mod:`alice_gym.bodies.variants`).

:class:`VariantEnv`, the second layer of :class:`~alice_gym.bodies.env.JabberwockyEnv`,
draws and applies what a variant changes from episode to episode; each body's
``variants.py`` supplies its draw (``draw_properties``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.task import TaskEnv
from alice_gym.bodies.variants import jitter_bounds
from alice_gym.core import scenarios
from alice_gym.core.angles import wrap_angle
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.types import Scenario
from alice_gym.core.workspace import configuration_problems

__all__ = ["VariantEnv", "count_range", "count_scenario"]


def count_range(info: Any) -> tuple[int, int] | None:
    """``(low, high)`` block counts a family allows, from :func:`alice_gym.core.scenarios.family_info`.

    Accepts an ``n_objects`` attribute or key holding a ``(low, high)`` pair, a
    ``range`` or a sequence of counts; None when ``info`` gives none.
    """
    value = info.get("n_objects") if isinstance(info, dict) else getattr(info, "n_objects", None)
    if value is None:
        return None
    if isinstance(value, (int, np.integer)):
        return int(value), int(value)
    counts = [int(v) for v in (value if not isinstance(value, range) else (value[0], value[-1]))]
    return (min(counts), max(counts)) if counts else None


def count_scenario(scenario: Any, *, required: bool) -> Any:
    """TestCount: ``scenario``'s task family at another block count, or None where it has none.

    The count is the scenario's plus one, or minus one at the family's
    maximum, drawn with the same family parameters (:func:`alice_gym.core.scenarios.load`
    with ``n_objects``); so a TestCount environment has one block count and
    fixed spaces.

    Raises:
        ConfigurationError: ``required`` (TestCount itself) and the scenario is
            not from a family that allows another count.
    """

    sc = scenario
    if isinstance(scenario, str) and scenarios.is_spec(scenario):
        sc = scenarios.load(scenario)
    family = getattr(sc, "family", None) if isinstance(sc, Scenario) else None
    info_fn = getattr(scenarios, "family_info", None)
    span = count_range(info_fn(family)) if family is not None and info_fn is not None else None
    n = len(sc.demonstration.objects) if isinstance(sc, Scenario) else None  # type: ignore[attr-defined]
    count = None
    if span is not None and n is not None:
        count = n + 1 if n + 1 <= span[1] else n - 1
        if not span[0] <= count <= span[1]:
            count = None
    if count is None:
        if not required:
            return None
        where = (f"scenario {getattr(sc, 'name', scenario)!r:.60} ({n} blocks)" if n is not None
                 else f"{scenario!r:.60}")
        allowed = (f"allows {span[0]}..{span[1]}" if span is not None and span[1] > span[0]
                   else "has a fixed count")
        raise ConfigurationError(
            f"variant='TestCount' needs a task family that allows another number of blocks; "
            f"{where} {allowed}", argument="variant")
    params = dict(getattr(sc, "params", None) or {})
    params.pop("n_objects", None)
    loader: Any = scenarios.load  # families: load(family, seed=..., n_objects=...)
    return loader(str(family), n_objects=count, **params)


class VariantEnv(TaskEnv):
    """The variants layer: this episode's physical properties and perturbed start."""

    variant_aspects: frozenset[str]
    start_mode: str
    _fixed_start: NDArray[np.float64]
    _start: NDArray[np.float64]
    _default_properties: dict[str, NDArray[np.float64]]
    _properties: dict[str, NDArray[np.float64]]
    _demo_footprints: NDArray[np.float64]

    def _jitter_start(self, base: NDArray[np.float64]) -> NDArray[np.float64]:
        """TestJitter: ``base`` with each coordinate perturbed uniformly by at most
        :data:`~alice_gym.bodies.variants.JITTER_FRACTION` of its range, from ``self.np_random``.

        The result is collision-free, and feasible (see :meth:`sample_start`)
        whenever ``base`` itself is and ``require_feasible_start`` is set.
        """
        n = self.n_objects
        bounds = np.array(jitter_bounds(self.workspace.width, self.workspace.height))
        need_feasible = self.require_feasible_start and self._feasible(base)
        rng = self.np_random
        for _ in range(10_000):
            poses = base + rng.uniform(-1.0, 1.0, (n, 3)) * bounds
            poses[:, 2] = wrap_angle(poses[:, 2])
            if configuration_problems(poses, self.footprints, self.objects, self.workspace):
                continue
            if not need_feasible or self._feasible(poses):
                return poses
        raise ConfigurationError(
            "could not perturb the start into a collision-free, feasible one in 10,000 tries",
            argument="variant")

    def _draw_properties(self, footprint: bool, dynamics: bool) -> dict[str, NDArray[np.float64]]:
        """Hook: physical properties drawn from ``self.np_random`` for TestFootprint
        (``footprint``) and TestDynamics (``dynamics``), as the embodiment's
        ``physical_properties`` gives them; the platforms' environments define it."""
        raise ConfigurationError(f"{type(self).__name__} has no footprint or dynamics variants",
                                 argument="variant")

    def _draw_variant(self, base: NDArray[np.float64] | None) -> None:
        """Draw and apply this episode's physical properties (TestFootprint, TestDynamics).

        With a fixed ``base`` start, footprints are redrawn (up to 1,000
        times) until ``base`` is collision-free with them, and feasible when it
        is feasible with the demonstration's footprints.
        """
        footprint = "footprint" in self.variant_aspects
        dynamics = "dynamics" in self.variant_aspects
        if not (footprint or dynamics):
            return
        need_feasible = False
        if footprint and base is not None:
            self.footprints = self._demo_footprints.copy()
            need_feasible = self.require_feasible_start and self._feasible(base)
        for _ in range(1000):
            props = self._draw_properties(footprint, dynamics)
            self.footprints = np.asarray(props.get("footprints", self._demo_footprints),
                                         dtype=np.float64).copy()
            if not footprint or base is None or not (
                    configuration_problems(base, self.footprints, self.objects, self.workspace)
                    or (need_feasible and not self._feasible(base))):
                self._apply_properties(props)
                return
        raise ConfigurationError("could not draw block footprints that keep the start "
                                 "collision-free and feasible in 1,000 tries", argument="variant")

    def _apply_properties(self, props: dict[str, NDArray[np.float64]]) -> None:
        """Give the embodiment ``props`` (checked there) and keep them as this episode's."""
        self.embodiment.set_physical_properties(props)
        self._properties = {k: np.array(v, dtype=np.float64) for k, v in props.items()}
        self.footprints = np.asarray(self._properties.get("footprints", self._demo_footprints),
                                     dtype=np.float64).copy()

    @property
    def variant_properties(self) -> dict[str, NDArray[np.float64]]:
        """This episode's physical properties of the embodiment (new arrays; the
        embodiment's ``physical_properties`` keys): the defaults unless the
        variant draws footprints or dynamics."""
        return {k: v.copy() for k, v in self._properties.items()}

    @property
    def default_properties(self) -> dict[str, NDArray[np.float64]]:
        """The embodiment's default physical properties (new arrays), which
        TestFootprint and TestDynamics scale."""
        return {k: v.copy() for k, v in self._default_properties.items()}

    @property
    def episode_start(self) -> NDArray[np.float64]:
        """``(N, 3)`` this episode's imitator start (after any variant draw)."""
        return self._start.copy()

    @property
    def scenario_start(self) -> NDArray[np.float64]:
        """``(N, 3)`` the start the Demo variant uses (the scenario's, or the given array)."""
        return np.array(self._fixed_start, dtype=np.float64)
