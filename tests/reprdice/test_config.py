"""The one declaration of options (reprdice.config): conversion, bounds, choices, errors
naming the field, and the docs read from the source."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import pytest

from reprdice.config import (Config, OptionError, convert, describe, from_dict, option,
                             parse_assignments, spec_of, to_dict)


@dataclass(frozen=True)
class Example(Config):
    rate: float = option(0.5, gt=0.0, le=1.0)
    """How fast."""
    count: int = option(3, ge=1)
    """How many."""
    widths: tuple[int, ...] = option((4, 4), min_items=1, item_ge=1)
    """Layer widths."""
    mode: str = option("a", choices=("a", "b"))
    """Which one."""
    flavour: Literal["sweet", "sour"] | None = None
    """Optional flavour."""
    on: bool = True
    """Switch."""


def test_values_from_text_and_json_are_converted_to_the_declared_type():
    assert from_dict(Example, {"rate": "0.25", "count": "2", "widths": "8,16", "on": "false",
                               "flavour": "none"}) == Example(rate=0.25, count=2,
                                                              widths=(8, 16), on=False)
    assert from_dict(Example, {"widths": [8, 16], "count": 2.0}) == Example(widths=(8, 16),
                                                                           count=2)
    for field, value in (("count", "two"), ("count", 2.5), ("count", True), ("on", "maybe"),
                         ("widths", "8,x"), ("rate", [1])):
        with pytest.raises(OptionError) as error:
            from_dict(Example, {field: value})
        assert error.value.field == field and "cannot use" in error.value.message


@pytest.mark.parametrize("field, value, message", [
    ("rate", 0.0, "must be greater than 0, got 0"),
    ("rate", 1.5, "must be at most 1, got 1.5"),
    ("rate", float("nan"), "must be a number, got nan"),
    ("count", 0, "must be at least 1, got 0"),
    ("widths", (), "needs at least 1 item(s), got ()"),
    ("widths", (4, 0), "every item must be at least 1, got (4, 0)"),
    ("mode", "c", "'c' is not one of a, b"),
    ("flavour", "salty", "'salty' is not one of sweet, sour"),
])
def test_a_value_outside_the_declaration_is_refused_naming_the_field(field, value, message):
    with pytest.raises(OptionError) as error:
        Example(**{field: value})  # built directly: the same check as from text
    assert (error.value.field, error.value.message) == (field, message)
    assert str(error.value) == f"{field}: {message}"


def test_unknown_fields_are_named_with_a_guess():
    with pytest.raises(OptionError, match=r"cuont \(did you mean count\?\); known: rate"):
        from_dict(Example, {"cuont": 1})


def test_the_description_carries_type_default_bounds_choices_and_help():
    specs = {s.name: s for s in describe(Example)}
    assert specs["rate"].to_dict() == {"name": "rate", "type": "float", "default": 0.5,
                                       "required": False, "doc": "How fast.", "choices": None,
                                       "bounds": {"gt": 0.0, "le": 1.0}, "path": None}
    assert specs["widths"].type == "tuple[int, ...]" and specs["widths"].default == [4, 4]
    assert specs["flavour"].type == "str | None" and specs["flavour"].choices == ("sweet", "sour")
    assert spec_of(Example, "mode").choices == ("a", "b")
    assert to_dict(Example(widths=(1,))) == {"rate": 0.5, "count": 3, "widths": [1], "mode": "a",
                                             "flavour": None, "on": True}
    assert convert(specs["flavour"], "null") is None


def test_assignments_are_field_value_pairs():
    assert parse_assignments(["a=1", " b = x,y "]) == {"a": "1", "b": "x,y"}
    for bad in (["a"], ["=1"]):
        with pytest.raises(ValueError, match="FIELD=VALUE"):
            parse_assignments(bad)


def test_every_job_option_and_algorithm_field_declares_its_help():
    from reprdice.algos import ALGORITHMS
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.training.options import JOB_OPTIONS

    classes = [*JOB_OPTIONS.values(), RepresentationConfig,
               *(entry.config_cls for entry in ALGORITHMS.values())]
    for cls in classes:
        for spec in describe(cls):
            assert spec.doc, (cls.__name__, spec.name)
