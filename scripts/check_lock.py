"""Checks that an environment holds only what a lock pins: every installed distribution
must appear in the lock at the same version. Run by scripts/setup.sh after installing;
exits 1 naming each distribution the lock does not account for.

    python scripts/check_lock.py requirements/cpu.txt [--allow NAME ...]
"""

from __future__ import annotations

import argparse
import importlib.metadata
import re
import sys
import sysconfig
from pathlib import Path

# The environment's own installers: present in every venv, never imported by reprdice.
INSTALLERS = {"pip", "setuptools", "wheel"}


def canonical(name: str) -> str:
    """A distribution name in PEP 503's normal form (``Foo_bar`` -> ``foo-bar``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: Path) -> dict[str, str]:
    """``name -> version`` of every ``name==version`` line of a lock file."""
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split(";", 1)[0].split("==", 1)
            pins[canonical(name.split("[", 1)[0])] = version.strip()
    return pins


def installed() -> list[importlib.metadata.Distribution]:
    """The distributions installed in this environment's site-packages: not those a package
    vendors on a path of its own (Ray puts its own psutil and colorama on sys.path once it
    is imported), which pip neither installed nor can."""
    paths = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    return list(importlib.metadata.distributions(path=paths))


def unlocked(pins: dict[str, str], allowed: set[str]) -> list[str]:
    """What this environment holds that the lock does not pin, or pins at another version."""
    problems = []
    for dist in installed():
        name = canonical(dist.metadata["Name"])
        if name in INSTALLERS or name in allowed:
            continue
        if name not in pins:
            problems.append(f"{name} {dist.version} is installed but not in the lock")
        elif pins[name] != dist.version:
            problems.append(f"{name} {dist.version} is installed, the lock pins {pins[name]}")
    return sorted(problems)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("lock", type=Path)
    parser.add_argument("--allow", action="append", default=[],
                        help="a distribution installed on purpose outside the lock")
    args = parser.parse_args()
    problems = unlocked(read_lock(args.lock), {canonical(n) for n in args.allow})
    for problem in problems:
        print(f"check_lock: {problem}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
