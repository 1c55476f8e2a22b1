"""What to imitate: inferring the effect metrics from several demonstrations.

The report gives the metrics by hand (section 9.2: "the metrics and the
sub-goal granularity are given") and names their discovery from the
demonstrator as the next step (sections 7.4 and 11.3).  This module infers
them from K >= 2 demonstrations of one task from different demonstrator
starts, with numpy only (no simulator).

Method
------
1. **Effect steps.**  Each demonstration is cut into sub-goals
   (:func:`alice_gym.core.subgoals.extract_subgoals`, report 9.2.1).  The sub-goals
   compared across demonstrations are its *rests*: the critical points at
   which every object is still (the ends of manipulations), consecutive rests
   with the same configuration merged.  Critical points inside a motion
   (direction or rotation changes) fall at start-dependent places along the
   path, so their number and meaning differ between demonstrations of one
   task; the rests do not (``rests=False`` keeps every critical point).
   With ``granularity="end"`` the steps are the first and last frame: the
   whole demonstration's effect.  Every demonstration must give the same
   number of steps (else :class:`~alice_gym.core.errors.InputError`).
2. **Prediction.**  For every ordered pair ``(i, j)``, ``i != j``, every step
   ``k`` and object ``o`` and every candidate metric, the candidate's
   minimiser computed from demonstration ``i`` (model ``before = i[k-1]``,
   ``after = i[k]``, report 8.1.1-8.1.3 via :class:`alice_gym.core.metrics.ObjectMetric`)
   applied to demonstration ``j``'s pose before the step (``j[k-1]``) predicts
   ``j[k][o]``.  ``relative_position`` is evaluated against the *observed*
   poses of the other objects in ``j`` after the step (the triangle ``ABC`` of
   report 8.1.1 is compared with the one actually formed).  A step counts for
   object ``o`` only when ``o`` moves in it in at least one demonstration (an
   effect metric describes what manipulating the object achieves; an object
   nobody touches says nothing about it).
3. **Calibrated score.**  Residuals are Gaussian with a per-candidate variance
   from first-order propagation of the pose noise through the minimiser
   (:func:`residual_variance_factors`): ``2 sigma^2`` per axis for a
   prediction that copies a pose (``absolute_displacement``, ``orientation``,
   no term), ``4 sigma^2`` for one that adds a model change (``relative_*``,
   ``rotation``, mirrors), and the similarity fit's propagation for
   ``relative_position``.  The log-likelihood of a candidate is
   ``-1/2 * sum over pairs r^2 / v / K`` (least squares over positions and
   wrapped angles, each residual in units of its own noise): summing the
   ``K (K - 1)`` leave-one-out pairs and dividing by ``K`` gives exactly the
   profile likelihood of a shared effect parameter for the metrics whose
   minimiser is affine in the imitator's pose (tested), so the score does not
   grow with the number of pairs.  The Gaussian normalisation ``log(2 pi v)``
   is left out, so that candidates fitting the demonstrations exactly tie
   exactly (it would favour the candidates with the smaller propagated
   variance by at most a few nats).  The posterior over candidates is the
   softmax of the log-likelihoods (uniform prior); the marginal posteriors
   of the displacement and angular terms are its sums.
4. **Decisions.**  ``spec`` holds every object's most probable candidate;
   candidates within ``TIE_TOLERANCE`` (1 nat) of it tie, and the earliest
   of them in ``candidates`` is chosen (the default order puts
   ``relative_displacement+rotation`` first, so that an object the
   demonstrations say nothing about keeps its pose).  An object that no
   demonstration moves takes the candidate most of the objects that move
   got (ties: the earlier candidate), so that, say, a bystander of an
   arrangement task stays part of the arrangement (and the solver's joint
   relative-position solution applies); it is reported ambiguous over every
   candidate all the same.  An object is
   *ambiguous* when its best candidate's posterior is below ``confidence``
   (default 0.95) or when no candidate explains the demonstrations (the best
   candidate's chi-square has a p-value below ``fit_p_value``); its credible
   set (most probable candidates up to ``confidence`` of the posterior mass)
   is reported.  The same table is computed for every step alone
   (``per_step``, report 8.2: metrics can vary between sub-goals).

Noise
-----
The LIBERTY's static noise is 0.08 cm RMS per position axis and 0.15 deg RMS
(report 7.2.1; :data:`alice_gym.core.scenarios.POSITION_NOISE`,
:data:`~alice_gym.core.scenarios.ANGLE_NOISE_DEG`).  Sub-goal extraction replaces
a still object's pose by its mean over the still interval, which at 240 Hz
holds at least ``REST_FRAMES`` (~ 0.25 s) frames, so the effective noise of
a sub-goal pose is ``sigma / sqrt(REST_FRAMES)`` (``REST_FRAMES = 24``: the
shortest rest, a 0.25 s pause less the detector's smoothing), with a small
floor (``POSITION_FLOOR``, ``ANGLE_FLOOR``) added in quadrature: 0.17 mm and
0.032 deg.  Longer rests average more frames, so on the generated families
the best candidate's chi-square per degree of freedom is 0.02-0.3: the
scores are conservative (they say "ambiguous" sooner rather than later),
see docs/notes/2026-12-16-inferring-metrics.md.  Pass ``position_noise`` / ``angle_noise``
for other captures (e.g. raw frames: the sensor's own 0.8 mm and 0.15 deg).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtrc

from alice_gym.core import subgoals as sg
from alice_gym.core.angles import angle_diff
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import InputError, MetricSpecError, choices_text
from alice_gym.core.metrics import (
    EffectContext,
    ObjectMetric,
    parse_metrics,
    similarity_transform,
)
from alice_gym.core.subgoals import extract_subgoals
from alice_gym.core.types import Subgoals
from alice_gym.core.validate import check_flag, check_number

__all__ = [
    "infer_metrics",
    "MetricInference",
    "CandidateScore",
    "StepInference",
    "effect_steps",
    "aspect_ambiguity",
    "residual_variance_factors",
    "default_candidates",
    "DEFAULT_CONFIDENCE",
    "DEFAULT_FIT_P_VALUE",
    "EFFECTIVE_POSITION_NOISE",
    "EFFECTIVE_ANGLE_NOISE",
    "INFERENCE_FORMAT",
    "INFERENCE_VERSION",
]

INFERENCE_FORMAT = "alice-gym/metric-inference"
INFERENCE_VERSION = 1

#: Capture noise of the Polhemus LIBERTY (report 7.2.1), as in alice_gym.core.scenarios.
CAPTURE_POSITION_NOISE = 0.0008  # m RMS per axis
CAPTURE_ANGLE_NOISE = math.radians(0.15)  # rad RMS
#: Frames a sub-goal pose is averaged over at least: the shortest rest of the
#: generated families is a 0.25 s pause at 240 Hz, less the 0.15 s the motion
#: detector's smoothing window spreads the motions on either side (0.1 s).
REST_FRAMES = 24
#: What sub-goal extraction leaves besides the averaged sensor noise (the tail of a
#: minimum-jerk motion inside the rest, the files' 1 micrometre / 1e-4 degree rounding).
POSITION_FLOOR = 0.00005  # m
ANGLE_FLOOR = math.radians(0.01)  # rad
#: The effective noise of one sub-goal pose: averaged sensor noise and the floor.
EFFECTIVE_POSITION_NOISE = math.hypot(CAPTURE_POSITION_NOISE / math.sqrt(REST_FRAMES),
                                      POSITION_FLOOR)
EFFECTIVE_ANGLE_NOISE = math.hypot(CAPTURE_ANGLE_NOISE / math.sqrt(REST_FRAMES), ANGLE_FLOOR)
#: Posterior an object's best candidate needs not to be ambiguous.
DEFAULT_CONFIDENCE = 0.95
#: Below this chi-square p-value the best candidate does not explain the demonstrations.
DEFAULT_FIT_P_VALUE = 1e-6
#: Candidates whose log-likelihoods lie within this many nats of the best tie: the
#: earliest of them in ``candidates`` is chosen (demonstrations that cannot tell
#: them apart then give the preferred one, not the one noise happens to favour).
TIE_TOLERANCE = 1.0
#: An object moves in a step when it translates at least this far (m) ...
MOVE_THRESHOLD = 0.002
#: ... or turns at least this much (rad); alice_gym.core.subgoals' MIN_MOVE and MIN_ROTATION.
TURN_THRESHOLD = math.radians(1.0)

# the preference order of the default candidates (ties go to the earlier one): an
# object the demonstrations cannot tell about keeps its pose under the first
_DEFAULT_DISPLACEMENTS = ("relative_displacement", "absolute_displacement",
                          "relative_position", "mirror_displacement")
_DEFAULT_ANGLES = ("rotation", "orientation", "mirror_rotation")

FloatArray = NDArray[np.float64]


def default_candidates(n_objects: int = 3) -> tuple[str, ...]:
    """The candidate metric combinations tried by default, in preference order.

    Every displacement metric of report 8.1.1/8.1.3 paired with every angular
    one of 8.1.2/8.1.3 (``relative_displacement+rotation`` first), except
    ``parallel_orientation``: on the demonstrator's own table it is the
    *orientation* metric with the table edge as feature (report 8.1.3), so
    demonstrations cannot tell the two apart.  ``relative_position`` needs at
    least two objects and is left out for one.
    """
    disp = [d for d in _DEFAULT_DISPLACEMENTS if n_objects >= 2 or d != "relative_position"]
    return tuple(f"{d}+{a}" for d in disp for a in _DEFAULT_ANGLES)


# ------------------------------------------------------------------ effect steps


def _rest_mask(demo: Demonstration, smoothing_window: float = 0.15) -> NDArray[np.bool_]:
    """``(T,)``: frames at which every object is still, by the detector of alice_gym.core.subgoals."""
    prof = sg.motion_profile(demo, smoothing_window)
    thr = np.maximum(sg.SPEED_FLOOR, sg.NOISE_SIGMAS * prof["speed_noise"])
    athr = np.maximum(sg.ANGULAR_SPEED_FLOOR, sg.NOISE_SIGMAS * prof["angular_noise"])
    still = (prof["speed"] <= thr) & (prof["angular_speed"] <= athr)
    return np.asarray(np.all(still, axis=1))


def _same_configuration(a: FloatArray, b: FloatArray) -> bool:
    """Whether no object moves between configurations ``a`` and ``b`` (``(N, 3)``)."""
    return not bool(np.any(_moved(a, b)))


def _moved(a: FloatArray, b: FloatArray) -> NDArray[np.bool_]:
    """``(N,)``: which objects translate or turn noticeably from ``a`` to ``b``."""
    d = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    t = np.abs(np.asarray(angle_diff(b[:, 2], a[:, 2])))
    return np.asarray((d >= MOVE_THRESHOLD) | (t >= TURN_THRESHOLD))


def effect_steps(demo: Demonstration | Subgoals, granularity: str = "coarse",
                 rests: bool = True) -> FloatArray:
    """``(S, N, 3)`` poses of a demonstration's effect steps (module docstring, step 1).

    Args:
        demo: a demonstration (its sub-goals are extracted at ``granularity``)
            or already extracted :class:`~alice_gym.core.types.Subgoals` (used as
            they are: their poses are the steps).
        granularity: a preset of :func:`alice_gym.core.subgoals.extract_subgoals`.
        rests: keep only the critical points at which every object is still,
            merging consecutive ones with the same configuration.
    """
    if isinstance(demo, Subgoals):
        return np.array(demo.poses, dtype=np.float64)
    if not isinstance(demo, Demonstration):
        raise InputError(f"must be an alice_gym.Demonstration or Subgoals, got "
                         f"{type(demo).__name__} {demo!r:.40}", argument="demonstrations")
    sub = extract_subgoals(demo, granularity)
    poses = np.array(sub.poses, dtype=np.float64)
    if not rests or len(sub) <= 2:
        return poses
    mask = _rest_mask(demo)
    keep = [k for k, f in enumerate(sub.frames) if mask[f] or k in (0, len(sub) - 1)]
    out = [poses[keep[0]]]
    for k in keep[1:]:
        if k == len(sub) - 1 and _same_configuration(out[-1], poses[k]) and len(out) > 1:
            out[-1] = poses[k]  # the last frame closes the last rest
        elif not _same_configuration(out[-1], poses[k]):
            out.append(poses[k])
    if len(out) == 1:  # nothing moved at all: the first and last frame
        out.append(poses[-1])
    return np.array(out)


# -------------------------------------------------------------- noise propagation


def residual_variance_factors(metric: ObjectMetric, model_after: FloatArray,
                              imitator_reference: FloatArray, i: int) -> tuple[float, float]:
    """``(c_pos, c_ang)``: residual variance per axis in units of the pose noise variance.

    First-order propagation of independent pose noise (``sigma^2`` per axis
    on every pose involved) through the candidate's minimiser (report 8.1)
    plus the observation's own noise:

    * no term of that kind (the pose is kept) or a copied pose
      (``absolute_displacement``, ``orientation``): ``2``;
    * a model change added or subtracted (``relative_displacement``,
      ``mirror_displacement``, ``rotation``, ``mirror_rotation``): ``4``;
    * ``parallel_orientation`` (a fixed feature angle): ``1``;
    * ``relative_position`` (target ``a p + b`` of the similarity ``(a, b)``
      fitted from the model's ``M`` other objects onto the imitator's, see
      :func:`alice_gym.core.metrics.similarity_transform`):
      ``1 + |a|^2 + (1/M + |p - mean p|^2 / S) (1 + |a|^2)`` with ``S`` the
      model's others' spread ``sum |p_m - mean p|^2`` (for ``M == 1`` the
      offset form, ``4``);
    * weighted combinations: the weighted mean of their terms' factors.
    """
    def pos_factor(name: str) -> float:
        if name == "absolute_displacement":
            return 2.0
        if name in ("relative_displacement", "mirror_displacement"):
            return 4.0
        n = model_after.shape[0]
        others = [m for m in range(n) if m != i]
        if len(others) < 2:
            return 4.0
        p_o, q_o = model_after[others, :2], imitator_reference[others, :2]
        a, _ = similarity_transform(p_o, q_o)
        centred = p_o - p_o.mean(axis=0)
        spread = float(np.sum(centred**2))
        lever = float(np.sum((model_after[i, :2] - p_o.mean(axis=0)) ** 2))
        a2 = abs(a) ** 2
        fit = 1.0 / len(others) + (lever / spread if spread > 0 else 0.0)
        return 1.0 + a2 + fit * (1.0 + a2)

    def ang_factor(name: str) -> float:
        return {"orientation": 2.0, "parallel_orientation": 1.0}.get(name, 4.0)

    def mean(factors: list[tuple[float, float]]) -> float:
        total = sum(w for _, w in factors)
        return sum(f * w for f, w in factors) / total

    d_terms, a_terms = metric.displacement_terms, metric.angular_terms
    c_pos = mean([(pos_factor(t.name), t.weight) for t in d_terms]) if d_terms else 2.0
    c_ang = mean([(ang_factor(t.name), t.weight) for t in a_terms]) if a_terms else 2.0
    return c_pos, c_ang


# ------------------------------------------------------------------------ result


@dataclass(frozen=True)
class CandidateScore:
    """One candidate metric's score for one object (a row of the score table).

    Attributes:
        candidate: the candidate's spec text, e.g. ``"relative_displacement+rotation"``.
        log_likelihood: the calibrated Gaussian log-likelihood (module docstring, step 3).
        posterior: its normalised posterior over the candidates (uniform prior).
        rms_position: RMS leave-one-out position residual, metres (per pair and step).
        rms_angle: RMS wrapped angle residual, radians.
        chi2: the residuals' chi-square (divided by K, module docstring).
        dof: its degrees of freedom (``3 (K - 1)`` per informative step).
    """

    candidate: str
    log_likelihood: float
    posterior: float
    rms_position: float
    rms_angle: float
    chi2: float
    dof: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"candidate": self.candidate, "log_likelihood": self.log_likelihood,
                "posterior": self.posterior, "rms_position_m": self.rms_position,
                "rms_angle_rad": self.rms_angle, "chi2": self.chi2, "dof": self.dof}


@dataclass(frozen=True)
class StepInference:
    """The inference from one effect step alone (report 8.2: metrics may vary per sub-goal).

    Attributes:
        step: the step index ``k >= 1`` (the change from step ``k-1`` to ``k``).
        best: per informative object, its most probable candidate at this step.
        posterior: that candidate's posterior.
        credible: the credible set (best first) of each informative object.
        aspects: per informative object, the credible set of its displacement
            terms and of its angular terms (``{"displacement": ..., "angle": ...}``).
    """

    step: int
    best: dict[str, str]
    posterior: dict[str, float]
    credible: dict[str, tuple[str, ...]]
    aspects: dict[str, dict[str, tuple[str, ...]]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"step": self.step, "best": dict(self.best), "posterior": dict(self.posterior),
                "credible": {o: list(c) for o, c in self.credible.items()},
                "aspects": {o: {k: list(v) for k, v in a.items()}
                            for o, a in self.aspects.items()}}


@dataclass(frozen=True)
class MetricInference:
    """The result of :func:`infer_metrics`.

    Attributes:
        spec: the per-object spec string (``"red=...,green=..."``), accepted by
            :func:`alice_gym.core.metrics.parse_metrics` and everywhere a spec is.
        objects: object names, in the first demonstration's order.
        ambiguous: object -> its credible set of candidates (best first) for
            every object the demonstrations cannot tell apart (or that no
            candidate explains); its entry in ``spec`` is the best all the same.
        scores: object -> every candidate's :class:`CandidateScore`, most probable first.
        displacement: object -> marginal posterior of each displacement term.
        angle: object -> marginal posterior of each angular term.
        explained: object -> whether its best candidate fits within the noise.
        choice: object -> its entry in ``spec``: the earliest candidate within
            ``TIE_TOLERANCE`` nats of the most likely one.
        informative_steps: object -> the steps in which it moves.
        per_step: one :class:`StepInference` per step ``k >= 1``.
        varying: objects for which single steps identify different displacement (or
            angular) terms: the metric changes between sub-goals (report 8.2).
        n_demonstrations: K.
        n_steps: steps per demonstration (including the start).
        granularity: as used.
        position_noise: effective pose noise used, metres.
        angle_noise: effective angle noise used, radians.
        confidence: posterior threshold used.
    """

    spec: str
    objects: tuple[str, ...]
    ambiguous: dict[str, tuple[str, ...]]
    scores: dict[str, tuple[CandidateScore, ...]]
    displacement: dict[str, dict[str, float]]
    angle: dict[str, dict[str, float]]
    explained: dict[str, bool]
    informative_steps: dict[str, tuple[int, ...]]
    per_step: tuple[StepInference, ...]
    varying: tuple[str, ...]
    n_demonstrations: int
    n_steps: int
    granularity: str
    position_noise: float
    angle_noise: float
    confidence: float
    candidates: tuple[str, ...] = field(default=())
    choice: dict[str, str] = field(default_factory=dict)

    def best(self, obj: str) -> str:
        """The inferred candidate of object ``obj`` (its entry in :attr:`spec`)."""
        return self.choice[obj]

    def displacement_spec(self) -> str:
        """:attr:`spec` with the angular terms left out (``none`` where nothing is left): for
        an embodiment that cannot match orientation (the robots without ``match_orientation``)."""
        metrics = parse_metrics(self.spec, self.objects)
        parts = []
        for name, m in zip(self.objects, metrics.per_object):
            terms = "+".join(t.to_string() for t in m.displacement_terms) or "none"
            parts.append(f"{name}={terms}")
        return ",".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """The JSON document ``alice-gym infer --out`` writes (format and version fields)."""
        return {
            "format": INFERENCE_FORMAT, "version": INFERENCE_VERSION,
            "spec": self.spec, "objects": list(self.objects),
            "ambiguous": {o: list(c) for o, c in self.ambiguous.items()},
            "ambiguous_aspects": {o: {k: list(v) for k, v in aspect_ambiguity(self, o).items()}
                                  for o in self.ambiguous},
            "explained": dict(self.explained),
            "varying": list(self.varying),
            "n_demonstrations": self.n_demonstrations, "n_steps": self.n_steps,
            "granularity": self.granularity,
            "position_noise_m": self.position_noise, "angle_noise_rad": self.angle_noise,
            "confidence": self.confidence, "candidates": list(self.candidates),
            "informative_steps": {o: list(s) for o, s in self.informative_steps.items()},
            "displacement": self.displacement, "angle": self.angle,
            "choice": dict(self.choice),
            "scores": {o: [s.to_dict() for s in rows] for o, rows in self.scores.items()},
            "per_step": [s.to_dict() for s in self.per_step],
        }

    def format_table(self, top: int = 4) -> str:
        """A readable table: per object its best candidates with posterior and residuals."""
        lines = [f"inferred from {self.n_demonstrations} demonstrations, {self.n_steps - 1} "
                 f"steps ({self.granularity}); noise {self.position_noise * 1000:.2f} mm, "
                 f"{math.degrees(self.angle_noise):.3f} deg",
                 f"spec: {self.spec}", ""]
        width = max(len(c) for c in self.candidates) if self.candidates else 30
        for o in self.objects:
            flag = ""
            if o in self.ambiguous:
                which = [k for k, v in aspect_ambiguity(self, o).items() if len(v) > 1]
                flag = (f"  AMBIGUOUS ({' and '.join(which) or 'combination'})"
                        if self.explained[o] else "  UNEXPLAINED (ambiguous)")
            steps = ",".join(map(str, self.informative_steps[o])) or "none"
            lines.append(f"{o}: moves in steps {steps}{flag}")
            lines.append(f"  {'candidate':<{width}}  posterior  rms pos [mm]  rms ang [deg]")
            for s in self.scores[o][:top]:
                mark = "*" if s.candidate == self.choice.get(o) else " "
                lines.append(f" {mark}{s.candidate:<{width}}  {s.posterior:9.3f}  "
                             f"{s.rms_position * 1000:12.3f}  {math.degrees(s.rms_angle):13.3f}")
            if o in self.ambiguous:
                lines.append(f"  cannot tell apart: {', '.join(self.ambiguous[o])}")
        if self.varying:
            lines.append("")
            lines.append("metric varies between steps (report 8.2): " + ", ".join(self.varying))
        lines.append("")
        lines.append("per step (best, posterior):")
        for st in self.per_step:
            cells = [f"{o}={st.best[o]} ({st.posterior[o]:.2f})" for o in self.objects
                     if o in st.best]
            lines.append(f"  step {st.step}: " + ("; ".join(cells) if cells else "nothing moves"))
        return "\n".join(lines)


# --------------------------------------------------------------------- inference


def _check_demonstrations(demonstrations: object) -> list[Demonstration | Subgoals]:
    if isinstance(demonstrations, (Demonstration, Subgoals, str, bytes)) or \
            not isinstance(demonstrations, Iterable):
        raise InputError(
            "must be a sequence of at least 2 demonstrations of the same task (one "
            "demonstration cannot tell the metrics apart)", argument="demonstrations")
    demos = list(demonstrations)
    for d in demos:
        if not isinstance(d, (Demonstration, Subgoals)):
            raise InputError(f"must hold alice_gym.Demonstration (or Subgoals) objects, got "
                             f"{type(d).__name__} {d!r:.40}", argument="demonstrations")
    if len(demos) < 2:
        raise InputError(
            f"needs at least 2 demonstrations of the same task from different starts, got "
            f"{len(demos)} (one demonstration cannot tell the metrics apart)",
            argument="demonstrations")
    objects = tuple(demos[0].objects)
    for k, d in enumerate(demos[1:], start=1):
        if sorted(d.objects) != sorted(objects):
            raise InputError(
                f"demonstration {k} has objects {choices_text(d.objects)}, demonstration 0 "
                f"has {choices_text(objects)}: all must show the same objects",
                argument="demonstrations")
    return demos


def _parse_candidates(candidates: object, objects: tuple[str, ...]
                      ) -> tuple[tuple[str, ...], list[ObjectMetric]]:
    if candidates is None:
        texts = default_candidates(len(objects))
    else:
        if isinstance(candidates, str) or not isinstance(candidates, Iterable):
            raise InputError(f"must be a sequence of metric spec texts such as "
                             f"'relative_displacement+rotation', got {candidates!r:.60}",
                             argument="candidates")
        texts = tuple(candidates)
        if len(texts) < 1:
            raise InputError("must hold at least one candidate", argument="candidates")
    metrics: list[ObjectMetric] = []
    canonical: list[str] = []
    for text in texts:
        if not isinstance(text, str) or "=" in text or "," in text:
            raise InputError(f"each candidate is one object's terms, e.g. "
                             f"'absolute_displacement+orientation', got {text!r:.60}",
                             argument="candidates")
        try:
            m = parse_metrics(text, objects)[0]
        except MetricSpecError as exc:
            raise InputError(exc.reason, argument="candidates") from exc
        if m.symmetric or not m.terms:
            raise InputError(f"candidate {text!r:.40} has no terms", argument="candidates")
        name = m.to_string()
        if name in canonical:
            raise InputError(f"candidate {name!r} given twice", argument="candidates")
        canonical.append(name)
        metrics.append(m)
    return tuple(canonical), metrics


def _aspect_key(metric: ObjectMetric, kind: str) -> str:
    terms = metric.displacement_terms if kind == "displacement" else metric.angular_terms
    return "+".join(t.to_string() for t in terms) or "none"


def _credible(names: Sequence[str], post: FloatArray, confidence: float) -> tuple[str, ...]:
    order = _ranking(post)
    out, mass = [], 0.0
    for c in order:
        out.append(names[c])
        mass += float(post[c])
        if mass >= confidence:
            break
    return tuple(out)


def _ranking(values: FloatArray) -> list[int]:
    """Indices by decreasing value, ties in candidate order (stable)."""
    return [int(k) for k in np.argsort(-values, kind="stable")]


def _choose(ll: FloatArray) -> int:
    """The earliest candidate within :data:`TIE_TOLERANCE` of the largest log-likelihood."""
    top = float(np.max(ll))
    return int(np.nonzero(ll >= top - TIE_TOLERANCE)[0][0])


def _softmax(ll: FloatArray) -> FloatArray:
    z = ll - np.max(ll)
    e = np.exp(z)
    return np.asarray(e / np.sum(e), dtype=np.float64)


@dataclass(frozen=True)
class _Options:
    """The checked tuning arguments of :func:`infer_metrics`."""

    confidence: float
    position_noise: float
    angle_noise: float
    fit_p_value: float
    rests: bool


def _check_options(confidence: object, position_noise: object, angle_noise: object,
                   fit_p_value: object, rests: object) -> _Options:
    conf = check_number(confidence, "confidence", 0.5, 1.0)
    sig_p = check_number(position_noise, "position_noise", 0.0, 1.0)
    sig_a = check_number(angle_noise, "angle_noise", 0.0, math.pi)
    fit_p = check_number(fit_p_value, "fit_p_value", 0.0, 1.0, open_low=False)
    flag = check_flag(rests, "rests", error=InputError, show_type=False)
    return _Options(conf, sig_p, sig_a, fit_p, flag)


def _effect_data(demos: list[Demonstration | Subgoals], objects: tuple[str, ...],
                 granularity: str, rests: bool) -> FloatArray:
    """Every demonstration's effect steps, objects in ``objects`` order: ``(K, S, N, 3)``."""
    steps = []
    for d in demos:
        poses = effect_steps(d, granularity, rests)
        order = [list(d.objects).index(o) for o in objects]
        steps.append(poses[:, order])
    counts = [s.shape[0] for s in steps]
    if len(set(counts)) != 1:
        raise InputError(
            f"the demonstrations have different numbers of effect steps {counts} at "
            f"granularity {granularity!r}: they do not show the same sequence of "
            f"manipulations (try granularity='end' to compare only the whole effects)",
            argument="demonstrations")
    return np.stack(steps)


