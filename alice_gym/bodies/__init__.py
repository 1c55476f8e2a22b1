"""Gymnasium environments, one per target embodiment (report 9.4).

Registered on ``import alice_gym`` (string entry points, so the simulators are
imported only when an environment is made)::

    import gymnasium as gym
    env = gym.make("alice_gym:Jabberwocky-Manipulator-v0")   # imports alice_gym itself
    env = gym.make("alice_gym:Jabberwocky-Robots-v0", metrics="relative_position")

Shared bases here: :mod:`~alice_gym.bodies.embodiment` (the ``Embodiment``
interface and argument checks), :mod:`~alice_gym.bodies.commands` (the command
layer), :mod:`~alice_gym.bodies.render` (pixel observations),
:mod:`~alice_gym.bodies.variants` (the variants), and the environment base
:mod:`~alice_gym.bodies.env` (``JabberwockyEnv``, ``EnvOptions``) on its layers
:mod:`~alice_gym.bodies.task`, :mod:`~alice_gym.bodies.variant_env` and
:mod:`~alice_gym.bodies.state`.

Adding a body means adding one folder, ``bodies/<name>/``, holding:

- ``embodiment.py``: an :class:`~alice_gym.bodies.embodiment.Embodiment` subclass
  (with a unique ``name``, its platform name, and the class attributes that describe
  it where it differs from the base's defaults: ``aspects``, ``blocked_move_policy``,
  ``plot_style``, ``effect_frame``, and ``tool_path`` for a body with a tool) and its
  :class:`~alice_gym.bodies.embodiment.ScriptedController`;
- ``commands.py``: a :class:`~alice_gym.bodies.commands.CommandLayer` subclass
  (``control="commands"``);
- ``render.py``: a :class:`~alice_gym.bodies.render.TopDownRenderer` subclass
  (pixel observations);
- ``variants.py``: its variant ranges and ``draw_properties`` (TestFootprint,
  TestDynamics), around the embodiment's ``physical_properties``;
- ``env.py``: a :class:`~alice_gym.bodies.env.JabberwockyEnv` subclass naming its
  ``embodiment_class``, ``command_layer_class`` and ``renderer_class``, its ``controls``
  (the default low-level mode first) and ``default_metrics``, taking its own keywords and
  ``**options`` (:class:`~alice_gym.bodies.env.EnvOptions`), with the Gymnasium
  docstring table (action and observation spaces, reward, starting state, episode
  end, arguments);
- ``__init__.py`` (empty), and any assets;

and registering it: one line ``Body("<name>", "<Id>-v0", "alice_gym.bodies.<name>.env:<Class>")``
in :data:`~alice_gym.bodies.registration.BODIES`, the one table of bodies.
"""

from __future__ import annotations

from alice_gym.bodies.registration import ENV_IDS, register_envs

__all__ = ["ENV_IDS", "register_envs"]
