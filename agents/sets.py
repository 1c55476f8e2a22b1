"""Count-free per-object policies: set observations, a DeepSets features extractor and a
replay buffer that skips idle slots.

The per-robot and per-block command views (:mod:`agents.per_robot`,
:mod:`agents.per_block_commands`) share one policy over the objects of a scene,
but each object's input ends with the other objects' positions concatenated, so
the network's first layer fixes the number of objects.  Here the others are an
*order-free set*: each object sees

| key | shape | content |
|---|---|---|
| ``observation`` | ``(D,)`` | the object's own state (the view's own features) |
| ``others`` | ``(MAX_OBJECTS - 1, 4)`` | each other object's ``x, y`` and its offset from this one, ``dx, dy`` (scaled positions); zeros past the scene's count |
| ``others_mask`` | ``(MAX_OBJECTS - 1,)`` | 1 for a real other object, 0 for padding |
| ``achieved_goal``, ``desired_goal`` | ``(G,)`` | the view's goal encoding |

and :class:`SetExtractor` embeds every other object with one shared network
``phi``, pools the embeddings with a masked mean and a masked max (DeepSets:
Zaheer et al. 2017), and concatenates the pool with the object's own state and
goals.  Its parameters do not depend on the count: one model acts on any scene
of up to :data:`MAX_OBJECTS` objects.

:class:`MaskedHerReplayBuffer` is SB3's ``HerReplayBuffer`` for a vectorised
environment some of whose slots are *idle* (``info["idle"]``: no object is
behind them this step, :mod:`agents.mixture`): an idle slot's transitions are
stored but never belong to an episode, so they are never sampled, real or
relabelled.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

__all__ = ["MAX_OBJECTS", "OTHER_FEATURES", "set_spaces", "others_features", "SetExtractor",
           "MaskedHerReplayBuffer", "SET_KEYS"]

#: the most objects a set policy's observation holds (the padding of ``others``)
MAX_OBJECTS = 8
#: features per other object: ``x, y, dx, dy``
OTHER_FEATURES = 4
#: the observation keys of a set view
SET_KEYS = ("observation", "others", "others_mask", "achieved_goal", "desired_goal")
_LIMIT = 10.0


def set_spaces(own_dim: int, goal_dim: int, action_dim: int) -> tuple[spaces.Dict, spaces.Box]:
    """The per-object observation and action spaces of a set view (module table)."""
    box = spaces.Box
    obs = spaces.Dict({
        "observation": box(-_LIMIT, _LIMIT, (own_dim,), np.float32),
        "others": box(-_LIMIT, _LIMIT, (MAX_OBJECTS - 1, OTHER_FEATURES), np.float32),
        "others_mask": box(0.0, 1.0, (MAX_OBJECTS - 1,), np.float32),
        "achieved_goal": box(-_LIMIT, _LIMIT, (goal_dim,), np.float32),
        "desired_goal": box(-_LIMIT, _LIMIT, (goal_dim,), np.float32),
    })
    return obs, box(-1.0, 1.0, (action_dim,), np.float32)


def others_features(xy: NDArray[Any]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``(others, mask)`` for ``(n, 2)`` scaled positions: row ``i`` holds every ``j != i``
    in scene order as ``x_j, y_j, x_j - x_i, y_j - y_i``, padded to ``MAX_OBJECTS - 1``.

    Raises:
        ValueError: more than :data:`MAX_OBJECTS` objects (the message names the limit).
    """
    p = np.asarray(xy, np.float64).reshape(-1, 2)
    n = len(p)
    if n > MAX_OBJECTS:
        raise ValueError(f"a set policy takes at most {MAX_OBJECTS} objects, the scene has {n}")
    others = np.zeros((n, MAX_OBJECTS - 1, OTHER_FEATURES), np.float32)
    mask = np.zeros((n, MAX_OBJECTS - 1), np.float32)
    for i in range(n):
        rest = np.delete(p, i, axis=0)
        others[i, : n - 1, :2] = rest
        others[i, : n - 1, 2:] = rest - p[i]
        mask[i, : n - 1] = 1.0
    return np.clip(others, -_LIMIT, _LIMIT), mask


def _extractor_base() -> Any:
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    return BaseFeaturesExtractor


class SetExtractor(_extractor_base()):  # type: ignore[misc]
    """DeepSets features of a set observation (module doc): ``[own, achieved, desired,
    mean(phi(others)), max(phi(others))]`` through one hidden layer.

    Args:
        observation_space: a set view's ``Dict`` space (:func:`set_spaces`).
        embed: width of the per-other embedding ``phi`` (two layers).
        features_dim: the output width.
    """

    def __init__(self, observation_space: spaces.Dict, embed: int = 32,
                 features_dim: int = 128) -> None:
        import torch.nn as nn

        super().__init__(observation_space, features_dim)
        missing = [k for k in SET_KEYS if k not in observation_space.spaces]
        if missing:
            raise ValueError(f"SetExtractor needs the keys {', '.join(SET_KEYS)}; "
                             f"missing {', '.join(missing)}")
        shapes = {k: tuple(observation_space[k].shape or ()) for k in SET_KEYS}
        own = sum(int(np.prod(shapes[k])) for k in ("observation", "achieved_goal", "desired_goal"))
        width = int(shapes["others"][-1])
        self.phi = nn.Sequential(nn.Linear(width, embed), nn.ReLU(), nn.Linear(embed, embed),
                                 nn.ReLU())
        self.head = nn.Sequential(nn.Linear(own + 2 * embed, features_dim), nn.ReLU())

    def forward(self, obs: dict[str, Any]) -> Any:
        """The features of a batch of set observations."""
        import torch

        others, mask = obs["others"], obs["others_mask"].unsqueeze(-1)
        emb = self.phi(others) * mask
        count = mask.sum(dim=1).clamp(min=1.0)
        mean = emb.sum(dim=1) / count
        # masked max: padding can't win (embeddings are >= 0 after ReLU; an empty set gives 0)
        peak = (emb - (1.0 - mask) * 1e6).amax(dim=1).clamp(min=0.0)
        own = torch.cat([obs["observation"], obs["achieved_goal"], obs["desired_goal"]], dim=1)
        return self.head(torch.cat([own, mean, peak], dim=1))


def _her_base() -> Any:
    from stable_baselines3 import HerReplayBuffer

    return HerReplayBuffer


class MaskedHerReplayBuffer(_her_base()):  # type: ignore[misc]
    """``HerReplayBuffer`` that never samples the transitions of idle slots (module doc).

    A slot whose ``info`` has ``idle=True`` stores its transition (the buffer's
    arrays hold every slot at each position) but its episode start moves past it,
    so it never lies inside an episode: ``ep_length`` stays 0 there and
    ``sample`` skips it.
    """

    def add(self, obs: dict[str, NDArray[Any]], next_obs: dict[str, NDArray[Any]],
            action: NDArray[Any], reward: NDArray[Any], done: NDArray[Any],
            infos: list[dict[str, Any]]) -> None:
        """Store the step; idle slots' episode starts move past it."""
        idle = [bool(info.get("idle", False)) for info in infos]
        if any(i and bool(d) for i, d in zip(idle, done)):
            raise ValueError("an idle slot cannot end an episode")
        super().add(obs, next_obs, action, reward, done, infos)
        for env_idx, is_idle in enumerate(idle):
            if is_idle:
                self._current_ep_start[env_idx] = self.pos