def _moves(data: FloatArray) -> NDArray[np.bool_]:
    """Informative (step, object): the object moves in at least one demonstration."""
    k_demos, n_steps, n_obj = data.shape[:3]
    moves = np.zeros((n_steps, n_obj), dtype=bool)
    for k in range(1, n_steps):
        for demo_k in range(k_demos):
            moves[k] |= _moved(data[demo_k, k - 1], data[demo_k, k])
    return moves


@dataclass(frozen=True)
class _Residuals:
    """Per step, object and candidate: summed residuals over the ordered pairs.

    ``chi`` holds the normalised squared residuals, ``sq_pos`` and ``sq_ang``
    the raw squared position and angle residuals, all ``(S, N, C)``.
    """

    chi: FloatArray
    sq_pos: FloatArray
    sq_ang: FloatArray


def _add_pair(res: _Residuals, data: FloatArray, k: int, pair: tuple[int, int],
              movers: Sequence[int], metrics: Sequence[ObjectMetric],
              variances: tuple[float, float]) -> None:
    """Add step ``k``'s residuals of demonstration ``j`` predicted from ``i`` (``pair``)."""
    (i, j), (var_p, var_a) = pair, variances
    ctx = EffectContext(model_before=data[i, k - 1], model_after=data[i, k],
                        imitator_before=data[j, k - 1], imitator_reference=data[j, k])
    observed = data[j, k]
    for o_ in movers:
        for c, m in enumerate(metrics):
            pred = m.target(ctx, o_)
            dp2 = float((observed[o_, 0] - pred[0]) ** 2 + (observed[o_, 1] - pred[1]) ** 2)
            da2 = float(angle_diff(observed[o_, 2], pred[2])) ** 2
            c_pos, c_ang = residual_variance_factors(m, ctx.model_after, data[j, k], o_)
            vp, va = c_pos * var_p, c_ang * var_a
            res.chi[k, o_, c] += dp2 / vp + da2 / va
            res.sq_pos[k, o_, c] += dp2
            res.sq_ang[k, o_, c] += da2


