"""The demo scripts keep the command-line promise: a bad --out is one line and exit 2, nothing written."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

DEMOS = Path(__file__).resolve().parents[1] / "demos"


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"demo_{name}", DEMOS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def bad_outs(tmp: Path) -> dict[str, str]:
    (tmp / "afile").write_text("x")
    os.mkfifo(tmp / "fifo")
    return {"empty": "", "a file": str(tmp / "afile"), "parent is a file": str(tmp / "afile/sub"),
            "a FIFO": str(tmp / "fifo"), "unwritable": "/proc/alice-gym-demo"}


@pytest.mark.parametrize("demo", ["reproduce_report", "cultural_transmission"])
@pytest.mark.parametrize("case", ["empty", "a file", "parent is a file", "a FIFO", "unwritable"])
def test_bad_out_is_one_line_and_writes_nothing(demo, case, tmp_path, capsys):
    out = bad_outs(tmp_path)[case]
    before = sorted(p.name for p in tmp_path.iterdir())
    assert load(demo).main(["--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_reproduce_report_checks_its_alice_grid_first(tmp_path, capsys):
    out = tmp_path / "out"
    assert load("reproduce_report").main(["--out", str(out), "--alice-seeds", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--alice-seeds" in err[0]
    assert not out.exists()
