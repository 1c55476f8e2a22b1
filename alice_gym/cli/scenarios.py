"""``alice-gym scenarios``: list every scenario family with its parameters.

Each family is printed as its name, the intended metric spec, the
granularity and the description, then one line per parameter with its
default and valid values, e.g.::

    line-up   intended: relative_position+rotation   granularity: coarse
      The blocks are placed one at a time in a row ...
      seed            default 0         [0, 4294967295]  seeds the layout and the sensor noise
      n_objects       default 4         [3, 5]           number of blocks
      ...

Any family loads by name or spec string wherever a scenario is taken:
``alice_gym.scenarios.load("line-up:seed=3,n_objects=4")``.
"""

from __future__ import annotations

import sys
import textwrap
from typing import TextIO

from alice_gym.core import scenarios

__all__ = ["format_families", "print_families"]


def format_families(width: int = 100) -> str:
    """The text ``alice-gym scenarios`` prints: every family and its parameters."""
    lines = ["Scenario families (load by name or spec string, e.g. 'line-up:seed=3,n_objects=4'):",
             ""]
    for info in scenarios.families().values():
        kind = "generated" if info.generated else "bundled (the report's)"
        lines.append(f"{info.name}   intended: {info.intended_metrics}   "
                     f"granularity: {info.granularity}   {kind}")
        lines += textwrap.wrap(info.description, width=width, initial_indent="  ",
                               subsequent_indent="  ")
        for p in info.parameters:
            default = p.text(p.default)
            lines.append(f"  {p.name:<15} default {default:<9} {p.range_text():<16} {p.doc}"
                         .rstrip())
        lines.append("")
    return "\n".join(lines)


def print_families(out: TextIO | None = None) -> int:
    """Print :func:`format_families` to ``out`` (default stdout); returns exit status 0."""
    print(format_families(), file=out if out is not None else sys.stdout)
    return 0