def _residuals(data: FloatArray, moves: NDArray[np.bool_], metrics: Sequence[ObjectMetric],
               opts: _Options) -> _Residuals:
    """Leave-one-out residuals of every candidate (module docstring, step 2)."""
    k_demos, n_steps, n_obj = data.shape[:3]
    shape = (n_steps, n_obj, len(metrics))
    res = _Residuals(np.zeros(shape), np.zeros(shape), np.zeros(shape))
    variances = (opts.position_noise**2, opts.angle_noise**2)
    for k in range(1, n_steps):
        if not moves[k].any():
            continue
        movers = [int(oi) for oi in np.nonzero(moves[k])[0]]
        for i in range(k_demos):
            for j in range(k_demos):
                if i != j:
                    _add_pair(res, data, k, (i, j), movers, metrics, variances)
    return res


@dataclass(frozen=True)
class _Evidence:
    """What the residuals say, shared by the per-object and per-step tables."""

    names: tuple[str, ...]
    disp_keys: list[str]
    ang_keys: list[str]
    moves: NDArray[np.bool_]
    residuals: _Residuals
    ll_steps: FloatArray  # (S, N, C)
    k_demos: int


@dataclass(frozen=True)
class _ObjectResult:
    """One object's whole-demonstration tables (see :class:`MetricInference`)."""

    informative: tuple[int, ...]
    scores: tuple[CandidateScore, ...]
    best: int
    explained: bool
    ambiguous: tuple[str, ...] | None
    displacement: dict[str, float]
    angle: dict[str, float]


