"""The action ranking accuracies (reprdice.algos.representation) of a grid's representations,
on the task's held-out expert episodes, for artifacts saved before the pre-training logged
them: does phi(s,a)^T mu(s') rank the taken action above uniform random actions, and above
the taken action plus noise of 5 % of the action box's width?

    python benchmarks/results/2026-12-18/s25/action_ranking.py GRID [GRID ...]
"""
import sys
from pathlib import Path

import numpy as np
import torch

from reprdice.algos.base import load_imitation_data
from reprdice.algos.representation import (Representation, action_ranking_accuracy,
                                           ranking_actions)

torch.set_num_threads(1)
for grid in map(Path, sys.argv[1:]):
    for artifact in sorted(grid.glob("representations/*/*/seed*")):
        task, data_name, seed = artifact.parts[-3:]
        rep = Representation.load(artifact)
        episodes = int(rep.provenance["expert_episodes"])  # the held-out ones follow them
        held = load_imitation_data(task, episodes).held_out.transitions(absorbing=True)
        obs, act, nxt = (torch.as_tensor(x) for x in (rep.normalizer(held.observations), held.actions,
                                                      rep.normalizer(held.next_observations)))
        uniform, local = (torch.as_tensor(a) for a in ranking_actions(held.actions, np.random.default_rng(0)))
        print(f"| {task} | {data_name} | {seed} | {rep.feature_dim} | {len(act)} "
              f"| {rep.diagnostics.get('repr/ranking_accuracy', float('nan')):.3f} "
              f"| {action_ranking_accuracy(rep.nets, obs, act, nxt, uniform).item():.3f} "
              f"| {action_ranking_accuracy(rep.nets, obs, act, nxt, local).item():.3f} |", flush=True)
