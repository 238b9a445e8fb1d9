"""Tiny data and configs shared by the algorithm tests (imported by them, not a test module).

Episodes come from the noisy linear system of :mod:`reprdice.data.synthetic`, shaped like
the hopper task (11 observation and 3 action features) so the same files also feed the CLI.
"""

from __future__ import annotations

import torch

from reprdice.algos.base import ImitationData
from reprdice.data.synthetic import linear_system_episodes


def tiny_data(auxiliary: bool = True) -> ImitationData:
    expert = linear_system_episodes(2, 40, seed=0)
    aux = linear_system_episodes(3, 40, seed=1, expert=False, terminate_first=False) if auxiliary else None
    return ImitationData("hopper", expert, aux, {"expert_transitions": expert.num_transitions})


# Small enough that an update takes milliseconds; the algorithms' structure is unchanged.
TINY_CONFIGS: dict[str, dict] = {
    "bc": {"hidden": (32, 32), "batch_size": 32},
    "valuedice": {"hidden": (32, 32), "actor_hidden": (32, 32), "batch_size": 32},
    "reprdice": {"actor_hidden": (32, 32), "f_hidden": (32, 32), "batch_size": 32},
    "demodice": {"hidden": (32, 32), "batch_size": 32},
    "dwbc": {"hidden": (32, 32), "batch_size": 32},
}

# The representation ReprValueDICE's tiny learners pre-train first.
TINY_REPRESENTATION = {"feature_dim": 16, "hidden": (32, 32), "steps": 30, "batch_size": 32}

# The quantity each algorithm minimises directly; it falls over a short run.
LOSS_KEYS = {"bc": "bc/nll", "valuedice": "valuedice/dual_loss",
             "reprdice": "reprvaluedice/dual_loss", "demodice": "demodice/discriminator_total",
             "dwbc": "dwbc/policy_loss"}


def build(name: str, data: ImitationData, seed: int = 0,
          representation: dict | None = None, **overrides):
    """A tiny learner of ``name``; ReprValueDICE's representation is pre-trained first, with
    :data:`TINY_REPRESENTATION` and the ``representation`` overrides."""
    from reprdice.algos import make_config
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.config import from_dict
    from reprdice.training.loop import build_learner
    config = make_config(name, {**TINY_CONFIGS[name], **overrides})
    pretraining = from_dict(RepresentationConfig, {**TINY_REPRESENTATION, **(representation or {})})
    return build_learner(name, data, config, seed, torch.device("cpu"),
                         representation_config=pretraining)


def run(learner, updates: int) -> list[dict[str, float]]:
    return [{k: float(v) for k, v in learner.update(learner.next_batch()).items()}
            for _ in range(updates)]
