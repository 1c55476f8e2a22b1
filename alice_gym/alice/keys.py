"""Building correspondence-library keys from perceived data (report sections 5 and 5.1).

A key is any combination of perceptual data about the model (its actions,
states and effects) and proprioceptive data about the imitator.  Which parts
form the key is configuration (:class:`KeyBuilder` ``parts``), saved with the
library as its ``key_config``:

==================  ============================================================
part                components (per object, in the order of the objects)
==================  ============================================================
``model_effect``    the model's displacement ``dx, dy`` and rotation ``dtheta``
                    from the previous sub-goal to the current one
``model_pose``      the model's absolute poses ``x, y, theta`` at the sub-goal
``imitator_pose``   the imitator's current object poses ``x, y, theta``
``proprioception``  the imitator's joint state (a flat vector, as given)
==================  ============================================================

Lengths (metres) are multiplied by ``length_scale`` and angles (radians) by
``angle_scale``, so that one Euclidean threshold is meaningful across both
(e.g. ``angle_scale=0.05``: one radian counts as 5 cm).  Each part may be
weighted further (``weights``).  Angles are encoded continuously across the
wrap-around at +-pi by default (``angle_encoding="sincos"``: the pair
``angle_scale * (cos a, sin a)``, whose Euclidean distance is the chord
``2 * angle_scale * sin(|a - b| / 2)``, about ``angle_scale * |a - b|`` for small
differences); ``"wrapped"`` uses the single component ``angle_scale * a`` with
``a`` in (-pi, pi], which is compact but jumps at +-pi.

The same builder maps the imitator's own experience into the key space for the
history mechanism (:meth:`KeyBuilder.history_key_fn`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.core.angles import angle_diff, wrap_angle
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.validate import check_positive

__all__ = ["KeyBuilder", "KEY_PARTS", "ANGLE_ENCODINGS", "KEY_BUILDER_FORMAT"]

#: Valid key part names.
KEY_PARTS = ("model_effect", "model_pose", "imitator_pose", "proprioception")
#: Valid angle encodings.
ANGLE_ENCODINGS = ("sincos", "wrapped")
KEY_BUILDER_FORMAT = "alice-gym/key-builder"
_VERSION = 1
#: Effect frames that :meth:`alice_gym.alice.loop.EffectKey.to_dict` adds to a
#: builder's description as ``effect_frame`` (``alice.loop.EFFECT_FRAMES`` less
#: ``"auto"``, which is resolved before it is saved).
KEY_CONFIG_EFFECT_FRAMES = ("world", "imitator")

#: Key modes a ``key_config`` may name (:data:`alice_gym.alice.objects.KEY_MODES`): a
#: per-object library says ``"object"``; a whole-scene one says nothing (or ``"scene"``).
KEY_CONFIG_KEY_MODES = ("scene", "object")

KeyFn = Callable[..., NDArray[np.float64]]


def _poses(value: Any, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"must be numeric, got {value!r:.60}", argument=name) from exc
    if arr.ndim < 2 or arr.shape[-1] != 3:
        raise ConfigurationError(f"must have shape (..., N, 3), got {arr.shape}", argument=name)
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError("contains NaN or infinity", argument=name)
    return arr


class KeyBuilder:
    """Build key vectors from named, already computed arrays.

    Args:
        parts: the key parts, in order (see :data:`KEY_PARTS`); at least one,
            no repeats.
        length_scale: factor applied to lengths (per metre).
        angle_scale: factor applied to angles (per radian).
        angle_encoding: ``"sincos"`` (continuous at +-pi) or ``"wrapped"``.
        weights: optional extra factor per part name (default 1).
        proprioception_scale: factor applied to the proprioception vector.
    """

    def __init__(
        self,
        parts: Sequence[str] = ("model_effect",),
        *,
        length_scale: float = 1.0,
        angle_scale: float = 0.1,
        angle_encoding: str = "sincos",
        weights: Mapping[str, float] | None = None,
        proprioception_scale: float = 1.0,
    ) -> None:
        if isinstance(parts, str):
            parts = (parts,)
        if not isinstance(parts, Sequence) or not all(isinstance(p, str) for p in parts):
            raise ConfigurationError(
                f"must be a sequence of part names of {choices_text(KEY_PARTS)}, got {parts!r:.60}",
                argument="parts",
            )
        parts = tuple(parts)
        if not parts:
            raise ConfigurationError(
                f"must name at least one part of {choices_text(KEY_PARTS)}", argument="parts"
            )
        for p in parts:
            if p not in KEY_PARTS:
                raise ConfigurationError(
                    f"unknown key part {p!r}; expected {choices_text(KEY_PARTS)}", argument="parts"
                )
        if len(set(parts)) != len(parts):
            raise ConfigurationError(f"repeats a part: {list(parts)}", argument="parts")
        if angle_encoding not in ANGLE_ENCODINGS:
            raise ConfigurationError(
                f"unknown angle encoding {angle_encoding!r}; expected "
                f"{choices_text(ANGLE_ENCODINGS)}",
                argument="angle_encoding",
            )
        if weights is not None and not isinstance(weights, Mapping):
            raise ConfigurationError(
                f"must be a mapping of part name to weight, got {weights!r:.60}", argument="weights"
            )
        w: dict[str, float] = {}
        for name, val in (weights or {}).items():
            if name not in KEY_PARTS:
                raise ConfigurationError(
                    f"unknown key part {name!r}; expected {choices_text(KEY_PARTS)}",
                    argument="weights",
                )
            w[name] = check_positive(val, f"weights[{name!r}]")
        self.parts: tuple[str, ...] = parts
        self.length_scale = check_positive(length_scale, "length_scale")
        self.angle_scale = check_positive(angle_scale, "angle_scale")
        self.angle_encoding = angle_encoding
        self.weights = w
        self.proprioception_scale = check_positive(proprioception_scale, "proprioception_scale")

    def __repr__(self) -> str:
        return f"KeyBuilder({self.to_dict()!r})"

    # ---------------------------------------------------------------- layout

    def _angle_width(self) -> int:
        return 2 if self.angle_encoding == "sincos" else 1

    def key_dim(self, n_objects: int, proprioception_dim: int = 0) -> int:
        """The key dimension for ``n_objects`` objects and a proprioception vector."""
        per_pose = 2 + self._angle_width()
        total = 0
        for p in self.parts:
            total += proprioception_dim if p == "proprioception" else n_objects * per_pose
        return total

    def accepts_key_dim(self, key_dim: int) -> bool:
        """Whether :meth:`key_dim` gives ``key_dim`` for some ``n_objects >= 1``.

        With a ``proprioception`` part any proprioception dimension ``>= 0`` is
        allowed; used to check a saved library's ``key_dim`` against its
        ``key_config``.
        """
        pose_parts = sum(1 for p in self.parts if p != "proprioception")
        block = pose_parts * (2 + self._angle_width())
        if block == 0:  # proprioception only
            return key_dim >= 1
        if "proprioception" in self.parts:
            return key_dim >= block
        return key_dim >= block and key_dim % block == 0

    def component_names(self, objects: Sequence[str], proprioception_dim: int = 0) -> list[str]:
        """Human-readable names of the key components, e.g. ``"model_effect.red.dx"``."""
        names: list[str] = []
        for p in self.parts:
            if p == "proprioception":
                names += [f"proprioception.{i}" for i in range(proprioception_dim)]
                continue
            if p == "model_effect":
                lin, ang = ("dx", "dy"), "dtheta"
            else:
                lin, ang = ("x", "y"), "theta"
            angs = [f"cos_{ang}", f"sin_{ang}"] if self.angle_encoding == "sincos" else [ang]
            for obj in objects:
                names += [f"{p}.{obj}.{c}" for c in (*lin, *angs)]
        return names

    # -------------------------------------------------------------- building

    def _encode(
        self, lin: NDArray[np.float64], ang: NDArray[np.float64], w: float
    ) -> NDArray[np.float64]:
        """(..., N, 2) lengths and (..., N) angles -> (..., N * k) components.

        With ``"sincos"`` the angles need not be wrapped (cos and sin are periodic).
        """
        width = 2 + self._angle_width()
        out = np.empty((*ang.shape, width), dtype=np.float64)
        np.multiply(lin, self.length_scale * w, out=out[..., :2])
        a = self.angle_scale * w
        if self.angle_encoding == "sincos":
            np.multiply(np.cos(ang), a, out=out[..., 2])
            np.multiply(np.sin(ang), a, out=out[..., 3])
        else:
            np.multiply(wrap_angle(ang), a, out=out[..., 2])
        return out.reshape(*ang.shape[:-1], -1)

    def build(
        self,
        model_before: ArrayLike | None,
        model_after: ArrayLike | None,
        imitator_poses: ArrayLike | None = None,
        proprioception: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Build the key.

        Args:
            model_before: ``(N, 3)`` model object poses at the previous sub-goal
                (needed for ``model_effect``).
            model_after: ``(N, 3)`` model object poses at the current sub-goal
                (needed for ``model_effect`` and ``model_pose``).
            imitator_poses: ``(N, 3)`` imitator's current object poses (needed
                for ``imitator_pose``).
            proprioception: the imitator's joint state (needed for ``proprioception``).

        Leading batch dimensions are allowed: ``(..., N, 3)`` poses and
        ``(..., P)`` proprioception give ``(..., D)`` keys.

        Returns:
            The ``(D,)`` (or ``(..., D)``) float64 key.
        """
        blocks: list[NDArray[np.float64]] = []
        batch: tuple[int, ...] | None = None
        for p in self.parts:
            w = self.weights.get(p, 1.0)
            if p == "model_effect":
                if model_before is None or model_after is None:
                    raise ConfigurationError(
                        "is required by key part 'model_effect'", argument="model_before"
                    )
                b = _poses(model_before, "model_before")
                a = _poses(model_after, "model_after")
                if a.shape[-2:] != b.shape[-2:]:
                    raise ConfigurationError(
                        f"has shape {a.shape}, model_before {b.shape}", argument="model_after"
                    )
                dtheta = a[..., 2] - b[..., 2]
                if self.angle_encoding == "wrapped":
                    dtheta = angle_diff(a[..., 2], b[..., 2])
                block = self._encode(a[..., :2] - b[..., :2], dtheta, w)
            elif p in ("model_pose", "imitator_pose"):
                name = "model_after" if p == "model_pose" else "imitator_poses"
                value = model_after if p == "model_pose" else imitator_poses
                if value is None:
                    raise ConfigurationError(f"is required by key part {p!r}", argument=name)
                arr = _poses(value, name)
                block = self._encode(arr[..., :2], arr[..., 2], w)
            else:
                if proprioception is None:
                    raise ConfigurationError(
                        "is required by key part 'proprioception'", argument="proprioception"
                    )
                pr = np.asarray(proprioception, dtype=np.float64)
                if pr.ndim < 1 or not np.all(np.isfinite(pr)):
                    raise ConfigurationError(
                        f"must be a finite vector, got shape {pr.shape}", argument="proprioception"
                    )
                block = pr * (self.proprioception_scale * w)
            blocks.append(block)
            batch = block.shape[:-1] if batch is None else batch
        shapes = {bl.shape[:-1] for bl in blocks}
        if len(shapes) > 1:
            try:
                full = np.broadcast_shapes(*shapes)
            except ValueError as exc:
                raise ConfigurationError(
                    f"batch shapes of the parts do not agree: {sorted(shapes)}", argument="parts"
                ) from exc
            blocks = [np.broadcast_to(bl, (*full, bl.shape[-1])) for bl in blocks]
        return np.ascontiguousarray(np.concatenate(blocks, axis=-1), dtype=np.float64)

    def history_key_fn(self) -> KeyFn:
        """A vectorised ``key_fn(start, end, context=None)`` for :class:`HistoryMechanism`.

        It maps the imitator's own experience into the key space: the effect
        from ``start`` to ``end`` poses (``(..., N, 3)``) stands for the model's
        effect, ``end`` for the model's poses at the sub-goal, ``start`` for the
        imitator's poses, and ``context`` (the imitator's proprioception at the
        start) for ``proprioception``.
        """

        def key_fn(
            start: ArrayLike, end: ArrayLike, context: ArrayLike | None = None
        ) -> NDArray[np.float64]:
            return self.build(start, end, start, context)

        return key_fn

    # ----------------------------------------------------------- persistence

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable description (store it as the library's ``key_config``)."""
        return {
            "format": KEY_BUILDER_FORMAT,
            "version": _VERSION,
            "parts": list(self.parts),
            "length_scale": self.length_scale,
            "angle_scale": self.angle_scale,
            "angle_encoding": self.angle_encoding,
            "weights": dict(self.weights),
            "proprioception_scale": self.proprioception_scale,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> KeyBuilder:
        """Rebuild a builder from :meth:`to_dict` output."""
        if not isinstance(data, Mapping):
            raise ConfigurationError("must be a mapping", argument="key_config")
        if data.get("format", KEY_BUILDER_FORMAT) != KEY_BUILDER_FORMAT:
            raise ConfigurationError(
                f"format {data.get('format')!r}, expected {KEY_BUILDER_FORMAT!r}",
                argument="key_config",
            )
        version = data.get("version", _VERSION)
        if version != _VERSION or isinstance(version, bool):
            raise ConfigurationError(
                f"unsupported version {data.get('version')!r}, expected {_VERSION}",
                argument="key_config",
            )
        known = {"format", "version", "parts", "length_scale", "angle_scale", "angle_encoding",
                 "weights", "proprioception_scale"}  # fmt: skip
        extra = sorted(set(data) - known)
        if extra:
            raise ConfigurationError(
                f"unknown field(s) {extra}; expected {choices_text(sorted(known))}",
                argument="key_config",
            )
        kwargs = {k: data[k] for k in known - {"format", "version", "parts"} if k in data}
        return cls(data.get("parts", ("model_effect",)), **kwargs)

    @classmethod
    def from_key_config(cls, data: Mapping[str, Any]) -> KeyBuilder:
        """Rebuild a builder from a library's ``key_config``.

        That is :meth:`to_dict` output, optionally with the ``effect_frame``
        that :meth:`alice_gym.alice.loop.EffectKey.to_dict` adds (one of
        :data:`KEY_CONFIG_EFFECT_FRAMES`) and the ``key_mode`` that
        :meth:`alice_gym.alice.objects.ObjectKeys.to_dict` adds (one of
        :data:`KEY_CONFIG_KEY_MODES`), and the ``control`` level the loop adds.

        Raises:
            ConfigurationError: (argument ``"key_config"``) for anything
                :meth:`from_dict` rejects or an unknown ``effect_frame``.
        """
        if not isinstance(data, Mapping):
            raise ConfigurationError("must be a mapping", argument="key_config")
        if "effect_frame" in data and data["effect_frame"] not in KEY_CONFIG_EFFECT_FRAMES:
            raise ConfigurationError(
                f"unknown effect_frame {data['effect_frame']!r:.60}; expected "
                f"{choices_text(KEY_CONFIG_EFFECT_FRAMES)}",
                argument="key_config",
            )
        if "key_mode" in data and data["key_mode"] not in KEY_CONFIG_KEY_MODES:
            raise ConfigurationError(
                f"unknown key_mode {data['key_mode']!r:.60}; expected "
                f"{choices_text(KEY_CONFIG_KEY_MODES)}",
                argument="key_config",
            )
        if "control" in data and not isinstance(data["control"], str):
            raise ConfigurationError(f"control must be a string, got {data['control']!r:.60}",
                                     argument="key_config")
        return cls.from_dict({k: v for k, v in data.items()
                              if k not in ("effect_frame", "key_mode", "control")})  # fmt: skip
