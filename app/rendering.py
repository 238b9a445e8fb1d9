"""The evaluate/render job: score a policy, record episodes as replayable rollouts
(qpos and qvel per step) and MP4 videos rendered headless, and project features of
expert, auxiliary and policy states for the inspector.

Videos are rendered from the recorded qpos, not during simulation, so a rollout file is
everything playback needs: the video, the viser inspector and an HTML export all replay it
without stepping the simulator. Rendering runs on MuJoCo's offscreen OpenGL context (EGL,
Mesa's CPU driver on a machine without a GPU); shadows and reflections are off because
they cost five times the rest of a frame on a CPU renderer.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from reprdice.algos.representation import META_FILE
from reprdice.rollouts import Rollout, record_rollout
from reprdice.training.loop import INLINE_REPRESENTATION
from reprdice.training.sinks import MetricSink

SOURCES = ("expert", "auxiliary", "policy")
POINTS_PER_DATASET = 1500


def render_video(rollout: Rollout, path: Path, width: int, height: int, fps: int) -> dict[str, Any]:
    """Encode the rollout as H.264/yuv420p MP4 (plays in every browser); returns what was
    written. States are sub-sampled so the video runs at real time at ``fps``."""
    import imageio.v2 as imageio
    import mujoco

    from reprdice import envs

    env = envs.make(rollout.task, **replay_env_options(rollout))
    model = env.unwrapped.model
    data = mujoco.MjData(model)
    stride = max(1, round(1.0 / (rollout.dt * fps)))
    real_fps = 1.0 / (rollout.dt * stride)
    camera = tracking_camera(rollout.task)
    options = mujoco.MjvOption()
    path.parent.mkdir(parents=True, exist_ok=True)
    renderer = mujoco.Renderer(model, height, width)
    frames = 0
    try:
        with imageio.get_writer(path, fps=real_fps, codec="libx264", pixelformat="yuv420p",
                                macro_block_size=2, quality=7,
                                ffmpeg_params=["-movflags", "+faststart"]) as writer:
            for index in range(0, len(rollout.qpos), stride):
                data.qpos[:] = rollout.qpos[index]
                data.qvel[:] = rollout.qvel[index]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera, options)
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
                writer.append_data(renderer.render())
                frames += 1
    finally:
        renderer.close()
        env.close()
    return {"path": str(path), "frames": frames, "fps": real_fps, "width": width,
            "height": height}


def replay_env_options(rollout: Rollout) -> dict[str, Any]:
    """The environment options that rebuild the model a rollout was recorded on: a Go2
    rollout names its dynamics variant and, for a user's own MJCF, the file it came from;
    other tasks record none and replay on the task's model."""
    extras = rollout.extras
    options: dict[str, Any] = {}
    if "dynamics" in extras:
        options["dynamics"] = str(np.asarray(extras["dynamics"]))
    source = str(np.asarray(extras.get("model_source", "")))
    if source == "user":  # the user's own MJCF: the same file
        options["model_path"] = str(np.asarray(extras["model_path"]))
    elif source in ("package", "primitive"):
        options["model_source"] = source
    return options


# Camera distance per task (metres); the model's own extent includes the floor plane.
CAMERA_DISTANCE = {"hopper": 3.0, "walker2d": 3.5, "halfcheetah": 4.0, "ant": 5.0}


def tracking_camera(task: str) -> Any:
    """A side view that follows the torso."""
    import mujoco

    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = 1
    camera.distance = CAMERA_DISTANCE.get(task, 4.0)
    camera.elevation = -15.0
    camera.azimuth = 90.0
    return camera


def _data_sources(policy_source: str) -> tuple[str | None, list[str], str | None, str | None]:
    """(expert dataset, auxiliary datasets, representation, task) of a run directory."""
    config_path = Path(policy_source) / "config.json"
    if not config_path.is_file():
        return None, [], None, None
    run = json.loads(config_path.read_text()).get("run", {})
    representation = run.get("representation")
    inline = Path(policy_source) / INLINE_REPRESENTATION
    if representation is None and (inline / META_FILE).is_file():  # pre-trained inline, finished
        representation = str(inline)
    return run.get("expert_dataset"), list(run.get("aux_datasets") or []), \
        representation, run.get("task")


def _sample_dataset(path: str, count: int, seed: int) -> tuple[np.ndarray, np.ndarray] | None:
    from reprdice.data import load_dataset

    if not path or not Path(path).is_file():
        return None
    dataset = load_dataset(path)
    # Observation rows with an action after them: the last state of an episode has none.
    ends = np.cumsum(dataset.episode_lengths + 1) - 1
    rows = np.setdiff1d(np.arange(len(dataset.observations)), ends)
    chosen = np.sort(np.random.default_rng(seed).choice(rows, min(count, len(rows)), replace=False))
    action_rows = chosen - np.searchsorted(ends, chosen)
    return dataset.observations[chosen], dataset.actions[action_rows]


