"""The benchmark scripts run: the reproduction grid on a tiny budget (and skips finished runs
when called again), the speed table on small sizes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from algo_support import linear_system_episodes
from reprdice.data import save_dataset

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> str:
    result = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                            timeout=600, env={"OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl",
                                              "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def _load_benchmark(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_every_reproduction_budget_gives_valid_runs_of_every_algorithm(tmp_path):
    # A budget whose evaluation interval the log interval does not divide once crashed a
    # grid only after an hour of pre-training; the run configs are checked here instead.
    reproduce = _load_benchmark("reproduce")
    for name, budget in reproduce.BUDGETS.items():
        for experiment, algo, uses_medium, setting in reproduce.GRID:
            job = reproduce.Job("train", "hopper", 0, str(tmp_path / name / algo), algo,
                                "medium.npz" if uses_medium else None,
                                "repr" if setting else None)
            config = reproduce.run_config(job, budget)
            config.validate()
            assert config.steps == budget.steps and config.checkpoint_every % config.log_every == 0


@pytest.mark.slow
def test_reproduce_tiny_grid_runs_then_resumes(tmp_path):
    expert, medium = tmp_path / "expert.npz", tmp_path / "medium.npz"
    save_dataset(linear_system_episodes(1, 60, seed=0), expert)
    save_dataset(linear_system_episodes(40, 30, seed=1, expert=False, terminate_first=False), medium)
    args = ["benchmarks/reproduce.py", "--budget", "tiny", "--tasks", "hopper", "--seeds", "1",
            "--algos", "bc", "dwbc", "--out", str(tmp_path / "grid"),
            "--expert-dataset", str(expert), "--medium-dataset", str(medium)]
    first = _run(*args)
    assert "2 job(s) to run" in first and "(1)" in first
    assert (tmp_path / "grid" / "experiment1.png").stat().st_size > 0
    again = _run(*args)
    assert "0 job(s) to run" in again


@pytest.mark.slow
def test_speed_table_prints_every_algorithm():
    out = _run("benchmarks/speed.py", "--threads", "1", "--seconds", "0.5", "--feature-dim", "64",
               "--hidden", "32", "--batch", "32", "--precision", "float32")
    for name in ("pretrain", "reprdice", "valuedice"):
        assert f"\n{name} " in out
