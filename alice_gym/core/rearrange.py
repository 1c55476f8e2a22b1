"""Rearranging blocks to fixed target poses, one block at a time, parking a block when needed.

:func:`rearrange` plans how to bring every block from its current pose to a
given target pose (a sub-goal's metric targets, with the aspects its metric
ignores left as they are).  It is the fallback of the analytic mechanism
(:class:`alice_gym.alice.generators.AnalyticMechanism`) where the solver's
recipe (:func:`alice_gym.core.solver.solve`) leaves a move blocked.  That
happens from random starts, where a block's target is often occupied by
another block that has not moved yet, and sometimes the two need each other's
place (a cycle that no order of the straight moves resolves).

The plan is greedy:

1. Move any pending block whose move is not blocked (lowest index first) under
   the body's blocked-move policy (:func:`alice_gym.core.motion.move_object`).
2. When every pending block is blocked, *park* a pending block that occupies
   another pending block's target: move it to the free pose nearest to it that keeps
   :data:`PARK_CLEARANCE` from every other block and from every pending target.
   It stays pending and moves to its own target later.
3. Stop when nothing is pending, when no block can be parked, or after
   ``2 N`` parkings; what is left moves as far as the policy allows.

The result is a :class:`~alice_gym.core.recipe.Recipe` with one sub-goal per
move, so that every body's existing executors (command layers and scripted
controllers) run it unchanged.  The report's solver (section 9.3) moves the
blocks in a fixed order and stops a blocked move at contact; parking is this
project's addition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.core.angles import wrap_angle
from alice_gym.core.metrics import MetricSpec
from alice_gym.core.motion import Move, Obstacles, move_object
from alice_gym.core.recipe import STILL_ANGLE, STILL_POSITION, Recipe
from alice_gym.core.workspace import Workspace

__all__ = ["rearrange", "goal_poses", "PARK_CLEARANCE", "PARK_GRID"]

#: Gap (m) a parked block keeps from every other block and every pending target.
PARK_CLEARANCE = 0.01
#: Spacing (m) of the candidate parking positions on the table.
PARK_GRID = 0.01
#: Orientations (rad, relative to the block's own) tried for a parking pose.
_PARK_TURNS = (0.0, np.pi / 2)


def goal_poses(spec: MetricSpec, poses: ArrayLike, targets: ArrayLike) -> NDArray[np.float64]:
    """``(N, 3)`` the targets with what each object's metric ignores kept at ``poses``.

    An object whose metric has no position term keeps its position, one with no
    angle term keeps its orientation (the report's "that object is ignored",
    section 9.4.2, per aspect); under a symmetric angle term (``parallel_orientation``)
    the goal is the nearer of the target's two orientations.
    """
    now = np.asarray(poses, dtype=np.float64)
    goal = np.asarray(targets, dtype=np.float64).copy()
    use_pos, use_ang, sym = spec.aspect_masks()
    goal[~use_pos, :2] = now[~use_pos, :2]
    goal[~use_ang, 2] = now[~use_ang, 2]
    flip = use_ang & sym & (np.abs(wrap_angle(goal[:, 2] - now[:, 2])) > np.pi / 2)
    goal[flip, 2] += np.pi  # a symmetric angle: the nearer of the two orientations
    goal[:, 2] = wrap_angle(goal[:, 2])
    return goal


@dataclass
class _Plan:
    """The moves planned so far: the configuration after each, and each one's mover and path."""

    start: NDArray[np.float64]
    configs: list[NDArray[np.float64]]
    movers: list[int]
    paths: list[NDArray[np.float64]]
    blocked: int = 0
    parked: int = 0

    @property
    def now(self) -> NDArray[np.float64]:
        return self.configs[-1] if self.configs else self.start

    def add(self, i: int, move: Move) -> None:
        config = self.now.copy()
        config[i] = move.achieved
        self.configs.append(config)
        self.movers.append(i)
        self.paths.append(move.path)
        self.blocked += int(move.blocked)


class _Rearranger:
    """One :func:`rearrange` problem: block sizes, table, policy and the goal poses."""

    def __init__(self, goal: NDArray[np.float64], sizes: NDArray[np.float64],
                 workspace: Workspace, policy: str) -> None:
        self.goal, self.sizes, self.workspace, self.policy = goal, sizes, workspace, policy
        self.n = len(goal)

    def try_move(self, now: NDArray[np.float64], i: int, target: NDArray[np.float64]) -> Move:
        """Block ``i``'s move from ``now[i]`` toward ``target`` among the others at ``now``."""
        others = [j for j in range(self.n) if j != i]
        obstacles = Obstacles(now[others], self.sizes[others], self.workspace)
        return move_object(now[i], target, self.sizes[i], obstacles, self.policy)

    def occupants(self, now: NDArray[np.float64], i: int) -> list[int]:
        """The blocks whose footprint at ``now`` overlaps block ``i``'s goal footprint."""
        out = []
        for j in range(self.n):
            if j == i:
                continue
            single = Obstacles(now[j:j + 1], self.sizes[j:j + 1], self.workspace)
            if not bool(single.free(self.goal[i:i + 1], self.sizes[i])[0]):
                out.append(j)
        return out

    def parking_pose(self, now: NDArray[np.float64], j: int,
                     pending: list[int]) -> NDArray[np.float64] | None:
        """The free pose nearest to block ``j`` clear of the others and the pending targets."""
        keep_clear = [k for k in range(self.n) if k != j]
        poses = [now[k] for k in keep_clear] + [self.goal[k] for k in pending if k != j]
        sizes = [self.sizes[k] for k in keep_clear] + [self.sizes[k] for k in pending if k != j]
        grown = np.asarray(sizes) + 2 * PARK_CLEARANCE
        obstacles = Obstacles(np.asarray(poses), grown, self.workspace)
        xs = np.arange(PARK_GRID / 2, self.workspace.width, PARK_GRID)
        ys = np.arange(PARK_GRID / 2, self.workspace.height, PARK_GRID)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        cells = np.column_stack([gx.ravel(), gy.ravel()])
        order = np.argsort(np.hypot(cells[:, 0] - now[j, 0], cells[:, 1] - now[j, 1]),
                           kind="stable")
        for turn in _PARK_TURNS:
            theta = float(wrap_angle(now[j, 2] + turn))
            candidates = np.column_stack([cells[order], np.full(len(order), theta)])
            ok = np.flatnonzero(obstacles.free(candidates, self.sizes[j]))
            for c in ok[:20]:  # the nearest free ones whose move is not blocked
                if not self.try_move(now, j, candidates[c]).blocked:
                    return candidates[c]
        return None


