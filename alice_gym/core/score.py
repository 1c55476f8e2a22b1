"""The benchmark's episode score: one number in [0, 1] per episode.

The score of an episode is the fraction of its sub-goals achieved::

    score = subgoals_achieved / n_subgoals

so it is 1.0 exactly when the episode succeeds (every sub-goal achieved) and
0.0 when none was.  The environments write it into ``info["score"]`` at every
episode end, and :func:`alice_gym.evaluate` averages it over episodes.

**Stability.**  The definition is versioned: :data:`SCORE_VERSION` is 1 and
stays 1 for as long as the formula above is the score.  Any change to the
definition (a new weighting of sub-goals, partial credit for metric values)
gets a new version number, recorded with every figure
(``alice_gym.evaluate``'s JSON carries ``score_version``), so that scores
reported under different definitions are never compared by mistake.
"""

from __future__ import annotations

import numbers
from typing import Any

from alice_gym.core.errors import ConfigurationError

__all__ = ["episode_score", "SCORE_VERSION"]

#: Version of the score's definition (see the module docstring); bumped on any change.
SCORE_VERSION = 1


def _count(value: Any, argument: str, minimum: int) -> int:
    """``value`` as an int >= ``minimum`` (numpy integers accepted, booleans not)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ConfigurationError(f"must be an integer >= {minimum}, got {value!r}",
                                 argument=argument)
    return int(value)


def episode_score(subgoals_achieved: int, n_subgoals: int) -> float:
    """The episode's score: the fraction of its sub-goals achieved, in [0, 1].

    1.0 exactly when ``subgoals_achieved == n_subgoals`` (the episode
    succeeded), 0.0 when none was achieved.  Stable: see :data:`SCORE_VERSION`.

    Args:
        subgoals_achieved: sub-goals achieved in the episode, ``0..n_subgoals``.
        n_subgoals: the episode's number of sub-goals, at least 1.

    Raises:
        ConfigurationError: an argument that is not an integer in its range.
    """
    n = _count(n_subgoals, "n_subgoals", 1)
    k = _count(subgoals_achieved, "subgoals_achieved", 0)
    if k > n:
        raise ConfigurationError(f"must be <= n_subgoals ({n}), got {k}",
                                 argument="subgoals_achieved")
    return 1.0 if k == n else k / n
