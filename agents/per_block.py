"""One block at a time: the manipulator's task as a chain of single-block goal episodes.

``Jabberwocky-Manipulator-v0`` asks one arm to put every block at its target,
with a goal of ``4N`` numbers and a reward that says nothing until a block
moves.  :class:`PerBlockVecEnv` presents it to stable-baselines3 as a sequence
of single-block goal-conditioned episodes on the same running environment
(object-centric goal decomposition, as in the Fetch pick-and-place tasks with
distractors):

* At the start of each sub-episode one block is *selected* by
  :func:`select_block`: the block the cup holds, else the block furthest from
  its target among those outside the tolerances (with ``select="free_target"``,
  among those whose target no other block occupies).
* The learner sees the tool, the selected block, its target and the other
  blocks (table below); the goal is the selected block's ``x, y, cos theta,
  sin theta`` (positions scaled by ``scale`` about the table centre).
* Reward: minus the selected block's term of the environment's reward (metres,
  ``position error + angle_weight * angle error``; aspects the block's metric
  does not use count zero), minus ``reach`` times the distance from the cup to
  the block's top face (plus ``grip_offset``) while the block is not held,
  minus ``disturb`` times how far the *other* blocks have been moved since the
  sub-episode began (summed distances, m), minus ``fault_penalty`` on the step
  that pushes a block off the table, plus ``success_bonus`` on steps that end
  with the block within tolerance of the goal and released.  The shaping terms
  depend on the transition only (they travel in ``info["reach"]``,
  ``info["disturb"]`` and ``info["fault"]``) and the bonus on the goals and
  ``info["held"]``, so hindsight relabelling (HER) recomputes the
  goal-dependent parts and keeps the shaping.
* A sub-episode ends *terminated* (*truncated* with ``success_truncates``)
  when the selected block lies within both tolerances with the cup released;
  *truncated* after ``max_steps`` steps or when :func:`select_block` would now
  pick another block (the cup picked up a different one, or dropped this one
  away from its target).  The next sub-episode continues the same environment
  episode; the environment is reset only when its own episode ends.
* With ``prefix_starts`` ``p > 0``, a share ``p`` of the environment's episodes
  begin with a *scripted prefix*: the scripted controller (the analytic
  solver's recipe, as in :func:`prefill_with_scripted`) runs for a random
  number of steps, uniform in ``1 .. prefix_max``, before the learner takes
  over.  The learner then starts from every stage of a demonstration: a block
  carried, a block held over its target, one or two blocks already placed.
  This is starting from demonstration states (Backplay, Resnick et al. 2018;
  Salimans and Chen 2018, "Learning Montezuma's Revenge from a single
  demonstration"), reached by replaying the controller rather than by
  restoring simulator states.  The prefix's steps are environment steps: they
  are counted in :attr:`PerBlockVecEnv.prefix_steps` (``agents.train`` counts
  them in the training budget) and are not stored as transitions.
* The *hybrid* (:class:`HybridRules`): a grip gate (``no_regrip``) and the
  command layer's grip and place phases as low-level primitives
  (``auto_grip``, ``auto_place``;
  :meth:`~alice_gym.bodies.manipulator.commands.ManipulatorCommandLayer.grip_step`
  and ``place_step``) take over parts of the action.

The options are those of the best low-level configuration (the
``Jabberwocky-Manipulator-v0`` entry of ``agents/hyperparams/sac.yml``) and the
few a researcher would turn; options that measured no gain were removed
(:mod:`agents.removed` names them and where their measurements are recorded).

| key | shape | content |
|---|---|---|
| ``observation`` | ``(23 + 2 (N - 1),)``, ``+ 5`` with ``fine`` | tool ``x, y, z, cos yaw, sin yaw``; joint velocities (4); suction; holds the selected block; holds another; selected block ``x, y, cos, sin``; cup-to-block and block-to-target ``dx, dy``; target ``cos, sin`` relative to the block; progress; the other blocks' ``x, y``; with ``fine``, five fine-error features (:class:`BlockView`) |
| ``achieved_goal`` | ``(4,)`` | the selected block's ``x, y, cos theta, sin theta`` |
| ``desired_goal`` | ``(4,)`` | its current target, same encoding |

The action space is the environment's.  :class:`PerBlockPolicy` puts a trained
model back on the real environment: it applies the same selection rule to the
environment's observation (as the training view does), builds the
single-block observation and predicts the arm's action.  Everything is computed
from the environment's observation alone (the tool pose by the arm's forward
kinematics), so the policy needs no access to the simulator.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from agents.removed import removed_option, without_removed
from agents.views import OneEnvVecEnv
from alice_gym.bodies.manipulator.commands import ManipulatorCommandLayer
from alice_gym.bodies.manipulator.embodiment import ManipulatorEmbodiment
from alice_gym.core.solver import SOLVE_ORDERS
from alice_gym.core.validate import check_in_range, check_one_of, check_true_false
from alice_gym.core.workspace import OVERLAP_AREA_TOLERANCE, overlap_area

__all__ = ["PerBlockVecEnv", "PerBlockPolicy", "PerBlockOptions", "HybridRules", "BlockView",
           "select_block", "target_free", "covering_blocks", "block_spaces", "prefill_with_scripted", "SELECT_RULES"]

#: the block-selection rules of :func:`select_block` (the view's ``select``)
SELECT_RULES = ("furthest", "free_target")
_SUCTION = 4  # the manipulator action's suction component
_CENTER = 0.25
_FINE_FEATURES = 5
_FINE_POSITION_GAIN = 30.0  # 1/m: tanh(30 * 1 cm) = 0.29, tanh(30 * 5 cm) = 0.91
_FINE_ANGLE_GAIN = 6.0  # 1/rad: tanh(6 * 5 degrees) = 0.48
_MAX_RULE_HEIGHT = 0.2  # m


def _drop_removed(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``kwargs`` (a run's ``per_block_kwargs``) without the removed options held at their
    "off" values; a removed option at any other value is an error
    (:func:`agents.removed.removed_option`)."""
    message = removed_option(kwargs, allow_off=True)
    if message is not None:
        raise ValueError(message)
    return without_removed(kwargs)


