"""What the sub-commands of ``alice-gym`` share: the source of a demonstration and path checks."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from alice_gym.core import scenarios
from alice_gym.core.demonstration import Demonstration, read_start_csv
from alice_gym.core.errors import ConfigurationError, InputError, choices_text

__all__ = ["Source", "check_path_argument", "resolve_source"]


class Source:
    """A demonstration plus an imitator start and workspace, from a scenario or files."""

    def __init__(self, name: str, demonstration: Any, start: np.ndarray, workspace: Any,
                 metrics: tuple[str, ...] = (), granularity: str | None = None) -> None:
        self.name = name
        self.demonstration = demonstration
        self.start = start
        self.workspace = workspace
        self.metrics = metrics
        self.granularity = granularity


def check_path_argument(value: str | None, argument: str, what: str) -> None:
    """Reject an empty (or blank) path, naming ``argument``; ``what`` says what is expected.

    ``Path("")`` is the current folder, so an empty argument would otherwise
    be read as a directory and reported as one.
    """
    if value is not None and not value.strip():
        raise ConfigurationError(f"is an empty path; give {what}", argument=argument)


def resolve_source(spec: str, start: str | None = None, *,
                   argument: str = "DEMO_OR_SCENARIO") -> Source:
    """Turn ``DEMO_OR_SCENARIO`` (and an optional ``--start`` CSV) into a :class:`Source`.

    A bundled scenario name wins over a file of the same name.  Without
    ``--start``, a scenario uses its own imitator start and a plain
    demonstration starts the imitator at the demonstration's first frame.
    ``argument`` names the positional argument in errors (an empty ``spec``
    or ``start`` is an error naming ``argument`` or ``--start``).
    """
    check_path_argument(spec, argument, "a demonstration file or a bundled scenario "
                        f"({choices_text(scenarios.names())})")
    check_path_argument(start, "--start", "a start configuration CSV (object,x,y,theta)")
    if spec in scenarios.names() or scenarios.is_spec(spec):  # a bundled name or family spec
        sc = scenarios.load(spec)
        demo = sc.demonstration
        src = Source(spec, demo, np.asarray(sc.imitator_start), sc.workspace, tuple(sc.metrics),
                     sc.granularity)
    else:
        path = Path(spec)
        if not path.exists():
            raise InputError(
                "no such demonstration file, and not a bundled scenario "
                f"({choices_text(scenarios.names())})",
                path=spec,
            )
        demo = Demonstration.load(path)
        src = Source(path.stem, demo, demo.poses[0].copy(), demo.workspace)
    if start is not None:
        names: tuple[str, ...] = tuple(src.demonstration.objects)
        objects, poses = read_start_csv(start, objects=names)
        order = [list(objects).index(o) for o in names]
        src.start = np.asarray(poses)[order]
    return src
