"""The frozen features of every expert row, computed once for ReprValueDICE's update.

phi and mu do not learn during imitation, so phi(s, a) of every expert row and mu of its
states, next states and the demonstrations' first states are tabled when the learner is
built; an update takes only their projections on omega and theta.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reprdice.data import Batch
from reprdice.nets import DynamicsRepresentation

# Rows of the feature tables computed per forward pass when they are built.
TABLE_CHUNK = 4096


@dataclass
class FeatureTables:
    """phi(s,a) of every expert row and mu of its states and next states.

    Tables of more rows than a batch gather the batch's rows and project them; smaller ones
    project whole (projecting a whole table reads all of it, forward and backward).
    """

    phi: torch.Tensor  # (N, k)
    mu_both: torch.Tensor  # (2N, k): mu(s) of every row, then mu(s')
    mu_start: torch.Tensor  # (E, k): mu of every demonstration's first state
    gather_above: int

    @classmethod
    @torch.no_grad()
    def build(cls, nets: DynamicsRepresentation, table: Batch,
              initial_observations: torch.Tensor, gather_above: int) -> "FeatureTables":
        """The tables of ``table``'s rows (normalised as ``nets`` take them)."""
        chunks = [(table.observations[i:i + TABLE_CHUNK], table.actions[i:i + TABLE_CHUNK],
                   table.next_observations[i:i + TABLE_CHUNK])
                  for i in range(0, len(table.actions), TABLE_CHUNK)]
        return cls(phi=torch.cat([nets.phi(s, a) for s, a, _ in chunks]),
                   mu_both=torch.cat([nets.mu(s) for s, _, _ in chunks]
                                     + [nets.mu(s_next) for _, _, s_next in chunks]),
                   mu_start=nets.mu(initial_observations), gather_above=gather_above)

    @property
    def mu(self) -> torch.Tensor:
        return self.mu_both[:len(self.phi)]

    @property
    def mu_next(self) -> torch.Tensor:
        return self.mu_both[len(self.phi):]

    def project(self, index: torch.Tensor, omega: torch.Tensor, theta: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """phi(s,a)^T omega, mu(s)^T theta, mu(s')^T theta of the batch's rows."""
        n = len(self.phi)
        if n <= self.gather_above:
            mu_theta = self.mu_both @ theta
            return (self.phi @ omega).index_select(0, index), mu_theta[:n][index], mu_theta[n:][index]
        return (self.phi.index_select(0, index) @ omega,
                self.mu.index_select(0, index) @ theta, self.mu_next.index_select(0, index) @ theta)
