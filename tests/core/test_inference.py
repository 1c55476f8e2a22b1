"""Inferring the effect metrics from several demonstrations (alice_gym.core.inference).

Demonstrations are built directly: minimum-jerk moves of one block (the
others stay) at 240 Hz from chosen starts, noise-free unless said otherwise,
so that the metric the demonstrator followed is known exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import FOOTPRINTS, OBJECTS, RATE, demo_from, make_task, scattered

import alice_gym
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import InputError
from alice_gym.core.inference import (
    aspect_ambiguity,
    default_candidates,
    effect_steps,
    infer_metrics,
)
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.scenarios import min_jerk

SETTINGS = settings(max_examples=12, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def build(metric, angular, k, seed):
    """make_task, or None where a drawn end falls off the table (hypothesis rejects it)."""
    from alice_gym.core.errors import WorkspaceError

    try:
        return make_task(metric, angular, k, seed)
    except WorkspaceError:
        return None


# ------------------------------------------------------------------- recovery


@SETTINGS
@given(seed=st.integers(0, 10_000),
       metric=st.sampled_from(["absolute_displacement", "relative_displacement",
                               "relative_position"]),
       angular=st.sampled_from(["orientation", "rotation"]),
       k=st.sampled_from([2, 3]))
def test_exact_recovery_noise_free(seed, metric, angular, k):
    from hypothesis import assume

    demos = build(metric, angular, k, seed)
    assume(demos is not None)
    r = infer_metrics(demos)
    assert r.best("red") == f"{metric}+{angular}"
    assert "red" not in r.ambiguous
    assert r.explained["red"]
    assert r.scores["red"][0].posterior >= 0.95
    assert parse_metrics(r.spec, OBJECTS)["red"].to_string() == f"{metric}+{angular}"
    # green and blue never move: nothing to tell, so ambiguous over every candidate
    for o in ("green", "blue"):
        assert set(r.ambiguous[o]) == set(default_candidates(3))
        assert r.informative_steps[o] == ()
        assert r.best(o) == r.best("red")  # a bystander takes what the moved objects got


@SETTINGS
@given(seed=st.integers(0, 10_000),
       metric=st.sampled_from(["mirror_displacement", "relative_displacement"]),
       angular=st.sampled_from(["mirror_rotation", "rotation"]))
def test_exact_recovery_of_the_mirror_metrics_from_two_demonstrations(seed, metric, angular):
    from hypothesis import assume

    demos = build(metric, angular, 2, seed)
    assume(demos is not None)
    r = infer_metrics(demos)
    assert r.best("red") == f"{metric}+{angular}"
    assert "red" not in r.ambiguous


def test_mirror_metrics_cannot_explain_three_demonstrations():
    # d1 = -d0, d2 = +d0: no metric maps every pair, so the best does not fit the noise
    demos = make_task("mirror_displacement", "rotation", 3, seed=4)
    r = infer_metrics(demos)
    assert not r.explained["red"]
    assert "red" in r.ambiguous


def test_noisy_recovery_at_liberty_level():
    rng_seeds = [11, 12, 13]
    base = make_task("relative_position", "orientation", 3, seed=7)
    noisy = [demo_from(d.poses[0], d.poses[-1], noise=s) for d, s in zip(base, rng_seeds)]
    r = infer_metrics(noisy)
    assert r.best("red") == "relative_position+orientation"
    assert "red" not in r.ambiguous
    assert r.explained["red"]


# -------------------------------------------------------------- relabelling


@SETTINGS
@given(seed=st.integers(0, 10_000), perm=st.permutations([0, 1, 2]),
       metric=st.sampled_from(["absolute_displacement", "relative_displacement",
                               "relative_position"]))
def test_inferred_spec_is_invariant_to_relabelling(seed, perm, metric):
    from hypothesis import assume

    demos = build(metric, "rotation", 3, seed)
    assume(demos is not None)
    names = ("alpha", "beta", "gamma")
    rename = dict(zip(OBJECTS, (names[p] for p in perm)))
    order = list(perm)
    relabelled = [Demonstration(tuple(rename[OBJECTS[i]] for i in order), d.times,
                                d.poses[:, order], d.footprints[order]) for d in demos]
    r0 = infer_metrics(demos)
    r1 = infer_metrics(relabelled)
    s0 = parse_metrics(r0.spec, OBJECTS)
    s1 = parse_metrics(r1.spec, r1.objects)
    for o in OBJECTS:
        assert s0[o].to_string() == s1[rename[o]].to_string()
        assert (o in r0.ambiguous) == (rename[o] in r1.ambiguous)
        p0 = {s.candidate: s.posterior for s in r0.scores[o]}
        p1 = {s.candidate: s.posterior for s in r1.scores[rename[o]]}
        for c in p0:
            assert p0[c] == pytest.approx(p1[c], abs=1e-9)


# --------------------------------------------------------------- ambiguity


@SETTINGS
@given(seed=st.integers(0, 10_000))
def test_identical_starts_cannot_tell_absolute_from_relative(seed):
    rng = np.random.default_rng(seed)
    s = scattered(rng)
    e = s.copy()
    e[0] += [0.06, -0.04, 0.8]
    demos = [demo_from(s, e), demo_from(s, e), demo_from(s, e)]
    r = infer_metrics(demos)
    amb = aspect_ambiguity(r, "red")
    # every displacement metric but the mirror predicts the same end; so do both angles
    assert set(amb["displacement"]) == {"relative_displacement", "absolute_displacement",
                                        "relative_position"}
    assert set(amb["angle"]) == {"rotation", "orientation"}
    assert "red" in r.ambiguous
    assert r.best("red") == "relative_displacement+rotation"  # the preferred of the tie


@SETTINGS
@given(seed=st.integers(0, 10_000))
def test_translated_starts_cannot_tell_relative_displacement_from_relative_position(seed):
    rng = np.random.default_rng(seed)
    s0 = scattered(rng) * [0.6, 0.6, 1.0] + [0.1, 0.1, 0.0]
    shift = np.array([0.07, 0.05, 0.0])
    e0 = s0.copy()
    e0[0, :2] += [0.05, 0.03]
    demos = [demo_from(s0, e0), demo_from(s0 + shift, e0 + shift)]
    r = infer_metrics(demos)
    amb = aspect_ambiguity(r, "red")
    assert set(amb["displacement"]) == {"relative_displacement", "relative_position"}
    assert "red" in r.ambiguous
    # not turned, and the start angles are the same: no angular metric can be told
    assert set(amb["angle"]) == {"rotation", "orientation", "mirror_rotation"}


def test_per_step_tables_and_a_metric_that_varies():
    # two steps: red is moved by a fixed vector, then put at a fixed place (report 8.2)
    rng = np.random.default_rng(3)
    demos = []
    place = np.array([0.25, 0.25])
    delta = np.array([0.0, 0.07])
    for _ in range(3):
        s = scattered(rng)
        s[0, :2] = np.clip(s[0, :2], 0.1, 0.35)
        t = np.arange(int(2.9 * RATE) + 1) / RATE
        a = min_jerk((t - 0.4) / 0.8)[:, None]
        b = min_jerk((t - 1.7) / 0.8)[:, None]
        poses = np.repeat(s[None], len(t), axis=0)
        mid = s[0, :2] + delta
        poses[:, 0, :2] = s[0, :2] + a * delta + b * (place - mid)
        demos.append(Demonstration(OBJECTS, t, poses, FOOTPRINTS))
    r = infer_metrics(demos)
    assert r.n_steps == 3
    assert [st.best["red"].split("+")[0] for st in r.per_step] == [
        "relative_displacement", "absolute_displacement"]
    assert "red" in r.varying
    assert not r.explained["red"]  # no one metric explains both steps
    assert "red" in r.ambiguous


# ------------------------------------------------------------ calibration


def test_pair_sum_equals_the_profile_likelihood_for_affine_metrics():
    demos = make_task("relative_displacement", "rotation", 4, seed=2)
    # perturb each end by a known offset: the chi-square must be the sample variance form
    offsets = np.array([[0.001, 0.0], [-0.0005, 0.0007], [0.0, -0.001], [0.0002, 0.0003]])
    moved = []
    for d, off in zip(demos, offsets):
        end = d.poses[-1].copy()
        end[0, :2] += off
        moved.append(demo_from(d.poses[0], end))
    r = infer_metrics(moved, candidates=["relative_displacement+rotation"])
    row = r.scores["red"][0]
    sigma2 = r.position_noise**2
    dev = offsets - offsets.mean(axis=0)
    expected = float(np.sum(dev**2)) / (2 * sigma2)  # d_j has variance 2 sigma^2 per axis
    assert row.chi2 == pytest.approx(expected, rel=1e-6, abs=1e-6)


# ------------------------------------------------------------------ errors


def test_one_demonstration_is_an_error():
    d = make_task("relative_displacement", "rotation", 2, seed=1)
    with pytest.raises(InputError, match="at least 2 demonstrations") as info:
        infer_metrics(d[:1])
    assert info.value.argument == "demonstrations"
    with pytest.raises(InputError, match="sequence"):
        infer_metrics(d[0])


def test_different_objects_are_an_error():
    d = make_task("relative_displacement", "rotation", 2, seed=1)
    other = Demonstration(("red", "green", "cyan"), d[1].times, d[1].poses, d[1].footprints)
    with pytest.raises(InputError, match="same objects") as info:
        infer_metrics([d[0], other])
    assert info.value.argument == "demonstrations"


def test_mismatched_step_counts_are_an_error():
    d = make_task("relative_displacement", "rotation", 2, seed=1)
    still = Demonstration(OBJECTS, d[1].times, np.repeat(d[1].poses[:1], len(d[1].times), 0),
                          d[1].footprints)
    r_end = infer_metrics([d[0], still], granularity="end")  # comparable at "end"
    assert not r_end.explained["red"] and "red" in r_end.ambiguous
    two = make_task("relative_displacement", "rotation", 1, seed=5)[0]
    t = np.concatenate([two.times, two.times[-1] + two.times[1:]])
    poses = np.concatenate([two.poses, two.poses[-1:] + 0 * two.poses[1:]])
    poses[len(two.times):, 1, 0] += 0.06 * min_jerk(
        (t[len(two.times):] - t[len(two.times)] - 0.3) / 0.8)
    longer = Demonstration(OBJECTS, t, poses, FOOTPRINTS)
    with pytest.raises(InputError, match="numbers of effect steps") as info:
        infer_metrics([d[0], longer])
    assert info.value.argument == "demonstrations"


def test_bad_candidates_and_numbers():
    d = make_task("relative_displacement", "rotation", 2, seed=1)
    for bad in (["nonsense"], ["red=relative_displacement"], [], "rotation",
                ["rotation", "rotation"]):
        with pytest.raises(InputError) as info:
            infer_metrics(d, candidates=bad)
        assert info.value.argument == "candidates"
    with pytest.raises(InputError) as info:
        infer_metrics(d, confidence=1.5)
    assert info.value.argument == "confidence"
    with pytest.raises(InputError) as info:
        infer_metrics(d, position_noise=-1.0)
    assert info.value.argument == "position_noise"


def test_lazy_export_and_json_round_trip():
    import json

    d = make_task("absolute_displacement", "orientation", 3, seed=9)
    r = alice_gym.infer_metrics(d)
    doc = json.loads(json.dumps(r.to_dict()))
    assert doc["format"] == "alice-gym/metric-inference" and doc["version"] == 1
    assert doc["spec"] == r.spec
    assert "red" in r.format_table()
    assert effect_steps(d[0]).shape == (2, 3, 3)
