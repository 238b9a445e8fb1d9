"""A pre-trained dynamics representation as an artifact: :class:`Representation`.

An artifact directory holds ``weights.pt`` (tensors only, ``torch.load(weights_only=True)``)
and ``representation.json`` (format, k, network sizes, the normaliser, the
:class:`~reprdice.algos.representation.RepresentationConfig`, data provenance, diagnostics,
and the sha256 of the weights). Each file is written atomically and the JSON last, so a
directory with a JSON is complete. :func:`reprdice.training.pretraining.pretrain` writes
one; ``reprdice train --algo reprdice --representation DIR`` and the dashboard read them.
"""

from __future__ import annotations

import copy
import hashlib
import json
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from reprdice.algos.representation import RepresentationConfig
from reprdice.config import from_dict
from reprdice.data import Normalizer
from reprdice.data.io import atomic_write
from reprdice.nets import DynamicsRepresentation

ARTIFACT_FORMAT = "reprdice-representation-v1"
WEIGHTS_FILE, META_FILE = "weights.pt", "representation.json"
# |held-out loss| beyond which a saved representation is reported as diverged on load: a
# healthy one's is of order 1e2, a diverged one's many orders of magnitude more.
DIVERGED_HELDOUT_LOSS = 1e6


@dataclass
class Representation:
    """A pre-trained phi, mu with the normaliser of their inputs and where they came from."""

    nets: DynamicsRepresentation
    normalizer: Normalizer
    config: RepresentationConfig
    provenance: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, float] = field(default_factory=dict)

    @property
    def feature_dim(self) -> int:
        return self.nets.feature_dim

    @torch.no_grad()
    def rebased(self, normalizer: Normalizer) -> DynamicsRepresentation:
        """phi and mu as functions of states normalised by ``normalizer`` instead of this
        representation's own normaliser: the same functions of the raw state, exactly.

        With x = (s - m_new) / s_new the representation's input is x * (s_new / s_own) +
        (m_new - m_own) / s_own, an affine map per state coordinate that the first layer of
        each network absorbs (W' = W diag(c), b' = b + W d); actions pass unchanged.
        """
        own, obs_dim = self.normalizer, self.nets.obs_dim
        if normalizer.dim != obs_dim:
            raise ValueError(f"normaliser of {normalizer.dim} coordinates for a representation "
                             f"of {obs_dim}-coordinate states")
        device = next(self.nets.parameters()).device
        scale = torch.as_tensor(normalizer.std / own.std, device=device)
        shift = torch.as_tensor((normalizer.mean - own.mean) / own.std, device=device)
        nets = copy.deepcopy(self.nets)
        for net in (nets.phi_net, nets.mu_net):
            first = net.body[0]
            state_weight = first.weight[:, :obs_dim]
            first.bias += state_weight @ shift
            state_weight *= scale
        return nets

    def to_state(self) -> dict[str, Any]:
        """Everything in plain tensors, lists and dicts (``torch.load(weights_only=True)``)."""
        return {"format": ARTIFACT_FORMAT, "networks": self.nets.config(), "absorbing": True,
                "normalizer": self.normalizer.state_dict(), "config": asdict(self.config),
                "provenance": self.provenance, "diagnostics": self.diagnostics,
                "weights": {k: v.detach().cpu() for k, v in self.nets.state_dict().items()}}

    @classmethod
    def from_state(cls, state: dict[str, Any], device: torch.device | str = "cpu") -> "Representation":
        if state.get("format") != ARTIFACT_FORMAT:
            raise ValueError(f"unknown representation format {state.get('format')!r}")
        nets = DynamicsRepresentation(**state["networks"])
        nets.load_state_dict(state["weights"])
        for parameter in nets.parameters():
            parameter.requires_grad_(False)
        return cls(nets.to(device).eval(), Normalizer.from_state_dict(state["normalizer"]),
                   from_dict(RepresentationConfig, state["config"]),
                   state.get("provenance", {}), state.get("diagnostics", {}))

    def save(self, directory: str | Path) -> Path:
        """Write the artifact directory: weights first, then the JSON that names them."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = self.to_state()
        weights = state.pop("weights")
        atomic_write(directory / WEIGHTS_FILE, lambda p: torch.save(weights, p))
        state["weights_sha256"] = hashlib.sha256((directory / WEIGHTS_FILE).read_bytes()).hexdigest()
        atomic_write(directory / META_FILE, lambda p: p.write_text(json.dumps(state, indent=2)))
        return directory

    @classmethod
    def load(cls, directory: str | Path, device: torch.device | str = "cpu") -> "Representation":
        directory = Path(directory)
        meta_path, weights_path = directory / META_FILE, directory / WEIGHTS_FILE
        if not meta_path.is_file() or not weights_path.is_file():
            raise FileNotFoundError(f"{directory}: not a representation artifact "
                                    f"(needs {META_FILE} and {WEIGHTS_FILE})")
        state = json.loads(meta_path.read_text())
        if hashlib.sha256(weights_path.read_bytes()).hexdigest() != state.get("weights_sha256"):
            raise ValueError(f"{directory}: {WEIGHTS_FILE} does not match {META_FILE}")
        state["weights"] = torch.load(weights_path, map_location="cpu", weights_only=True)
        try:
            representation = cls.from_state(state, device)
        except ValueError as error:
            raise ValueError(f"{directory}: {error}") from None
        heldout = representation.diagnostics.get("repr/heldout_loss")
        if heldout is not None and not -DIVERGED_HELDOUT_LOSS < heldout < DIVERGED_HELDOUT_LOSS:
            warnings.warn(f"{directory}: held-out loss {heldout:.3g}, so its pre-training most "
                          f"likely diverged (negatives={representation.config.negatives!r}; "
                          "see RepresentationConfig.negatives)", UserWarning, stacklevel=2)
        return representation

    def check_fits(self, obs_dim: int, act_dim: int, source: str | Path = "") -> None:
        """Raise ValueError unless phi(s, a) and mu(s') take this task's states and actions."""
        # States carry the absorbing indicator as one more coordinate.
        expected, found = (obs_dim + 1, act_dim), (self.nets.obs_dim, self.nets.act_dim)
        if found != expected:
            raise ValueError(f"{source}: representation of (obs_dim+1, act_dim) = {found}, "
                             f"but the data has {expected}")
