"""The docs follow the code: the options reference is generated from the declarations."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_options_reference_is_up_to_date():
    result = subprocess.run([sys.executable, "scripts/options_doc.py", "--check"], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