def _aspect_marginals(keys: Sequence[str], post: FloatArray) -> dict[str, float]:
    """Posterior summed per aspect term, most probable first."""
    marg: dict[str, float] = {}
    for c, key in enumerate(keys):
        marg[key] = marg.get(key, 0.0) + float(post[c])
    return dict(sorted(marg.items(), key=lambda kv: -kv[1]))


def _object_result(ev: _Evidence, o: int, opts: _Options) -> _ObjectResult:
    """Score table, fit, ambiguity and aspect marginals of object ``o`` over all steps."""

    res, names, k_demos = ev.residuals, ev.names, ev.k_demos
    inf_steps = tuple(int(k) for k in np.nonzero(ev.moves[:, o])[0])
    ll = ev.ll_steps[:, o, :].sum(axis=0)
    post = _softmax(ll)
    n_inf = len(inf_steps)
    dof = 3 * (k_demos - 1) * n_inf
    count = max(1, k_demos * (k_demos - 1) * n_inf)
    rows = tuple(CandidateScore(
        names[c], float(ll[c]), float(post[c]),
        math.sqrt(float(res.sq_pos[:, o, c].sum()) / count),
        math.sqrt(float(res.sq_ang[:, o, c].sum()) / count),
        float(res.chi[:, o, c].sum()) / k_demos, dof) for c in _ranking(ll))
    best_c = _choose(ll)
    # chdtrc(dof, x) is the chi-square survival function, chi2.sf(x, dof)
    fit_ok = n_inf == 0 or float(chdtrc(dof, rows[0].chi2)) >= opts.fit_p_value
    cred = _credible(names, post, opts.confidence)
    ambiguous = None
    if len(cred) > 1 or not fit_ok:
        ambiguous = tuple([names[best_c]] + [c for c in cred if c != names[best_c]])
    return _ObjectResult(inf_steps, rows, best_c, bool(fit_ok), ambiguous,
                         _aspect_marginals(ev.disp_keys, post),
                         _aspect_marginals(ev.ang_keys, post))


