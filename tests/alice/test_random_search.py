"""random_search at command level: deterministic, generic (no solver), and it imitates."""

from __future__ import annotations

import numpy as np
import pytest

import alice_gym
import alice_gym.core.solver
from alice_gym.alice import generators
from alice_gym.alice.generators import RandomSearchMechanism, Situation
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.solver import target_function
from alice_gym.suite.evaluation import make_evaluation_env

BODIES = ("robots", "manipulator")


def first_situation(body: str, seed: int, family: str = "move-one") -> tuple[object, Situation]:
    """The environment at its first sub-goal that is not achieved where it starts."""
    env = make_evaluation_env(body, scenario=family, control="commands",
                                        imitator_start="random").unwrapped
    env.reset(seed=seed)
    emb = env.embodiment
    cost_of = env.metric_spec.cost_function(env.angle_weight, env.position_tolerance,
                                            env.angle_tolerance)
    for k in range(len(env.subgoals)):  # (the targets as the evaluation computes them)
        poses0 = emb.object_poses().copy()
        targets = target_function(env.metric_spec, *env.subgoals.model_pair(k))(poses0)
        env.begin_subgoal(k, targets, poses0)
        if not cost_of(poses0, targets)[1]:
            break
    return env, Situation(observation=env.observe(), snapshot=env.get_state(), subgoal=k,
                          targets=targets, rng=np.random.default_rng(seed),
                          max_steps=int(env.default_sequence_length))


def _fresh(sit: Situation, seed: int) -> Situation:
    return Situation(observation=sit.observation, snapshot=sit.snapshot, subgoal=sit.subgoal,
                     targets=sit.targets, rng=np.random.default_rng(seed),
                     max_steps=sit.max_steps)


@pytest.mark.parametrize("body", BODIES)
def test_same_seed_same_proposal(body):
    env, sit = first_situation(body, 70000)
    mech = RandomSearchMechanism()
    first = mech.propose(env, _fresh(sit, 1))
    again = RandomSearchMechanism().propose(env, _fresh(sit, 1))
    assert first.shape[1] == env.action_space.shape[0]
    np.testing.assert_array_equal(first, again)
    # the snapshot is restored
    np.testing.assert_allclose(env.embodiment.object_poses(),
                               first_situation(body, 70000)[0].embodiment.object_poses())


def test_no_solver_no_analytic_mechanism(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("random_search must not use the analytic solution")

    monkeypatch.setattr(alice_gym.core.solver, "solve", forbidden)
    monkeypatch.setattr(generators, "solve", forbidden)
    monkeypatch.setattr(generators, "rearrange", forbidden)
    monkeypatch.setattr(generators.AnalyticMechanism, "propose", forbidden)
    for body in BODIES:
        env, sit = first_situation(body, 70001)
        monkeypatch.setattr(env.command_layer, "recipe_actions", forbidden)
        seq = RandomSearchMechanism().propose(env, sit)
        assert seq.ndim == 2 and seq.shape[0] >= 1 and sit.env_steps > 0


@pytest.mark.parametrize("body", BODIES)
@pytest.mark.parametrize("family", ["debug", "move-one"])
def test_random_search_imitates_small_families(body, family):
    report = alice_gym.evaluate("random_search", body, scenario=family, episodes=2, seed=70000,
                                control="commands", imitator_start="random")
    assert all(e.success for e in report.episodes), [e.subgoals_achieved for e in report.episodes]
    # a local model: a few rollouts per command, not a population
    assert all(e.proposal_env_steps <= 40 * e.n_subgoals for e in report.episodes)


def test_the_cem_alone_is_still_there():
    """``newton_steps=0``: every command by the cross-entropy method, as before the model."""
    env, sit = first_situation("robots", 70000, family="debug")
    mech = RandomSearchMechanism(newton_steps=0, population=8, iterations=2, elites=2)
    seq = mech.propose(env, sit)
    assert seq.shape[0] >= 1 and sit.env_steps >= 8
    with pytest.raises(ConfigurationError, match="newton_steps"):
        RandomSearchMechanism(newton_steps=-1)
    with pytest.raises(ConfigurationError, match="probe"):
        RandomSearchMechanism(probe=0.0)
