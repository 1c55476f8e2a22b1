"""Training across the suite: a mixture of tasks seen by one count-free per-object policy.

:class:`TaskMixture` draws a task per episode: a family (``--scenarios``), a
demonstration seed, a number of objects (``--n-objects``, within the family's
range) and a variant (``--variants``), from random imitator starts (a variant
that decides the start, such as TestJitter, keeps its own).  Training seeds lie
below :data:`TRAIN_SEEDS`; evaluations use seeds from 50000 on, so every
evaluated demonstration is new.

:class:`MixtureVecEnv` presents the mixture to stable-baselines3 as ``slots``
per-object goal environments (one robot or one block each, the set views of
:mod:`agents.set_views`).  Several scenes run side by side; each occupies as many
slots as it has objects.  When a scene's episode ends, its slots are freed and
the next drawn task starts as soon as enough slots are free; until then the
free slots are *idle* (``info["idle"]``), and
:class:`~agents.sets.MaskedHerReplayBuffer` never samples their steps.
Environments are cached by task (:data:`ENV_CACHE`), so a task drawn again
reuses its simulator.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.set_views import (
    SetBlockCommandPolicy,
    SetBlockCommandVecEnv,
    SetRobotPolicy,
    SetRobotVecEnv,
)
from agents.sets import MAX_OBJECTS
from agents.views import ViewVecEnv
from alice_gym.bodies.variants import START_VARIANTS, VARIANTS
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.scenarios import families
from alice_gym.core.validate import choices_text, options_from_mapping

__all__ = ["Task", "TaskMixture", "MixtureVecEnv", "SuiteOptions", "TRAIN_SEEDS", "ENV_CACHE",
           "parse_count_range", "task_env_kwargs", "default_slots", "TaskSwitcher",
           "EnvBoundPolicy", "suite_envs", "suite_policy", "set_view_factory"]

#: demonstration seeds of training tasks lie in ``[0, TRAIN_SEEDS)``
TRAIN_SEEDS = 1000
#: environments kept for reuse, by task
ENV_CACHE = 48
#: variants a mixture may draw (TestCount and TestAll change the count: use ``--n-objects``)
MIXTURE_VARIANTS = tuple(v for v in VARIANTS if v not in ("TestCount", "TestAll"))


@dataclass(frozen=True)
class Task:
    """One training or evaluation task: a family's demonstration, its object count and a
    variant (``None``: Demo)."""

    family: str
    seed: int
    n_objects: int
    variant: str | None = None

    @property
    def scenario(self) -> str:
        """The scenario spec string (``"line-up:seed=3,n_objects=4"``)."""
        info = families()[self.family]
        low, high = info.n_objects
        count = f",n_objects={self.n_objects}" if low < high else ""
        return f"{self.family}:seed={self.seed}{count}"


def task_env_kwargs(task: Task, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The environment's keyword arguments for ``task``: ``env_kwargs`` with its scenario and
    variant, from random starts unless the variant decides the start."""
    kwargs = {k: v for k, v in env_kwargs.items() if k not in ("scenario", "variant")}
    kwargs["scenario"] = task.scenario
    if task.variant not in (None, "Demo"):
        kwargs["variant"] = task.variant
    if task.variant in START_VARIANTS:
        kwargs.pop("imitator_start", None)
    else:
        kwargs["imitator_start"] = "random"
    return kwargs


def parse_count_range(text: str | None, argument: str = "--n-objects") -> tuple[int, int] | None:
    """``"2-6"`` -> ``(2, 6)``, ``"4"`` -> ``(4, 4)``, None -> None (each family's default).

    Raises:
        ConfigurationError: not ``N`` or ``LOW-HIGH`` with ``1 <= LOW <= HIGH <= MAX_OBJECTS``.
    """
    if text is None:
        return None
    low_text, _, high_text = str(text).strip().partition("-")
    try:
        low = int(low_text)
        high = int(high_text) if high_text else low
    except ValueError:
        raise ConfigurationError(f"expected N or LOW-HIGH (e.g. 2-6), got {text!r:.40}",
                                 argument=argument) from None
    if not 1 <= low <= high <= MAX_OBJECTS:
        raise ConfigurationError(f"expected 1 <= LOW <= HIGH <= {MAX_OBJECTS}, got {text!r:.40}",
                                 argument=argument)
    return low, high


