"""Sweeps: one job's options crossed with axes of values, and the table of their scores.

A sweep is a base config of one job kind (its options, as a job takes them) plus axes:
``{"seed": [0, 1, 2], "algo_config.lr": [1e-4, 3e-4]}`` gives six cells, every
combination, each a complete, checked config of that kind. A nested field is named with a
dot (``algo_config.lr``, ``representation_config.feature_dim``). The cells are run by the
dashboard's queue (a sweep job's children) or one after the other by ``reprdice sweep``;
either way a finished cell is never run again.

The table groups the cells by every axis but ``seed`` and gives, per group, the end score
(the last evaluation's normalised score) and the late score (the mean over the last 40 % of
the evaluations, which is less noisy than one point), each as mean, standard deviation and
the number of seeds behind it.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reprdice.config import OptionError, describe, from_dict, to_dict
from reprdice.data.io import atomic_write

MAX_CELLS = 1000
"""The most cells one sweep may have."""
MAX_VALUES = 100
"""The most values one axis may take."""
LATE_SHARE = 0.4
"""The late score averages the last 40 % of a run's evaluations."""


@dataclass(frozen=True)
class Cell:
    """One combination of the axes' values and the whole config it gives."""

    index: int
    values: dict[str, Any]
    """axis -> this cell's value, in the axes' order."""
    config: dict[str, Any]
    """The kind's options with this cell's values, checked and JSON-able."""

    @property
    def label(self) -> str:
        return " ".join(f"{axis}={_text(value)}" for axis, value in self.values.items())

    @property
    def group(self) -> tuple[tuple[str, str], ...]:
        """The cell's values on every axis but the seed: its row in the table."""
        return tuple((axis, _text(value)) for axis, value in self.values.items()
                     if axis != "seed")