@dataclass(frozen=True)
class HybridRules:
    """The hybrid's scripted parts, applied to the learner's action by the training view and by
    :class:`PerBlockPolicy` alike (:meth:`apply`).

    Args:
        no_regrip: a *grip gate*: the suction is held off while nothing is held
            and the cup's centre is over a placed block
            (:meth:`BlockView.over_placed`).  Without it a policy whose suction
            stays on picks a block it has just placed up again.
        auto_place: with a height ``h > 0`` (m, at most 0.2), a *place
            primitive* takes over while the selected block is held within both
            tolerances of its target: the command layer's place and release
            phases one step at a time (straight down, suction on, off once the
            cup face is at most ``h`` above a resting block's top;
            :meth:`BlockView.place_action`).  The replay buffer stores the
            learner's own action (SB3 stores what it asked for), the transition
            is what the primitive did.
        auto_grip: a *grip primitive*: while nothing is held and the cup's
            centre lies over the selected block's top face, the command layer's
            descend and grip phases (straight down to 1 mm above the face,
            suction on; :meth:`BlockView.grip_action`), so the cup attaches on
            arrival.  The learner brings the cup over the block.
    """

    no_regrip: bool = False
    auto_place: float = 0.0
    auto_grip: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "no_regrip", check_true_false("no_regrip", self.no_regrip))
        object.__setattr__(self, "auto_grip", check_true_false("auto_grip", self.auto_grip))
        object.__setattr__(self, "auto_place", check_in_range(
            "auto_place", self.auto_place, 0.0, _MAX_RULE_HEIGHT,
            what=f"a height in [0, {_MAX_RULE_HEIGHT:g}] m"))

    def apply(self, view: BlockView, parts: dict[str, Any], i: int,
              action: NDArray[np.float32]) -> NDArray[np.float32]:
        """``action`` for selected block ``i`` after the rules: the grip gate switches the
        suction off; the grip primitive, else the place primitive, replaces the whole
        action.  The input is never modified."""
        if self.no_regrip and view.over_placed(parts):
            action = action.copy()
            action[_SUCTION] = -1.0
        if self.auto_grip:
            gripping = view.grip_action(parts, i, action)
            if gripping is not None:
                return gripping
        if self.auto_place:
            placing = view.place_action(parts, i, self.auto_place, action)
            if placing is not None:
                action = placing
        return action