def _step_inference(ev: _Evidence, k: int, objects: tuple[str, ...], confidence: float,
                    identified: dict[tuple[str, str], set[str]]) -> StepInference:
    """Step ``k``'s table; adds the terms it identifies on its own to ``identified``."""
    names, n_cand = ev.names, len(ev.names)
    best: dict[str, str] = {}
    pk: dict[str, float] = {}
    cred_k: dict[str, tuple[str, ...]] = {}
    aspects_k: dict[str, dict[str, tuple[str, ...]]] = {}
    for o, obj in enumerate(objects):
        if not ev.moves[k, o]:
            continue
        post = _softmax(ev.ll_steps[k, o])
        c = _choose(ev.ll_steps[k, o])
        best[obj], pk[obj] = names[c], float(post[c])
        cred_k[obj] = _credible(names, post, confidence)
        aspects_k[obj] = {}
        for kind, keys in (("displacement", ev.disp_keys), ("angle", ev.ang_keys)):
            terms = list(dict.fromkeys(keys))
            marg = np.array([sum(float(post[c2]) for c2 in range(n_cand)
                                 if keys[c2] == t) for t in terms])
            aspects_k[obj][kind] = _credible(terms, marg, confidence)
            if len(aspects_k[obj][kind]) == 1:
                identified.setdefault((obj, kind), set()).add(aspects_k[obj][kind][0])
    return StepInference(k, best, pk, cred_k, aspects_k)


