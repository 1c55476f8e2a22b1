"""The alice-gym suite, version 1: the benchmark's canonical grid.

One function, :func:`canonical_grid`, lists every cell a paper means when it
reports "the alice-gym suite v1": task family x embodiment (environment id) x
variant x metric spec.

* Families: every family of :func:`alice_gym.core.scenarios.families` (the
  report's two runs when the scenarios module has no families), each at its
  default parameters (``scenarios.load(family)``).
* Embodiments: ``Jabberwocky-Manipulator-v0`` and ``Jabberwocky-Robots-v0``.
* Variants: every name of :data:`alice_gym.bodies.variants.VARIANTS`, except
  ``TestCount`` for a family with a fixed block count.
* Metric specs: the family's intended spec (``scenario.intended_metrics``)
  where it declares one, else every spec the report uses with it
  (``scenario.metrics``, report section 10).  On the robots, which match
  displacement only (report 9.4.1), each spec keeps its displacement terms;
  duplicates are dropped.

The grid is ordered (family, environment id, variant, metric spec) as listed
above and is the same on every call and machine.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from alice_gym.bodies.registration import ENV_IDS, load
from alice_gym.bodies.variant_env import count_range
from alice_gym.bodies.variants import VARIANTS
from alice_gym.core import scenarios
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.metrics import parse_metrics

__all__ = ["SUITE_NAME", "SUITE_VERSION", "SUITE_ENV_IDS", "SuiteEntry", "canonical_grid"]

#: The name a paper cites.
SUITE_NAME = "alice-gym suite"
#: Its version: a change to the grid's definition is a new version.
SUITE_VERSION = 1
#: The embodiments of the grid, as environment ids: written out, not derived from the table of
#: bodies, because they define version 1 (a new body enters the grid with a new version).
SUITE_ENV_IDS = ("Jabberwocky-Manipulator-v0", "Jabberwocky-Robots-v0")


@dataclass(frozen=True)
class SuiteEntry:
    """One cell of the canonical grid.

    Attributes:
        family: the task family (a name :func:`alice_gym.core.scenarios.load` accepts).
        env_id: the Gymnasium environment id (the embodiment).
        variant: one of :data:`alice_gym.bodies.variants.VARIANTS`.
        metrics: the metric spec string (``metrics=`` of the environment).
    """

    family: str
    env_id: str
    variant: str
    metrics: str

    def __post_init__(self) -> None:
        for name in ("family", "env_id", "variant", "metrics"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise ConfigurationError(f"must be a non-empty string, got {value!r:.40}",
                                         argument=name)
        if self.env_id not in SUITE_ENV_IDS:
            raise ConfigurationError(f"unknown env_id {self.env_id!r}; valid: "
                                     f"{choices_text(SUITE_ENV_IDS)}", argument="env_id")
        if self.variant not in VARIANTS:
            raise ConfigurationError(f"unknown variant {self.variant!r}; valid: "
                                     f"{choices_text(VARIANTS)}", argument="variant")

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``gym.make(self.env_id, **...)`` for this cell."""
        return {"scenario": self.family, "variant": self.variant, "metrics": self.metrics}


def _families() -> list[str]:
    """The suite's families: ``scenarios.families()``, else the report's two runs."""
    listing = getattr(scenarios, "families", None)
    if listing is None:
        return ["report-run1", "report-run2"]
    return [str(f) for f in listing()]


def _allows_count(family: str) -> bool:
    """Whether ``family`` allows more than one block count (TestCount applies)."""
    info_fn = getattr(scenarios, "family_info", None)
    if info_fn is None:
        return False
    span = count_range(info_fn(family))
    return span is not None and span[1] > span[0]


def _displacement_only(spec: str) -> str:
    """``spec`` with its displacement terms only (``none`` for an object left without any)."""
    named = [part.split("=", 1)[0].strip() for part in spec.split(",") if "=" in part]
    objects = tuple(named) if named else ("a", "b", "c")
    parsed = parse_metrics(spec, objects)
    texts = ["+".join(t.to_string() for t in om.displacement_terms) or "none"
             for om in parsed.per_object]
    if not named:
        return texts[0]
    return ",".join(f"{name}={text}" for name, text in zip(parsed.objects, texts))


def _family_specs(family: str) -> list[str]:
    """The family's metric specs in the grid: its intended spec, else the report's specs."""
    info_fn = getattr(scenarios, "family_info", None)
    intended = getattr(info_fn(family), "intended_metrics", "") if info_fn is not None else ""
    if intended:
        return [str(intended)]
    scenario = scenarios.load(family)
    intended = getattr(scenario, "intended_metrics", "")
    return [str(intended)] if intended else [str(s) for s in scenario.metrics]


def _specs(specs: list[str], env_id: str) -> list[str]:
    """The grid's specs on one embodiment (displacement terms only where its body, built
    with its defaults, cannot match orientation)."""
    if "orientation" not in load(ENV_IDS[env_id]).embodiment_class.aspects:
        specs = [_displacement_only(s) for s in specs]
    return list(dict.fromkeys(specs))


def canonical_grid() -> list[SuiteEntry]:
    """The alice-gym suite v1: every (family, environment id, variant, metric spec) cell.

    See the module docstring for the definition.  ``len(canonical_grid())``
    and its order are stable for a given set of families; each entry's
    :meth:`SuiteEntry.env_kwargs` makes its environment.
    """
    grid: list[SuiteEntry] = []
    for family in _families():
        family_specs = _family_specs(family)
        count = _allows_count(family)
        variants = [v for v in VARIANTS if v != "TestCount" or count]
        for env_id in SUITE_ENV_IDS:
            specs = _specs(family_specs, env_id)
            for variant in variants:
                for spec in specs:
                    grid.append(SuiteEntry(family, env_id, variant, spec))
    return grid
