"""The ``sb3`` mechanism loads code and models only from the installed package.

A folder holding an ``agents/`` package, or a folder named like a shipped model,
in the working directory changes nothing: ``sb3:NAME`` is the shipped model and
nothing from the working directory is imported.  Each case runs ``python -c``
in a subprocess whose working directory is the hostile folder (``python -c``
puts the working directory first on ``sys.path``, as ``python -m`` does).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from agents.sb3_generator import TRAINED_DIR, SB3Generator, is_model_name  # noqa: E402
from alice_gym.core.errors import ConfigurationError  # noqa: E402

SHIPPED = str(TRAINED_DIR / "robots-commands" / "model.zip")
PROBE = (
    "import json, sys\n"
    "from alice_gym.alice import generators\n"
    "mechanism = generators.from_spec('sb3:robots-commands')\n"
    "import agents\n"
    "print(json.dumps({'model': str(mechanism.path), 'agents': agents.__file__,\n"
    "                  'class': type(mechanism).__module__}))\n"
)


def _probe(cwd: Path) -> tuple[dict[str, str], str]:
    """Run :data:`PROBE` with ``cwd`` as the working directory: its JSON line and stderr."""
    res = subprocess.run([sys.executable, "-c", PROBE], cwd=cwd, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1]), res.stderr


def _hostile_agents(root: Path, marker: Path) -> None:
    """An ``agents/`` package in ``root`` that writes ``marker`` when imported, with a model
    of its own under the shipped name."""
    package = root / "agents"
    (package / "trained" / "robots-commands").mkdir(parents=True)
    (package / "__init__.py").write_text(f"open({str(marker)!r}, 'w').write('imported')\n"
                                         "def register_sb3():\n    pass\n")
    (package / "sb3_generator.py").write_text(f"open({str(marker)!r}, 'w').write('imported')\n")
    (package / "trained" / "robots-commands" / "model.zip").write_bytes(b"not the shipped one")


def test_an_agents_package_in_the_working_directory_is_never_imported(tmp_path: Path) -> None:
    marker = tmp_path / "MARKER"
    _hostile_agents(tmp_path, marker)
    seen, _ = _probe(tmp_path)
    assert not marker.exists()
    assert seen["model"] == SHIPPED
    assert Path(seen["agents"]).resolve() == TRAINED_DIR.parent.resolve() / "__init__.py"
    assert seen["class"] == "agents.sb3_generator"


def test_a_local_folder_named_like_a_shipped_model_does_not_change_what_loads(
        tmp_path: Path) -> None:
    local = tmp_path / "robots-commands"
    local.mkdir()
    (local / "model.zip").write_bytes(b"a local file that must not be loaded")
    (local / "config.json").write_text("{}")
    seen, err = _probe(tmp_path)
    assert seen["model"] == SHIPPED
    lines = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(lines) == 1 and "shipped model" in lines[0] and "./robots-commands" in lines[0]


def test_a_spec_with_a_slash_or_zip_is_a_path() -> None:
    assert is_model_name("robots-commands")
    for spec in ("./robots-commands", "x/model.zip", "model.zip", "MODEL.ZIP"):
        assert not is_model_name(spec)
    with pytest.raises(ConfigurationError, match="no model file at 'robots-commands'"):
        SB3Generator("./robots-commands")  # not the shipped one, even though that exists
    with pytest.raises(ConfigurationError, match="no shipped model named 'nope'; shipped: "):
        SB3Generator("nope")
