"""The ALICE framework (report section 5): correspondence library, history, generating mechanisms.

* :class:`CorrespondenceLibrary` -- entries keyed by what the imitator perceives
  of the model (and optionally of itself), holding corresponding action
  sequences (5.1).
* :class:`KeyBuilder` -- which percepts form the key: configuration, not code.
* :class:`History`, :class:`HistoryMechanism` -- the imitator's own performed
  actions and their effects, mined for sequences that improve the library (5.4).
* :class:`GeneratingMechanism`, :mod:`alice_gym.alice.generators` -- the
  interchangeable generating mechanisms (5.3): ``analytic``, ``random``,
  ``random_search`` and any registered one.
* :func:`run`, :class:`LoopConfig`, :class:`Record` -- the loop of repeated
  exposures, its settings and its per-exposure record.
* :class:`ImitationEnv` -- what the loop and the mechanisms need of an
  environment (:mod:`alice_gym.alice.protocol`).
"""

from __future__ import annotations

from alice_gym.alice.generators import GeneratingMechanism, Situation
from alice_gym.alice.history import History, HistoryMatches, HistoryMechanism
from alice_gym.alice.keys import KeyBuilder
from alice_gym.alice.library import ActionSequence, CorrespondenceLibrary, Entry
from alice_gym.alice.loop import EffectKey, LoopConfig, Record, run
from alice_gym.alice.protocol import ImitationEnv

__all__ = [
    "ActionSequence",
    "CorrespondenceLibrary",
    "EffectKey",
    "Entry",
    "GeneratingMechanism",
    "History",
    "HistoryMatches",
    "HistoryMechanism",
    "ImitationEnv",
    "KeyBuilder",
    "LoopConfig",
    "Record",
    "Situation",
    "run",
]
