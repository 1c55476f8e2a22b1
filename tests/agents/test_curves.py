"""agents.curves: learning curves over training seeds, from agents.train's eval.csv files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents import curves

REPO = Path(__file__).resolve().parents[2]
FIELDS = "timesteps,sim_steps,success_rate,mean_final_metric,wall_time,env_steps,cpu_time"


def make_run(root: Path, name: str, seed: int, success: list[float], start: int = 1000,
             cpu: bool = True) -> Path:
    """A fake agents.train run folder: eval.csv with the given success rates, config.json."""
    run = root / name
    run.mkdir()
    lines = [FIELDS if cpu else FIELDS.rsplit(",", 1)[0]]
    for i, rate in enumerate(success):
        t = start * (i + 1)
        row = f"{t},{t * 100 + seed},{rate},0.01,{t / 10},{t * 2 + seed}"
        lines.append(row + (f",{t / 20}" if cpu else ""))
    (run / "eval.csv").write_text("\n".join(lines) + "\n")
    (run / "config.json").write_text(json.dumps({"seed": seed, "env": "X"}))
    return run


def test_add_then_plot_gives_the_mean_and_first_crossing(tmp_path: Path) -> None:
    runs = [make_run(tmp_path, "a", 0, [0.0, 0.9, 1.0, 1.0]),
            make_run(tmp_path, "b", 1, [0.0, 1.0, 0.9, 0.9]),
            make_run(tmp_path, "c", 2, [0.0, 0.95, 0.95, 1.0])]
    into = tmp_path / "curves"
    assert curves.main(["add", "g1", *map(str, runs), "--into", str(into)]) == 0
    assert sorted(p.name for p in (into / "g1").iterdir()) == [
        "seed-0.csv", "seed-0.json", "seed-1.csv", "seed-1.json", "seed-2.csv", "seed-2.json"]
    group = curves.read_group(into / "g1")
    # mean success per evaluation: 0, 0.95, 0.95, 0.9667: first >= 95 % at index 1 (2000 steps)
    assert group.first_reaching() == 1
    np.testing.assert_allclose(group.at_common("env_steps")[:, 1], [4000, 4001, 4002])
    assert curves.main(["plot", "--into", str(into)]) == 0
    text = (into / "README.md").read_text()
    assert "| success at 4000 learner steps | 1.00 | 0.90 | 1.00 | 0.97 +- 0.05 |" in text
    assert "| learner steps at the seed's first 95% | 3000 | 2000 | 2000 | |" in text
    assert "| environment steps at the mean's first 95% (2000 learner steps) | 4000 | 4001 | " \
           "4002 | 4001 +- 1 |" in text
    assert "| CPU seconds at the mean's first 95%" in text
    assert (into / "g1.png").stat().st_size > 1000


def test_seeds_are_compared_where_every_seed_evaluated(tmp_path: Path) -> None:
    into = tmp_path / "curves"
    curves.add_runs("g", [make_run(tmp_path, "a", 0, [0.0, 0.5, 1.0]),
                          make_run(tmp_path, "b", 1, [0.0, 1.0], cpu=False)], into)
    group = curves.read_group(into / "g")
    np.testing.assert_array_equal(group.timesteps, [1000, 2000])
    assert group.first_reaching() is None  # mean 0.75 at 2000
    text = "\n".join(curves.summary_rows(group))
    assert "never reaches 95%" in text and "CPU seconds" not in text


def test_the_final_evaluation_row_is_not_part_of_the_curve(tmp_path: Path) -> None:
    run = make_run(tmp_path, "a", 0, [0.0, 1.0])
    with open(run / "eval.csv", "a") as fh:  # agents.train's final evaluation, same step
        fh.write("2000,200000,0.5,0.01,200,4000,100\n")
    curve = curves.read_curve(run / "eval.csv", 0)
    np.testing.assert_array_equal(curve.timesteps, [1000, 2000])
    np.testing.assert_array_equal(curve.success, [0.0, 1.0])


def test_a_never_reaching_seed_is_reported(tmp_path: Path) -> None:
    into = tmp_path / "curves"
    curves.add_runs("g", [make_run(tmp_path, "a", 0, [0.0, 0.5])], into)
    text = "\n".join(curves.summary_rows(curves.read_group(into / "g")))
    assert "| learner steps at the seed's first 95% | never | |" in text


@pytest.mark.parametrize("case", ["no_eval", "duplicate_seed", "bad_group", "bad_number",
                                  "bad_seed", "unordered"])
def test_bad_input_is_refused_before_anything_is_written(tmp_path: Path, case: str,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    a = make_run(tmp_path, "a", 0, [0.0, 1.0])
    b = make_run(tmp_path, "b", 1 if case != "duplicate_seed" else 0, [0.0, 1.0])
    group = "bad/name" if case == "bad_group" else "g"
    if case == "no_eval":
        (b / "eval.csv").unlink()
    if case == "bad_number":
        (b / "eval.csv").write_text(FIELDS + "\n1000,10,abc,0.1,1,2,3\n")
    if case == "unordered":
        (b / "eval.csv").write_text(FIELDS + "\n2000,1,0,0,1,2,3\n1000,1,0,0,1,2,3\n"
                                    "3000,1,0,0,1,2,3\n")
    if case == "bad_seed":
        (b / "config.json").write_text(json.dumps({"seed": "one"}))
    into = tmp_path / "curves"
    assert curves.main(["add", group, str(a), str(b), "--into", str(into)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1
    expected = {"no_eval": "no eval.csv", "duplicate_seed": "both seed 0",
                "bad_group": "not a group name", "bad_number": "line 2: column 'success_rate'",
                "bad_seed": "'seed' is 'one'",
                "unordered": "line 3: 'timesteps' does not increase"}[case]
    assert expected in err
    assert not into.exists()


def test_plot_without_groups_is_an_error(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert curves.main(["plot", "--into", str(tmp_path / "none")]) == 2
    assert "no group folders" in capsys.readouterr().err


def test_the_committed_curves_and_their_readme_agree(tmp_path: Path) -> None:
    """agents/curves/README.md is what `python -m agents.curves plot` makes of the CSVs."""
    committed = REPO / "agents" / "curves"
    names = curves.write_all(committed, tmp_path)
    assert names, "no committed learning curves"
    for name in names:
        assert len(curves.read_group(committed / name).seeds) >= 2, name
    assert (tmp_path / "README.md").read_text() == (committed / "README.md").read_text()


def test_cpu_time_without_the_evaluations_is_summarised_when_every_seed_has_it(
        tmp_path: Path) -> None:
    runs = []
    for seed, success in ((0, [0.0, 1.0]), (1, [0.5, 1.0])):
        run = make_run(tmp_path, f"r{seed}", seed, success)
        rows = (run / "eval.csv").read_text().splitlines()
        # the evaluations' own CPU: 10 s each, so the bare CPU is cpu_time - 10 * evaluations
        bare = [f"{float(r.split(',')[-1]) - 10 * i:.1f}" for i, r in enumerate(rows[1:], start=1)]
        (run / "eval.csv").write_text("\n".join([rows[0] + ",cpu_time_excl_eval"]
                                                + [f"{r},{b}" for r, b in zip(rows[1:], bare)])
                                      + "\n")
        runs.append(run)
    into = tmp_path / "curves"
    curves.add_runs("g", runs, into)
    group = curves.read_group(into / "g")
    assert group.first_reaching() == 1  # mean 1.0 at 2000 steps: cpu_time 100, without 80
    text = "\n".join(curves.summary_rows(group))
    assert "| CPU seconds at the mean's first 95% (2000 learner steps) | 100 | 100 |" in text
    assert ("| CPU seconds without the evaluations at the mean's first 95% (2000 learner steps) "
            "| 80 | 80 | 80 +- 0 |") in text
    # a group whose runs predate the column: no such line
    plain = [make_run(tmp_path, f"p{seed}", seed, [0.0, 1.0]) for seed in (0, 1)]
    curves.add_runs("old", plain, into)
    text = "\n".join(curves.summary_rows(curves.read_group(into / "old")))
    assert "CPU seconds at the mean's first 95%" in text and "without the evaluations" not in text
