"""Build the shipped expert and medium weights and the manifest from SAC training output.

For each task: the expert is the snapshot with the best evaluated return during training
(or, with ``--candidates N``, the best under the protocol of the N best-evaluated ones,
and the medium policy chosen under the protocol too);
the medium policy is the earlier snapshot whose return is closest to one third of the
expert's (D4RL's "medium"). Both are converted from stable-baselines3's actor layout into
:class:`reprdice.nets.TanhGaussianActor` (no SB3 needed to use them) and re-scored with the
evaluation protocol (20 episodes, mean action); the uniform random policy is scored the
same way. The result is ``weights/{task}_{expert,medium}.pt`` and ``manifest.json``.

    python -m reprdice.experts.build --state-dir ~/.cache/reprdice/sac [--tasks hopper ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch

from reprdice import envs
from reprdice.data.io import atomic_write
from reprdice.data.normalizer import Normalizer
from reprdice.evaluation.protocol import evaluate
from reprdice.evaluation.reference_returns import MANIFEST_PATH
from reprdice.experts import WEIGHTS_DIR, weights_path
from reprdice.experts.sac_training import default_state_dir
from reprdice.nets import TanhGaussianActor
from reprdice.policies import ActorPolicy, RandomPolicy

# stable-baselines3's SAC actor: latent_pi (Linear-ReLU-Linear-ReLU), mu, log_std heads;
# its log-std is clamped to [-20, 2].
_SB3_KEYS = {"latent_pi.0": "trunk.0", "latent_pi.2": "trunk.2", "mu": "mean", "log_std": "log_std"}
SB3_LOG_STD_MIN = -20.0


def actor_from_sb3(state: dict[str, torch.Tensor]) -> TanhGaussianActor:
    """A reprdice actor computing exactly what the SB3 actor with ``state`` computes."""
    renamed = {}
    for key, value in state.items():
        prefix, _, leaf = key.rpartition(".")
        if prefix not in _SB3_KEYS:
            raise ValueError(f"unexpected SB3 actor parameter {key!r}")
        renamed[f"{_SB3_KEYS[prefix]}.{leaf}"] = value
    obs_dim = renamed["trunk.0.weight"].shape[1]
    hidden = (renamed["trunk.0.weight"].shape[0], renamed["trunk.2.weight"].shape[0])
    act_dim = renamed["mean.weight"].shape[0]
    actor = TanhGaussianActor(obs_dim, act_dim, hidden, log_std_min=SB3_LOG_STD_MIN)
    actor.load_state_dict(renamed)
    return actor


def policy_from_snapshot(path: Path) -> ActorPolicy:
    actor = actor_from_sb3(torch.load(path, map_location="cpu", weights_only=True))
    return ActorPolicy(actor, Normalizer.identity(actor.obs_dim))


def _score(result) -> dict[str, Any]:
    return {"mean": result.return_mean, "std": result.return_std, "episodes": result.episodes}


def _snapshot(state_dir: Path, task: str, step: int) -> Path:
    return state_dir / task / "snapshots" / f"actor_{step:07d}.pt"


def build_task(task: str, state_dir: Path, candidates: int = 1) -> dict[str, Any]:
    """The task's manifest entry; writes its expert and medium weights.

    ``candidates`` > 1 re-scores that many snapshots with the best training evaluations
    under the protocol and keeps the best of them as the expert: training evaluations
    (10 episodes, noisy where episodes can fall) overrate the snapshot they pick. The medium
    policy is then the one, of as many earlier snapshots nearest a third of the expert's
    protocol return by training evaluation, nearest it under the protocol. The entry records
    how the expert was chosen.
    """
    history = json.loads((state_dir / task / "history.json").read_text())
    if not history:
        raise SystemExit(f"{task}: no evaluated snapshots in {state_dir / task}")
    ranked = sorted(history, key=lambda h: h["return_mean"], reverse=True)[:max(1, candidates)]
    scored: dict[int, Any] = {}

    def protocol(step: int) -> Any:  # each snapshot is scored once
        if step not in scored:
            scored[step] = evaluate(policy_from_snapshot(_snapshot(state_dir, task, step)), task)
        return scored[step]

    if len(ranked) > 1:
        for record in ranked:
            protocol(record["step"])
            print(f"{task:12s} candidate step {record['step']:>8d}  return "
                  f"{scored[record['step']].return_mean:8.1f}", flush=True)
        best = max(ranked, key=lambda h: scored[h["step"]].return_mean)
    else:
        best = ranked[0]
    earlier = [h for h in history if h["step"] < best["step"]] or history
    if scored:  # the same for the medium policy: a third of the expert's protocol return
        target = scored[best["step"]].return_mean / 3.0
        near = sorted(earlier, key=lambda h: abs(h["return_mean"] - target))[:len(ranked)]
        medium = min(near, key=lambda h: abs(protocol(h["step"]).return_mean - target))
    else:
        target = best["return_mean"] / 3.0
        medium = min(earlier, key=lambda h: abs(h["return_mean"] - target))
    entry: dict[str, Any] = {
        "sac_steps_trained": history[-1]["step"],
        "expert_selected_by": (f"best protocol return of the {len(ranked)} snapshots with the "
                               "best training evaluations" if len(ranked) > 1
                               else "best training evaluation")}
    for quality, record in (("expert", best), ("medium", medium)):
        policy = policy_from_snapshot(_snapshot(state_dir, task, record["step"]))
        result = scored.get(record["step"]) or evaluate(policy, task)
        policy.save(weights_path(task, quality),
                    extra={"task": task, "quality": quality, "sac_step": record["step"]})
        entry[quality] = {**_score(result), "sac_step": record["step"],
                          "training_eval_return": record["return_mean"]}
        print(f"{task:12s} {quality:7s} step {record['step']:>8d}  return "
              f"{result.return_mean:8.1f} +- {result.return_std:6.1f}", flush=True)
    random_result = evaluate(RandomPolicy(envs.get_spec(task).act_dim), task, deterministic=False)
    entry["random"] = _score(random_result)
    print(f"{task:12s} random                 return {random_result.return_mean:8.1f}")
    return entry


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Export SAC snapshots into shipped weights and manifest.")
    parser.add_argument("--state-dir", type=Path, default=default_state_dir())
    parser.add_argument("--tasks", nargs="+", default=None)
    parser.add_argument("--candidates", type=int, default=1,
                        help="re-score this many best-evaluated snapshots with the protocol "
                             "and ship the best (default 1: the best training evaluation)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    WEIGHTS_DIR.mkdir(parents=True, exist_ok=True)
    manifest = json.loads(MANIFEST_PATH.read_text()) if MANIFEST_PATH.exists() else {}
    tasks = args.tasks or [t for t in envs.names() if (args.state_dir / t / "history.json").exists()]
    for task in tasks:
        manifest[task] = {
            **build_task(task, args.state_dir, args.candidates),
            "source": "SAC, stable-baselines3 MlpPolicy (256x256), rl-zoo MuJoCo defaults, seed 0",
            "protocol": "20 episodes, reset seeds 1000000.., mean action (random: uniform)",
        }
    atomic_write(MANIFEST_PATH, lambda p: p.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n"))
    print(f"wrote {MANIFEST_PATH}")


if __name__ == "__main__":
    main()