@dataclass(frozen=True)
class PerBlockOptions:
    """The per-block view's options (checked on construction; a bad value is a ``ValueError``
    naming the option).

    Args:
        scale: position scale of the learner's inputs (rewards stay in metres).
        reach: weight of the cup-to-block shaping term (0 disables it).
        max_steps: step limit of one sub-episode.
        disturb: weight of the other blocks' displacement since the
            sub-episode began (0 disables it).
        grip_offset: added to the reach distance (m) while the block is not
            held, so that holding it is worth ``reach * grip_offset`` per step.
        success_bonus: added to the reward of every step that ends with the
            block within both tolerances of the goal and not held (a function of
            the goals and the stored ``info["held"]``, so HER relabels it too).
        fine: add the fine-error features to the observation (:class:`BlockView`).
        prefix_starts: the share of environment episodes that begin with a
            scripted prefix (module doc); 0 disables it.
        prefix_max: the longest scripted prefix (steps); the controller's
            whole run from a start is about 400 steps for three blocks.
        success_truncates: end a sub-episode whose block is placed (and every
            end the environment reports as terminated: its successful end, and
            a block pushed off the table) as *truncated* rather than
            *terminated*, so that the learner bootstraps from the placed state.
            Needed with a positive ``success_bonus``: HER relabels rewards but
            keeps the stored termination flags, so relabelled goals that a
            resting block already meets earn the bonus at every step without
            ever terminating and the critic values "not done yet" above a real
            placement.
        fault_penalty: subtracted from the reward of the step on which the
            environment's episode ends with a block pushed off the table
            (``info["fault"]``, kept by HER); in ``[0, 100]``.
        select: the block-selection rule (:func:`select_block`, one of
            :data:`SELECT_RULES`); :class:`PerBlockPolicy` must use the same.
        scripted_order: the analytic solver's ``order`` for the recipes the
            scripted controller follows in prefixes and in
            :func:`prefill_with_scripted`; ``"search"`` tries another order where
            the default one's moves are blocked.
        no_regrip, auto_place, auto_grip: the hybrid's rules (:class:`HybridRules`).
    """

    scale: float = 6.67
    reach: float = 0.5
    max_steps: int = 150
    disturb: float = 0.0
    grip_offset: float = 0.0
    success_bonus: float = 0.0
    fine: bool = False
    prefix_starts: float = 0.0
    prefix_max: int = 400
    success_truncates: bool = False
    fault_penalty: float = 0.0
    select: str = "furthest"
    scripted_order: str = "dependency"
    no_regrip: bool = False
    auto_place: float = 0.0
    auto_grip: bool = False

    def __post_init__(self) -> None:
        numbers = {"scale": (0.0, None), "reach": (0.0, None), "disturb": (0.0, None),
                   "grip_offset": (0.0, None), "success_bonus": (0.0, None),
                   "prefix_starts": (0.0, 1.0), "fault_penalty": (0.0, 100.0)}
        for key, (low, high) in numbers.items():
            value = check_in_range(key, getattr(self, key), low, high,
                              what="a number > 0" if key == "scale" else None)
            if key == "scale" and value <= 0.0:
                raise ValueError(f"scale must be a number > 0, got {getattr(self, key)!r}")
            object.__setattr__(self, key, value)
        for key in ("max_steps", "prefix_max"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{key} must be at least 1, got {value!r}")
            object.__setattr__(self, key, int(value))
        for key in ("fine", "success_truncates"):
            object.__setattr__(self, key, check_true_false(key, getattr(self, key)))
        check_one_of("select", self.select, SELECT_RULES)
        check_one_of("scripted_order", self.scripted_order, SOLVE_ORDERS)
        HybridRules(self.no_regrip, self.auto_place, self.auto_grip)  # checks them
        object.__setattr__(self, "auto_place", float(self.auto_place))

    @classmethod
    def from_mapping(cls, kwargs: Mapping[str, Any] | None) -> PerBlockOptions:
        """Options from a mapping (a run's ``per_block_kwargs``); the removed options
        (:mod:`agents.removed`) are accepted at their "off" values only, any other key is an
        error naming the valid ones."""
        kw = _drop_removed(kwargs or {})
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(kw) - set(valid))
        if unknown:
            raise ValueError(f"unknown per-block option(s) {', '.join(map(repr, unknown))}; "
                             f"valid: {', '.join(valid)}")
        return cls(**kw)

    @property
    def rules(self) -> HybridRules:
        """The hybrid's rules among these options."""
        return HybridRules(self.no_regrip, self.auto_place, self.auto_grip)

    def as_dict(self) -> dict[str, Any]:
        """The options as a plain dict (``config.json``'s ``per_block_kwargs``)."""
        return dataclasses.asdict(self)


def block_spaces(n: int, fine: bool = False) -> tuple[spaces.Dict, int]:
    """The single-block observation space for ``n`` blocks and its observation size
    (``fine`` adds the five fine-error features, see :class:`BlockView`)."""
    dim = 23 + 2 * (n - 1) + (_FINE_FEATURES if fine else 0)
    obs = spaces.Dict({
        "observation": spaces.Box(-10.0, 10.0, (dim,), np.float32),
        "achieved_goal": spaces.Box(-10.0, 10.0, (4,), np.float32),
        "desired_goal": spaces.Box(-10.0, 10.0, (4,), np.float32),
    })
    return obs, dim