def _still(goal: NDArray[np.float64], now: NDArray[np.float64], i: int) -> bool:
    """Is block ``i`` at its goal already (the recipe's own no-move tolerances)?"""
    d = float(np.hypot(*(goal[i, :2] - now[i, :2])))
    a = abs(float(wrap_angle(goal[i, 2] - now[i, 2])))
    return d <= STILL_POSITION and a <= STILL_ANGLE


def _plan_moves(problem: _Rearranger, plan: _Plan) -> None:
    """Fill ``plan`` with the greedy moves and parkings (module docstring, steps 1-3)."""
    pending = [i for i in range(problem.n) if not _still(problem.goal, plan.now, i)]
    while pending:
        for i in pending:
            move = problem.try_move(plan.now, i, problem.goal[i])
            if not move.blocked:
                plan.add(i, move)
                pending.remove(i)
                break
        else:
            if plan.parked >= 2 * problem.n or not _park_one(problem, plan, pending):
                for i in list(pending):  # as far as the policy allows
                    plan.add(i, problem.try_move(plan.now, i, problem.goal[i]))
                return


def _park_one(problem: _Rearranger, plan: _Plan, pending: list[int]) -> bool:
    """Park one block that sits on a pending block's target; False if none can be parked."""
    for i in pending:
        # only a block still to move: one at its goal that covers another's target means
        # the two targets overlap, which no parking resolves
        for j in (j for j in problem.occupants(plan.now, i) if j in pending):
            spot = problem.parking_pose(plan.now, j, pending)
            if spot is None:
                continue
            plan.add(j, problem.try_move(plan.now, j, spot))
            plan.parked += 1
            return True
    return False


def rearrange(spec: MetricSpec, poses: ArrayLike, targets: ArrayLike, sizes: ArrayLike,
              workspace: Workspace, *, policy: str = "clamp") -> Recipe:
    """A recipe that brings every block from ``poses`` to ``targets`` (module docstring).

    Args:
        spec: the metric spec (which aspects of each object matter, and the recipe's metrics).
        poses: ``(N, 3)`` the blocks' current poses (m, m, rad).
        targets: ``(N, 3)`` their target poses; the aspects ``spec`` ignores are kept.
        sizes: ``(N, 2)`` footprints (length, width) in metres.
        workspace: the table.
        policy: the body's blocked-move policy (:data:`alice_gym.core.motion.BLOCKED_POLICIES`).

    Returns:
        A recipe of one sub-goal per move (frames ``0..M-1``; at least one, a
        still one when nothing needs to move); ``info`` holds ``blocked_moves``
        and ``parked``, the number of parking moves.
    """
    start = np.asarray(poses, dtype=np.float64).copy()
    goal = goal_poses(spec, start, targets)
    problem = _Rearranger(goal, np.asarray(sizes, dtype=np.float64), workspace, policy)
    plan = _Plan(start=start, configs=[], movers=[], paths=[])
    _plan_moves(problem, plan)
    if not plan.configs:
        plan.configs.append(start.copy())
        plan.movers.append(-1)
        plan.paths.append(np.empty((0, 3)))
    return _to_recipe(spec, plan, goal, policy)


def _to_recipe(spec: MetricSpec, plan: _Plan, goal: NDArray[np.float64], policy: str) -> Recipe:
    """The planned moves as a :class:`Recipe`, one sub-goal per move."""
    m, n = len(plan.configs), len(plan.start)
    achieved = np.stack(plan.configs)
    paths = []
    previous = plan.start
    for k in range(m):
        row = [np.stack([previous[i], achieved[k, i]]) for i in range(n)]
        if plan.movers[k] >= 0:
            row[plan.movers[k]] = plan.paths[k]
        paths.append(tuple(row))
        previous = achieved[k]
    residuals = np.hypot(*(achieved[..., :2] - goal[None, :, :2]).transpose(2, 0, 1))
    return Recipe(objects=tuple(spec.objects), metrics=spec.to_string(), granularity="custom",
                  frames=np.arange(m, dtype=np.int64), start=plan.start.copy(),
                  targets=np.broadcast_to(goal, (m, n, 3)).copy(), achieved=achieved,
                  paths=tuple(paths), residuals=residuals, on_blocked=policy,
                  info={"blocked_moves": plan.blocked, "parked": plan.parked})
