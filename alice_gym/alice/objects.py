"""Per-object keys: library entries that carry from one demonstration to the next (report 5.1).

A whole-scene key (:class:`~alice_gym.alice.loop.EffectKey`) concatenates every
object's effect, so two demonstrations share an entry only where every object's
effect agrees.  With ``key_mode="object"`` the ALICE loop keys each object
apart instead:

* the key of object ``i`` at a sub-goal is the effect it needs: from its pose
  now to its metric target (the model's effect, for a relative metric), in the
  frame the body's effects carry over in (:attr:`Embodiment.effect_frame`:
  the table's for the arm, the robot's own at the sub-goal's start for the
  robots), encoded as :class:`~alice_gym.alice.keys.KeyBuilder` encodes one
  object's ``model_effect`` (``dx, dy`` in metres; the turn as ``angle_scale *
  (cos, sin)``).  An aspect the object's metric ignores counts as no change
  (no turn where only the position is scored);
* a sub-goal that moves several objects is looked up object by object, so
  the order of the objects and the rest of the scene do not matter;
* an entry stores one object's part of the commands (the command layer's
  :meth:`~alice_gym.bodies.commands.CommandLayer.split`: the arm's ``(dx, dy,
  dtheta)`` of a pick-and-place, a robot's own way-point), and
  :meth:`~alice_gym.bodies.commands.CommandLayer.compose` re-targets it to the
  object it is applied to (the arm's ``select``, the robot's slot);
* an entry created from the generating mechanism's proposal is keyed by the
  effect the part *had* on its object when executed (its true effect, so that a
  later lookup finds it only where it applies), and a part that did not reach
  the object's target is stored all the same: it is what that part does.

Per-object keys need a command layer that splits actions per object (both
bodies at ``control="commands"``); the history mechanism then mines each
object's own part of the performed commands (:meth:`ObjectKeys.record`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.alice.history import History
from alice_gym.alice.keys import KeyBuilder
from alice_gym.alice.library import ActionSequence, CorrespondenceLibrary, Entry
from alice_gym.core.errors import ConfigurationError, choices_text

__all__ = ["KEY_MODES", "ObjectKeys", "ObjectPlan", "Adaptation", "adapted_part", "object_key_builder",
           "object_layer", "ADAPT_NEIGHBOURS", "ADAPT_RIDGE", "ADAPT_CORRECTIONS"]

#: How many neighbours :func:`adapted_part` fits, and its ridge (key units squared).
ADAPT_NEIGHBOURS = 8
ADAPT_RIDGE = 1e-6
#: How many corrections (:meth:`Adaptation.corrected`) the loop tries after the first
#: adapted rollout, each verified by one more rollout.
ADAPT_CORRECTIONS = 2

#: How the loop keys a sub-goal: the whole scene at once, or each object apart.
KEY_MODES = ("scene", "object")


def object_layer(env: Any) -> Any:
    """The command layer of ``env`` if it splits actions per object, else a ConfigurationError."""
    layer = getattr(env, "command_layer", None)
    if layer is None or getattr(layer, "object_width", None) is None:
        control = getattr(env, "control", "low")
        raise ConfigurationError(
            f"key mode 'object' needs a body whose commands split per object "
            f"(control='commands'), got control={control!r}; use key mode 'scene' there",
            argument="key_mode",
        )
    return layer


def object_key_builder(env: Any) -> KeyBuilder:
    """The default per-object key: the effect alone; one radian counts ``env.angle_weight``
    metres where the body's commands turn objects, and negligibly where they cannot.

    It does not depend on the metric, so that demonstrations scored by different
    metrics share one library.
    """
    turns = bool(getattr(object_layer(env), "turns", False))
    return KeyBuilder(("model_effect",), length_scale=1.0,
                      angle_scale=float(env.angle_weight) if turns else 1e-6)  # fmt: skip


def _rotate(dx: float, dy: float, heading: float) -> tuple[float, float]:
    c, s = math.cos(heading), math.sin(heading)
    return c * dx + s * dy, -s * dx + c * dy


class ObjectKeys:
    """Keys of one object's effect (see the module docstring).

    Args:
        builder: a :class:`KeyBuilder` of the ``model_effect`` part alone.
        effect_frame: ``"world"`` or ``"imitator"``.
    """

    def __init__(self, builder: KeyBuilder, effect_frame: str) -> None:
        if builder.parts != ("model_effect",):
            raise ConfigurationError(
                f"key mode 'object' keys the effect alone (parts ['model_effect']), got "
                f"{list(builder.parts)}", argument="key_builder")  # fmt: skip
        if effect_frame not in ("world", "imitator"):
            raise ConfigurationError(
                f"unknown effect frame {effect_frame!r}; expected "
                f"{choices_text(('world', 'imitator'))}", argument="effect_frame")  # fmt: skip
        self.builder = builder
        self.effect_frame = effect_frame

    def effect(self, start: NDArray[np.float64], end: NDArray[np.float64]) -> NDArray[np.float64]:
        """The ``(3,)`` effect ``start -> end`` of one object in the key's frame."""
        dx, dy = float(end[0] - start[0]), float(end[1] - start[1])
        if self.effect_frame == "imitator":
            dx, dy = _rotate(dx, dy, float(start[2]))
        return np.array([dx, dy, float(end[2] - start[2])])

    def encode(self, effects: NDArray[np.float64]) -> NDArray[np.float64]:
        """Keys ``(..., D)`` of effects ``(..., 3)`` (the builder's encoding of one object)."""
        eff = np.asarray(effects, dtype=np.float64)[..., None, :]
        return self.builder.build(np.zeros_like(eff), eff)

    def key(self, start: NDArray[np.float64], end: NDArray[np.float64]) -> NDArray[np.float64]:
        """The key of one object's effect ``start -> end`` (poses ``(3,)``)."""
        return self.encode(self.effect(start, end))

    def required(self, pose: NDArray[np.float64], target: NDArray[np.float64],
                 masks: tuple[bool, bool, bool]) -> NDArray[np.float64]:
        """The key of the effect an object at ``pose`` needs to reach ``target``: an aspect
        its metric ignores (``masks``: uses position, uses angle, symmetric) counts as no
        change; a symmetric angle takes the nearer of the two turns."""
        use_pos, use_ang, sym = masks
        eff = self.effect(pose, target)
        if not use_pos:
            eff[:2] = 0.0
        turn = (float(eff[2]) + math.pi) % (2 * math.pi) - math.pi
        if not use_ang:
            turn = 0.0
        elif sym and abs(turn) > math.pi / 2:
            turn -= math.copysign(math.pi, turn)
        eff[2] = turn
        return self.encode(eff)

    def history_key_fn(self) -> Any:
        """``key_fn(start (..., 1, 3), end (..., 1, 3), context=None)`` for the history mechanism."""

        def key_fn(start: Any, end: Any, context: Any = None) -> NDArray[np.float64]:
            s = np.asarray(start, dtype=np.float64)[..., 0, :]
            e = np.asarray(end, dtype=np.float64)[..., 0, :]
            d = e - s
            if self.effect_frame == "imitator":
                c, sn = np.cos(s[..., 2]), np.sin(s[..., 2])
                d = np.stack([c * d[..., 0] + sn * d[..., 1], -sn * d[..., 0] + c * d[..., 1],
                              d[..., 2]], axis=-1)  # fmt: skip
            return self.encode(d)

        return key_fn

    def to_dict(self) -> dict[str, Any]:
        """The library's ``key_config``: the builder, the frame and ``key_mode: "object"``."""
        return {**self.builder.to_dict(), "effect_frame": self.effect_frame, "key_mode": "object"}

    @staticmethod
    def record(history: History, layer: Any, actions: NDArray[np.floating[Any]],
               traj: NDArray[np.float64], good: int) -> None:
        """Append each object's part of the first ``good`` performed ``actions`` to the
        one-object ``history`` (its pose before and after each of its commands; parts of
        different objects are never continuous, so no mined subsequence mixes them)."""
        for i, (idx, rows) in enumerate(layer.split(np.asarray(actions)[:good])):
            for t, row in zip(idx.tolist(), rows):
                history.append(row, traj[t, i : i + 1], traj[t + 1, i : i + 1])