def project_features(policy: Any, policy_source: str, task: str, rollouts: list[Rollout],
                     path: Path, seed: int = 0) -> dict[str, Any] | None:
    """PCA of features of expert, auxiliary and policy states into ``path``; None when
    the policy offers no feature source (a shipped random policy)."""
    from app.features import choose_source, pca_3d
    from reprdice.experts.collect import default_dataset_path

    expert_path, aux_paths, representation, _ = _data_sources(policy_source)
    source = choose_source(policy, representation)
    if source is None:
        return None
    if expert_path is None:
        shipped = default_dataset_path(task, "expert")
        expert_path = str(shipped) if shipped.exists() else None
    groups: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
    expert = _sample_dataset(expert_path, POINTS_PER_DATASET, seed) if expert_path else None
    if expert is not None:
        groups.append((0, *expert, np.full(len(expert[0]), -1)))
    for aux_path in aux_paths:
        aux = _sample_dataset(aux_path, POINTS_PER_DATASET // max(1, len(aux_paths)), seed)
        if aux is not None:
            groups.append((1, *aux, np.full(len(aux[0]), -1)))
    for episode, rollout in enumerate(rollouts):
        steps = len(rollout.actions)
        # Frame f of episode e is encoded as e * 100000 + f, so the viewer can highlight it.
        groups.append((2, rollout.observations[:steps], rollout.actions,
                       episode * 100_000 + np.arange(steps)))
    features = np.concatenate([source.features(obs, act) for _, obs, act, _ in groups])
    points, explained = pca_3d(features)
    labels = np.concatenate([np.full(len(obs), code, np.int8) for code, obs, _, _ in groups])
    frames = np.concatenate([f for *_, f in groups]).astype(np.int64)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, points=points, source=labels, frame=frames,
                        source_names=np.array(SOURCES), feature_source=source.name,
                        explained_variance=explained)
    return {"path": str(path), "points": int(len(points)), "feature_source": source.name,
            "explained_variance": explained.tolist()}


def evaluate_and_render(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    from app.job_kinds import env_options
    from reprdice.cli import load_any_policy
    from reprdice.evaluate import EVAL_SEED_OFFSET, evaluate

    task, source = config["task"], config["policy"]
    options = env_options(config)
    policy = load_any_policy(task, source)
    deterministic = source != "random"
    scored = evaluate(policy, task, config["episodes"], seed=config["seed"],
                      deterministic=deterministic, env_options=options)
    record = {"eval/return_mean": scored.return_mean, "eval/return_std": scored.return_std}
    if scored.normalized_score is not None:
        record["eval/normalized_score"] = scored.normalized_score
    for index, episode_return in enumerate(scored.returns):
        sink.log(index + 1, {"eval/episode_return": episode_return,
                             "eval/episode_length": float(scored.lengths[index])})
    sink.log(len(scored.returns), record)
    rollouts, videos = [], []
    for episode in range(config["render_episodes"]):
        rollout = record_rollout(policy, task, seed=EVAL_SEED_OFFSET + config["seed"] + episode,
                                 max_steps=config["max_steps"], deterministic=deterministic,
                                 env_options=options)
        rollout.save(job_dir / "rollouts" / f"episode_{episode}.npz")
        videos.append(render_video(rollout, job_dir / "videos" / f"episode_{episode}.mp4",
                                   config["width"], config["height"], config["fps"]))
        rollouts.append(rollout)
        print(f"episode {episode}: return {rollout.episode_return:.1f}, "
              f"{len(rollout.actions)} steps, {videos[-1]['frames']} frames", flush=True)
    projection = None
    if config["projection"] and rollouts:
        projection = project_features(policy, source, task, rollouts,
                                      job_dir / "rollouts" / "projection.npz", config["seed"])
    exports = []
    if rollouts:
        from app.viewer.export import export_html

        first = job_dir / "rollouts" / "episode_0.npz"
        exports.append(str(export_html(first, job_dir / "rollouts" / "projection.npz",
                                       first.with_suffix(".html"))))
    return {**scored.as_dict(), "videos": videos, "projection": projection, "exports": exports,
            "rollouts": [{"episode": i, "steps": len(r.actions), "return": r.episode_return}
                         for i, r in enumerate(rollouts)]}
