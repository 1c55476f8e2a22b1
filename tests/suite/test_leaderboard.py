"""The leaderboard engine (alice_gym.suite.leaderboard): grid, files, determinism, resume."""

from __future__ import annotations

import csv
import importlib.util
import json
import zlib
from dataclasses import replace
from pathlib import Path

import pytest

from alice_gym.core.errors import ConfigurationError
from alice_gym.core.outputs import LOCK_NAME, OutputFolder
from alice_gym.suite import leaderboard as lb
from alice_gym.suite.grid import canonical_grid

TINY = lb.LeaderboardOptions(mechanisms=("analytic", "random"), episodes=2,
                             families=("debug", "move-one"), bodies=("robots",))
FILES = ("results.csv", "results.json", "leaderboard.md", "leaderboard.png", "run.json")


def _untimed(rows):
    return [{k: v for k, v in r.items() if k not in lb.TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("board")
    rows = lb.run_leaderboard(TINY, out, backend="serial", progress=False)
    return out, rows


# ----------------------------------------------------------------------- the grid


def test_the_grid_is_stable_and_its_seeds_depend_on_the_cell_alone():
    cells = lb.grid_cells("suite-v1")
    assert cells == lb.grid_cells("suite-v1")
    entries = canonical_grid()
    commands = [c for c in cells if c.control == "commands"]
    low = [c for c in cells if c.control == "low"]
    assert len(commands) == sum(e.variant != "TestAll" for e in entries)
    assert len(low) == sum(e.variant == "Demo" for e in entries)
    assert {c.variant for c in low} == {"Demo"} and "TestAll" not in {c.variant for c in cells}
    assert cells == commands + low  # commands first, each in the canonical grid's order
    first = cells[0]
    text = f"{first.family}|{first.env_id}|{first.variant}|{first.metrics}"
    assert first.seed == 100_000 + (zlib.crc32(text.encode()) % 100_000) * 100
    by_definition = {(c.family, c.env_id, c.variant, c.metrics): c.seed for c in commands}
    assert all(by_definition[(c.family, c.env_id, c.variant, c.metrics)] == c.seed for c in low)
    assert {c.variant: c.episodes for c in cells} == {
        "Demo": 10, "TestStart": 10, "TestFootprint": 5, "TestDynamics": 5, "TestJitter": 5,
        "TestCount": 5}
    # a filter keeps cells, their order and seeds; --episodes changes only the count
    chosen = lb.select_cells(TINY)
    full = {(c.family, c.env_id, c.variant, c.control): c.seed for c in cells}
    assert all(full[(c.family, c.env_id, c.variant, c.control)] == c.seed for c in chosen)
    assert {c.episodes for c in chosen} == {2} and {c.body for c in chosen} == {"robots"}
    assert chosen == [replace(c, episodes=2) for c in cells
                      if c.family in TINY.families and c.body == "robots"]


def test_jobs_are_every_cell_with_every_mechanism_in_grid_order():
    jobs = lb.plan_jobs(TINY)
    assert len(jobs) == 2 * len(lb.select_cells(TINY))
    assert [j.mechanism for j in jobs[:4]] == ["analytic", "random", "analytic", "random"]
    assert len({j.file_name() for j in jobs}) == len(jobs)
    sb3 = lb.Job("suite-v1", jobs[0].cell, "sb3")
    control = jobs[0].cell.control
    suite = f"sb3:robots-{control}-suite"  # the suite model first, where one is shipped
    assert sb3.agent == (suite if lb.shipped_model_exists(suite) else f"sb3:robots-{control}")


@pytest.mark.parametrize(("change", "argument", "text"), [
    ({"families": ("nope",)}, "families", "'debug'"),
    ({"bodies": ("humanoid",)}, "bodies", "'manipulator'"),
    ({"variants": ("TestAll",)}, "variants", "'TestCount'"),
    ({"controls": ("mid",)}, "controls", "'commands' or 'low'"),
    ({"families": ("debug", "debug")}, "families", "repeats"),
    ({"mechanisms": ("analytic", "foo")}, "mechanisms", "'random_search'"),
    ({"mechanisms": ()}, "mechanisms", "at least one"),
    ({"episodes": 0}, "episodes", "1..1000000"),
    ({"grid": "suite-v0"}, "grid", "'suite-v1'"),
])
def test_bad_options_name_the_argument_and_the_choices(change, argument, text):
    options = lb.LeaderboardOptions(**{**TINY.to_dict(), **change})
    with pytest.raises(ConfigurationError) as info:
        lb.plan_jobs(options)
    assert info.value.argument == argument and text in str(info.value)


# ----------------------------------------------------------------------- a run


def test_a_tiny_run_writes_every_file_with_the_documented_columns(tiny_run):
    out, rows = tiny_run
    assert all((out / name).is_file() for name in FILES)
    assert (out / "leaderboard.png").read_bytes()[:4] == b"\x89PNG"
    with open(out / "results.csv", newline="") as handle:
        table = list(csv.DictReader(handle))
    assert tuple(table[0]) == lb.COLUMNS and len(table) == len(rows) == len(lb.plan_jobs(TINY))
    data = json.loads((out / "results.json").read_text())
    assert data["rows"] == rows and tuple(data["columns"]) == lb.COLUMNS
    assert {r["status"] for r in rows} == {"ok"}
    analytic = [r for r in rows if r["mechanism"] == "analytic"]
    assert all(r["successes"] == 2 and r["score"] == 1.0 for r in analytic)
    assert all(0.0 <= r["success_low"] <= r["success_rate"] <= r["success_high"] <= 1.0
               for r in rows)
    assert len(list((out / "cells").glob("*.json"))) == len(rows)
    for column in lb.COLUMNS:  # the module docs document every column
        assert column.split("_")[0] in lb.__doc__
    md = (out / "leaderboard.md").read_text()
    assert md.index("## robots, control commands") < md.index("## robots, control low")
    section = md.split("## robots, control commands")[1]
    assert section.index("Families, Demo") < section.index("Families, test") < section.index(
        "Variants")
    assert "| analytic | 1.00 [0.34, 1.00] |" in md


def test_the_same_run_gives_the_same_results_on_another_backend(tiny_run, tmp_path):
    out, rows = tiny_run
    again = lb.run_leaderboard(TINY, tmp_path, backend="local", workers=2, progress=False)
    assert _untimed(again) == _untimed(rows)
    def untimed_tables(folder):  # the cost table holds wall and CPU times
        return (folder / "leaderboard.md").read_text().split("## Cost")[0]

    assert untimed_tables(tmp_path) == untimed_tables(out)
    columns = [c for c in lb.COLUMNS if c not in lb.TIMING_COLUMNS]

    def csv_rows(folder: Path):
        with open(folder / "results.csv", newline="") as handle:
            return [[r[c] for c in columns] for r in csv.DictReader(handle)]

    assert csv_rows(tmp_path) == csv_rows(out)


def test_an_interrupted_run_resumes_to_the_uninterrupted_results(tiny_run, tmp_path):
    _, rows = tiny_run
    options = lb.LeaderboardOptions(**{**TINY.to_dict(), "families": ("debug",)})
    ran: list[str] = []

    def stops_after(k):
        def runner(jobs, workers, address):
            for n, (job, row) in enumerate(lb.run_serial(jobs)):
                if n == k:
                    raise KeyboardInterrupt
                ran.append(job.label())
                yield job, row
        return runner

    with pytest.raises(KeyboardInterrupt):
        lb.run_leaderboard(options, tmp_path, progress=False, runner=stops_after(3))
    assert len(list((tmp_path / "cells").glob("*.json"))) == 3
    assert not (tmp_path / "results.csv").exists()
    total = len(lb.plan_jobs(options))
    resumed = lb.run_leaderboard(options, tmp_path, progress=False, runner=stops_after(99))
    assert len(ran) == total  # the three written jobs were not run again
    assert len(set(ran)) == total
    expected = [r for r in rows if r["family"] == "debug"]  # seeds do not depend on filters
    assert _untimed(resumed) == _untimed(expected)


def test_a_resume_with_other_options_stops_before_any_work(tiny_run):
    out, _ = tiny_run
    before = sorted(p.name for p in (out / "cells").iterdir())

    def tripwire(jobs, workers, address):
        raise AssertionError("a job ran")

    options = lb.LeaderboardOptions(**{**TINY.to_dict(), "episodes": 3})
    with pytest.raises(ConfigurationError, match="differs from the run") as info:
        lb.run_leaderboard(options, out, progress=False, runner=tripwire)
    assert info.value.argument == "episodes"
    assert sorted(p.name for p in (out / "cells").iterdir()) == before
    # the same options: nothing left to run
    lb.run_leaderboard(TINY, out, progress=False, runner=tripwire)


def test_a_resume_may_narrow_or_add_mechanisms_and_reuses_the_jobs_written(tiny_run):
    out, rows = tiny_run

    def tripwire(jobs, workers, address):
        raise AssertionError(f"{len(jobs)} jobs ran")

    narrow = lb.LeaderboardOptions(**{**TINY.to_dict(), "mechanisms": ("analytic",)})
    kept = lb.run_leaderboard(narrow, out, progress=False, runner=tripwire)
    assert _untimed(kept) == _untimed([r for r in rows if r["mechanism"] == "analytic"])
    ran = []

    def counting(jobs, workers, address):
        ran.extend(jobs)
        return lb.run_serial(jobs, workers, address)

    wider = lb.LeaderboardOptions(**{**TINY.to_dict(), "mechanisms": ("analytic", "random")})
    lb.run_leaderboard(wider, out, progress=False, runner=counting)
    assert not ran  # every job of the wider run was written by the first


@pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is None,
                    reason="needs the rl extra (stable-baselines3)")
def test_sb3_without_a_fitting_shipped_model_is_an_na_row(tmp_path):
    # the single-task models act per object for another number of objects than debug's: the
    # manipulator's bare sb3 (no suite model is shipped for it) and robots-commands named
    # explicitly; the robots' bare sb3 is the count-free suite model, which acts
    options = lb.LeaderboardOptions(mechanisms=("sb3", "sb3:robots-commands"), episodes=1,
                                    families=("debug",), bodies=("robots", "manipulator"),
                                    variants=("Demo",), controls=("commands",))
    rows = lb.run_leaderboard(options, tmp_path, backend="serial", progress=False)
    by_agent = {(r["body"], r["agent"]): r for r in rows}
    assert by_agent[("robots", "sb3:robots-commands-suite")]["status"] == "ok"
    for key, reason in [(("robots", "sb3:robots-commands"), "number of robots"),
                        (("manipulator", "sb3:manipulator-commands"), "number of blocks")]:
        assert by_agent[key]["status"] == "n/a" and by_agent[key]["score"] is None
        assert reason in by_agent[key]["reason"]
    with pytest.raises(ConfigurationError, match="no model file at") as info:
        lb.check_builds(["analytic", "sb3:no-such-model.zip"])
    assert info.value.argument == "mechanisms"


def test_tables_only_runs_nothing_and_marks_what_is_not_run(tmp_path):
    first = lb.LeaderboardOptions(mechanisms=("analytic",), episodes=1, families=("debug",),
                                  bodies=("robots",), variants=("Demo",), controls=("commands",))
    rows = lb.run_leaderboard(first, tmp_path, backend="serial", progress=False,
                              command="first pass")

    wider = lb.LeaderboardOptions(**{**first.to_dict(), "mechanisms": ("analytic", "random")})
    partial = lb.rebuild_tables(wider, tmp_path)
    assert _untimed(partial) == _untimed(rows)  # only the job written
    table = (tmp_path / "leaderboard.md").read_text()
    assert f"| random | {lb.NOT_RUN} | {lb.NOT_RUN} |" in table
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["passes"] == ["first pass"]


def _tripwire(jobs, workers, address):
    raise AssertionError(f"{len(jobs)} jobs ran")


def test_an_output_folder_gives_the_overwrite_and_resume_rules(tiny_run, tmp_path):
    out, rows = tiny_run
    with pytest.raises(ConfigurationError, match="is not empty"):  # neither flag: refused
        lb.run_leaderboard(TINY, OutputFolder(out), progress=False, runner=_tripwire)
    kept = lb.run_leaderboard(TINY, OutputFolder(out, resume=True), progress=False,
                              runner=_tripwire)
    assert _untimed(kept) == _untimed(rows)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ConfigurationError, match="not a run folder of this command"):
        lb.run_leaderboard(TINY, other, progress=False, runner=_tripwire)  # a path resumes
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    one = lb.LeaderboardOptions(**{**TINY.to_dict(), "families": ("debug",),
                                   "mechanisms": ("analytic",)})
    fresh = lb.run_leaderboard(one, OutputFolder(other, overwrite=True), backend="serial",
                               progress=False)
    assert not (other / "notes.txt").exists() and len(fresh) == len(lb.plan_jobs(one))


def test_a_second_writer_is_refused_before_any_work(tiny_run):
    out, _ = tiny_run
    with OutputFolder(out, resume=True):
        with pytest.raises(ConfigurationError, match="another run is writing to"):
            lb.run_leaderboard(TINY, out, progress=False, runner=_tripwire)
    assert not (out / LOCK_NAME).exists()


def test_a_model_file_inside_the_output_folder_is_refused(tmp_path):
    (tmp_path / "model.zip").write_bytes(b"PK")
    options = lb.LeaderboardOptions(mechanisms=("analytic",), episodes=1, families=("debug",))
    assert lb.model_inputs(["analytic", "sb3:robots-commands", f"sb3:{tmp_path}/model.zip",
                            "sb3:m.zip"]) == [f"{tmp_path}/model.zip", "m.zip"]
    with pytest.raises(ConfigurationError, match="holds the input"):
        with OutputFolder(tmp_path, overwrite=True, inputs=[tmp_path / "model.zip"]) as folder:
            lb.run_leaderboard(options, folder, progress=False, runner=_tripwire)
    assert (tmp_path / "model.zip").read_bytes() == b"PK"
