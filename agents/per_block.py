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
  sub-episode began (summed distances, m), minus ``lift`` times the cup's
  height above a resting block's top while it holds the block, plus
  ``success_bonus`` on steps that end with the block within tolerance of the
  goal and released.  The shaping terms depend on the transition only (they
  travel in ``info["reach"]``, ``info["disturb"]`` and ``info["lift"]``) and
  the bonus on the goals and ``info["held"]``, so
  hindsight relabelling (HER) recomputes the goal-dependent parts and keeps
  the shaping.
* A sub-episode ends *terminated* (*truncated* with ``success_truncates``)
  when the selected block lies within both tolerances with the cup released;
  *truncated* after ``max_steps`` steps or when :func:`select_block` would now
  pick another block (the cup picked up a
  different one, or dropped this one away from its target).  The next
  sub-episode continues the same environment episode; the environment is reset
  only when its own episode ends.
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
* With ``suction="bernoulli"`` the suction component ``a`` of the learner's
  action is a probability rather than a threshold: the environment receives
  "on" with probability ``(1 + a) / 2`` and "off" otherwise, drawn afresh at
  every step (the replay buffer keeps ``a``).  A squashed-Gaussian policy
  (SAC) drives a binary switch's output into saturation, where its own
  sampling never tries the other state and the critic's value of the switch
  is a step it cannot differentiate; through the Bernoulli draw the value is
  linear in ``a``, so the actor's gradient points towards releasing wherever
  releasing is worth more, and the policy itself sets how often it tries
  (a Bernoulli head for the one binary part of the action, without changing
  the algorithm).  Evaluation and :class:`PerBlockPolicy` use the
  environment's own threshold at 0, the Bernoulli's more likely outcome.
  The scripted controller's suction commands are exactly -1 or +1, so its
  demonstrations are not affected.

| key | shape | content |
|---|---|---|
| ``observation`` | ``(23 + 2 (N - 1),)``, ``+ 5`` with ``fine`` | tool ``x, y, z, cos yaw, sin yaw``; joint velocities (4); suction; holds the selected block; holds another; selected block ``x, y, cos, sin``; cup-to-block and block-to-target ``dx, dy``; target ``cos, sin`` relative to the block; progress; the other blocks' ``x, y``; with ``fine``, five fine-error features (:class:`BlockView`) |
| ``achieved_goal`` | ``(4,)`` | the selected block's ``x, y, cos theta, sin theta`` |
| ``desired_goal`` | ``(4,)`` | its current target, same encoding |