def _text(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def expand(options: type, base: Mapping[str, Any], axes: Mapping[str, Sequence[Any]]
           ) -> list[Cell]:
    """Every cell of a sweep over the options dataclass ``options``: an
    :class:`OptionError` names the axis (``axes.FIELD``) or base field it refuses."""
    if not axes:
        raise OptionError("axes", "a sweep needs at least one axis, e.g. seed: [0, 1, 2]")
    fields = {spec.name for spec in describe(options)}
    for axis, values in axes.items():
        head = axis.split(".", 1)[0]
        if head not in fields:
            raise OptionError(f"axes.{axis}", f"{options.__name__} has no field {head!r}")
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or not values:
            raise OptionError(f"axes.{axis}", "takes a non-empty list of values")
        if len(values) > MAX_VALUES:
            raise OptionError(f"axes.{axis}", f"at most {MAX_VALUES} values, got {len(values)}")
        if axis in base and "." not in axis:
            raise OptionError(f"axes.{axis}", "is also set in the base config; set it in one")
    count = math.prod(len(values) for values in axes.values())
    if count > MAX_CELLS:
        raise OptionError("axes", f"{count} cells; a sweep has at most {MAX_CELLS}")
    cells = []
    for index, combination in enumerate(itertools.product(*axes.values())):
        values = dict(zip(axes, combination, strict=True))
        config = {key: dict(value) if isinstance(value, Mapping) else value
                  for key, value in base.items()}
        for axis, value in values.items():
            head, _, nested = axis.partition(".")
            if nested:
                config[head] = {**config.get(head, {}), nested: value}
            else:
                config[head] = value
        try:
            built = from_dict(options, config)
        except OptionError as error:
            # The axis's own field when it is the one refused, else the base's.
            refused = next((axis for axis in values if error.field == axis
                            or error.field.startswith(axis + ".")), None)
            where = f"axes.{refused}" if refused else f"base.{error.field}"
            raise OptionError(where, f"{error.message} (cell {index}: "
                                     f"{' '.join(f'{a}={_text(v)}' for a, v in values.items())})"
                              ) from None
        checked = to_dict(built)
        # Each value as the cell's config holds it (typed, e.g. "1e-3" -> 0.001).
        shown = {axis: (checked[axis.partition(".")[0]][axis.partition(".")[2]]
                        if "." in axis else checked[axis]) for axis in values}
        cells.append(Cell(index, shown, checked))
    return cells


def run_scores(curve: Sequence[tuple[int, float]]) -> dict[str, float] | None:
    """One run's end score (the last evaluation's) and late score (the mean of the last
    40 % of its evaluations, at least one), from its (step, score) points; None without any."""
    points = [score for _, score in sorted(curve) if score is not None and math.isfinite(score)]
    if not points:
        return None
    late = points[-max(1, math.ceil(LATE_SHARE * len(points))):]
    return {"end": points[-1], "late": sum(late) / len(late)}


def _spread(values: list[float]) -> dict[str, float | int]:
    mean = sum(values) / len(values)
    # The seeds' sample standard deviation; 0 with one seed.
    var = sum((v - mean) ** 2 for v in values) / (len(values) - 1) if len(values) > 1 else 0.0
    return {"mean": mean, "std": math.sqrt(var), "n": len(values)}


def score_table(cells: Sequence[Cell], curves: Mapping[int, Sequence[tuple[int, float]]]
                ) -> list[dict[str, Any]]:
    """A row per group of cells that differ only in seed: the group's values, how many of
    its cells have scores and how many it has, and the end and late scores' mean, std and
    seed count over the cells that have one. ``curves`` maps a cell's index to its
    (step, normalised score) points."""
    groups: dict[tuple, list[Cell]] = {}
    for cell in cells:
        groups.setdefault(cell.group, []).append(cell)
    rows = []
    for group, members in groups.items():
        scored = [s for cell in members if (s := run_scores(curves.get(cell.index, ())))]
        row: dict[str, Any] = {"values": dict(group), "cells": [c.index for c in members],
                               "finished": len(scored), "total": len(members)}
        for key in ("end", "late"):
            row[key] = _spread([s[key] for s in scored]) if scored else None
        rows.append(row)
    return rows


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The score table as text: one line per row, ``mean +- std (n)`` per score."""
    def cell(spread: Mapping[str, Any] | None) -> str:
        return "-" if spread is None else (f"{spread['mean']:7.1f} +- {spread['std']:5.1f} "
                                           f"({spread['n']})")

    labels = [" ".join(f"{k}={v}" for k, v in row["values"].items()) or "(all)" for row in rows]
    width = max([len(label) for label in labels] + [5])
    lines = [f"{'cell':{width}s}  {'end score':>20s}  {'late score':>20s}  runs"]
    for label, row in zip(labels, rows, strict=True):
        lines.append(f"{label:{width}s}  {cell(row['end']):>20s}  {cell(row['late']):>20s}  "
                     f"{row['finished']}/{row['total']}")
    return "\n".join(lines)


SCORE = "eval/normalized_score"
"""The metric a sweep's table is made of."""


def read_curve(metrics: Path, key: str = SCORE) -> list[tuple[int, float]]:
    """The (step, value) points of ``key`` in a run's metrics.jsonl (none if it has none)."""
    if not metrics.exists():
        return []
    points = []
    for line in metrics.read_text().splitlines():
        record = json.loads(line) if line.strip() else {}
        if record.get(key) is not None:
            points.append((int(record["step"]), float(record[key])))
    return points


def run_sweep(cells: Sequence[Cell], out: str | Path, progress: bool = False,
              log: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """Train every imitation cell into ``out/cell-NNN`` one after the other and return the
    score table. Run again on the same ``out`` it skips the finished cells and resumes an
    interrupted one; ``out`` holding another sweep is a RunError."""
    from reprdice.training.loop import RunError, train
    from reprdice.training.options import ImitateOptions

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunError(f"{out} is a file, not a sweep directory; choose another --out")
    manifest = {"kind": "imitate", "cells": [{"index": c.index, "values": c.values,
                                              "config": c.config} for c in cells]}
    path = out / "sweep.json"
    if path.exists() and ([c["config"] for c in json.loads(path.read_text())["cells"]]
                          != json.loads(json.dumps([c.config for c in cells]))):
        raise RunError(f"{out} holds another sweep; choose another --out or delete it")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: p.write_text(json.dumps(manifest, indent=2)))
    curves = {}
    for cell in cells:
        directory = out / f"cell-{cell.index:03d}"
        if (directory / "summary.json").exists():
            log(f"cell {cell.index} ({cell.label}): finished before")
        else:
            log(f"cell {cell.index} ({cell.label}): training")
            train(from_dict(ImitateOptions, cell.config), directory, progress=progress)
        curves[cell.index] = read_curve(directory / "metrics.jsonl")
    return score_table(cells, curves)