class BlockView:
    """Parses the manipulator environment's observation and scores single blocks.

    Args:
        env: the (unwrapped) manipulator environment whose observation layout,
            tolerances, ``angle_weight`` and metric aspects are used.
        scale: position scale about the table centre for the learner's inputs.
        fine: append five *fine-error* features to the observation: ``tanh`` of
            30/m times the block-to-target ``dx, dy``, of 6/rad times the
            block's signed angle error (wrapped to a half turn for a symmetric
            metric), and of 30/m times the cup-to-block ``dx, dy``.  With
            positions scaled by ``scale`` alone, the last centimetre of the
            1 cm tolerance spans 0.07 input units; these features spread the
            region around the tolerances over most of ``(-1, 1)`` and saturate
            far away.
        select: the block-selection rule of :func:`select_block`, one of
            :data:`SELECT_RULES`.
    """

    def __init__(self, env: Any, scale: float = 6.67, fine: bool = False,
                 select: str = "furthest") -> None:
        if select not in SELECT_RULES:
            raise ValueError(f"select must be one of {', '.join(SELECT_RULES)}, got {select!r}")
        #: the block-selection rule (:func:`select_block`)
        self.select = select
        u = env.unwrapped
        self.n = int(u.n_objects)
        self.scale = float(scale)
        self.fine = bool(fine)
        self.angle_weight = float(u.angle_weight)
        self.position_tolerance = float(u.position_tolerance)
        self.angle_tolerance = float(u.angle_tolerance)
        #: ``(N, 2)`` half length and half width of each block's footprint (m)
        self.half_footprints = 0.5 * np.asarray(u.embodiment.footprints, dtype=np.float64)
        #: ``(N,)`` half diagonals: two footprints farther apart than the sum cannot overlap
        self.half_diagonals = np.hypot(self.half_footprints[:, 0], self.half_footprints[:, 1])
        # per block: (uses position, uses angle, symmetric under a half turn)
        self.aspects = [tuple(bool(v) for v in m)
                        for m in zip(*(x.tolist() for x in u.metric_spec.aspect_masks()))]
        if not any(p or a for p, a, _ in self.aspects):
            raise ValueError("the metric constrains no block")
        #: the height (m) of a resting block's top face above the table
        self.block_top = float(u.embodiment.block_height)

    # ----------------------------------------------------------- parsing
    def parts(self, obs: dict[str, NDArray[Any]]) -> dict[str, Any]:
        """Joint state, suction, held block, block poses, targets and progress."""
        o = np.asarray(obs["observation"], dtype=np.float64)
        n = self.n
        q, qd = o[0:4], o[4:8]
        held_onehot = o[9 : 9 + n]
        held = int(np.argmax(held_onehot)) if held_onehot.max() > 0.5 else -1
        ach = np.asarray(obs["achieved_goal"], dtype=np.float64).reshape(n, 4)
        des = np.asarray(obs["desired_goal"], dtype=np.float64).reshape(n, 4)
        return {"q": q, "qd": qd, "suction": o[8] > 0.5, "held": held, "achieved": ach,
                "desired": des, "progress": o[-1]}

    def block_errors(self, achieved: NDArray[np.float64], desired: NDArray[np.float64],
                     i: int) -> tuple[float, float]:
        """Block ``i``'s position (m) and angle (rad) errors; unused aspects count zero."""
        use_p, use_a, sym = self.aspects[i]
        a, d = achieved[i], desired[i]
        p = math.hypot(a[0] - d[0], a[1] - d[1]) if use_p else 0.0
        ang = 0.0
        if use_a:
            dth = math.atan2(a[3] * d[2] - a[2] * d[3], a[2] * d[2] + a[3] * d[3])
            ang = abs(dth)
            if sym:
                ang = min(ang, math.pi - ang)
        return p, ang

    def done(self, parts: dict[str, Any], i: int) -> bool:
        """Block ``i`` within both tolerances and not held."""
        p, a = self.block_errors(parts["achieved"], parts["desired"], i)
        return (parts["held"] != i and p <= self.position_tolerance
                and a <= self.angle_tolerance)

    def cup_lift(self, parts: dict[str, Any]) -> float:
        """The cup face's height (m) above a resting block's top face (0 when touching it)."""
        return float(ManipulatorEmbodiment.forward_kinematics(parts["q"])[2] - self.block_top)

    def place_action(self, parts: dict[str, Any], i: int, height: float,
                     action: NDArray[np.float32]) -> NDArray[np.float32] | None:
        """The place primitive (``auto_place``): while block ``i`` is held within both
        tolerances of its target, the command layer's place step
        (:meth:`~alice_gym.bodies.manipulator.commands.ManipulatorCommandLayer.place_step`:
        straight down, suction on, and off once the cup face is at most ``height`` m above
        a resting block's top); None otherwise (the learner's ``action`` stands)."""
        if height <= 0.0 or parts["held"] != i:
            return None
        p, a = self.block_errors(parts["achieved"], parts["desired"], i)
        if p > self.position_tolerance or a > self.angle_tolerance:
            return None
        return ManipulatorCommandLayer.place_step(self.cup_lift(parts), height).astype(
            action.dtype, copy=False)

    def over_block(self, parts: dict[str, Any], j: int,
                   tool: NDArray[np.float64] | None = None) -> bool:
        """The cup's centre lies over block ``j``'s (rotated) footprint (``tool``: the tool
        pose of ``parts``, if the caller has it already)."""
        if tool is None:
            tool = ManipulatorEmbodiment.forward_kinematics(parts["q"])
        x, y, c, s = parts["achieved"][j]
        dx, dy = tool[0] - x, tool[1] - y
        hx, hy = self.half_footprints[j]
        return bool(abs(c * dx + s * dy) <= hx and abs(-s * dx + c * dy) <= hy)

    def grip_action(self, parts: dict[str, Any], i: int,
                    action: NDArray[np.float32]) -> NDArray[np.float32] | None:
        """The grip primitive (``auto_grip``): while nothing is held, block ``i`` is not
        placed and the cup's centre lies over its top face, the command layer's grip step
        (:meth:`~alice_gym.bodies.manipulator.commands.ManipulatorCommandLayer.grip_step`: straight
        down, at most one step's travel, to 1 mm above the top face, suction on), so that
        the cup attaches on arrival; None otherwise (the learner's ``action`` stands)."""
        if parts["held"] >= 0 or self.done(parts, i) or not self.over_block(parts, i):
            return None
        return ManipulatorCommandLayer.grip_step(self.cup_lift(parts)).astype(action.dtype,
                                                                              copy=False)

    def over_placed(self, parts: dict[str, Any]) -> bool:
        """The gate of ``no_regrip``: nothing is held and the cup's centre lies over the
        footprint of a *placed* block (one within both tolerances of its target), where
        switching the suction on would pick it up again."""
        if parts["held"] >= 0:
            return False
        ach, des = parts["achieved"], parts["desired"]
        tool = ManipulatorEmbodiment.forward_kinematics(parts["q"])
        for j in range(self.n):
            if self.over_block(parts, j, tool):
                p, a = self.block_errors(ach, des, j)
                return p <= self.position_tolerance and a <= self.angle_tolerance
        return False

    def observe(self, parts: dict[str, Any], i: int) -> dict[str, NDArray[np.float32]]:
        """The single-block observation for block ``i`` (see the module's table)."""
        s, c = self.scale, _CENTER
        tool = ManipulatorEmbodiment.forward_kinematics(parts["q"])
        ach, des = parts["achieved"], parts["desired"]
        b, g = ach[i], des[i]
        others = np.delete(ach[:, :2], i, axis=0).ravel()
        held = parts["held"]
        # target orientation relative to the block's: cos, sin of (target - current)
        rel_c = g[2] * b[2] + g[3] * b[3]
        rel_s = g[3] * b[2] - g[2] * b[3]
        obs = np.concatenate([
            [(tool[0] - c) * s, (tool[1] - c) * s, tool[2] * s, math.cos(tool[3]), math.sin(tool[3])],
            parts["qd"] * 0.2,
            [1.0 if parts["suction"] else 0.0, 1.0 if held == i else 0.0,
             1.0 if held >= 0 and held != i else 0.0],
            [(b[0] - c) * s, (b[1] - c) * s, b[2], b[3]],
            [(b[0] - tool[0]) * s, (b[1] - tool[1]) * s, (g[0] - b[0]) * s, (g[1] - b[1]) * s],
            [rel_c, rel_s, parts["progress"]],
            (others - c) * s,
        ])
        if self.fine:
            dth = math.atan2(rel_s, rel_c)
            if self.aspects[i][2]:  # symmetric under a half turn: the nearer of the two
                dth = (dth + 0.5 * math.pi) % math.pi - 0.5 * math.pi
            k = _FINE_POSITION_GAIN
            obs = np.concatenate([obs, np.tanh([
                k * (g[0] - b[0]), k * (g[1] - b[1]), _FINE_ANGLE_GAIN * dth,
                k * (b[0] - tool[0]), k * (b[1] - tool[1])])])
        return {
            "observation": np.clip(obs, -10.0, 10.0).astype(np.float32),
            "achieved_goal": np.array([(b[0] - c) * s, (b[1] - c) * s, b[2], b[3]], np.float32),
            "desired_goal": np.array([(g[0] - c) * s, (g[1] - c) * s, g[2], g[3]], np.float32),
        }

    def reach(self, parts: dict[str, Any], i: int, grip_offset: float = 0.0) -> float:
        """Distance (m) from the cup face to block ``i``'s top-face centre, plus
        ``grip_offset`` while the block is not held; 0 while it is held."""
        if parts["held"] == i:
            return 0.0
        tool = ManipulatorEmbodiment.forward_kinematics(parts["q"])
        b = parts["achieved"][i]
        return grip_offset + math.sqrt(
            (tool[0] - b[0]) ** 2 + (tool[1] - b[1]) ** 2 + (tool[2] - self.block_top) ** 2)

    def goal_errors(self, achieved: NDArray[Any], desired: NDArray[Any]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (m) and angle (rad) errors between ``(..., 4)`` scaled goals.

        An aspect the metric does not use counts zero.  The aspects are the
        first block's (those of a relabelled goal's block are unknown);
        :class:`PerBlockVecEnv` refuses metrics whose blocks do not all
        constrain the same aspects.
        """
        a = np.asarray(achieved, np.float64)
        d = np.asarray(desired, np.float64)
        use_p, use_a, sym = self.aspects[0]
        pos = np.zeros(a.shape[:-1])
        ang = np.zeros(a.shape[:-1])
        if use_p:
            pos = np.linalg.norm(a[..., :2] - d[..., :2], axis=-1) / self.scale
        if use_a:
            ang = np.abs(np.arctan2(a[..., 3] * d[..., 2] - a[..., 2] * d[..., 3],
                                    a[..., 2] * d[..., 2] + a[..., 3] * d[..., 3]))
            if sym:
                ang = np.minimum(ang, np.pi - ang)
        return pos, ang

    def within(self, achieved: NDArray[Any], desired: NDArray[Any]) -> NDArray[np.bool_]:
        """Whether ``(..., 4)`` scaled goals are within both tolerances."""
        pos, ang = self.goal_errors(achieved, desired)
        return np.asarray((pos <= self.position_tolerance) & (ang <= self.angle_tolerance))

    def goal_reward(self, achieved: NDArray[Any], desired: NDArray[Any]) -> NDArray[np.float64]:
        """Minus the position + weighted angle error between ``(..., 4)`` scaled goals (m)."""
        pos, ang = self.goal_errors(achieved, desired)
        return np.asarray(-(pos + self.angle_weight * ang))


def covering_blocks(view: BlockView, parts: dict[str, Any], i: int) -> list[int]:
    """The other blocks whose current footprint overlaps block ``i``'s target footprint."""
    ach, des = parts["achieved"], parts["desired"]
    radius = view.half_diagonals
    sizes = 2.0 * view.half_footprints
    target = (des[i, 0], des[i, 1], math.atan2(des[i, 3], des[i, 2]))
    cover = []
    for j in range(view.n):
        if j == i or math.hypot(ach[j, 0] - des[i, 0], ach[j, 1] - des[i, 1]) >= radius[i] + radius[j]:
            continue
        pose = (ach[j, 0], ach[j, 1], math.atan2(ach[j, 3], ach[j, 2]))
        if overlap_area(target, sizes[i], pose, sizes[j]) > OVERLAP_AREA_TOLERANCE:
            cover.append(j)
    return cover