def _per_step(ev: _Evidence, objects: tuple[str, ...], confidence: float
              ) -> tuple[tuple[StepInference, ...], tuple[str, ...]]:
    """The per-step tables and the objects whose identified terms vary between steps."""
    # the terms a step identifies on its own, per object and aspect
    identified: dict[tuple[str, str], set[str]] = {}
    per_step = tuple(_step_inference(ev, k, objects, confidence, identified)
                     for k in range(1, ev.moves.shape[0]))
    varying = tuple(o for o in objects
                    if any(len(identified.get((o, kind), ())) > 1
                           for kind in ("displacement", "angle")))
    return per_step, varying


def _choice(names: tuple[str, ...], objects: tuple[str, ...],
            results: dict[str, _ObjectResult]) -> dict[str, str]:
    """Each object's chosen candidate; uninformative objects take the common one."""
    spec_map = {obj: names[results[obj].best] for obj in objects}
    # an object no demonstration moves says nothing: it takes the candidate most of the
    # informative objects got (a bystander of an arrangement stays part of it)
    told = [spec_map[name] for name in objects if results[name].informative]
    if told:
        common = max(names, key=lambda c: (told.count(c), -names.index(c)))
        for name in objects:
            if not results[name].informative:
                spec_map[name] = common
    return spec_map


