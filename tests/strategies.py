"""Shared test helpers: hypothesis strategies for JSON documents and demonstration builders.

``tests/conftest.py`` puts this folder on ``sys.path``, so any test module imports them
with ``from strategies import ...``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from hypothesis import strategies as st

from alice_gym.core.angles import wrap_angle
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.metrics import similarity_transform
from alice_gym.core.scenarios import min_jerk

# --------------------------------------------------------------------------- JSON documents


def json_paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value inside a JSON document."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += json_paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += json_paths(v, (*prefix, i))
    return out


def json_values(samples: Sequence[Any]) -> st.SearchStrategy[Any]:
    """JSON-like values (and a few that JSON cannot hold) nested up to six leaves, with
    ``samples`` among the leaves."""
    return st.recursive(
        st.none() | st.booleans() | st.floats() | st.text(max_size=6)
        | st.integers(-(10**30), 10**30) | st.sampled_from(list(samples)),
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                    max_size=3),
        max_leaves=6,
    )  # fmt: skip


# --------------------------------------------------------------------------- demonstrations


OBJECTS = ("red", "green", "blue")
FOOTPRINTS = np.array([[0.04, 0.03]] * 3)
RATE = 240.0


def demo_from(start: np.ndarray, end: np.ndarray, objects=OBJECTS, noise=None) -> Demonstration:
    """Objects rest at ``start`` for 0.4 s, move (all together) to ``end`` in 0.8 s, rest 0.4 s."""
    t = np.arange(int(1.6 * RATE) + 1) / RATE
    s = min_jerk((t - 0.4) / 0.8)[:, None, None]
    turn = np.asarray(wrap_angle(end[:, 2] - start[:, 2]))
    delta = np.concatenate([end[:, :2] - start[:, :2], turn[:, None]], axis=1)
    poses = start[None] + s * delta[None]
    if noise is not None:
        rng = np.random.default_rng(noise)
        poses = poses + rng.normal(0.0, 1.0, poses.shape) * [0.0008, 0.0008, math.radians(0.15)]
    poses[..., 2] = wrap_angle(poses[..., 2])
    return Demonstration(tuple(objects), t, poses, FOOTPRINTS[:len(objects)])


def scattered(rng: np.random.Generator) -> np.ndarray:
    """Three blocks in distinct cells of a 3 x 3 grid over the middle of the table."""
    cells = rng.choice(9, size=3, replace=False)
    xy = np.array([[0.14 + 0.11 * (c % 3), 0.14 + 0.11 * (c // 3)] for c in cells])
    xy += rng.uniform(-0.015, 0.015, xy.shape)
    return np.column_stack([xy, rng.uniform(-math.pi, math.pi, 3)])


def make_task(metric: str, angular: str, k: int, seed: int):
    """``k`` demonstrations of red moved under ``metric`` + ``angular`` (the others stay)."""
    rng = np.random.default_rng(seed)
    delta = rng.uniform(0.05, 0.08) * np.array([math.cos(a := rng.uniform(-math.pi, math.pi)),
                                                 math.sin(a)])
    place = np.array([0.25, 0.25]) + rng.uniform(-0.03, 0.03, 2)
    turn = math.radians(rng.uniform(30, 90)) * rng.choice([-1, 1])
    heading = rng.uniform(-math.pi, math.pi)
    starts = [scattered(rng) for _ in range(k)]
    demos = []
    for j, s in enumerate(starts):
        e = s.copy()
        sign = -1.0 if j % 2 else 1.0  # the mirror metrics alternate (k == 2 only)
        if metric == "absolute_displacement":
            e[0, :2] = place
        elif metric == "relative_displacement":
            e[0, :2] = s[0, :2] + delta
        elif metric == "mirror_displacement":
            e[0, :2] = s[0, :2] + sign * delta
        elif metric == "relative_position":  # red's place relative to green and blue
            a, b = similarity_transform(starts[0][1:, :2], s[1:, :2])
            z = a * complex(*(starts[0][0, :2] + delta)) + b
            e[0, :2] = [z.real, z.imag]
        if angular == "orientation":
            e[0, 2] = heading
        elif angular == "rotation":
            e[0, 2] = s[0, 2] + turn
        elif angular == "mirror_rotation":
            e[0, 2] = s[0, 2] + sign * turn
        demos.append(demo_from(s, e))
    return demos