def target_free(view: BlockView, parts: dict[str, Any], i: int) -> bool:
    """Block ``i``'s target footprint overlaps no other block's current footprint."""
    return not covering_blocks(view, parts, i)


def select_block(view: BlockView, parts: dict[str, Any]) -> int:
    """The block to work on: the one held, else one of those not done; if every block is
    done, the furthest from its target overall.

    Among the blocks not done, ``view.select`` decides:

    * ``"furthest"``: the furthest from its target (error ``position + angle_weight *
      angle``; ties to the lowest index).
    * ``"free_target"``: the furthest among those whose target footprint overlaps no
      other block where it lies now, else (all targets occupied) the furthest.  A block
      whose target another block occupies cannot be put down there; moving the
      occupier first frees it.
    """
    if parts["held"] >= 0:
        return int(parts["held"])
    errors = []
    for i in range(view.n):
        p, a = view.block_errors(parts["achieved"], parts["desired"], i)
        errors.append(p + view.angle_weight * a)
    todo = [i for i in range(view.n) if not view.done(parts, i)]
    if not todo:
        return int(np.argmax(errors))
    if view.select == "free_target":
        free = [i for i in todo if target_free(view, parts, i)]
        todo = free or todo
    return max(todo, key=lambda i: (errors[i], -i))