def infer_metrics(
    demonstrations: Sequence[Demonstration | Subgoals],
    granularity: str = "coarse",
    candidates: Sequence[str] | None = None,
    *,
    confidence: float = DEFAULT_CONFIDENCE,
    position_noise: float = EFFECTIVE_POSITION_NOISE,
    angle_noise: float = EFFECTIVE_ANGLE_NOISE,
    fit_p_value: float = DEFAULT_FIT_P_VALUE,
    rests: bool = True,
) -> MetricInference:
    """Infer each object's effect metric from several demonstrations of one task.

    See the module docstring for the method (leave-one-out prediction of each
    demonstration from every other through each candidate's minimiser, report
    8.1; calibrated Gaussian posterior; ambiguity; per-step tables, report 8.2).

    Args:
        demonstrations: K >= 2 demonstrations (or their Subgoals) of the same
            task, with the same objects, from different demonstrator starts.
        granularity: the sub-goal preset (:func:`alice_gym.core.subgoals.extract_subgoals`);
            ``"end"`` compares the whole demonstrations' effects.
        candidates: candidate metric texts (one object's terms each, e.g.
            ``"relative_position+orientation"``); default :func:`default_candidates`.
            Ties go to the earlier candidate.
        confidence: posterior a best candidate needs not to be ambiguous, in (0.5, 1).
        position_noise: effective noise of one sub-goal position, metres per axis.
        angle_noise: effective noise of one sub-goal angle, radians.
        fit_p_value: chi-square p-value below which no candidate explains an object.
        rests: compare the rest steps (module docstring); ``False``: every sub-goal.

    Returns:
        A :class:`MetricInference`.

    Raises:
        InputError: fewer than 2 demonstrations, demonstrations of different
            objects or with different numbers of steps (argument
            ``demonstrations``), a bad candidate (``candidates``) or number.
    """
    demos = _check_demonstrations(demonstrations)
    objects = tuple(demos[0].objects)
    opts = _check_options(confidence, position_noise, angle_noise, fit_p_value, rests)
    names, metrics = _parse_candidates(candidates, objects)
    data = _effect_data(demos, objects, granularity, opts.rests)  # (K, S, N, 3)
    moves = _moves(data)
    residuals = _residuals(data, moves, metrics, opts)
    k_demos = len(demos)
    ev = _Evidence(names, [_aspect_key(m, "displacement") for m in metrics],
                   [_aspect_key(m, "angle") for m in metrics], moves, residuals,
                   -0.5 * residuals.chi / k_demos, k_demos)
    results = {obj: _object_result(ev, o, opts) for o, obj in enumerate(objects)}
    per_step, varying = _per_step(ev, objects, opts.confidence)
    spec_map = _choice(names, objects, results)
    return MetricInference(
        spec=parse_metrics(spec_map, objects).to_string(), objects=objects,
        ambiguous={obj: r.ambiguous for obj, r in results.items() if r.ambiguous is not None},
        scores={obj: r.scores for obj, r in results.items()},
        displacement={obj: r.displacement for obj, r in results.items()},
        angle={obj: r.angle for obj, r in results.items()},
        explained={obj: r.explained for obj, r in results.items()},
        informative_steps={obj: r.informative for obj, r in results.items()},
        per_step=per_step, varying=varying, n_demonstrations=k_demos,
        n_steps=int(data.shape[1]), granularity=str(granularity),
        position_noise=opts.position_noise, angle_noise=opts.angle_noise,
        confidence=opts.confidence, candidates=names, choice=spec_map)


def aspect_ambiguity(result: MetricInference, obj: str,
                     confidence: float | None = None) -> dict[str, tuple[str, ...]]:
    """Per aspect (``"displacement"``, ``"angle"``) of ``obj``: its credible set of terms.

    A set of one term means that aspect is identified even when the
    combination as a whole is ambiguous (e.g. a block that is only translated
    cannot tell ``rotation`` from ``mirror_rotation``, but its displacement
    metric may be clear).
    """
    conf = result.confidence if confidence is None else float(confidence)
    out: dict[str, tuple[str, ...]] = {}
    for kind, table in (("displacement", result.displacement), ("angle", result.angle)):
        names = list(table[obj])
        post = np.array([table[obj][n] for n in names])
        out[kind] = _credible(names, post, conf)
    return out

