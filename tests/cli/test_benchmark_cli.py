"""``alice-gym benchmark``: a tiny leaderboard, ``--list``, and bad input (exit 2, one line)."""

from __future__ import annotations

import csv

import pytest

from alice_gym.cli.app import main
from alice_gym.suite.leaderboard import COLUMNS

TINY = ["benchmark", "--families", "debug", "--bodies", "robots", "--controls", "commands",
        "--variants", "Demo,TestStart", "--episodes", "2", "--mechanisms", "analytic,random"]


def test_benchmark_writes_the_leaderboard_of_a_tiny_grid(tmp_path, capsys):
    out = tmp_path / "board"
    assert main([*TINY, "--workers", "1", "--out", str(out), "--quiet"]) == 0
    assert "4 rows, 0 n/a" in capsys.readouterr().out
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == COLUMNS and len(rows) == 4
    assert [(r["variant"], r["mechanism"]) for r in rows] == [
        ("Demo", "analytic"), ("Demo", "random"), ("TestStart", "analytic"),
        ("TestStart", "random")]
    assert "| analytic | 1.00 [0.34, 1.00] |" in (out / "leaderboard.md").read_text()
    assert (out / "leaderboard.png").is_file() and (out / "results.json").is_file()
    assert "| analytic | robots | commands | 4 |" in (out / "leaderboard.md").read_text()  # cost
    # the same command again with --resume: nothing is left to run, the same rows
    page = tmp_path / "BENCHMARK.md"
    assert main([*TINY, "--backend", "serial", "--out", str(out), "--quiet",
                 "--markdown", str(page), "--resume"]) == 0
    with open(out / "results.csv", newline="") as handle:
        assert list(csv.DictReader(handle)) == rows
    text = page.read_text()
    command = ("alice-gym benchmark --grid suite-v1 --mechanisms analytic,random --episodes 2 "
               "--families debug --bodies robots --variants Demo,TestStart --controls commands "
               f"--backend serial --out {out}")
    assert text.startswith("# Leaderboard of the alice-gym suite (suite-v1)")
    assert command in text
    passes = text.split("the job files of these passes over the folder, in order:")[1]
    assert passes.split("```")[1].strip().splitlines() == [
        command.replace("--backend serial", "--workers 1"), command]
    assert "Each entry:" in text and "## Cost" in text


def test_list_prints_the_cells_with_their_seeds_and_episodes(capsys):
    assert main(["benchmark", "--list", "--families", "debug,move-one", "--bodies", "robots"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split("\t") == ["family", "body", "env_id", "variant", "control", "metrics",
                                    "seed", "episodes"]
    cells = [line.split("\t") for line in lines[1:-1]]
    assert len(cells) == 13 and lines[-1].startswith("# 13 cells of suite-v1")
    assert cells[0][:5] == ["debug", "robots", "Jabberwocky-Robots-v0", "Demo", "commands"]
    assert cells[0][7] == "10" and cells[2][7] == "5" and cells[-1][4] == "low"
    assert cells[-1][6] == cells[5][6]  # move-one Demo: the same seed at both levels


@pytest.mark.parametrize(("extra", "text"), [
    (["--families", "debug,nope"], "argument '--families': unknown family 'nope'; valid:"),
    (["--mechanisms", "analytic,,random"], "argument '--mechanisms': has an empty item"),
    (["--workers", "0"], "argument '--workers': must be an integer >= 1, got 0"),
    (["--address", "127.0.0.1:6379"], "argument '--address': needs --backend ray"),
    (["--variants", "TestAll"], "argument '--variants': unknown variant 'TestAll'"),
])
def test_bad_input_is_one_line_and_exit_2_before_any_work(tmp_path, capsys, extra, text):
    out = tmp_path / "board"
    argv = [*TINY, "--out", str(out), "--quiet"]
    for i in range(0, len(extra), 2):  # replace an option of TINY, or add it
        if extra[i] in argv:
            argv[argv.index(extra[i]) + 1] = extra[i + 1]
        else:
            argv += extra[i:i + 2]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("alice-gym: error: ") and text in err
    assert not out.exists()


def test_resuming_with_other_options_names_the_option(tmp_path, capsys):
    out = tmp_path / "board"
    small = ["benchmark", "--families", "debug", "--bodies", "robots", "--variants", "Demo",
             "--controls", "commands", "--mechanisms", "analytic", "--episodes", "2"]
    assert main([*small, "--backend", "serial", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    small[small.index("--episodes") + 1] = "3"
    assert main([*small, "--backend", "serial", "--out", str(out), "--quiet", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "argument '--episodes': differs from the run in" in err and "episodes=2" in err


def test_a_non_empty_out_needs_resume_or_overwrite(tmp_path, capsys):
    out = tmp_path / "board"
    small = ["benchmark", "--families", "debug", "--bodies", "robots", "--variants", "Demo",
             "--controls", "commands", "--mechanisms", "analytic", "--episodes", "1",
             "--backend", "serial", "--out", str(out), "--quiet"]
    assert main(small) == 0
    (out / "stale.txt").write_text("from before")
    before = sorted(p.name for p in out.rglob("*"))
    capsys.readouterr()
    assert main(small) == 2  # a re-run without a flag is refused, and writes nothing
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not empty" in err and "--overwrite" in err
    assert "--resume" in err and sorted(p.name for p in out.rglob("*")) == before
    assert main([*small, "--resume", "--overwrite"]) == 2
    assert "--overwrite and --resume cannot be given together" in capsys.readouterr().err
    assert main([*small, "--tables-only", "--overwrite"]) == 2
    assert "argument '--overwrite': does not go with --tables-only" in capsys.readouterr().err
    assert main([*small, "--overwrite"]) == 0  # replaced whole: the stale file is gone
    assert not (out / "stale.txt").exists() and (out / "results.csv").is_file()
    assert len(list((out / "cells").iterdir())) == 1
    assert not (out / ".alice-gym.lock").exists()


def test_a_markdown_page_over_a_model_is_refused(tmp_path, capsys):
    model = tmp_path / "model.zip"
    model.write_bytes(b"PK")
    argv = ["benchmark", "--families", "debug", "--bodies", "robots", "--variants", "Demo",
            "--controls", "commands", "--mechanisms", f"analytic,sb3:{model}", "--episodes", "1",
            "--out", str(tmp_path / "board"), "--markdown", str(model)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "argument '--markdown'" in err and "is the input" in err
    assert model.read_bytes() == b"PK" and not (tmp_path / "board").exists()
