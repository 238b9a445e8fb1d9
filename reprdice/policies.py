"""Policies as the environment sees them: raw observations in, actions in [-1, 1] out.

A trained actor works on normalised states (and, for DICE methods, states with an
absorbing indicator); :class:`ActorPolicy` wraps it with its normaliser so evaluation,
data collection and the dashboard never need to know how it was trained. A policy file is a
plain ``torch.save`` of tensors and lists, loadable with ``weights_only=True``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from reprdice.data.io import atomic_write
from reprdice.data.normalizer import Normalizer
from reprdice.nets import TanhGaussianActor

POLICY_FORMAT = "reprdice-policy-v1"


class Policy(Protocol):
    act_dim: int

    def act(self, observations: np.ndarray, deterministic: bool = True,
            generator: torch.Generator | None = None) -> np.ndarray:
        """Actions for a batch of raw observations, shape (batch, act_dim)."""
        ...


class ActorPolicy:
    """A :class:`TanhGaussianActor` behind its observation normaliser."""

    def __init__(self, actor: TanhGaussianActor, normalizer: Normalizer,
                 absorbing: bool = False, device: torch.device | str = "cpu") -> None:
        self.actor = actor.to(device).eval()
        self.normalizer = normalizer
        self.absorbing = absorbing
        self.device = torch.device(device)
        self.act_dim = actor.act_dim
        # The actor of an absorbing-state run reads one indicator column more.
        self.obs_dim = actor.obs_dim - int(absorbing)

    def _inputs(self, observations: np.ndarray) -> torch.Tensor:
        obs = np.asarray(observations, dtype=np.float32)
        if obs.ndim == 1:
            obs = obs[None]
        if self.absorbing:
            obs = np.concatenate([obs, np.zeros((len(obs), 1), np.float32)], axis=1)
        return torch.as_tensor(self.normalizer(obs), device=self.device)

    @torch.no_grad()
    def act(self, observations: np.ndarray, deterministic: bool = True,
            generator: torch.Generator | None = None) -> np.ndarray:
        inputs = self._inputs(observations)
        if deterministic:
            actions = self.actor.deterministic(inputs)
        else:
            actions, _ = self.actor.sample(inputs, generator=generator)
        return actions.cpu().numpy().astype(np.float32)

    def state(self) -> dict[str, Any]:
        return {
            "format": POLICY_FORMAT,
            "actor_config": self.actor.config(),
            "actor_state": {k: v.detach().cpu() for k, v in self.actor.state_dict().items()},
            "normalizer": self.normalizer.state_dict(),
            "absorbing": self.absorbing,
        }

    def save(self, path: str | os.PathLike, extra: dict[str, Any] | None = None) -> Path:
        state = self.state()
        state["extra"] = dict(extra or {})
        return atomic_write(path, lambda tmp: torch.save(state, tmp))

    @classmethod
    def from_state(cls, state: dict[str, Any], device: torch.device | str = "cpu") -> "ActorPolicy":
        if state.get("format") != POLICY_FORMAT:
            raise ValueError(f"not a reprdice policy (format {state.get('format')!r})")
        config = dict(state["actor_config"])
        actor = TanhGaussianActor(config.pop("obs_dim"), config.pop("act_dim"),
                                  hidden=config.pop("hidden"), **config)
        actor.load_state_dict(state["actor_state"])
        return cls(actor, Normalizer.from_state_dict(state["normalizer"]),
                   absorbing=bool(state["absorbing"]), device=device)

    @classmethod
    def load(cls, path: str | os.PathLike, device: torch.device | str = "cpu") -> "ActorPolicy":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such policy file")
        return cls.from_state(torch.load(path, map_location="cpu", weights_only=True), device)


class RandomPolicy:
    """Uniform actions in [-1, 1]; the same generator gives the same actions."""

    def __init__(self, act_dim: int) -> None:
        self.act_dim = act_dim

    def act(self, observations: np.ndarray, deterministic: bool = True,
            generator: torch.Generator | None = None) -> np.ndarray:
        batch = 1 if np.ndim(observations) == 1 else len(observations)
        actions = torch.rand((batch, self.act_dim), generator=generator) * 2.0 - 1.0
        return actions.numpy().astype(np.float32)
