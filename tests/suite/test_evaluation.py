"""The evaluation protocol (alice_gym.evaluate), its Wilson interval and the episode score."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import alice_gym
from alice_gym.cli.app import main as cli_main
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.score import SCORE_VERSION, episode_score
from alice_gym.suite.evaluation import (
    EVALUATION_FORMAT,
    EvaluationReport,
    evaluate,
    evaluate_env,
    markdown_table,
    wilson_interval,
)

ROBOTS = "Jabberwocky-Robots-v0"


# ------------------------------------------------------------------ Wilson interval

# Newcombe (1998), "Two-sided confidence intervals for the single proportion",
# Statistics in Medicine 17, 857-872, Table II, method 3 (score interval, no
# continuity correction), to four decimals.
NEWCOMBE = [((81, 263), (0.2553, 0.3662)), ((15, 148), (0.0624, 0.1605)),
            ((0, 20), (0.0, 0.1611)), ((1, 29), (0.0061, 0.1718))]


@pytest.mark.parametrize(("counts", "expected"), NEWCOMBE)
def test_wilson_interval_matches_published_values(counts, expected):
    lo, hi = wilson_interval(*counts)
    assert lo == pytest.approx(expected[0], abs=5e-5)
    assert hi == pytest.approx(expected[1], abs=5e-5)


def test_wilson_interval_edge_cases():
    # 0/n: [0, z^2 / (n + z^2)]; n/n its mirror; exactly 0 and exactly 1 at the ends
    z2 = 1.959963984540054 ** 2
    assert wilson_interval(0, 10) == (0.0, pytest.approx(z2 / (10 + z2)))
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(10 / (10 + z2))
    assert wilson_interval(0, 1)[0] == 0.0 and wilson_interval(1, 1)[1] == 1.0
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(1 - hi) and lo == pytest.approx(0.2366, abs=5e-5)
    # a wider interval at a higher confidence
    assert wilson_interval(5, 10, 0.99)[0] < lo


@given(st.integers(1, 10_000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_interval_properties(counts):
    k, n = counts
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert lo < hi  # never collapses to a point
    mlo, mhi = wilson_interval(n - k, n)  # symmetric under success <-> failure
    assert mlo == pytest.approx(1 - hi, abs=1e-12) and mhi == pytest.approx(1 - lo, abs=1e-12)
    if 0 < k < n:  # more trials at the same rate: a narrower interval
        lo4, hi4 = wilson_interval(4 * k, 4 * n)
        assert hi4 - lo4 < hi - lo


@pytest.mark.parametrize(("args", "argument"), [
    ((0, 0), "trials"), ((1, 0), "trials"), ((3, 2), "successes"), ((-1, 2), "successes"),
    ((True, 2), "successes"), ((1.0, 2), "successes"), ((1, 2, 1.0), "confidence"),
    ((1, 2, 0.0), "confidence"),
])
def test_wilson_interval_rejects_bad_input(args, argument):
    with pytest.raises(ConfigurationError) as info:
        wilson_interval(*args)
    assert info.value.argument == argument


# ------------------------------------------------------------------------- score


@given(st.integers(1, 10_000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_score_range_and_properties(counts):
    k, n = counts
    s = episode_score(k, n)
    assert 0.0 <= s <= 1.0
    assert (s == 1.0) == (k == n) and (s == 0.0) == (k == 0)
    assert s == pytest.approx(k / n)
    if k < n:
        assert episode_score(k + 1, n) > s  # each further sub-goal raises it


@pytest.mark.parametrize(("args", "argument"), [
    ((0, 0), "n_subgoals"), ((3, 2), "subgoals_achieved"), ((-1, 2), "subgoals_achieved"),
    ((1.0, 2), "subgoals_achieved"), ((True, 2), "subgoals_achieved"), ((1, 2.0), "n_subgoals"),
])
def test_score_rejects_bad_input(args, argument):
    with pytest.raises(ConfigurationError) as info:
        episode_score(*args)
    assert info.value.argument == argument
    assert SCORE_VERSION == 1


def test_env_writes_the_score_at_every_episode_end():
    env = gym.make(ROBOTS, control="commands")
    _, info = env.reset(seed=0)
    assert "score" not in info
    # the environment's own time limit (gym.make would take max_episode_steps for a
    # TimeLimit wrapper's) after one no-op command: truncated, the score of the sub-goals
    # passed so far
    from alice_gym.suite.imitate import make_env

    env = make_env("robots", control="commands", max_episode_steps=1)
    _, info = env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert truncated and not terminated
    assert info["score"] == episode_score(info["subgoal"], info["n_subgoals"]) < 1.0
    # a non-finite action ends the episode too
    env.reset(seed=0)
    _, _, _, truncated, info = env.step(np.full(env.action_space.shape, np.nan, np.float32))
    assert truncated and "fault" in info and 0.0 <= info["score"] < 1.0
    env.close()


# -------------------------------------------------------------------- evaluate


def _random_policy(env_id: str = ROBOTS, seed: int = 0, **kwargs):
    space = gym.make(env_id, **kwargs).action_space
    rng = np.random.default_rng(seed)

    def random_policy(obs):
        return rng.uniform(space.low, space.high).astype(np.float32)

    return random_policy


@pytest.mark.parametrize("control", [None, "commands"])
def test_analytic_succeeds_on_report_run1(control):
    kwargs = {} if control is None else {"control": control}
    report = alice_gym.evaluate("analytic", ROBOTS, scenario="report-run1", episodes=2, seed=0,
                                **kwargs)
    assert report.success_rate == 1.0 and report.score == 1.0 and report.subgoal_fraction == 1.0
    assert report.success_interval[1] == 1.0 and report.success_interval[0] < 1.0
    assert report.agent == "analytic" and report.agent_kind == "mechanism"
    assert report.scenario == "report-run1" and report.n_episodes == 2
    assert report.env_steps > 0 and report.sim_steps >= report.env_steps
    if control == "commands":  # a command takes many control steps
        assert report.sim_steps > report.env_steps
    assert all(e.score == 1.0 and e.success for e in report.episodes)


def test_random_policy_scores_lower_and_steps_add_up():
    policy = _random_policy(control="commands")
    report = evaluate(policy, ROBOTS, scenario="report-run1", episodes=2, seed=0,
                      control="commands")
    assert report.agent_kind == "policy" and report.agent == "random_policy"
    assert report.score < 1.0 and report.success_rate < 1.0
    assert 0.0 <= report.score <= 1.0
    assert report.env_steps == sum(e.env_steps for e in report.episodes)
    # a policy runs the environment's own episode: to its time limit when it never succeeds
    limit = gym.make(ROBOTS, control="commands").unwrapped.max_episode_steps
    assert all(e.env_steps == limit for e in report.episodes if not e.success)
    assert report.proposal_env_steps == 0
    assert report.mean_final_metric > 0


def test_a_model_with_predict_is_asked_for_its_mean_action():
    seen = []

    class Model:
        def predict(self, obs, deterministic=True):
            seen.append(deterministic)
            return np.zeros(6, np.float32), None

    report = evaluate(Model(), ROBOTS, episodes=1, control="commands", max_episode_steps=3)
    assert report.agent_kind == "model" and report.agent == "Model"
    assert seen == [True] * 3 and report.env_steps == 3
    evaluate(Model(), ROBOTS, episodes=1, control="commands", max_episode_steps=2,
             deterministic=False)
    assert seen[-2:] == [False, False]


def test_json_and_markdown(tmp_path):
    report = evaluate("analytic", ROBOTS, episodes=2, seed=3, control="commands",
                      imitator_start="random")
    path = tmp_path / "eval.json"
    report.write_json(path)
    data = json.loads(path.read_text())
    assert data["format"] == EVALUATION_FORMAT and data["version"] == 1
    assert data["score_version"] == SCORE_VERSION
    assert data["episodes"] == 2 and len(data["per_episode"]) == 2
    assert data["success_rate"] == report.success_rate
    assert data["success_interval"] == list(report.success_interval)
    for key in ("mean_final_metric", "median_final_metric", "subgoal_fraction", "score",
                "env_steps", "sim_steps", "env_kwargs", "seed"):
        assert key in data
    assert [e["seed"] for e in data["per_episode"]] == [3, 4]
    table = report.to_markdown().splitlines()
    assert len(table) == 3 and table[0].startswith("| agent |") and set(table[1]) <= set("|-")
    assert "| analytic |" in table[2] and "1.000 [" in table[2]
    two = markdown_table([report, report]).splitlines()
    assert len(two) == 4 and two[2] == two[3]
    with pytest.raises(ConfigurationError):
        markdown_table([])
    with pytest.raises(ConfigurationError, match="is a directory"):
        report.write_json(tmp_path)


def test_cli_writes_json_and_markdown(tmp_path, capsys):
    out, md = tmp_path / "r.json", tmp_path / "r.md"
    assert cli_main(["evaluate", "analytic", "--env", "robots", "--control", "commands",
                     "--episodes", "2", "--quiet", "--out", str(out), "--markdown", str(md)]) == 0
    printed = capsys.readouterr().out
    assert json.loads(out.read_text())["success_rate"] == 1.0
    assert md.read_text() == printed and printed.startswith("| agent |")


@pytest.mark.parametrize(("argv", "needle"), [
    (["nope", "--env", "robots"], "argument 'AGENT': unknown generating mechanism 'nope'"),
    (["analytic", "--env", "nope"], "argument '--env': unknown environment"),
    (["analytic", "--env", "robots", "--episodes", "0"], "argument '--episodes'"),
    (["analytic", "--env", "robots", "--seed", "-2"], "argument '--seed'"),
    (["analytic", "--env", "robots", "--env-kwargs", '{"bogus": 1}'], "argument '--env-kwargs'"),
    (["analytic", "--env", "robots", "--control", "x", "--env-kwargs", '{"control": "y"}'],
     "argument '--env-kwargs'"),
])
def test_cli_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, argv, needle):
    out = tmp_path / "r.json"
    assert cli_main(["evaluate", *argv, "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()


def test_determinism_under_a_seed():
    def run(seed):
        report = evaluate("random", ROBOTS, episodes=2, seed=seed, control="commands",
                          imitator_start="random")
        data = report.to_dict()
        data.pop("wall_time")
        return data

    first = run(5)
    assert run(5) == first
    assert run(6)["per_episode"] != first["per_episode"]  # the seed matters


def test_evaluate_env_reports_each_episode_and_leaves_the_env_open():
    env = gym.make(ROBOTS, control="commands", imitator_start="random")
    starts = []
    report = evaluate_env("analytic", env, episodes=2, seed=7,
                          on_episode_end=lambda e, r: starts.append(
                              e.unwrapped.get_state()["start"].copy()))
    assert len(starts) == 2 and not np.allclose(starts[0], starts[1])
    assert isinstance(report, EvaluationReport) and report.env_id == ROBOTS
    env.reset(seed=0)  # still usable
    env.close()


def test_bad_input_errors():
    with pytest.raises(ConfigurationError) as info:
        evaluate("analytic", ROBOTS, episodes=0)
    assert info.value.argument == "episodes"
    with pytest.raises(ConfigurationError) as info:
        evaluate("analytic", ROBOTS, seed=-1)
    assert info.value.argument == "seed"
    with pytest.raises(ConfigurationError) as info:
        evaluate("no_such_mechanism", ROBOTS)
    assert info.value.argument == "agent"
    for name in ("analytic", "random_search", "sb3"):
        assert repr(name) in str(info.value)
    with pytest.raises(ConfigurationError, match="callable policy") as info:
        evaluate(42, ROBOTS)
    assert info.value.argument == "agent"
    with pytest.raises(ConfigurationError, match="Jabberwocky-Manipulator-v0") as info:
        evaluate("analytic", "CartPole-v9")
    assert info.value.argument == "env_id"
    with pytest.raises(ConfigurationError) as info:
        evaluate("analytic", ROBOTS, no_such_argument=1)
    assert info.value.argument == "env_kwargs"
    with pytest.raises(ConfigurationError) as info:
        evaluate_env("analytic", gym.make("CartPole-v1"))
    assert info.value.argument == "env"


def test_report_figures_from_episodes():
    from alice_gym.suite.evaluation import EpisodeResult

    eps = tuple(EpisodeResult(seed=i, success=i == 0, subgoals_achieved=k, n_subgoals=4,
                              score=episode_score(k, 4), final_metric=m, env_steps=10,
                              sim_steps=20)
                for i, (k, m) in enumerate([(4, 0.0), (2, 0.5), (1, math.inf)]))
    r = EvaluationReport(agent="a", agent_kind="policy", env_id=ROBOTS, env_kwargs={},
                         scenario=None, variant=None, seed=0, deterministic=True, episodes=eps)
    assert r.success_rate == pytest.approx(1 / 3) and r.successes == 1
    assert r.score == pytest.approx((1 + 0.5 + 0.25) / 3)
    assert r.subgoal_fraction == pytest.approx(7 / 12)
    assert r.mean_final_metric == 0.25 and r.median_final_metric == 0.25  # finite ones only
    assert r.env_steps == 30 and r.sim_steps == 60 and r.mean_episode_length == 10
    json.loads(r.to_json())  # strict JSON: the infinite metric is null
    assert r.to_dict()["per_episode"][2]["final_metric"] is None
    with pytest.raises(ConfigurationError):
        EvaluationReport(agent="a", agent_kind="policy", env_id=ROBOTS, env_kwargs={},
                         scenario=None, variant=None, seed=0, deterministic=True, episodes=())


def test_the_report_names_the_spec_imitated_even_when_inferred() -> None:
    """``metrics="infer"``: the report (and its JSON) holds the inferred spec, not the word."""
    report = alice_gym.evaluate("analytic", "robots", scenario="swap:demonstrations=3",
                                episodes=1, seed=0, metrics="infer", control="commands")
    env = gym.make("Jabberwocky-Robots-v0", scenario="swap:demonstrations=3", metrics="infer")
    assert report.metrics == env.unwrapped.metric_spec.to_string() != "infer"
    assert report.to_dict()["metrics"] == report.metrics
