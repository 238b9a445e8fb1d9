"""benchmarks/speed.py prints its tables on small sizes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]  # the repository: tests/benchmarks/ is two down


@pytest.mark.slow
def test_speed_table_prints_every_algorithm():
    result = subprocess.run(
        [sys.executable, "benchmarks/speed.py", "--threads", "1", "--seconds", "0.5",
         "--feature-dim", "64", "--hidden", "32", "--batch", "32", "--precision", "float32",
         "--eval-tasks", "hopper", "--eval-episodes", "2"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
        env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr[-2000:]
    for name in ("pretrain", "reprdice", "valuedice"):
        assert f"\n{name} " in result.stdout
    assert "3x needs" in result.stdout
    # The evaluation row: both paths timed, and their returns checked equal by the script.
    assert "\nhopper " in result.stdout and "gym step s" in result.stdout
