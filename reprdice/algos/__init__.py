"""Algorithm registry: name -> (config dataclass, constructor from ImitationData)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from reprdice.algos.base import ImitationData, Learner
from reprdice.algos.bc import BC, BCConfig
from reprdice.algos.demodice import DemoDICE, DemoDICEConfig
from reprdice.algos.dwbc import DWBC, DWBCConfig
from reprdice.algos.repr_valuedice import ReprValueDICE, ReprValueDICEConfig
from reprdice.algos.representation import RepresentationConfig
from reprdice.algos.valuedice import ValueDICE, ValueDICEConfig
from reprdice.config import OptionSpec, describe, from_dict


@dataclass(frozen=True)
class AlgorithmEntry:
    name: str
    config_cls: type
    build: Callable[..., Learner]
    """``build(data, config, seed, device[, representation=...]) -> Learner``."""
    summary: str
    uses_representation: bool = False
    """Whether the learner works on a pre-trained dynamics representation: ``build`` then
    takes ``representation=`` (a :class:`~reprdice.algos.representation_artifact.Representation`),
    which the training loop loads, or pre-trains when a run names none."""


ALGORITHMS: dict[str, AlgorithmEntry] = {
    "bc": AlgorithmEntry("bc", BCConfig, BC.from_data,
                         "behaviour cloning, tanh-Gaussian max likelihood"),
    "valuedice": AlgorithmEntry("valuedice", ValueDICEConfig, ValueDICE.from_data,
                                "ValueDICE (Kostrikov et al. 2020), offline"),
    "reprdice": AlgorithmEntry("reprdice", ReprValueDICEConfig, ReprValueDICE.from_data,
                               "ReprValueDICE: ValueDICE on pre-trained dynamics representations",
                               uses_representation=True),
    "demodice": AlgorithmEntry("demodice", DemoDICEConfig, DemoDICE.from_data,
                               "DemoDICE (Kim et al. 2022), expert plus auxiliary data"),
    "dwbc": AlgorithmEntry("dwbc", DWBCConfig, DWBC.from_data,
                           "discriminator-weighted BC (Xu et al. 2022), needs auxiliary data"),
}


def get_algorithm(name: str) -> AlgorithmEntry:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose from {', '.join(ALGORITHMS)}") from None


def make_config(name: str, overrides: dict[str, Any] | None = None) -> Any:
    return from_dict(get_algorithm(name).config_cls, overrides or {})


REPRESENTATION = "representation"
"""The name :func:`config_fields` gives the pre-training config (``reprdice pretrain --set``)."""


def config_fields(name: str) -> tuple[OptionSpec, ...]:
    """The fields ``--set FIELD=VALUE`` takes, with type, default, doc and choices: of the
    algorithm ``name``'s config, or of pre-training's for ``"representation"``."""
    if name == REPRESENTATION:
        return describe(RepresentationConfig)
    try:
        return describe(get_algorithm(name).config_cls)
    except ValueError:
        raise ValueError(f"unknown algorithm {name!r}; choose from "
                         f"{', '.join([*ALGORITHMS, REPRESENTATION])}") from None


def catalogue(name: str | None = None) -> list[dict[str, Any]]:
    """The algorithms and pre-training with their config fields, JSON-able (``reprdice algos
    --json``, the app's ``/api/algorithms``): every entry, or the one named."""
    entries = [{"name": k, "summary": v.summary, "command": f"reprdice train --algo {k}",
                "uses_representation": v.uses_representation} for k, v in ALGORITHMS.items()]
    entries.append({"name": REPRESENTATION, "command": "reprdice pretrain",
                    "summary": "dynamics-representation pre-training (phi, mu)",
                    "uses_representation": False})
    chosen = [e for e in entries if name is None or e["name"] == name]
    if not chosen:
        config_fields(name or "")  # raises ValueError naming the choices
    return [{**e, "fields": [f.to_dict() for f in config_fields(e["name"])]} for e in chosen]


__all__ = ["ALGORITHMS", "REPRESENTATION", "AlgorithmEntry", "OptionSpec", "ImitationData",
           "Learner", "catalogue", "config_fields", "get_algorithm", "make_config"]
