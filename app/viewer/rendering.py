"""Rollout videos rendered headless: MP4 from a recorded rollout (qpos and qvel per step).

Videos are rendered from the recorded qpos, not during simulation, so a rollout file is
everything playback needs: the video, the viser inspector and an HTML export all replay it
without stepping the simulator. Rendering runs on MuJoCo's offscreen OpenGL context (EGL,
Mesa's CPU driver on a machine without a GPU); shadows and reflections are off because
they cost five times the rest of a frame on a CPU renderer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from reprdice.evaluation.recording import Rollout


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
