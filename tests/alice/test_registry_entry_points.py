"""Mechanisms from upper layers register through the ``alice_gym.generators`` entry points."""

from __future__ import annotations

import dataclasses
import textwrap
from importlib.metadata import EntryPoint

import numpy as np
import pytest

from alice_gym.alice import generators
from alice_gym.core.errors import ConfigurationError

GROUP = generators.ENTRY_POINT_GROUP


def _only(*declared: EntryPoint):
    def fake(*, group: str, name: str | None = None):
        assert group == GROUP
        return [ep for ep in declared if name is None or ep.name == name]

    return fake


def test_the_sb3_entry_point_is_declared():
    assert GROUP == "alice_gym.generators"
    assert {"analytic", "random", "random_search", "sb3"} <= set(generators.available_names())


def test_an_entry_point_registers_its_mechanism_on_first_use(tmp_path, monkeypatch):
    (tmp_path / "alice_test_plugin.py").write_text(textwrap.dedent("""
        import numpy as np
        from alice_gym.alice import generators

        class Still:
            name = "test-still"

            def __init__(self, steps=1):
                self.steps = steps

            def propose(self, env, situation):
                return np.zeros((self.steps, env.action_space.shape[0]), dtype=np.float32)

        def register():
            generators.register("test-still", Still)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    ep = EntryPoint(name="test-still", value="alice_test_plugin:register", group=GROUP)
    monkeypatch.setattr(generators, "entry_points", _only(ep))
    try:
        assert "test-still" not in generators.names()
        assert "test-still" in generators.available_names()
        mech = generators.get("test-still", steps=2)
        assert mech.name == "test-still" and mech.steps == 2
        assert "test-still" in generators.names()
    finally:
        generators._REGISTRY.pop("test-still", None)


def test_a_missing_package_names_the_package(monkeypatch):
    ep = EntryPoint(name="test-missing", value="alice_no_such_package_xyz:register", group=GROUP)
    monkeypatch.setattr(generators, "entry_points", _only(ep))
    with pytest.raises(ConfigurationError, match="needs the 'alice_no_such_package_xyz' package"):
        generators.get("test-missing")


def test_sb3_without_its_entry_point_names_agents(monkeypatch):
    monkeypatch.setattr(generators, "entry_points", _only())
    monkeypatch.delitem(generators._REGISTRY, "sb3", raising=False)
    with pytest.raises(ConfigurationError, match="'sb3' generating mechanism needs the 'agents' "
                                                 "package") as err:
        generators.get("sb3")
    assert err.value.argument == "generator"
    assert "source checkout" not in str(err.value)


def test_an_undeclared_name_is_unknown(monkeypatch):
    monkeypatch.setattr(generators, "entry_points", _only())
    with pytest.raises(ConfigurationError, match="unknown generating mechanism 'nope'"):
        generators.get("nope")


def test_search_options_are_the_mechanisms_keywords():
    opts = generators.SearchOptions(population=8, elites=2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.population = 9  # type: ignore[misc]
    mech = generators.RandomSearchMechanism(options=opts, iterations=2)
    assert mech.options == generators.SearchOptions(population=8, elites=2, iterations=2)
    assert generators.RandomSearchMechanism(population=8, elites=2).options == opts
    assert isinstance(mech.options.init_std, float)
    with pytest.raises(ConfigurationError, match="retries"):
        generators.RandomSearchMechanism(retries=11)
    with pytest.raises(TypeError):  # the old first positional argument (knots) is not options
        generators.RandomSearchMechanism(6)  # type: ignore[misc]
    with pytest.raises(TypeError, match="options must be a SearchOptions"):
        generators.RandomSearchMechanism(options=6)  # type: ignore[arg-type]
    with pytest.raises(ConfigurationError, match="smoothing"):
        generators.SearchOptions(smoothing=np.float64(2.0))
    with pytest.raises(ConfigurationError, match="bad arguments for generating mechanism "
                                                 "'random_search': .*unexpected keyword "
                                                 "argument 'bogus'"):
        generators.get("random_search", bogus=1)
