"""The live inspector: a viser server (its own port, its own threads) that plays back a
recorded rollout beside a 3-D projection of features, with the current step's point
highlighted as playback moves.

It runs in the server process but does no training: loading a rollout is reading two
.npz files, and a frame is forward kinematics plus a batch of pose updates.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.viewer.scene import HIGHLIGHT, SOURCE_COLOURS, RobotScene, model_of

SPEEDS = ("0.25", "0.5", "1", "2", "4")
# Pose updates per second while playing; each is one batch of messages to every client,
# and a slow (software-rendering) browser falls behind at higher rates.
DISPLAY_HZ = 20.0
# The text under the slider changes at a few hertz only: GUI updates cost more than poses.
INFO_EVERY_S = 0.25
# The feature cloud floats beside the robot (on its left as the camera sees it, away from
# the GUI panel), following it along x.
CLOUD_OFFSET = np.array([-2.2, 0.0, 1.2])
CLOUD_SCALE = 0.8


@dataclass
class Loaded:
    label: str
    task: str
    qpos: np.ndarray
    rewards: np.ndarray
    dt: float
    episode: int
    points: np.ndarray | None = None
    point_frames: np.ndarray | None = None
    """Per projected point: the frame index of this episode it belongs to, or -1."""
    export_url: str | None = None


class Inspector:
    def __init__(self, host: str, port: int) -> None:
        import viser

        self.server = viser.ViserServer(host=host, port=port, label="reprdice inspector",
                                        verbose=False)
        self.port = self.server.get_port()
        # A side view of the robot with the feature cloud beside it.
        self.server.initial_camera.position = (-1.0, -4.8, 1.8)
        self.server.initial_camera.look_at = (-1.0, 0.0, 0.9)
        self._lock = threading.RLock()
        self._loaded: Loaded | None = None
        self._robot: RobotScene | None = None
        self._robot_task: str | None = None
        self._cloud_handles: list[Any] = []
        self._highlight = None
        self._cloud_frame = None
        self._info_time = 0.0
        self._build_gui()
        self._stop = threading.Event()
        self._player = threading.Thread(target=self._play_loop, name="inspector-playback",
                                        daemon=True)
        self._player.start()

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        self.info = gui.add_markdown("No rollout loaded. Open a run that has a rendered rollout.")
        with gui.add_folder("Playback"):
            self.frame_slider = gui.add_slider("frame", min=0, max=1, step=1, initial_value=0)
            self.playing = gui.add_checkbox("playing", initial_value=True)
            self.speed = gui.add_dropdown("speed", SPEEDS, initial_value="1")
            self.loop = gui.add_checkbox("loop", initial_value=True)
            self.step_info = gui.add_markdown("")
        with gui.add_folder("Features"):
            self.cloud_visible = gui.add_checkbox("show projection", initial_value=True)
            self.legend = gui.add_markdown(
                "<span style='color:rgb(40,170,90)'>●</span> expert &nbsp; "
                "<span style='color:rgb(240,150,40)'>●</span> auxiliary &nbsp; "
                "<span style='color:rgb(50,110,230)'>●</span> policy &nbsp; "
                "<span style='color:rgb(230,30,40)'>●</span> current step")

        @self.frame_slider.on_update
        def _(_event) -> None:
            self._show_frame(int(self.frame_slider.value))

        @self.cloud_visible.on_update
        def _(_event) -> None:
            with self._lock:
                for handle in self._cloud_handles:
                    handle.visible = self.cloud_visible.value

    # ------------------------------------------------------------------ loading
    def load(self, rollout_path: Path, projection_path: Path | None, label: str,
             export_url: str | None = None) -> None:
        from reprdice.evaluation.recording import Rollout

        rollout = Rollout.load(rollout_path)
        episode = int(rollout_path.stem.rsplit("_", 1)[-1]) if "_" in rollout_path.stem else 0
        loaded = Loaded(label=label, task=rollout.task, qpos=rollout.qpos,
                        rewards=rollout.rewards, dt=rollout.dt, episode=episode,
                        export_url=export_url)
        if projection_path is not None and projection_path.exists():
            with np.load(projection_path) as projection:
                loaded.points = projection["points"]
                frames = projection["frame"]
                sources = projection["source"]
                names = [str(n) for n in projection["source_names"]]
                feature_source = str(projection["feature_source"])
            own = (frames >= 0) & (frames // 100_000 == episode)
            loaded.point_frames = np.where(own, frames % 100_000, -1)
        with self._lock, self.server.atomic():
            if self._robot_task != rollout.task:
                self.server.scene.reset()
                self._robot = RobotScene(self.server.scene, model_of(rollout.task))
                self._robot_task = rollout.task
                self._cloud_handles, self._highlight = [], None
            if self._cloud_frame is not None:
                self._cloud_frame.remove()  # takes its children (clouds, highlight) along
                self._cloud_frame = None
            self._cloud_handles, self._highlight = [], None
            if loaded.points is not None:
                self._cloud_frame = self.server.scene.add_frame("/features", show_axes=False)
                self._cloud_handles.append(self._cloud_frame)
                for code, name in enumerate(names):
                    mask = sources == code
                    if name == "policy":
                        mask &= loaded.point_frames >= 0
                    if not mask.any():
                        continue
                    self._cloud_handles.append(self.server.scene.add_point_cloud(
                        f"/features/{name}", loaded.points[mask] * CLOUD_SCALE,
                        colors=SOURCE_COLOURS.get(name, (120, 120, 120)), point_size=0.025,
                        point_shape="circle"))
                self._highlight = self.server.scene.add_icosphere(
                    "/features/current", radius=0.05, color=HIGHLIGHT)
                self._cloud_handles.append(self._highlight)
                self.legend.content = self.legend.content.split("<br>")[0] + (
                    f"<br>source: {feature_source}, PCA of {len(loaded.points)} points")
            self._loaded = loaded
            self.frame_slider.max = len(loaded.qpos) - 1
            self.frame_slider.value = 0
            self.info.content = (f"**{label}** · {rollout.task} · {len(rollout.actions)} steps · "
                                 f"return {rollout.episode_return:.1f}")
        self._show_frame(0)

    def _show_frame(self, frame: int) -> None:
        with self._lock:
            loaded, robot = self._loaded, self._robot
            if loaded is None or robot is None:
                return
            frame = min(max(frame, 0), len(loaded.qpos) - 1)
            with self.server.atomic():
                root = robot.pose(loaded.qpos[frame])
                if self._cloud_frame is not None:
                    self._cloud_frame.position = np.array([root[0], 0.0, 0.0]) + CLOUD_OFFSET
                if self._highlight is not None and loaded.point_frames is not None:
                    # The state before action `frame`; the last state has no action.
                    index = np.flatnonzero(loaded.point_frames == min(frame, len(loaded.rewards) - 1))
                    if index.size:
                        self._highlight.position = loaded.points[index[0]] * CLOUD_SCALE
            now = time.monotonic()
            if self.playing.value and now - self._info_time < INFO_EVERY_S:
                return
            self._info_time = now
            reward = loaded.rewards[frame - 1] if frame > 0 else 0.0
            self.step_info.content = (f"t = {frame * loaded.dt:.2f} s · reward {reward:.2f} · "
                                      f"return so far {loaded.rewards[:frame].sum():.1f}")

    # ------------------------------------------------------------------ playback
    def _play_loop(self) -> None:
        carry = 0.0
        while not self._stop.wait(1.0 / DISPLAY_HZ):
            loaded = self._loaded
            if loaded is None or not self.playing.value:
                continue
            carry += float(self.speed.value) / (DISPLAY_HZ * loaded.dt)
            advance, carry = int(carry), carry - int(carry)
            if not advance:
                continue
            frame = int(self.frame_slider.value) + advance
            last = len(loaded.qpos) - 1
            if frame > last:
                frame = 0 if self.loop.value else last
                if not self.loop.value:
                    self.playing.value = False
            # Setting the slider's value runs its update callback, which poses the frame.
            self.frame_slider.value = frame

    def state(self) -> dict[str, Any]:
        loaded = self._loaded
        return {"port": self.port, "loaded": loaded.label if loaded else None,
                "frames": len(loaded.qpos) if loaded else None,
                "points": int(len(loaded.points)) if loaded and loaded.points is not None else None,
                "export_url": loaded.export_url if loaded else None}

    def stop(self) -> None:
        self._stop.set()
        self._player.join(timeout=5)
        self.server.stop()