@dataclass(frozen=True)
class TaskMixture:
    """The tasks a suite model trains on (module doc).

    Args:
        scenarios: family names, each of :func:`alice_gym.core.scenarios.families`.
        n_objects: ``(low, high)`` object counts, clipped to each family's range (None: each
            family's default count only).
        variants: the variants drawn from (``"Demo"``: none).
        seeds: demonstration seeds are drawn from ``[seed_base, seed_base + seeds)``.
        seed_base: the first seed.
    """

    scenarios: tuple[str, ...]
    n_objects: tuple[int, int] | None = None
    variants: tuple[str, ...] = ("Demo",)
    seeds: int = TRAIN_SEEDS
    seed_base: int = 0
    counts: dict[str, tuple[int, ...]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        known = families()
        if not self.scenarios:
            raise ConfigurationError("give at least one family", argument="--scenarios")
        counts: dict[str, tuple[int, ...]] = {}
        for name in self.scenarios:
            if name not in known:
                raise ConfigurationError(f"unknown family {name!r:.40}; valid: "
                                         f"{choices_text(known)}", argument="--scenarios")
            counts[name] = self._family_counts(name)
        for v in self.variants:
            if v not in MIXTURE_VARIANTS:
                raise ConfigurationError(f"variant {v!r:.40} cannot be drawn (TestCount and TestAll "
                                         "change the count: use --n-objects); valid: "
                                         f"{choices_text(MIXTURE_VARIANTS)}", argument="--variants")
        if not self.variants:
            raise ConfigurationError("give at least one variant (Demo: none)", argument="--variants")
        if self.seeds < 1:
            raise ConfigurationError("must be at least 1", argument="seeds")
        object.__setattr__(self, "counts", counts)

    def _family_counts(self, name: str) -> tuple[int, ...]:
        info = families()[name]
        low, high = info.n_objects
        if self.n_objects is None:
            return (int(info.defaults()["n_objects"]),)
        lo, hi = max(low, self.n_objects[0]), min(high, self.n_objects[1])
        if lo > hi:
            raise ConfigurationError(
                f"family {name!r} has {low}-{high} objects, outside --n-objects "
                f"{self.n_objects[0]}-{self.n_objects[1]}", argument="--n-objects")
        return tuple(range(lo, hi + 1))

    @classmethod
    def parse(cls, scenarios: str, n_objects: str | None = None,
              variants: str | None = None) -> TaskMixture:
        """The mixture of the command line's ``--scenarios``, ``--n-objects`` and
        ``--variants`` (comma-separated names; ``all``: every family but ``debug``)."""
        names = [s.strip() for s in str(scenarios).split(",") if s.strip()]
        if names == ["all"]:
            names = [n for n in families() if n != "debug"]
        kinds = [v.strip() for v in str(variants or "Demo").split(",") if v.strip()]
        return cls(tuple(names), parse_count_range(n_objects), tuple(kinds))

    @property
    def max_objects(self) -> int:
        """The largest count the mixture draws."""
        return max(max(c) for c in self.counts.values())

    def draw(self, rng: np.random.Generator) -> Task:
        """A task: family, seed, count and variant, each uniform."""
        family = self.scenarios[int(rng.integers(len(self.scenarios)))]
        counts = self.counts[family]
        return Task(family, self.seed_base + int(rng.integers(self.seeds)),
                    counts[int(rng.integers(len(counts)))],
                    self.variants[int(rng.integers(len(self.variants)))])

    def record(self) -> dict[str, Any]:
        """The mixture as ``config.json`` records it."""
        return {"scenarios": list(self.scenarios),
                "n_objects": None if self.n_objects is None else list(self.n_objects),
                "variants": list(self.variants), "seeds": self.seeds, "seed_base": self.seed_base}


class _EnvCache:
    """Environments by task, least recently used first out (closed when dropped)."""

    def __init__(self, make: Callable[[Task], Any], capacity: int = ENV_CACHE) -> None:
        self.make = make
        self.capacity = capacity
        self._idle: OrderedDict[Task, list[Any]] = OrderedDict()
        self.made = 0

    def take(self, task: Task) -> Any:
        """An environment of ``task``: a cached idle one, or a new one."""
        envs = self._idle.get(task)
        if envs:
            env = envs.pop()
            if not envs:
                del self._idle[task]
            return env
        self.made += 1
        return self.make(task)

    def give_back(self, task: Task, env: Any) -> None:
        """Keep ``env`` for reuse, dropping the least recently used beyond the capacity."""
        self._idle.setdefault(task, []).append(env)
        self._idle.move_to_end(task)
        while sum(len(v) for v in self._idle.values()) > self.capacity:
            _, old = self._idle.popitem(last=False)
            for e in old:
                e.close()

    def close(self) -> None:
        """Close every cached environment."""
        for envs in self._idle.values():
            for e in envs:
                e.close()
        self._idle.clear()


@dataclass
class _Scene:
    """One running scene: its task, per-object view and the slots its objects occupy."""

    task: Task
    view: Any
    slots: list[int]


class MixtureVecEnv(ViewVecEnv):
    """Tasks of a :class:`TaskMixture` seen as ``slots`` per-object environments (module doc).

    Args:
        env_id: the body's environment id.
        env_kwargs: keyword arguments of every task's environment (control, granularity...).
        mixture: the tasks.
        view: ``view(env) -> set view`` (:mod:`agents.set_views`); its spaces are the slots'.
        slots: per-object environments; at least the mixture's largest count.
        seed: seeds the task draws and the starts.
    """

    #: no rendering (the scenes change from episode to episode)
    render_mode = None

    def __init__(self, env_id: str, env_kwargs: dict[str, Any], mixture: TaskMixture,
                 view: Callable[[Any], Any], slots: int, seed: int = 0) -> None:
        if slots < mixture.max_objects:
            raise ConfigurationError(f"{slots} slots cannot hold a scene of "
                                     f"{mixture.max_objects} objects", argument="slots")
        self.env_id, self.env_kwargs, self.mixture = env_id, dict(env_kwargs), mixture
        self._view = view
        self._cache = _EnvCache(self._make)
        self._rng = np.random.default_rng(seed)
        self._queue: deque[Task] = deque()
        self._scenes: list[_Scene] = []
        #: no gymnasium environment of a mixture is restored on a resume (its scenes restart)
        self.envs: list[Any] = []
        probe = view(self._make(mixture.draw(np.random.default_rng(seed))))
        super().__init__(slots, probe.observation_space, probe.action_space)
        #: a view of the first drawn task, kept for its reward (a function of the goals only,
        #: the same for every task of the body)
        self._reward_view = probe
        obs_spaces: dict[str, Any] = dict(probe.observation_space.spaces)
        self._zero = {k: np.zeros(s.shape, s.dtype) for k, s in obs_spaces.items()}
        self._obs = self._blank()
        self._actions = np.zeros((slots, *tuple(probe.action_space.shape or ())), np.float32)
        #: steps of the real environments (all scenes) and their physics steps
        self.env_steps = 0
        self.sim_steps = 0
        self.episodes = 0
        #: tasks drawn but skipped: the environment found no feasible random start
        self.skipped: list[str] = []

    # ------------------------------------------------------------------ scenes
    def _make(self, task: Task) -> Any:
        kwargs = task_env_kwargs(task, self.env_kwargs)
        return gym.make(self.env_id, disable_env_checker=True, **kwargs)

    def _blank(self) -> dict[str, NDArray[Any]]:
        return {k: np.repeat(z[None], self.num_envs, axis=0) for k, z in self._zero.items()}

    def _free_slots(self) -> list[int]:
        used = {s for scene in self._scenes for s in scene.slots}
        return [s for s in range(self.num_envs) if s not in used]

    def _start_scenes(self) -> None:
        """Start queued or drawn tasks while their objects fit in the free slots."""
        free = self._free_slots()
        while True:
            if not self._queue:
                self._queue.append(self.mixture.draw(self._rng))
            task = self._queue[0]
            if task.n_objects > len(free):
                return
            self._queue.popleft()
            view = self._view(self._cache.take(task))
            view.seed(int(self._rng.integers(2**31 - 1)))
            try:
                obs = view.reset()
            except ConfigurationError:  # no feasible random start for this task: skip it
                view.env.close()
                self.skipped.append(task.scenario)
                continue
            slots, free = free[: task.n_objects], free[task.n_objects:]
            self._scenes.append(_Scene(task, view, slots))
            for k in self._obs:
                self._obs[k][slots] = obs[k]

    def _end_scene(self, scene: _Scene) -> None:
        self._scenes.remove(scene)
        self._cache.give_back(scene.task, scene.view.env)
        self.episodes += 1

    @property
    def scenes(self) -> list[Task]:
        """The tasks running now."""
        return [s.task for s in self._scenes]

    @property
    def envs_made(self) -> int:
        """Environments constructed so far (cache misses)."""
        return self._cache.made

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> dict[str, NDArray[Any]]:  # type: ignore[override]
        """End every scene and start new ones."""
        for scene in list(self._scenes):
            self._end_scene(scene)
        self.episodes = 0
        self._obs = self._blank()
        self._start_scenes()
        return {k: v.copy() for k, v in self._obs.items()}

    def step_async(self, actions: NDArray[Any]) -> None:
        """Store the ``(slots, ...)`` actions."""
        self._actions = np.asarray(actions, np.float32).reshape(self._actions.shape)

    def step_wait(self) -> Any:
        """Step every scene once; free the slots of ended scenes and start new ones."""
        n = self.num_envs
        rewards = np.zeros(n, np.float32)
        dones = np.zeros(n, bool)
        infos: list[dict[str, Any]] = [{"idle": True, "sim_steps": 0, "env_steps": 0}
                                       for _ in range(n)]
        ended = []
        for scene in list(self._scenes):
            scene.view.step_async(self._actions[scene.slots])
            obs, rew, done, scene_infos = scene.view.step_wait()
            env_steps = int(scene_infos[0].get("env_steps", 1))
            sim_steps = int(scene_infos[0].get("sim_steps", 0))
            self.env_steps += env_steps
            self.sim_steps += sim_steps
            # per slot, the scene's steps times slots / objects: summed over the slots and
            # divided by the slots (agents.train's counting), the real environments' steps
            share = n / len(scene.slots)
            for j, slot in enumerate(scene.slots):
                rewards[slot], dones[slot] = rew[j], done[j]
                infos[slot] = dict(scene_infos[j], task=scene.task.scenario,
                                   env_steps=env_steps * share, sim_steps=sim_steps * share)
                for k in self._obs:
                    self._obs[k][slot] = obs[k][j]
            if bool(np.all(done)):
                ended.append(scene)
        for scene in ended:
            self._end_scene(scene)
            for k, z in self._zero.items():
                self._obs[k][scene.slots] = z
        if ended:
            self._start_scenes()
        return {k: v.copy() for k, v in self._obs.items()}, rewards, dones, infos

    def compute_reward(self, achieved_goal: NDArray[Any], desired_goal: NDArray[Any],
                       info: Any) -> NDArray[np.float64]:
        """The set view's reward for goals (it depends on the goals only, for HER)."""
        return self._reward(achieved_goal, desired_goal)

    def _reward(self, achieved_goal: NDArray[Any], desired_goal: NDArray[Any]) -> Any:
        return self._reward_view.compute_reward(achieved_goal, desired_goal, None)

    def close(self) -> None:
        """Close every scene's, every cached and the reward view's environment."""
        for scene in self._scenes:
            scene.view.env.close()
        self._scenes.clear()
        self._cache.close()
        self._reward_view.close()

    def seed(self, seed: int | None = None) -> list[int | None]:  # type: ignore[override]
        """Reseed the task draws and starts (from the next reset)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        return [seed] * self.num_envs

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """An attribute of this vectorised environment, once per slot."""
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Not supported: the slots' environments change from episode to episode."""
        raise AttributeError(f"cannot set {attr_name!r} on a task mixture")

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        """``compute_reward`` (HER); no other method (the environments change)."""
        if method_name != "compute_reward":
            raise AttributeError(f"a task mixture has no environment method {method_name!r}")
        return [self._reward(*method_args[:2])] * len(self._indices(indices))



def default_slots(mixture: TaskMixture) -> int:
    """Slots for a mixture: room for two of its largest scenes."""
    return int(2 * mixture.max_objects) if mixture.max_objects > 1 else 2


@dataclass(frozen=True)
class SuiteOptions:
    """The suite view's options (``agents.zoo.SuiteView``; ``agents.train --scenarios
    --n-objects --variants``; a run's ``config.json`` records them as ``suite``), checked on
    construction: a bad value is a ``ValueError`` naming the option.

    Args:
        scenarios: comma-separated families (``all``: every family but ``debug``).
        n_objects: ``N`` or ``LOW-HIGH`` (None: each family's default count).
        variants: comma-separated variants drawn from (``Demo``: none).
        scale: position scale of the per-object inputs.
        dead_zone: the manipulator's dead zone (:mod:`agents.per_block_commands`).
        slots: per-object learner environments (None: room for two of the largest scenes).
        seeds: training demonstrations per family (seeds ``0 .. seeds - 1``).
    """

    scenarios: str = "all"
    n_objects: str | None = None
    variants: str = "Demo"
    scale: float = 6.67
    dead_zone: float = 0.5
    slots: int | None = None
    seeds: int = TRAIN_SEEDS

    def __post_init__(self) -> None:
        try:
            largest = self.mixture().max_objects
        except ConfigurationError as exc:
            raise ValueError(str(exc)) from None
        if not (isinstance(self.scale, (int, float)) and self.scale > 0):
            raise ValueError(f"scale must be a number > 0, got {self.scale!r}")
        if self.slots is not None and not (isinstance(self.slots, int) and
                                           largest <= self.slots <= 256):
            raise ValueError(f"slots must be an integer in [{largest}, 256] "
                             f"(the largest scene), got {self.slots!r}")

    @classmethod
    def from_mapping(cls, kwargs: Any) -> SuiteOptions:
        """Options from a mapping; an unknown key is an error naming the valid ones."""
        values = dict(kwargs or {})
        if "n_objects" in values and values["n_objects"] is not None:
            values["n_objects"] = str(values["n_objects"])
        return options_from_mapping(cls, values, "suite")

    def mixture(self) -> TaskMixture:
        """The :class:`TaskMixture` these options describe."""
        mix = TaskMixture.parse(self.scenarios, self.n_objects, self.variants)
        return TaskMixture(mix.scenarios, mix.n_objects, mix.variants, seeds=int(self.seeds))

    def slot_count(self) -> int:
        """The slots (given, or :func:`default_slots`)."""
        return int(self.slots) if self.slots is not None else default_slots(self.mixture())


class TaskSwitcher(gym.Wrapper):  # type: ignore[type-arg]
    """The evaluation environment of a suite run: ``reset(seed=s)`` switches to the task of
    seed ``s`` (family ``s mod F`` of the mixture's ``F``, demonstration seed ``s``, the
    family's default count within the mixture's range, Demo, a random start from ``s``),
    so that a run's evaluations cycle through its families on demonstrations no training
    episode drew (seeds from :data:`TRAIN_SEEDS` on).

    Args:
        env_id, env_kwargs: the body and its keyword arguments.
        mixture: the run's mixture.
    """

    def __init__(self, env_id: str, env_kwargs: dict[str, Any], mixture: TaskMixture) -> None:
        self.env_id, self.env_kwargs, self.mixture = env_id, dict(env_kwargs), mixture
        self._cache = _EnvCache(self._make, capacity=len(mixture.scenarios) + 1)
        self.task = self.task_of(TRAIN_SEEDS)
        super().__init__(self._cache.take(self.task))

    def _make(self, task: Task) -> Any:
        return gym.make(self.env_id, disable_env_checker=True, **task_env_kwargs(task, self.env_kwargs))

    def task_of(self, seed: int) -> Task:
        """The evaluation task of ``seed``."""
        family = self.mixture.scenarios[seed % len(self.mixture.scenarios)]
        counts = self.mixture.counts[family]
        default = int(families()[family].defaults()["n_objects"])
        count = default if default in counts else counts[len(counts) // 2]
        return Task(family, seed, count, None)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """Switch to ``seed``'s task (None: stay) and reset it from ``seed``."""
        if seed is not None and self.task_of(seed) != self.task:
            self._cache.give_back(self.task, self.env)
            self.task = self.task_of(seed)
            self.env = self._cache.take(self.task)
        return self.env.reset(seed=seed, options=options)

    def close(self) -> None:
        """Close the current and the cached environments."""
        self.env.close()
        self._cache.close()


class EnvBoundPolicy:
    """A per-environment policy (``make(env)``) rebuilt whenever the environment under
    ``switcher`` changes: a block command model on a :class:`TaskSwitcher`."""

    def __init__(self, make: Callable[[Any], Any], switcher: Any) -> None:
        self.make, self.switcher = make, switcher
        self._env: Any = None
        self._policy: Any = None

    def predict(self, obs: Any, deterministic: bool = True) -> Any:
        """The bound policy's action for the current environment."""
        env = self.switcher.unwrapped
        if env is not self._env:
            self._env, self._policy = env, self.make(self.switcher.env)
        return self._policy.predict(obs, deterministic=deterministic)


def set_view_factory(options: SuiteOptions, robots: bool) -> Callable[[Any], Any]:
    """``env -> set view`` of a mixture's scenes: the robots' per-robot view or the
    manipulator's per-block command view, in set form, reset by the mixture itself."""

    def view(env: Any) -> Any:
        made = (SetRobotVecEnv(env, options.scale) if robots
                else SetBlockCommandVecEnv(env, options.scale, options.dead_zone))
        made.autoreset = False
        return made

    return view


def suite_envs(run: dict[str, Any]) -> tuple[MixtureVecEnv, TaskSwitcher]:
    """The training mixture and the evaluation switcher of a suite run (``config.json``'s
    ``suite``, with the body's per-robot or per-block command options)."""
    options = SuiteOptions.from_mapping(run["suite"])
    mixture = options.mixture()
    train = MixtureVecEnv(run["env"], run["env_kwargs"], mixture,
                          set_view_factory(options, bool(run["per_robot"])),
                          options.slot_count(), seed=int(run["seed"]))
    return train, TaskSwitcher(run["env"], run["env_kwargs"], mixture)


def suite_policy(run: dict[str, Any], train_env: Any, eval_env: Any) -> tuple[int, Any]:
    """``(learner transitions per mixture step, model -> the policy evaluated)``."""
    options = SuiteOptions.from_mapping(run["suite"])
    if run["per_robot"]:
        return train_env.num_envs, lambda m: SetRobotPolicy(m, 1, options.scale)
    return train_env.num_envs, lambda m: EnvBoundPolicy(
        lambda env: SetBlockCommandPolicy(m, env, options.scale, options.dead_zone), eval_env)
