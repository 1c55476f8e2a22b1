"""``Jabberwocky-Manipulator-v0``: the manipulator and three objects (report 9.4.2)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.env import EnvOptions, JabberwockyEnv
from alice_gym.bodies.manipulator.commands import ManipulatorCommandLayer
from alice_gym.bodies.manipulator.embodiment import CONTROL_MODES, ManipulatorEmbodiment
from alice_gym.bodies.manipulator.render import MujocoTopDown
from alice_gym.bodies.manipulator.variants import draw_properties
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.workspace import Workspace

__all__ = ["ManipulatorEnv", "CONTROLS"]

#: The control levels: the arm's low-level modes and its command layer.
CONTROLS = (*CONTROL_MODES, "commands")


class ManipulatorEnv(JabberwockyEnv):
    """A SCARA arm with a suction cup arranges the blocks to imitate a demonstration.

    The imitator is a single-arm manipulator mounted beside the 0.5 m x 0.5 m
    table (MuJoCo): shoulder and elbow revolute joints about vertical axes, a
    vertical prismatic lift and a wrist yaw joint, ending in the report's
    vertical yellow cylinder with a suction cup that holds a block only while
    it touches it with suction on.  It can match both displacement and angular
    effects (report 9.4.2).

    ## Action space
    ``Box(-1, 1, (5,), float32)``.  With ``control="cartesian"`` (default):
    end-effector ``dx, dy, dz`` (1 cm per step at 1.0), ``dyaw`` (10 degrees per
    step) through the arm's analytic inverse kinematics, and suction (on when
    > 0).  With ``control="joint"``: shoulder and elbow (0.05 rad), lift (1 cm)
    and wrist (10 degrees) position-target deltas, and suction.  Targets are
    clamped to the reachable set and joint limits; servos have force limits.
    With ``control="commands"``: ``Box(-1, 1, (4,), float32)``, one
    pick-and-place per step (:mod:`alice_gym.bodies.commands`):
    ``select`` picks a block (``[-1, 1]`` in N equal bins, report order),
    ``dx, dy`` (0.25 m at 1.0) and ``dtheta`` (pi at 1.0) place it relative to
    its pose at the pick; the arm's scripted controller goes approach,
    descend, suction on, lift, carry, rotate, place, release, retreat (at most
    1500 control steps); ``info["sim_steps"]`` says how many it took.  A
    stored command sequence transfers to other starts for the
    ``relative_displacement`` and ``rotation`` metrics.
    At every control level, finite values outside ``[-1, 1]`` are clipped to
    the Box; an action with a NaN or infinite entry is not applied and ends
    the episode (see Episode end); an action of another shape than the Box's
    raises :class:`~alice_gym.core.errors.InputError`.

    ## Observation space
    ``Dict`` in the Gymnasium-Robotics convention:

    | key | shape | content |
    |---|---|---|
    | ``observation`` | ``(9 + N + 4N + 4N + 1,)`` | joint positions (4), joint velocities (4), suction flag, held-block one-hot (N), block poses ``(x, y, cos, sin)`` (4N), the model's effect at the current sub-goal ``(dx, dy, cos dtheta, sin dtheta)`` (4N), progress ``k / K`` |
    | ``achieved_goal`` | ``(4N,)`` | current block poses ``(x, y, cos theta, sin theta)`` |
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

    The manipulator's image comes from one ``mujoco.Renderer`` per environment
    (no shadows or multisampling, the arm's links translucent).

    ## Rewards
    Minus the current sub-goal's weighted effect metric, summed over blocks:
    position error in metres plus ``angle_weight`` (default
    ``position_tolerance / angle_tolerance`` m/rad) times the angle error in
    radians; an aspect the block's metric does not use counts zero.
    :meth:`compute_reward` gives the same from ``(achieved_goal, desired_goal)``.

    ## Starting state
    Blocks rest on the table at the scenario's imitator start (``"scenario"``),
    at a given ``(N, 3)`` configuration, or at a collision-free configuration
    drawn from ``reset(seed=...)`` (``"random"``), or as the variant says (see Variants); the arm is at home above the
    table's upper-left corner with suction off.

    ## Episode end
    A sub-goal is achieved when every block is within ``position_tolerance`` and
    ``angle_tolerance`` of its target and none is held; the next sub-goal then
    becomes current.  ``terminated`` when the last sub-goal is achieved, or when
    a block leaves the table (``info["fault"]``); ``truncated`` after
    ``max_episode_steps``, on a physics instability (``info["fault"]``), or
    on an action with a NaN or infinite entry (``info["fault"]`` starts with
    ``"non-finite action"``, ``info["invalid_action"]`` is True; the arm does
    not move).  :meth:`set_state` of a snapshot taken before a fault clears it.

    ## Variants
    ``variant=`` (default None, the same as ``"Demo"``) names what changes from
    episode to episode (:mod:`alice_gym.bodies.variants`); every draw comes from
    ``reset(seed=...)`` and is part of :meth:`get_state`
    (``state["variant"]``, also :attr:`variant_properties`):

    | variant | per episode | range |
    |---|---|---|
    | ``"Demo"`` | nothing: the scenario's imitator start | - |
    | ``"TestStart"`` | a random collision-free, feasible start (``imitator_start="random"``) | the table, 2 cm from its edges |
    | ``"TestFootprint"`` | each side of each block (the mass follows at the same density) | x [0.75, 1.25] (uniform) of the scenario's sides, redrawn until the start is collision-free (and feasible) |
    | ``"TestDynamics"`` | per block: mass and sliding friction; the table's friction (a contact uses the larger of its two geoms') | mass x [0.5, 2] (log-uniform); frictions in [0.3, 0.9] (defaults 0.45 and 0.5) |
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
    ``scenario`` (bundled name or demonstration path, default ``"report-run1"``),
    ``metrics`` (spec string, default ``"relative_displacement+rotation"``),
    ``granularity`` (``"fine"``, ``"coarse"``, ``"end"``; default the scenario's),
    ``imitator_start`` (``"scenario"``, ``"random"``, an ``(N, 3)`` array, or None: the
    variant's), ``variant`` (see Variants), ``control`` (``"cartesian"``, ``"joint"`` or ``"commands"``),
    ``position_tolerance`` (m, in ``(0, 1]``, default 0.01), ``angle_tolerance``
    (rad, in ``(0, pi]``, default 5 degrees), ``max_episode_steps`` (an integer
    in ``[1, 10^9]``, default 600 per sub-goal (200 per block from four blocks on),
    or 2N commands per sub-goal at ``control="commands"``), ``render_mode``
    (``"rgb_array"``, ``"human"``), ``frame_skip`` (an integer in ``[1, 100]``,
    default 10 physics steps of 2 ms), ``angle_weight`` (m/rad, in
    ``[0, 1000]``), ``obs_mode`` (``"state"``, ``"pixels"`` or ``"state+pixels"``,
    default ``"state"``), ``pixel_size`` (``(height, width)`` or one integer, each
    an integer in ``[16, 1024]``, default ``(96, 96)``).  A value of the wrong type
    or outside its range raises :class:`~alice_gym.core.errors.ConfigurationError`
    naming the argument.

    ``info`` carries ``subgoal``, ``n_subgoals``, per-block ``metric_values``,
    ``position_errors`` and ``angle_errors``, ``is_success`` and the
    ``correspondence_class`` (report Table 2).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 25}
    steps_per_subgoal = 600
    default_metrics = "relative_displacement+rotation"

    #: its embodiment class, whose class attributes describe the body
    embodiment_class = ManipulatorEmbodiment
    #: its control levels, the default low-level mode first
    controls = CONTROLS
    command_layer_class = ManipulatorCommandLayer
    renderer_class = MujocoTopDown
    #: :attr:`_init_kwargs`' order: the constructor's arguments as they were listed
    _ARGUMENT_ORDER = ("scenario", "metrics", "granularity", "imitator_start", "control",
                       "position_tolerance", "angle_tolerance", "max_episode_steps",
                       "render_mode", "frame_skip", "angle_weight", "obs_mode", "pixel_size",
                       "variant")

    def __init__(self, scenario: str | Path = "report-run1", *, control: str = "cartesian",
                 frame_skip: int = 10, **options: Any) -> None:
        """See the class docstring's Arguments; ``options`` are the shared ones (:class:`EnvOptions`)."""
        opts = EnvOptions.of(type(self).__name__, scenario=scenario, **options)
        self._init_kwargs = opts.init_kwargs(self._ARGUMENT_ORDER, control=control,
                                             frame_skip=frame_skip)
        if control not in CONTROLS:
            raise ConfigurationError(
                f"unknown control {control!r}; valid: {choices_text(CONTROLS)}", argument="control"
            )
        self.control = control
        body_control = "cartesian" if control == "commands" else control

        def factory(objects: tuple[str, ...], footprints: NDArray[np.float64],
                    workspace: Workspace) -> ManipulatorEmbodiment:
            return ManipulatorEmbodiment(objects=objects, footprints=footprints,
                                         workspace=workspace, control=body_control,
                                         frame_skip=frame_skip)

        super().__init__(opts, embodiment_factory=factory, commands=control == "commands")
        self.metadata = dict(self.metadata)
        self.metadata["render_fps"] = int(round(1.0 / self.embodiment.control_dt))

    def _draw_properties(self, footprint: bool, dynamics: bool) -> dict[str, NDArray[np.float64]]:
        """The body's draw (:func:`~alice_gym.bodies.manipulator.variants.draw_properties`)
        around the default properties, from ``np_random``."""
        return draw_properties(self.np_random, self.n_objects, self.default_properties,
                               footprint, dynamics)

    def _steps_per_subgoal(self) -> int:
        """:attr:`steps_per_subgoal` (600), or 200 control steps per block where that is more
        (four blocks or more): from a random start every block may need a pick-and-place
        in one sub-goal, some 150-270 steps each."""
        return max(int(self.steps_per_subgoal), 200 * self.n_objects)

    def _commands_per_subgoal(self) -> int:
        """Two pick-and-places per block and sub-goal (one to place it, one to correct)."""
        return 2 * self.n_objects

    @property
    def model(self) -> Any:
        """The ``mujoco.MjModel`` (as in Gymnasium's MuJoCo environments)."""
        return self.embodiment.model

    @property
    def data(self) -> Any:
        """The ``mujoco.MjData``."""
        return self.embodiment.data

    @property
    def frame_skip(self) -> int:
        """Physics steps per environment step."""
        return int(self.embodiment.frame_skip)

    def _settled(self) -> bool:
        """A sub-goal counts only once no block is held and all rest on the table."""
        emb = self.embodiment
        if emb.gripped is not None:
            return False
        heights = emb.object_heights()
        return bool(np.all(np.abs(heights - emb.block_height * 0.5) < 0.005))