@dataclass
class Pick:
    """A library hit of one object: the entry, its chosen sequence and that sequence's value
    from the snapshot (the object's own metric value, ``inf`` if not evaluated)."""

    entry: Entry
    stored: ActionSequence
    value: float = math.inf


@dataclass
class ObjectPlan:
    """What one sub-goal executes in key mode ``"object"``.

    Attributes:
        need: the objects outside their tolerances at the sub-goal's start.
        picks: per object index, its library hit.
        adapted: per object index that missed, the part adapted from its neighbours
            (:func:`adapted_part`).
        actions: the ``(L, dim)`` commands to execute.
        generated: whether ``actions`` is the mechanism's proposal (else the hits'
            composition).
        end: the poses after ``actions`` where the loop executed them already (a
            composition tried and kept), else None.
    """

    need: list[int]
    picks: dict[int, Pick] = field(default_factory=dict)
    adapted: dict[int, Adaptation] = field(default_factory=dict)
    actions: NDArray[np.float32] | None = None
    generated: bool = False
    end: NDArray[np.float64] | None = None


@dataclass
class Adaptation:
    """A part adapted from the library's neighbours of a key (:func:`adapted_part`).

    Attributes:
        key: the key the part is for.
        part: the adapted ``(L, object_width)`` part.
        jt: the fitted linear map from key offsets to part offsets (``(D, L * w)``), or
            None where no neighbour besides the nearest has the nearest's shape.
    """

    key: NDArray[np.float64]
    part: NDArray[np.float64]
    jt: NDArray[np.float64] | None = None

    def corrected(self, achieved: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The part moved by the map along the key's offset from the ``achieved`` effect's
        key (one Newton step of the fitted inverse model), or None without a map."""
        if self.jt is None:
            return None
        step = (np.asarray(self.key) - np.asarray(achieved)) @ self.jt
        return np.asarray((self.part.ravel() + step).reshape(self.part.shape))


def adapted_part(library: CorrespondenceLibrary, key: NDArray[np.float64], radius: float,
                 neighbours: int = ADAPT_NEIGHBOURS, ridge: float = ADAPT_RIDGE
                 ) -> Adaptation | None:  # fmt: skip
    """A part for ``key`` adapted from the library's entries near it, or None if none is
    within ``radius``.

    The nearest entry's best-recent part ``a0`` (key ``k0``) is moved along a linear map
    fitted to the other neighbours whose parts have its shape: ``a0 + (key - k0) J``, with
    ``J`` the ridge least-squares fit of their part offsets on their key offsets from
    ``k0`` (a local inverse model of the entries).  Alone (no such neighbour), the
    nearest part itself.  Nothing here knows what the parts mean: the map is learnt
    from the entries, and the loop verifies the result by a rollout before using it.
    """
    near = library.neighbours(key, radius, neighbours)
    if not near:
        return None
    k0 = near[0][0].key
    a0 = np.asarray(library.use(near[0][0], "best_recent").actions, dtype=np.float64)
    others = [(e.key, np.asarray(library.use(e, "best_recent").actions, dtype=np.float64))
              for e, _ in near[1:]]  # fmt: skip
    others = [(k, a) for k, a in others if a.shape == a0.shape]
    if not others:
        return Adaptation(np.asarray(key), a0)
    dk = np.array([k - k0 for k, _ in others])
    da = np.array([(a - a0).ravel() for _, a in others])
    jt = np.linalg.solve(dk.T @ dk + ridge * np.eye(dk.shape[1]), dk.T @ da)
    part = (a0.ravel() + (np.asarray(key) - k0) @ jt).reshape(a0.shape)
    return Adaptation(np.asarray(key), np.asarray(part), np.asarray(jt, dtype=np.float64))
