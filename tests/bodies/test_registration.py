"""The one table of bodies: every other table derives from it, each body describes itself."""

from __future__ import annotations

import pytest

from alice_gym.bodies.embodiment import ASPECTS, Embodiment
from alice_gym.bodies.registration import (
    BODIES,
    ENV_IDS,
    PLATFORM_ENV_IDS,
    PLATFORMS,
    Body,
    env_class,
)


def test_tables_derive_from_bodies() -> None:
    assert ENV_IDS == {b.env_id: b.entry_point for b in BODIES}
    assert PLATFORMS == {b.platform: b.entry_point for b in BODIES}
    assert list(PLATFORMS) == sorted(PLATFORMS)
    assert list(ENV_IDS) == sorted(ENV_IDS)
    assert list(PLATFORM_ENV_IDS) == [b.platform for b in BODIES]


@pytest.mark.parametrize("body", BODIES, ids=lambda b: b.platform)
def test_each_body_describes_itself(body: Body) -> None:
    cls = env_class(body.platform)
    emb = cls.embodiment_class
    assert issubclass(emb, Embodiment)
    assert emb.name == body.platform
    assert emb.aspects <= frozenset(ASPECTS)
    assert emb.plot_style in ("blocks", "robots")
    assert emb.effect_frame in ("world", "imitator")
    assert cls.controls[-1] == "commands"
