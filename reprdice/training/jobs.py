"""What each job kind does, given its options: one function per kind that the command line
(``reprdice collect``, ``pretrain``, ``train``, ``eval``) and the dashboard's worker both
call, so a job launched from either is the same job. Imitation is
:func:`reprdice.training.loop.train`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from reprdice.algos.base import load_imitation_data
from reprdice.algos.representation_artifact import META_FILE, Representation
from reprdice.data import EpisodeDataset, save_dataset
from reprdice.data.io import atomic_write
from reprdice.evaluation.protocol import EvalResult, evaluate
from reprdice.policies import Policy
from reprdice.training.loop import RunError, resolve_device
from reprdice.training.options import CollectOptions, EvaluateOptions, PretrainOptions
from reprdice.training.pretraining import pretrain, pretraining_output
from reprdice.training.sinks import MetricSink


def default_collect_path(options: CollectOptions) -> Path:
    """Where ``collect_dataset`` writes without ``out``: the dataset's place under the runs
    directory's datasets/, named after what it holds."""
    from reprdice.experts.collect import default_dataset_path

    return default_dataset_path(
        options.task, options.quality, options.episode_count, options.seed, options.dynamics,
        options.actions, options.counterfactuals, options.counterfactual_noise,
        options.simulator_states)


def collect_dataset(options: CollectOptions, out: str | Path | None = None,
                    progress: bool = False) -> tuple[EpisodeDataset, Path]:
    """Record the dataset ``options`` describe into ``out`` (default: its place under the
    runs directory's datasets/); returns it and where it was written."""
    from reprdice.experts.collect import collect

    episodes = options.episode_count
    path = Path(out) if out is not None else default_collect_path(options)
    dataset = collect(options.task, options.quality, episodes, options.seed, progress=progress,
                      env_options=options.env_options, actions=options.actions,
                      counterfactuals=options.counterfactuals,
                      counterfactual_noise=options.counterfactual_noise,
                      simulator_states=options.simulator_states)
    return dataset, save_dataset(dataset, path)


def pretrain_representation(options: PretrainOptions, out: str | Path,
                            sink: MetricSink | None = None,
                            progress: bool = False) -> Representation:
    """Pre-train the representation ``options`` describe into the artifact directory
    ``out`` (resuming an interrupted pre-training there), with its metrics in
    ``out/metrics.jsonl`` and ``sink``; also writes ``out/summary.json``."""
    out = Path(out)
    if (out / META_FILE).exists():
        raise RunError(f"{out} already holds a representation; choose another --out or delete it")
    if out.exists() and not out.is_dir():
        raise RunError(f"{out} is a file, not a directory; choose another --out")
    config = options.pretraining_config()
    device = resolve_device(options.device)
    data = load_imitation_data(options.task, options.expert_episodes, options.expert_dataset,
                               options.datasets, progress=progress,
                               env_options=options.env_options)
    out.mkdir(parents=True, exist_ok=True)
    with pretraining_output(out, config.steps, "pre-training", progress, sink) as (output,
                                                                                  on_step):
        representation = pretrain(data, config, seed=options.seed, device=device, sink=output,
                                  out=out, log_every=options.log_every,
                                  eval_every=options.eval_every,
                                  checkpoint_every=options.checkpoint_every, on_step=on_step)
    summary = {"task": options.task, "steps": config.steps, "seed": options.seed,
               "feature_dim": representation.feature_dim, **data.provenance,
               **{key: value for key, value in representation.diagnostics.items()
                  if isinstance(value, (int, float))}}
    atomic_write(out / "summary.json", lambda p: p.write_text(json.dumps(summary, indent=2)))
    return representation


def load_any_policy(task: str, source: str) -> Policy:
    """A shipped policy name, a run directory (its policy.pt) or a policy file; a ValueError
    when a trained policy's sizes do not fit ``task``."""
    from reprdice import envs
    from reprdice.experts import POLICY_NAMES, load_policy
    from reprdice.policies import ActorPolicy

    if source in POLICY_NAMES:
        return load_policy(task, source)
    path = Path(source)
    if path.is_dir():
        path = path / "policy.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{source}: not a shipped policy name ({', '.join(POLICY_NAMES)}), "
                                f"run directory with policy.pt, or policy file")
    policy = ActorPolicy.load(path)
    spec = envs.get_spec(task)
    if (policy.obs_dim, policy.act_dim) != (spec.obs_dim, spec.act_dim):
        raise ValueError(f"{source}: the policy reads {policy.obs_dim} observation features "
                         f"and writes {policy.act_dim} actions, but task {task} has "
                         f"{spec.obs_dim} and {spec.act_dim}")
    return policy


def evaluate_policy(options: EvaluateOptions) -> tuple[Policy, EvalResult]:
    """The policy ``options`` name and its score by the paper's protocol (the mean action,
    except for the uniform random policy, which has none)."""
    policy = load_any_policy(options.task, options.policy)
    result = evaluate(policy, options.task, options.episodes, seed=options.seed,
                      deterministic=options.policy != "random", env_options=options.env_options)
    return policy, result


def summary_of(result: EvalResult, options: EvaluateOptions) -> dict[str, Any]:
    """An evaluation as JSON: the policy, the environment's options and the result."""
    return {"policy": options.policy, **options.env_options, **result.as_dict()}