The action space is the environment's.  :class:`PerBlockPolicy` puts a trained
model back on the real environment: it applies the same selection rule to the
environment's observation (as the training view does), builds the
single-block observation and predicts the arm's action.  Everything is computed from the environment's
observation alone (the tool pose by the arm's forward kinematics), so the
policy needs no access to the simulator.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from alice_gym.embodiments.manipulator import CARTESIAN_STEP, ManipulatorEmbodiment
from alice_gym.workspace import OVERLAP_AREA_TOLERANCE, overlap_area

__all__ = ["PerBlockVecEnv", "PerBlockPolicy", "BlockView", "select_block", "block_spaces",
           "prefill_with_scripted", "behaviour_clone", "SuctionReleaseNoise", "SUCTION_MODES",
           "SELECT_RULES"]

#: how the learner's suction component drives the switch (PerBlockVecEnv's ``suction``)
SUCTION_MODES = ("threshold", "bernoulli")
#: the block-selection rules of :func:`select_block` (the view's ``select``)
SELECT_RULES = ("furthest", "free_target")
_SUCTION = 4  # the manipulator action's suction component
_CENTER = 0.25
_BLOCK_TOP = 0.03  # the blocks' height: the cup face touches a resting block's top at z = 0.03 m
_GRIP_CLEARANCE = 0.001  # the grip primitive lowers the cup face to this far above the top (m)
_FINE_FEATURES = 5
_FINE_POSITION_GAIN = 30.0  # 1/m: tanh(30 * 1 cm) = 0.29, tanh(30 * 5 cm) = 0.91
_FINE_ANGLE_GAIN = 6.0  # 1/rad: tanh(6 * 5 degrees) = 0.48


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

    @staticmethod
    def cup_lift(parts: dict[str, Any]) -> float:
        """The cup face's height (m) above a resting block's top face (0 when touching it)."""
        return float(ManipulatorEmbodiment.forward_kinematics(parts["q"])[2] - _BLOCK_TOP)

    def releases(self, parts: dict[str, Any], i: int, height: float) -> bool:
        """The release rule (``auto_release``): block ``i`` is held, within both tolerances of
        its target, and the cup face is at most ``height`` m above a resting block's top face
        (so the block's underside is at most that high above the table)."""
        if height <= 0.0 or parts["held"] != i:
            return False
        p, a = self.block_errors(parts["achieved"], parts["desired"], i)
        if p > self.position_tolerance or a > self.angle_tolerance:
            return False
        return self.cup_lift(parts) <= height

    def place_action(self, parts: dict[str, Any], i: int, height: float,
                     action: NDArray[np.float32]) -> NDArray[np.float32] | None:
        """The place primitive (``auto_place``): while block ``i`` is held within both
        tolerances of its target, the action that lowers it straight down (no horizontal or
        wrist motion, suction on) and lets go once the cup face is at most ``height`` m above
        a resting block's top; None otherwise (the learner's ``action`` stands)."""
        if height <= 0.0 or parts["held"] != i:
            return None
        p, a = self.block_errors(parts["achieved"], parts["desired"], i)
        if p > self.position_tolerance or a > self.angle_tolerance:
            return None
        out = np.zeros_like(action)
        out[2] = -1.0
        out[_SUCTION] = 1.0 if self.cup_lift(parts) > height else -1.0
        return out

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
        placed and the cup's centre lies over its top face, the action that lowers the cup
        straight down (no horizontal or wrist motion; at most one step's travel, to 1 mm
        above the top face) with the suction on, so that the cup attaches on arrival; None
        otherwise (the learner's ``action`` stands)."""
        if parts["held"] >= 0 or self.done(parts, i) or not self.over_block(parts, i):
            return None
        out = np.zeros_like(action)
        out[2] = float(np.clip((_GRIP_CLEARANCE - self.cup_lift(parts)) / CARTESIAN_STEP[2],
                               -1.0, 1.0))
        out[_SUCTION] = 1.0
        return out

    def apply_rules(self, parts: dict[str, Any], i: int, action: NDArray[np.float32],
                    auto_release: float, no_regrip: bool,
                    auto_place: float, auto_grip: bool = False) -> NDArray[np.float32]:
        """``action`` for selected block ``i`` after the hybrid's rules, as the training view
        and :class:`PerBlockPolicy` both apply them: the release rule (``auto_release``,
        :meth:`releases`) and the grip gate (``no_regrip``, :meth:`over_placed`) switch the
        suction off; the grip primitive (``auto_grip``, :meth:`grip_action`) and the place
        primitive (``auto_place``, :meth:`place_action`) replace the whole action.  The
        input is never modified."""
        if (auto_release and self.releases(parts, i, auto_release)) or (
                no_regrip and self.over_placed(parts)):
            action = action.copy()
            action[_SUCTION] = -1.0
        if auto_grip:
            gripping = self.grip_action(parts, i, action)
            if gripping is not None:
                return gripping
        if auto_place:
            placing = self.place_action(parts, i, auto_place, action)
            if placing is not None:
                action = placing
        return action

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
            (tool[0] - b[0]) ** 2 + (tool[1] - b[1]) ** 2 + (tool[2] - _BLOCK_TOP) ** 2)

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


def _rule_height(name: str, value: float) -> float:
    """A rule's height (m) in ``[0, 0.2]`` (0: the rule is off), checked for both the
    training view and :class:`PerBlockPolicy`."""
    if not 0.0 <= float(value) <= 0.2:
        raise ValueError(f"{name} must be a height in [0, 0.2] m, got {value!r}")
    return float(value)


def _target_free(view: BlockView, parts: dict[str, Any], i: int) -> bool:
    """Block ``i``'s target footprint overlaps no other block's current footprint."""
    ach, des = parts["achieved"], parts["desired"]
    radius = view.half_diagonals
    sizes = 2.0 * view.half_footprints
    target = (des[i, 0], des[i, 1], math.atan2(des[i, 3], des[i, 2]))
    for j in range(view.n):
        if j == i or math.hypot(ach[j, 0] - des[i, 0], ach[j, 1] - des[i, 1]) >= radius[i] + radius[j]:
            continue
        pose = (ach[j, 0], ach[j, 1], math.atan2(ach[j, 3], ach[j, 2]))
        if overlap_area(target, sizes[i], pose, sizes[j]) > OVERLAP_AREA_TOLERANCE:
            return False
    return True


def select_block(view: BlockView, parts: dict[str, Any]) -> int:
    """The block to work on: the one held, else one of those not done; if every block is
    done, the furthest from its target overall.

    Among the blocks not done, ``view.select`` decides:

    * ``"furthest"``: the furthest from its target (error ``position + angle_weight *
      angle``; ties to the lowest index).
    * ``"free_target"``: the furthest among those whose target footprint overlaps no
      other block where it lies now, else (all targets occupied) the furthest.  A block
      whose target another block occupies cannot be put down there; moving the
      occupier first frees it.  Measured on 200 random starts of report-run1 (eval
      seeds 50000-50199), by moving blocks to their targets one at a time in the
      rule's order and failing at the first occupied target: "furthest" completes
      144, "free_target" 185.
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
        free = [i for i in todo if _target_free(view, parts, i)]
        todo = free or todo
    return max(todo, key=lambda i: (errors[i], -i))


class PerBlockVecEnv(VecEnv):
    """The manipulator environment as a chain of single-block goal episodes (module doc).

    Args:
        env: a ``Jabberwocky-Manipulator-v0`` environment (wrappers such as
            ``Monitor`` are kept for stepping).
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
        suction: ``"threshold"`` (the environment's: on when the suction
            component is above 0) or ``"bernoulli"`` (module doc).
        lift: weight of the cup face's height above a resting block's top (m)
            while the cup holds the selected block: the cost of carrying high.
            It makes the learner lower a block it holds over its target, which
            the release rule (``auto_release``) needs; it depends on the
            transition only (``info["lift"]``), so HER keeps it.
        auto_release: with a height ``h > 0`` (m), a *release rule* overrides the
            suction component: the cup lets go as soon as the selected block is
            held within both tolerances of its target with the cup face at most
            ``h`` above a resting block's top (:meth:`BlockView.releases`).  The
            learner then reaches, grips, carries, turns and lowers; releasing is
            no longer its decision.  :class:`PerBlockPolicy` applies the same
            rule, so evaluation and the ``sb3`` mechanism run the same hybrid.
        success_truncates: end a sub-episode whose block is placed (and every
            end the environment reports as terminated: its successful end, and
            a block pushed off the table) as *truncated* rather than
            *terminated*, so that the learner bootstraps from the placed state
            instead of counting its future as zero.  (Under the terminating
            default, with rewards mostly below zero, pushing a block off the
            table ends the negative rewards and looks worth it; bootstrapped,
            it is worth what the critic gives the faulted state.)  Needed with a positive
            ``success_bonus``: HER relabels rewards but keeps the stored
            termination flags, so relabelled goals that a resting block already
            meets earn the bonus at every step without ever terminating, the
            critic learns a positive value for "not yet done" (measured with
            ``agents.diagnose`` on the 600k model of configuration G: Q of
            holding a block over its target 4.8-5.2 against 0.7-0.9 for
            releasing it), and a real placement, which terminated at a value
            of about 0.17, looked like a loss.  With the flag, every end is a
            truncation, and a placed block's value is the critic's estimate
            for the placed state whether its goal is real or relabelled (about
            ``(success_bonus - reach * grip_offset) / (1 - gamma)`` if nothing
            moves it).  On its own it did not make G's continued runs release
            (``agents/hyperparams/sac.yml``).
        no_regrip: a *grip gate*: the suction is held off while nothing is held and
            the cup's centre is over a placed block (:meth:`BlockView.over_placed`).
            Without it a policy whose suction stays on picks a block it has just
            placed (or that ``auto_release`` let go of) up again: measured on
            configuration M's model with a 3 cm release rule at evaluation.
            The scripted prefill is not subject to it (nor to the other rules:
            :func:`prefill_with_scripted`).  :class:`PerBlockPolicy` applies the
            same gate.
        fault_penalty: subtracted from the reward of the step on which the
            environment's episode ends terminated by a fault (a block pushed
            off the table: ``info["fault"]``); stored as ``info["fault"]`` so
            HER keeps it.  Under ``success_truncates`` such an end is a
            truncation and is otherwise worth what the critic gives the faulted
            state; the penalty makes it a loss (13 of configuration M's 80
            hybrid failures in 100 starts were blocks pushed off the table).
        select: the block-selection rule (:func:`select_block`, one of
            :data:`SELECT_RULES`); :class:`PerBlockPolicy` must use the same.
        auto_place: with a height ``h > 0`` (m), a *place primitive* takes over
            while the selected block is held within both tolerances of its
            target: straight down, suction on, and off once the cup face is at
            most ``h`` above a resting block's top
            (:meth:`BlockView.place_action`).  The learner reaches, grips,
            carries and turns the block into tolerance; lowering and releasing
            are the primitive's.  The replay buffer stores the learner's own
            action (SB3 stores what it asked for), the transition is what the
            primitive did.  :class:`PerBlockPolicy` applies the same primitive.
        auto_grip: a *grip primitive*: while nothing is held and the cup's centre
            lies over the selected block's top face, the action becomes "straight
            down to 1 mm above the face, suction on"
            (:meth:`BlockView.grip_action`), so the cup attaches on arrival.
            The learner brings the cup over the block; lowering and switching on
            are the primitive's.  Measured on
            configuration M's model (trained without it) with the place
            primitive, the gate and ``free_target`` at evaluation, the learned
            policy's own failures were mostly stalls with nothing held: a mean
            action of zero with the cup hovering 1-2 cm above the block, or
            wandering at the lift's top.  :class:`PerBlockPolicy` applies the
            same primitive.
        scripted_order: the analytic solver's ``order`` for the recipes the
            scripted controller follows in prefixes and in
            :func:`prefill_with_scripted`; ``"search"`` (another order where the
            default one's moves are blocked) completes 92 of 100 random starts
            where ``"dependency"`` completes 67 (seeds 50000-50099).
    """

    def __init__(self, env: Any, scale: float = 6.67, reach: float = 0.5,
                 max_steps: int = 150, disturb: float = 0.0, grip_offset: float = 0.0,
                 success_bonus: float = 0.0, fine: bool = False, prefix_starts: float = 0.0,
                 prefix_max: int = 400, suction: str = "threshold",
                 success_truncates: bool = False, auto_release: float = 0.0,
                 lift: float = 0.0, no_regrip: bool = False,
                 select: str = "furthest", scripted_order: str = "dependency",
                 auto_place: float = 0.0, fault_penalty: float = 0.0,
                 auto_grip: bool = False) -> None:
        self.auto_grip = bool(auto_grip)
        if not 0.0 <= float(fault_penalty) <= 100.0:
            raise ValueError(f"fault_penalty must be in [0, 100], got {fault_penalty!r}")
        self.fault_penalty = float(fault_penalty)
        self.auto_place = _rule_height("auto_place", auto_place)
        from alice_gym.solver import SOLVE_ORDERS

        if scripted_order not in SOLVE_ORDERS:
            raise ValueError(f"scripted_order must be one of {', '.join(SOLVE_ORDERS)}, got "
                             f"{scripted_order!r}")
        #: the analytic solver's order for the scripted controller (prefixes, prefill)
        self.scripted_order = scripted_order
        self.no_regrip = bool(no_regrip)
        self.lift_weight = float(lift)
        self.auto_release = _rule_height("auto_release", auto_release)
        self.success_truncates = bool(success_truncates)
        if suction not in SUCTION_MODES:
            raise ValueError(f"suction must be one of {', '.join(SUCTION_MODES)}, got {suction!r}")
        self.suction = suction
        self._suction_rng = np.random.default_rng(1)
        if not 0.0 <= float(prefix_starts) <= 1.0:
            raise ValueError(f"prefix_starts must be in [0, 1], got {prefix_starts!r}")
        if int(prefix_max) < 1:
            raise ValueError(f"prefix_max must be at least 1, got {prefix_max!r}")
        self.prefix_starts = float(prefix_starts)
        self.prefix_max = int(prefix_max)
        #: environment steps taken by scripted prefixes (not seen by the learner)
        self.prefix_steps = 0
        #: how many environment episodes began with a scripted prefix
        self.prefix_episodes = 0
        self._prefix_rng = np.random.default_rng(0)
        self._prefix_enabled = True
        #: whether step_async applies the hybrid's rules (off for the scripted prefill)
        self._rules_enabled = True
        self.env = env
        self.view = BlockView(env, scale, fine, select)
        if len(set(self.view.aspects)) != 1:
            raise ValueError("per_block needs every block to use the same metric aspects")
        self.reach_weight = float(reach)
        self.disturb_weight = float(disturb)
        self.grip_offset = float(grip_offset)
        self.success_bonus = float(success_bonus)
        self._others0: NDArray[np.float64] = np.zeros((self.view.n, 2))
        self.max_steps = int(max_steps)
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
        """Store the action."""
        self._action = np.asarray(actions, dtype=np.float32).reshape(self.env.action_space.shape)
        if self.suction == "bernoulli":
            a = float(np.clip(self._action[_SUCTION], -1.0, 1.0))
            self._action = self._action.copy()
            self._action[_SUCTION] = 1.0 if self._suction_rng.random() < 0.5 * (1.0 + a) else -1.0
        if self._parts is not None and self._rules_enabled:
            self._action = self.view.apply_rules(self._parts, self._block, self._action,
                                                 self.auto_release, self.no_regrip,
                                                 self.auto_place, self.auto_grip)

    def step_wait(self) -> Any:
        """Step the environment; end the sub-episode as described in the module doc."""
        obs, _, terminated, truncated, info = self.env.step(self._action)
        parts = self.view.parts(obs)
        self._parts = parts
        self._steps += 1
        i = self._block
        single = self.view.observe(parts, i)
        reach = self.view.reach(parts, i, self.grip_offset)
        moved = np.linalg.norm(parts["achieved"][:, :2] - self._others0, axis=1)
        disturb = float(np.sum(moved) - moved[i])
        held = parts["held"] == i
        lift = max(0.0, self.view.cup_lift(parts)) if held else 0.0
        reward = float(self.view.goal_reward(single["achieved_goal"], single["desired_goal"])
                       - self.reach_weight * reach - self.disturb_weight * disturb
                       - self.lift_weight * lift)
        if self.success_bonus and not held and self.view.within(single["achieved_goal"],
                                                                single["desired_goal"]):
            reward += self.success_bonus
        fault = bool(terminated) and info.get("fault") is not None
        if fault:
            reward -= self.fault_penalty
        self._episode_return += reward
        self._episode_len += 1
        env_done = bool(terminated or truncated) or self._end_requested
        block_done = self.view.done(parts, i)
        switched = select_block(self.view, parts) != i
        sub_terminated = block_done or bool(terminated)
        sub_truncated = not sub_terminated and (
            env_done or switched or self._steps >= self.max_steps)
        if self.success_truncates and sub_terminated:
            sub_terminated, sub_truncated = False, True
        out: dict[str, Any] = {"reach": reach, "disturb": disturb, "lift": lift,
                               "held": bool(held), "fault": fault,
                               "is_success": bool(block_done),
                               "env_is_success": bool(info.get("is_success", False))}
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
        if info is not None and (self.reach_weight or self.disturb_weight or self.lift_weight
                                 or self.fault_penalty):
            infos = np.ravel(info)
            shaping = np.array([self.reach_weight * float(d.get("reach", 0.0))
                                + self.disturb_weight * float(d.get("disturb", 0.0))
                                + self.lift_weight * float(d.get("lift", 0.0))
                                + self.fault_penalty * float(bool(d.get("fault", False)))
                                for d in infos])
            r = r - shaping.reshape(r.shape)
        if self.success_bonus:
            released = np.ones(r.shape, dtype=bool)
            if info is not None:
                released = ~np.array([bool(d.get("held", False)) for d in np.ravel(info)]
                                     ).reshape(r.shape)
            r = r + self.success_bonus * (self.view.within(achieved_goal, desired_goal) & released)
        return r

    def close(self) -> None:
        """Close the real environment."""
        self.env.close()

    def seed(self, seed: int | None = None) -> list[int | None]:  # type: ignore[override]
        """Seed the next environment reset (and the scripted prefixes' draws)."""
        self._seed = seed
        if seed is not None:
            self._prefix_rng = np.random.default_rng([int(seed), 7])
            self._suction_rng = np.random.default_rng([int(seed), 11])
        return [seed]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """An attribute of the real environment."""
        return [getattr(self.env, attr_name)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute on the real environment."""
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        """``compute_reward`` is the single-block one (HER); others go to the real environment."""
        if method_name == "compute_reward":
            return [self.compute_reward(*method_args, **method_kwargs)]
        return [getattr(self.env, method_name)(*method_args, **method_kwargs)]

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
        """Never reported as wrapped (the single-block view is not a gym wrapper)."""
        return [False]

    def get_images(self) -> Any:
        """No images."""
        return [None]


class PerBlockPolicy:
    """A single-block SB3 model acting on the full manipulator environment.

    ``predict(obs)`` takes the environment's observation and returns its action,
    like an SB3 model's ``predict``.  The block worked on is :func:`select_block`
    of the observation: the training view ends a sub-episode as soon as that
    rule picks another block, so it, too, always works on the rule's block.
    """

    def __init__(self, model: Any, env: Any, scale: float = 6.67, fine: bool = False,
                 auto_release: float = 0.0, no_regrip: bool = False,
                 select: str = "furthest", auto_place: float = 0.0,
                 auto_grip: bool = False) -> None:
        #: the grip primitive, as in :class:`PerBlockVecEnv`
        self.auto_grip = bool(auto_grip)
        #: the release rule's height (m, 0: off), as in :class:`PerBlockVecEnv`
        self.auto_release = _rule_height("auto_release", auto_release)
        #: the place primitive's release height (m, 0: off), as in :class:`PerBlockVecEnv`
        self.auto_place = _rule_height("auto_place", auto_place)
        self.model = model
        self.view = BlockView(env, scale, fine, select)
        self.action_space = env.action_space
        #: the grip gate, as in :class:`PerBlockVecEnv`
        self.no_regrip = bool(no_regrip)

    @classmethod
    def from_kwargs(cls, model: Any, env: Any, kwargs: dict[str, Any] | None) -> PerBlockPolicy:
        """The policy for a run's ``per_block_kwargs`` (its ``config.json``): the view's scale,
        the fine inputs, the release rule, the grip gate, the selection rule and the place
        primitive; missing keys take their defaults."""
        kw = kwargs or {}
        for key in ("fine", "no_regrip", "auto_grip"):
            if not isinstance(kw.get(key, False), bool):
                raise ValueError(f"{key} must be true or false, got {kw[key]!r}")
        return cls(model, env, float(kw.get("scale", 6.67)), bool(kw.get("fine", False)),
                   float(kw.get("auto_release", 0.0)), bool(kw.get("no_regrip", False)),
                   str(kw.get("select", "furthest")), float(kw.get("auto_place", 0.0)),
                   bool(kw.get("auto_grip", False)))

    def predict(self, obs: dict[str, NDArray[Any]], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Any, None]:
        """The arm's action for the environment's observation."""
        parts = self.view.parts(obs)
        block = select_block(self.view, parts)
        single = self.view.observe(parts, block)
        action, _ = self.model.predict(single, deterministic=deterministic)
        out = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        return self.view.apply_rules(parts, block, out, self.auto_release, self.no_regrip,
                                     self.auto_place, self.auto_grip), None


class SuctionReleaseNoise:
    """Exploration of the suction switch: on a random ``probability`` of the steps, push the
    suction action below zero (release), otherwise add nothing.

    A trained SAC policy that holds a block drives the suction's pre-squash mean
    far above zero (about 2.3 with a standard deviation of 0.4, measured on a
    250k-step model), so its own sampling essentially never releases and the
    critic never learns what releasing at the target is worth beyond the
    demonstrations.  This noise, SB3's ``action_noise`` slot (added to the scaled
    action, clipped to ``[-1, 1]``, stored in the replay buffer as executed),
    makes the learner try releases: since the policy spends most of a held
    sub-episode near the target, most tries happen there.  Like epsilon-greedy
    on the one binary part of the action.

    Args:
        dim: the action dimension.
        probability: the chance per step of a release push.
        index: the suction component (the manipulator's last, 4).
        seed: seeds the draws.
        base: another action noise to add (e.g. Gaussian for TD3), or None.
    """

    def __init__(self, dim: int, probability: float, index: int = 4, seed: int = 0,
                 base: Any = None) -> None:
        p = float(probability)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"release probability must be in [0, 1], got {probability!r}")
        if not 0 <= int(index) < int(dim):
            raise ValueError(f"suction index {index} outside the action's {dim} components")
        self.dim, self.probability, self.index = int(dim), p, int(index)
        self.base = base
        self._rng = np.random.default_rng(seed)

    def __call__(self) -> NDArray[np.float64]:
        """This step's noise: ``-2`` on the suction component with the given probability."""
        out = np.zeros(self.dim) if self.base is None else np.asarray(self.base(), np.float64)
        if self._rng.random() < self.probability:
            out = out.copy()
            out[self.index] -= 2.0  # any scaled action in [-1, 1] ends at or below -1
        return out

    def reset(self) -> None:
        """Reset the base noise, if any (the draws are independent per step)."""
        if self.base is not None and hasattr(self.base, "reset"):
            self.base.reset()

    def __repr__(self) -> str:
        return f"SuctionReleaseNoise(p={self.probability}, index={self.index})"


def prefill_with_scripted(model: Any, vec: PerBlockVecEnv, episodes: int,
                          idle_steps: int = 50,
                          collect: list[tuple[dict[str, NDArray[Any]], NDArray[np.float32]]]
                          | None = None) -> int:
    """Put ``episodes`` environment episodes of the scripted controller into ``model``'s replay buffer.

    The analytic solver's recipe from each episode's start, executed by the
    manipulator's scripted controller (the analytic generating mechanism),
    seen through the single-block view exactly as the learner's own steps are
    (same observations, rewards, sub-episode ends), and stored with SB3's own
    ``_store_transition`` (HER relabels them like any episode).  The controller
    is a complete policy: the hybrid's rules (``auto_release``, ``no_regrip``,
    ``auto_place``, ``auto_grip``), which stand in for parts of the learner,
    do not alter its actions, so each stored action is the one executed.  (The
    grip primitive would otherwise grip during the controller's approach, which
    then switches the suction off again: 8 of 20 random starts completed
    instead of 19.)  Demonstrations
    in the replay buffer against the exploration problem of pick-and-place
    (Nair et al. 2018, "Overcoming exploration in reinforcement learning with
    demonstrations"), without their behaviour-cloning loss.  An episode whose
    commands are done is ended ``idle_steps`` later if the environment has not
    ended it.  With ``collect`` a list, every ``(observation, action)`` pair is
    appended to it as well (for :func:`behaviour_clone`).  Returns the number of
    environment steps taken (count them in the training budget).
    """
    u = vec.env.unwrapped
    emb = u.embodiment
    zero = np.zeros(vec.action_space.shape, dtype=np.float32)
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
                if collect is not None:
                    collect.append(({k: v[0].copy() for k, v in obs.items()}, buffer_action[0].copy()))
                new_obs, reward, done, infos = vec.step(buffer_action)
                model._store_transition(model.replay_buffer, buffer_action, new_obs, reward, done, infos)
                obs = new_obs
                steps += 1
    finally:
        vec._prefix_enabled = enabled
        vec._rules_enabled = rules
    return steps


def behaviour_clone(model: Any, pairs: list[tuple[dict[str, NDArray[Any]], NDArray[np.float32]]],
                    steps: int, batch_size: int = 256, learning_rate: float = 1e-3,
                    seed: int = 0) -> float:
    """Fit a SAC model's actor to ``(observation, action)`` pairs (behaviour cloning).

    Minimises the squared error between the actor's deterministic (squashed)
    action and the demonstrated one, with its own Adam optimiser, for ``steps``
    mini-batches; the critics are left to learn from the replay buffer.  An
    initialisation for fine-tuning with reinforcement learning ("BC
    pre-training", as in Nair et al. 2018 and Rajeswaran et al. 2018).  Returns
    the last batch's loss.
    """
    import torch

    if not hasattr(model, "actor") or not hasattr(model.actor, "action_dist"):
        raise ValueError("behaviour cloning supports SAC models only")
    if not pairs:
        raise ValueError("no demonstration pairs to clone")
    keys = list(pairs[0][0])
    obs_all = {k: np.stack([o[k] for o, _ in pairs]) for k in keys}
    act_all = np.stack([a for _, a in pairs]).astype(np.float32)
    rng = np.random.default_rng(seed)
    actor = model.actor
    optimiser = torch.optim.Adam(actor.parameters(), lr=learning_rate)
    loss_value = math.nan
    actor.set_training_mode(True)
    for _ in range(int(steps)):
        idx = rng.integers(0, len(pairs), size=min(batch_size, len(pairs)))
        obs_t, _ = model.policy.obs_to_tensor({k: v[idx] for k, v in obs_all.items()})
        target = torch.as_tensor(act_all[idx], device=model.device)
        predicted = actor(obs_t, deterministic=True)
        loss = torch.nn.functional.mse_loss(predicted, target)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        loss_value = float(loss.item())
    actor.set_training_mode(False)
    return loss_value
