"""``Jabberwocky-Robots-v0``: three robots as objects (report 9.4.1)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.env import EnvOptions, JabberwockyEnv
from alice_gym.bodies.robots.commands import RobotsCommandLayer
from alice_gym.bodies.robots.embodiment import RobotsEmbodiment
from alice_gym.bodies.robots.render import RobotsTopDown
from alice_gym.bodies.robots.variants import draw_properties
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.workspace import Workspace

__all__ = ["RobotsEnv", "CONTROLS"]

#: The control levels: wheel speeds, or the robots' command layer (way-points).
CONTROLS = ("wheels", "commands")


class RobotsEnv(JabberwockyEnv):
    """Differential-drive robots, one per demonstrated object, imitate its displacements.

    The imitator's table holds no blocks: each demonstrated object corresponds
    to a 4 cm x 4 cm differential-drive robot named after it (pymunk), which
    collides with the other robots and the table's edges.  The robots cannot
    match orientation while moving, so angular metrics are rejected unless
    ``match_orientation=True``, which turns a robot on the spot at the way-points
    (report 9.4.1).

    ## Action space
    ``Box(-1, 1, (2N,), float32)``: left and right wheel speeds of each robot,
    as fractions of ``max_wheel_speed`` (0.15 m/s) (``control="wheels"``, the
    default).  With ``control="commands"``: ``Box(-1, 1, (2N,), float32)``
    (``(3N,)`` with ``match_orientation``), one synchronised way-point per
    robot and step (:mod:`alice_gym.bodies.commands`): ``(forward,
    left)`` in the robot's own frame, 0.25 m at 1.0 (plus a heading change,
    pi at 1.0), clamped onto the table; the robots' scripted controller drives
    all of them there at once (at most 400 control steps) and lets them come
    to rest; ``info["sim_steps"]`` says how many steps it took.  A stored
    command sequence transfers to other starts and headings for displacement
    metrics.  Finite values outside ``[-1, 1]`` are clipped to the Box; an
    action with a NaN or infinite entry is not applied and ends the episode
    (see Episode end); an action of another shape than the Box's raises
    :class:`~alice_gym.core.errors.InputError`.

    ## Observation space
    ``Dict`` in the Gymnasium-Robotics convention:

    | key | shape | content |
    |---|---|---|
    | ``observation`` | ``(6N + 4N + 4N + 1,)`` | per robot ``x, y, theta, vx, vy, omega`` (6N), robot poses ``(x, y, cos, sin)`` (4N), the model's effect at the current sub-goal ``(dx, dy, cos dtheta, sin dtheta)`` (4N), progress ``k / K`` |
    | ``achieved_goal`` | ``(4N,)`` | current robot poses ``(x, y, cos theta, sin theta)`` |
    | ``desired_goal`` | ``(4N,)`` | the current sub-goal's metric targets, same encoding |

    With ``obs_mode`` (:mod:`alice_gym.bodies.render`) the goals stay these state
    vectors, so ``compute_reward`` and HER work unchanged; the image is an
    orthographic top-down RGB view of the table (``x`` right, ``y`` up, 2 cm
    margin), ``pixel_size = (H, W)``:

    | ``obs_mode`` | ``observation`` | extra key |
    |---|---|---|
    | ``"state"`` (default) | the state vector above; nothing is rendered | |
    | ``"pixels"`` | ``Box(0, 255, (H, W, 3), uint8)`` image | |
    | ``"state+pixels"`` | the state vector above | ``pixels``: the image |

    The robots are drawn with numpy (each a square of its colour with a white
    stripe from its centre to its front; no trails).

    ## Rewards
    Minus the current sub-goal's effect metric summed over robots: position
    error in metres (plus ``angle_weight`` times the angle error when
    orientation is matched).  :meth:`compute_reward` gives the same from
    ``(achieved_goal, desired_goal)``.

    ## Starting state
    Robots at the scenario's imitator start (``"scenario"``), a given ``(N, 3)``
    configuration, or a collision-free configuration drawn from
    ``reset(seed=...)`` (``"random"``), or as the variant says (see Variants), at rest.

    ## Episode end
    A sub-goal is achieved when every robot is within ``position_tolerance`` (and
    ``angle_tolerance`` if orientation is matched) of its target and moving
    slower than 2 cm/s; the next then becomes current.  ``terminated`` when the
    last is achieved or a robot leaves the table (``info["fault"]``);
    ``truncated`` after ``max_episode_steps``, on a physics instability
    (``info["fault"]``), or on an action with a NaN or infinite entry
    (``info["fault"]`` starts with ``"non-finite action"``,
    ``info["invalid_action"]`` is True; no robot moves).  :meth:`set_state` of
    a snapshot taken before a fault clears it.

    ## Variants
    ``variant=`` (default None, the same as ``"Demo"``) names what changes from
    episode to episode (:mod:`alice_gym.bodies.variants`); every draw comes from
    ``reset(seed=...)`` and is part of :meth:`get_state`
    (``state["variant"]``, also :attr:`variant_properties`):

    | variant | per episode | range |
    |---|---|---|
    | ``"Demo"`` | nothing: the scenario's imitator start | - |
    | ``"TestStart"`` | a random collision-free, feasible start (``imitator_start="random"``) | the table, 2 cm from its edges |
    | ``"TestFootprint"`` | the side of all robots (square) | uniform in [0.03, 0.05] m (default 0.04) |
    | ``"TestDynamics"`` | per robot: mass, wheel grip ``mu`` (traction ``mu m g``), body friction | mass 0.1 kg x [0.5, 2] (log-uniform); ``mu`` in [0.5, 1.0] (default 0.8); body friction in [0.1, 0.6] (default 0.3) |
    | ``"TestJitter"`` | the scenario's start perturbed, kept collision-free (and feasible) | x, y, theta each by at most 5% of its range: +-2.5 cm on the 0.5 m table, +-18 degrees |
    | ``"TestCount"`` | nothing per episode: the scenario's task family at N + 1 blocks (N - 1 at its maximum), chosen at construction (so the spaces are fixed for the environment) | the family's ``n_objects`` range; the report's runs have a fixed count (a ConfigurationError) |
    | ``"TestAll"`` | TestStart, TestFootprint, TestDynamics, and TestCount where the family allows it | as above |

    Draw order: footprints, dynamics, then the start.  ``imitator_start``
    (default None: the variant's) may be given with ``TestFootprint``,
    ``TestDynamics`` and ``TestCount``; with the variants that set the start
    (``Demo``: ``"scenario"``, ``TestStart`` and ``TestAll``: ``"random"``,
    ``TestJitter``: the perturbed scenario start) any other value is a
    :class:`~alice_gym.core.errors.ConfigurationError` naming both arguments.

    ## Arguments
    ``scenario`` (default ``"report-run1"``), ``metrics`` (default
    ``"relative_displacement"``), ``granularity``, ``imitator_start`` (``"scenario"``,
    ``"random"``, an ``(N, 3)`` array, or None: the variant's), ``variant`` (see Variants),
    ``position_tolerance`` (m, in ``(0, 1]``, default 0.01), ``angle_tolerance``
    (rad, in ``(0, pi]``, default 5 degrees), ``max_episode_steps`` (an integer
    in ``[1, 10^9]``, default 100 per sub-goal, or 3 N commands per sub-goal at
    ``control="commands"``), ``angle_weight`` (m/rad, in
    ``[0, 1000]``), ``render_mode``
    (``"rgb_array"``, ``"human"``: a top-down image with coloured trails as in
    the report's figure 3), ``match_orientation`` (False), ``synchronised``
    (True: the scripted controller makes all robots wait for each other at every
    sub-goal, as in the report's experiments), ``control`` (``"wheels"`` or
    ``"commands"``), ``obs_mode`` (``"state"``, ``"pixels"`` or ``"state+pixels"``,
    default ``"state"``), ``pixel_size`` (``(height, width)`` or one integer, each
    an integer in ``[16, 1024]``, default ``(96, 96)``).  ``match_orientation`` and
    ``synchronised`` must be booleans.  A value of the wrong type or outside
    its range raises :class:`~alice_gym.core.errors.ConfigurationError` naming the
    argument.

    ``info`` carries ``subgoal``, ``n_subgoals``, per-robot ``metric_values``,
    ``position_errors`` and ``angle_errors``, ``is_success`` and the
    ``correspondence_class`` (report Table 2).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 20}
    steps_per_subgoal = 100
    default_metrics = "relative_displacement"

    #: its embodiment class, whose class attributes describe the body
    embodiment_class = RobotsEmbodiment
    #: its control levels, the default low-level mode first
    controls = CONTROLS
    command_layer_class = RobotsCommandLayer
    renderer_class = RobotsTopDown
    #: :attr:`_init_kwargs`' order: the constructor's arguments as they were listed
    _ARGUMENT_ORDER = ("scenario", "metrics", "granularity", "imitator_start",
                       "position_tolerance", "angle_tolerance", "max_episode_steps",
                       "render_mode", "match_orientation", "synchronised", "angle_weight",
                       "control", "obs_mode", "pixel_size", "variant")

    def __init__(self, scenario: str | Path = "report-run1", *, match_orientation: bool = False,
                 synchronised: bool = True, control: str = "wheels", **options: Any) -> None:
        """See the class docstring's Arguments; ``options`` are the shared ones (:class:`EnvOptions`)."""
        opts = EnvOptions.of(type(self).__name__, scenario=scenario, **options)
        if control not in CONTROLS:
            raise ConfigurationError(
                f"unknown control {control!r}; valid: {choices_text(CONTROLS)}", argument="control"
            )
        self.control = control
        self._init_kwargs = opts.init_kwargs(self._ARGUMENT_ORDER,
                                             match_orientation=match_orientation,
                                             synchronised=synchronised, control=control)

        def factory(objects: tuple[str, ...], footprints: NDArray[np.float64],
                    workspace: Workspace) -> RobotsEmbodiment:
            return RobotsEmbodiment(objects=objects, workspace=workspace,
                                    match_orientation=match_orientation,
                                    synchronised=synchronised)

        super().__init__(opts, embodiment_factory=factory, commands=control == "commands")
        self.settle_speed = 0.02  # m/s: a sub-goal counts once every robot is this slow
        size = self.embodiment.robot_size
        #: footprints of the captured imitation (the robots' own 4 x 4 cm)
        self.embodiment.imitation_footprints = np.full((self.n_objects, 2), size)

    def _commands_per_subgoal(self) -> int:
        """Three commands per robot and sub-goal: the robots move together in one command where
        their paths allow; from a random start the analytic mechanism may move them one at a
        time, with a detour or a parking move and a correction each
        (:class:`~alice_gym.alice.generators.AnalyticMechanism`)."""
        return 3 * self.n_objects

    def _draw_properties(self, footprint: bool, dynamics: bool) -> dict[str, NDArray[np.float64]]:
        """The body's draw (:func:`~alice_gym.bodies.robots.variants.draw_properties`)
        around the default properties, from ``np_random``."""
        return draw_properties(self.np_random, self.n_objects, self.default_properties,
                               footprint, dynamics)

    def _apply_properties(self, props: dict[str, NDArray[np.float64]]) -> None:
        """As the base class; a new robot size also resizes the captured imitation's
        footprints and the command layer's table margins."""
        size = self.embodiment.robot_size
        super()._apply_properties(props)
        if self.embodiment.robot_size != size:
            self.embodiment.imitation_footprints = np.full((self.n_objects, 2),
                                                           self.embodiment.robot_size)
            if self.command_layer is not None:
                self.command_layer = self.command_layer_class(self.embodiment)

    def _settled(self) -> bool:
        """A sub-goal counts only once every robot has (nearly) stopped."""
        p = self.embodiment.proprioception().reshape(self.n_objects, 6)
        return bool(np.all(np.hypot(p[:, 3], p[:, 4]) < self.settle_speed))