class PerBlockVecEnv(OneEnvVecEnv):
    """The manipulator environment as a chain of single-block goal episodes (module doc).

    Args:
        env: a ``Jabberwocky-Manipulator-v0`` environment (wrappers such as
            ``Monitor`` are kept for stepping).
        options: the view's options (:class:`PerBlockOptions`); or give them as
            keyword arguments (``reach=0.5, auto_grip=True, ...``), not both.
    """

    def __init__(self, env: Any, options: PerBlockOptions | None = None, **kwargs: Any) -> None:
        if options is not None and kwargs:
            raise TypeError("give the per-block options as options= or as keywords, not both")
        opts = options if options is not None else PerBlockOptions(**kwargs)
        #: the view's options
        self.options = opts
        #: the hybrid's rules (grip gate, grip and place primitives)
        self.rules = opts.rules
        self.env = env
        self.view = BlockView(env, opts.scale, opts.fine, opts.select)
        if len(set(self.view.aspects)) != 1:
            raise ValueError("per_block needs every block to use the same metric aspects")
        #: the analytic solver's order for the scripted controller (prefixes, prefill)
        self.scripted_order = opts.scripted_order
        self.max_steps = opts.max_steps
        self.prefix_starts, self.prefix_max = opts.prefix_starts, opts.prefix_max
        #: environment steps taken by scripted prefixes (not seen by the learner)
        self.prefix_steps = 0
        #: how many environment episodes began with a scripted prefix
        self.prefix_episodes = 0
        self._prefix_rng = np.random.default_rng(0)
        self._prefix_enabled = True
        #: whether step_async applies the hybrid's rules (off for the scripted prefill)
        self._rules_enabled = True
        self._others0: NDArray[np.float64] = np.zeros((self.view.n, 2))
        obs_space, _ = block_spaces(self.view.n, self.view.fine)
        super().__init__(1, obs_space, env.action_space)
        self._action: NDArray[np.float32] = np.zeros(env.action_space.shape, np.float32)
        self._seed: int | None = None
        self._parts: dict[str, Any] | None = None
        self._block = 0
        self._steps = 0
        self._env_done = True
        self._episode_return = 0.0
        self._episode_len = 0
        self._end_requested = False
        #: how many environment episodes have been started
        self.env_episodes = 0

    @staticmethod
    def _batch(o: dict[str, NDArray[np.float32]]) -> dict[str, NDArray[np.float32]]:
        return {k: v[None] for k, v in o.items()}

    def _start_subepisode(self) -> dict[str, NDArray[np.float32]]:
        if self._env_done:
            obs, _ = self.env.reset(seed=self._seed)
            self._seed = None
            self._env_done = False
            self._end_requested = False
            self.env_episodes += 1
            if (self._prefix_enabled and self.prefix_starts > 0.0
                    and self._prefix_rng.random() < self.prefix_starts):
                obs = self._scripted_prefix(obs)
            self._parts = self.view.parts(obs)
        assert self._parts is not None
        self._block = select_block(self.view, self._parts)
        self._others0 = self._parts["achieved"][:, :2].copy()
        self._steps = 0
        self._episode_return, self._episode_len = 0.0, 0
        return self.view.observe(self._parts, self._block)

    def _scripted_prefix(self, obs: dict[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
        """Run the scripted controller for a random number of steps from the episode's start;
        the observation where the learner takes over (the start's again, after a fresh
        reset, should the environment's episode end during the prefix)."""
        u = self.env.unwrapped
        emb = u.embodiment
        k = int(self._prefix_rng.integers(1, self.prefix_max + 1))
        controller = emb.controller(emb.commands(u.solve_recipe(order=self.scripted_order)))
        self.prefix_episodes += 1
        for _ in range(k):
            action = controller.act(emb)
            if action is None:
                break
            obs, _, terminated, truncated, _ = self.env.step(action)
            self.prefix_steps += 1
            if terminated or truncated:  # e.g. all blocks placed: start plainly instead
                obs, _ = self.env.reset()
                break
        return obs

    # ----------------------------------------------------------- VecEnv API
    def reset(self) -> dict[str, NDArray[np.float32]]:  # type: ignore[override]
        """Reset the environment (seeded once by :meth:`seed`) and select a block."""
        self._env_done = True
        return self._batch(self._start_subepisode())

    def step_async(self, actions: NDArray[Any]) -> None:
        """Store the action, after the hybrid's rules (:class:`HybridRules`)."""
        self._action = np.asarray(actions, dtype=np.float32).reshape(self.env.action_space.shape)
        if self._parts is not None and self._rules_enabled:
            self._action = self.rules.apply(self.view, self._parts, self._block, self._action)

    def _shaping(self, parts: dict[str, Any], i: int) -> tuple[float, float, bool]:
        """The transition's shaping inputs for block ``i``: cup-to-block distance, the other
        blocks' displacement since the sub-episode began, whether the cup holds ``i``."""
        reach = self.view.reach(parts, i, self.options.grip_offset)
        moved = np.linalg.norm(parts["achieved"][:, :2] - self._others0, axis=1)
        return reach, float(np.sum(moved) - moved[i]), parts["held"] == i

    def _step_reward(self, single: dict[str, NDArray[np.float32]], reach: float,
                     disturb: float, held: bool, fault: bool) -> float:
        """This step's reward (module doc); :meth:`compute_reward` gives the same from the
        stored ``info``."""
        reward = float(self.view.goal_reward(single["achieved_goal"], single["desired_goal"])
                       - self.options.reach * reach - self.options.disturb * disturb)
        if self.options.success_bonus and not held and self.view.within(single["achieved_goal"],
                                                                single["desired_goal"]):
            reward += self.options.success_bonus
        if fault:
            reward -= self.options.fault_penalty
        return reward

    def _sub_episode_end(self, parts: dict[str, Any], i: int, terminated: bool,
                         env_done: bool) -> tuple[bool, bool, bool]:
        """``(terminated, truncated, block placed)`` of the sub-episode of block ``i``."""
        block_done = self.view.done(parts, i)
        switched = select_block(self.view, parts) != i
        sub_terminated = block_done or bool(terminated)
        sub_truncated = not sub_terminated and (
            env_done or switched or self._steps >= self.max_steps)
        if self.options.success_truncates and sub_terminated:
            sub_terminated, sub_truncated = False, True
        return sub_terminated, sub_truncated, block_done

    def step_wait(self) -> Any:
        """Step the environment; end the sub-episode as described in the module doc."""
        obs, _, terminated, truncated, info = self.env.step(self._action)
        parts = self.view.parts(obs)
        self._parts = parts
        self._steps += 1
        i = self._block
        single = self.view.observe(parts, i)
        reach, disturb, held = self._shaping(parts, i)
        fault = bool(terminated) and info.get("fault") is not None
        reward = self._step_reward(single, reach, disturb, held, fault)
        self._episode_return += reward
        self._episode_len += 1
        env_done = bool(terminated or truncated) or self._end_requested
        sub_terminated, sub_truncated, block_done = self._sub_episode_end(parts, i, terminated,
                                                                          env_done)
        out: dict[str, Any] = {"reach": reach, "disturb": disturb, "held": bool(held),
                               "fault": fault, "is_success": bool(block_done),
                               "env_is_success": bool(info.get("is_success", False)),
                               "sim_steps": int(info.get("sim_steps", 1))}
        done = sub_terminated or sub_truncated
        if done:
            out["TimeLimit.truncated"] = bool(sub_truncated)
            out["terminal_observation"] = single
            out["episode"] = {"r": self._episode_return, "l": self._episode_len, "t": 0.0}
            self._env_done = env_done
            single = self._start_subepisode()
        return (self._batch(single), np.array([reward], np.float32), np.array([done]), [out])

    def end_env_episode(self) -> None:
        """Make the next step end the environment's episode (truncated, then reset)."""
        self._end_requested = True

    def compute_reward(self, achieved_goal: NDArray[Any], desired_goal: NDArray[Any],
                       info: Any) -> NDArray[np.float64]:
        """The goal term for ``(..., 4)`` goals minus the stored shaping terms (vectorised, HER)."""
        r = self.view.goal_reward(achieved_goal, desired_goal)
        if info is not None and (self.options.reach or self.options.disturb or self.options.fault_penalty):
            infos = np.ravel(info)
            shaping = np.array([self.options.reach * float(d.get("reach", 0.0))
                                + self.options.disturb * float(d.get("disturb", 0.0))
                                + self.options.fault_penalty * float(bool(d.get("fault", False)))
                                for d in infos])
            r = r - shaping.reshape(r.shape)
        if self.options.success_bonus:
            released = np.ones(r.shape, dtype=bool)
            if info is not None:
                released = ~np.array([bool(d.get("held", False)) for d in np.ravel(info)]
                                     ).reshape(r.shape)
            r = r + self.options.success_bonus * (self.view.within(achieved_goal, desired_goal) & released)
        return r

    def seed(self, seed: int | None = None) -> list[int | None]:  # type: ignore[override]
        """Seed the next environment reset (and the scripted prefixes' draws)."""
        self._seed = seed
        if seed is not None:
            self._prefix_rng = np.random.default_rng([int(seed), 7])
        return [seed]


#: the options :class:`PerBlockPolicy` reads from a run's ``per_block_kwargs``
POLICY_OPTIONS = ("scale", "fine", "select", "no_regrip", "auto_place", "auto_grip")


class PerBlockPolicy:
    """A single-block SB3 model acting on the full manipulator environment.

    ``predict(obs)`` takes the environment's observation and returns its action,
    like an SB3 model's ``predict``.  The block worked on is :func:`select_block`
    of the observation: the training view ends a sub-episode as soon as that
    rule picks another block, so it, too, always works on the rule's block.  The
    hybrid's rules (``no_regrip``, ``auto_place``, ``auto_grip``:
    :class:`HybridRules`) apply as in training.
    """

    #: the platform this view acts on
    platform = ManipulatorEmbodiment.name

    def __init__(self, model: Any, env: Any, scale: float = 6.67, fine: bool = False, *,
                 no_regrip: bool = False, select: str = "furthest", auto_place: float = 0.0,
                 auto_grip: bool = False) -> None:
        self.model = model
        self.view = BlockView(env, scale, fine, select)
        self.action_space = env.action_space
        #: the hybrid's rules, as in :class:`PerBlockVecEnv`
        self.rules = HybridRules(no_regrip, auto_place, auto_grip)

    @classmethod
    def from_kwargs(cls, model: Any, env: Any, kwargs: Mapping[str, Any] | None) -> PerBlockPolicy:
        """The policy for a run's ``per_block_kwargs`` (its ``config.json``): the options of
        :data:`POLICY_OPTIONS` (missing keys take their defaults; the training-only options
        are ignored; the removed options (:mod:`agents.removed`) are accepted at their "off"
        values only)."""
        kw = _drop_removed(kwargs or {})
        known = {f.name for f in dataclasses.fields(PerBlockOptions)}
        unknown = sorted(set(kw) - known)
        if unknown:
            raise ValueError(f"unknown per-block option(s) {', '.join(map(repr, unknown))}; "
                             f"valid: {', '.join(POLICY_OPTIONS)}")
        for key in ("fine", "no_regrip", "auto_grip"):
            check_true_false(key, kw.get(key, False))
        picked = {k: kw[k] for k in POLICY_OPTIONS if k in kw}
        scale, fine = float(picked.pop("scale", 6.67)), bool(picked.pop("fine", False))
        return cls(model, env, scale, fine, **picked)

    def predict(self, obs: dict[str, NDArray[Any]], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Any, None]:
        """The arm's action for the environment's observation."""
        parts = self.view.parts(obs)
        block = select_block(self.view, parts)
        single = self.view.observe(parts, block)
        action, _ = self.model.predict(single, deterministic=deterministic)
        out = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        return self.rules.apply(self.view, parts, block, out), None


def prefill_with_scripted(model: Any, vec: PerBlockVecEnv, episodes: int,
                          idle_steps: int = 50) -> int:
    """Put ``episodes`` environment episodes of the scripted controller into ``model``'s replay buffer.

    The analytic solver's recipe from each episode's start, executed by the
    manipulator's scripted controller (the analytic generating mechanism),
    seen through the single-block view exactly as the learner's own steps are
    (same observations, rewards, sub-episode ends), and stored with SB3's own
    ``_store_transition`` (HER relabels them like any episode).  The controller
    is a complete policy: the hybrid's rules (``no_regrip``, ``auto_place``,
    ``auto_grip``: :class:`HybridRules`), which stand in for parts of the learner,
    do not alter its actions, so each stored action is the one executed (the
    grip primitive would otherwise grip during the controller's approach, which
    then switches the suction off again).  Demonstrations
    in the replay buffer against the exploration problem of pick-and-place
    (Nair et al. 2018, "Overcoming exploration in reinforcement learning with
    demonstrations"), without their behaviour-cloning loss.  An episode whose
    commands are done is ended ``idle_steps`` later if the environment has not
    ended it.  Returns the number of environment steps taken (count them in the
    training budget).
    """
    u = vec.env.unwrapped
    emb = u.embodiment
    zero = np.zeros(vec.action_space.shape or (), dtype=np.float32)
    enabled, vec._prefix_enabled = vec._prefix_enabled, False  # demonstrations from true starts
    rules, vec._rules_enabled = vec._rules_enabled, False  # the controller's own actions
    try:
        obs = vec.reset()
        steps = 0
        for _ in range(int(episodes)):
            controller = emb.controller(emb.commands(u.solve_recipe(order=vec.scripted_order)))
            episode, idle = vec.env_episodes, 0
            while vec.env_episodes == episode:
                action = controller.act(emb)
                if action is None:
                    action = zero
                    idle += 1
                    if idle == idle_steps:
                        vec.end_env_episode()
                buffer_action = np.asarray(action, dtype=np.float32)[None]
                model._last_obs = obs
                new_obs: Any
                new_obs, reward, done, infos = vec.step(buffer_action)
                model._store_transition(model.replay_buffer, buffer_action, new_obs, reward, done, infos)
                obs = new_obs
                steps += 1
    finally:
        vec._prefix_enabled = enabled
        vec._rules_enabled = rules
    return steps


