"""Sweeps: the cells of a base config crossed with axes, the scores of each, and the local
runner that never trains a finished cell twice."""

from __future__ import annotations

import json
import math

import pytest

from reprdice.config import OptionError
from reprdice.training.options import ImitateOptions
from reprdice.training.sweeps import Cell, expand, run_scores, score_table

BASE = {"algo": "bc", "task": "hopper", "steps": 100}


def test_the_cells_are_every_combination_of_the_axes_each_a_checked_config():
    cells = expand(ImitateOptions, BASE, {"seed": [0, 1, 2], "algo_config.lr": ["1e-3", 3e-4]})
    assert len(cells) == 6 and [c.index for c in cells] == list(range(6))
    assert cells[1].values == {"seed": 0, "algo_config.lr": 3e-4}
    assert cells[1].config["algo_config"] == {"lr": 3e-4} and cells[1].config["steps"] == 100
    assert cells[0].values["algo_config.lr"] == 0.001  # typed, as the config holds it
    assert cells[4].group == (("algo_config.lr", "0.001"),)  # its row: every axis but seed


@pytest.mark.parametrize("axes, field", [
    ({}, "axes"),
    ({"sede": [0]}, "axes.sede"),
    ({"seed": []}, "axes.seed"),
    ({"seed": "012"}, "axes.seed"),
    ({"steps": [10]}, "axes.steps"),  # also in the base
    ({"seed": [0, -1]}, "axes.seed"),
    ({"algo_config.lr": [-1]}, "axes.algo_config.lr"),
    ({"seed": list(range(40)), "eval_episodes": list(range(1, 41))}, "axes"),  # 1600 cells
])
def test_a_bad_axis_is_refused_naming_it(axes, field):
    with pytest.raises(OptionError) as error:
        expand(ImitateOptions, BASE, axes)
    assert error.value.field == field


def test_a_missing_base_field_is_named_as_the_base_s():
    with pytest.raises(OptionError) as error:
        expand(ImitateOptions, {"algo": "bc"}, {"seed": [0]})
    assert error.value.field == "base.task"


def test_end_and_late_scores_by_hand():
    # Five evaluations: the end is the last, the late score the mean of the last two
    # (40 % of five); the points come in any order and non-finite ones are skipped.
    curve = [(500, 50.0), (100, 10.0), (200, 20.0), (300, float("nan")), (400, 40.0),
             (600, 60.0)]
    assert run_scores(curve) == {"end": 60.0, "late": 55.0}
    assert run_scores([(1, 7.0)]) == {"end": 7.0, "late": 7.0}
    assert run_scores([]) is None


def test_the_table_groups_seeds_with_mean_std_and_counts():
    cells = [Cell(i, {"seed": s, "algo_config.lr": lr}, {}) for i, (lr, s) in
             enumerate([(0.1, 0), (0.1, 1), (0.2, 0), (0.2, 1)])]
    curves = {0: [(1, 10.0)], 1: [(1, 20.0)], 2: [(1, 30.0)]}  # cell 3 has not finished
    low, high = score_table(cells, curves)
    assert low["values"] == {"algo_config.lr": "0.1"} and low["cells"] == [0, 1]
    assert low["end"] == {"mean": 15.0, "std": pytest.approx(math.sqrt(50.0)), "n": 2}
    assert (low["finished"], low["total"]) == (2, 2)
    assert high["end"] == {"mean": 30.0, "std": 0.0, "n": 1} and high["finished"] == 1


def test_the_sweep_command_trains_each_cell_once_and_tables_them(tmp_path, hopper_expert_file,
                                                                  capsys):
    from reprdice.cli import main

    out = tmp_path / "sweep"
    argv = ["sweep", "--algo", "bc", "--task", "hopper", "--expert-dataset",
            str(hopper_expert_file), "--steps", "40", "--log-every", "20",
            "--checkpoint-every", "20", "--eval-every", "20", "--eval-episodes", "1",
            "--set", "batch_size=32", "--axis", "seed", "0", "1", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    first = capsys.readouterr().out
    assert first.count(": training") == 2 and "2/2" in first
    manifest = json.loads((out / "sweep.json").read_text())
    assert [c["values"] for c in manifest["cells"]] == [{"seed": 0}, {"seed": 1}]
    assert all((out / f"cell-{i:03d}" / "summary.json").exists() for i in (0, 1))
    assert main(argv) == 0  # again: nothing to train
    again = capsys.readouterr().out
    assert ": training" not in again and again.count("finished before") == 2
    assert again.splitlines()[-1] == first.splitlines()[-1]  # the same table
    # Other axes on the same directory are refused, in one line.
    assert main([*argv[:-3], "--axis", "seed", "2", "--out", str(out)]) == 2
    assert "holds another sweep" in capsys.readouterr().err
