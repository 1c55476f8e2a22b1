"""The shared validators and the keyword option groups of the public functions."""

from __future__ import annotations

import pytest

import alice_gym
from alice_gym.core import scenarios
from alice_gym.core.errors import ConfigurationError, InputError
from alice_gym.core.solver import SolveOptions
from alice_gym.core.subgoals import SubgoalOptions
from alice_gym.core.validate import check_choice, check_flag, check_range, resolve_options


def test_an_unknown_keyword_is_the_type_error_python_raises() -> None:
    sc = scenarios.load("report-run1")
    with pytest.raises(TypeError, match=r"^extract_subgoals\(\) got an unexpected keyword "
                                        r"argument 'speed'$"):
        alice_gym.extract_subgoals(sc.demonstration, speed=1.0)
    sg = alice_gym.extract_subgoals(sc.demonstration)
    with pytest.raises(TypeError, match=r"^solve\(\) got an unexpected keyword argument 'foo'$"):
        alice_gym.solve(sg, "rotation", sc.imitator_start, foo=1)


def test_options_and_keywords_give_the_same_result() -> None:
    sc = scenarios.load("report-run1")
    by_keyword = alice_gym.extract_subgoals(sc.demonstration, merge_window=0.1, denoise=False)
    by_options = alice_gym.extract_subgoals(
        sc.demonstration, options=SubgoalOptions(merge_window=0.1, denoise=False))
    assert list(by_keyword.frames) == list(by_options.frames)
    one = alice_gym.solve(by_keyword, "rotation", sc.imitator_start, order="search")
    two = alice_gym.solve(by_keyword, "rotation", sc.imitator_start,
                          options=SolveOptions(order="objects"), order="search")
    assert one.to_dict() == two.to_dict()


def test_resolve_options() -> None:
    assert resolve_options("f", SolveOptions, None, {}) == SolveOptions()
    base = SolveOptions(order="objects")
    assert resolve_options("f", SolveOptions, base, {}) is base
    assert resolve_options("f", SolveOptions, base, {"symmetric": True}) == \
        SolveOptions(order="objects", symmetric=True)
    with pytest.raises(TypeError, match="options must be a SolveOptions"):
        resolve_options("f", SolveOptions, SubgoalOptions(), {})


def test_checks_name_the_argument() -> None:
    assert check_range(3, "n", 1, 5, integer=True) == 3
    with pytest.raises(ConfigurationError, match=r"must be an integer in \[1, 5\], got 9") as info:
        check_range(9, "n", 1, 5, integer=True)
    assert info.value.argument == "n"
    assert check_flag(True, "f") is True
    with pytest.raises(InputError, match=r"must be True or False, got 1$"):
        check_flag(1, "f", error=InputError, show_type=False)
    with pytest.raises(ConfigurationError, match=r"must be True or False, got int 1$"):
        check_flag(1, "f")
    assert check_choice("stop", ("stop", "plan"), "on_blocked", "policy") == "stop"
    with pytest.raises(ConfigurationError, match=r"unknown policy 'x'; valid: "):
        check_choice("x", ("stop", "plan"), "on_blocked", "policy")
