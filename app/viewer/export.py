"""A rollout as one standalone HTML file that plays offline: viser records the scene and
every frame's poses, and its client (shipped inside the viser wheel) replays the
recording from data embedded in the page."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np

from app.viewer.scene import (CLOUD_OFFSET, CLOUD_SCALE, HIGHLIGHT, SOURCE_COLOURS,
                              RobotScene, model_of)

EXPORT_FPS = 30.0


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def export_html(rollout_path: Path, projection_path: Path | None, out: Path,
                episode: int = 0) -> Path:
    import viser

    from reprdice.evaluation.recording import Rollout

    rollout = Rollout.load(rollout_path)
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    server.initial_camera.position = (-1.0, -4.8, 1.8)
    server.initial_camera.look_at = (-1.0, 0.0, 0.9)
    try:
        robot = RobotScene(server.scene, model_of(rollout.task))
        cloud, highlight, point_frames, points = None, None, None, None
        if projection_path is not None and projection_path.exists():
            with np.load(projection_path) as projection:
                points, frames = projection["points"], projection["frame"]
                sources, names = projection["source"], [str(n) for n in projection["source_names"]]
            own = (frames >= 0) & (frames // 100_000 == episode)
            point_frames = np.where(own, frames % 100_000, -1)
            cloud = server.scene.add_frame("/features", show_axes=False)
            for code, name in enumerate(names):
                mask = (sources == code) & ((point_frames >= 0) if name == "policy" else True)
                if mask.any():
                    server.scene.add_point_cloud(f"/features/{name}", points[mask] * CLOUD_SCALE,
                                                 colors=SOURCE_COLOURS.get(name, (120, 120, 120)),
                                                 point_size=0.025, point_shape="circle")
            highlight = server.scene.add_icosphere("/features/current", radius=0.05,
                                                   color=HIGHLIGHT)
        serializer = server.get_scene_serializer()
        stride = max(1, round(1.0 / (rollout.dt * EXPORT_FPS)))
        for frame in range(0, len(rollout.qpos), stride):
            with server.atomic():
                root = robot.pose(rollout.qpos[frame])
                if cloud is not None:
                    cloud.position = np.array([root[0], 0.0, 0.0]) + CLOUD_OFFSET
                    index = np.flatnonzero(point_frames == min(frame, len(rollout.actions) - 1))
                    if index.size:
                        highlight.position = points[index[0]] * CLOUD_SCALE
            serializer.insert_sleep(stride * rollout.dt)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(serializer.as_html())
        return out
    finally:
        server.stop()
