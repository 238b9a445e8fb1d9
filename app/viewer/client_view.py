"""One browser client's inspector: its own rollout, playback, follow camera and feature
projection, built from viser's per-client handles (``client.gui``, ``client.scene``,
``client.camera``) so nothing one tab does reaches another.

A view is built when its client connects and dropped when it leaves; a reconnecting
browser is a new client and gets a freshly built view of the same run.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from app.viewer.scene import (CLOUD_OFFSET, CLOUD_SCALE, HIGHLIGHT, SOURCE_COLOURS,
                              RobotScene)

SPEEDS = ("0.25", "0.5", "1", "2", "4")
# The text under the slider changes at a few hertz only: GUI updates cost more than poses.
INFO_EVERY_S = 0.25
# Where the followed camera looks, from the ground point under the root body: a little
# towards the feature cloud (on the robot's left as the camera sees it) and at torso
# height, so the robot and the cloud share the frame.
LOOK_AT_OFFSET = np.array([-1.0, 0.0, 0.9])
# The camera a client starts with, before following: a side view.
INITIAL_CAMERA_POSITION = (-1.0, -4.8, 1.8)
INITIAL_LOOK_AT = (-1.0, 0.0, 0.9)
LEGEND = ("<span style='color:rgb(40,170,90)'>●</span> expert &nbsp; "
          "<span style='color:rgb(240,150,40)'>●</span> auxiliary &nbsp; "
          "<span style='color:rgb(50,110,230)'>●</span> policy &nbsp; "
          "<span style='color:rgb(230,30,40)'>●</span> current step")


@dataclass(frozen=True)
class RolloutSource:
    """What one view shows: a job's recorded episodes (name -> rollout file, in order)
    and the feature projection saved beside them."""

    label: str
    episodes: dict[str, Path]
    projection: Path | None = None
    export_urls: dict[str, str | None] = field(default_factory=dict)
    first: str | None = None
    """The episode shown first; None: the first of ``episodes``."""


@dataclass
class Episode:
    name: str
    task: str
    qpos: np.ndarray
    rewards: np.ndarray
    dt: float
    episode_return: float
    points: np.ndarray | None = None
    sources: np.ndarray | None = None
    source_names: list[str] = field(default_factory=list)
    feature_source: str | None = None
    point_frames: np.ndarray | None = None
    """Per projected point: the frame of this episode it belongs to, or -1."""
    summary: str = ""
    """The representation's diagnostics in markdown (app.viewer.projections), or ""."""

    @property
    def last_frame(self) -> int:
        return len(self.qpos) - 1


def episode_index(name: str) -> int:
    stem = Path(name).stem
    return int(stem.rsplit("_", 1)[-1]) if "_" in stem else 0


def load_episode(name: str, path: Path, projection: Path | None) -> Episode:
    from reprdice.evaluation.recording import Rollout

    rollout = Rollout.load(path)
    episode = Episode(name=name, task=rollout.task, qpos=rollout.qpos, rewards=rollout.rewards,
                      dt=rollout.dt, episode_return=float(rollout.episode_return))
    if projection is not None and projection.exists():
        with np.load(projection) as saved:
            episode.points, episode.sources = saved["points"], saved["source"]
            frames = saved["frame"]
            episode.source_names = [str(n) for n in saved["source_names"]]
            episode.feature_source = str(saved["feature_source"])
            if "summary" in saved.files:  # absent from projections saved before it was
                episode.summary = str(saved["summary"])
        index = episode_index(name)
        # Frame f of episode e is saved as e * 100000 + f (see app.viewer.projections).
        own = (frames >= 0) & (frames // 100_000 == index)
        episode.point_frames = np.where(own, frames % 100_000, -1)
    return episode


def follow_look_at(root: np.ndarray) -> np.ndarray:
    """Where the followed camera looks when the root body is at ``root``."""
    return np.array([root[0], root[1], 0.0]) + LOOK_AT_OFFSET


class ClientView:
    """The inspector as one client sees it."""

    def __init__(self, client: Any, source: RolloutSource | None,
                 model_of: Callable[[str], mujoco.MjModel], message: str | None = None) -> None:
        self.client = client
        self.source = source
        self._model_of = model_of
        self.lock = threading.RLock()
        self.closed = False
        self.episode: Episode | None = None
        self.frame = 0
        self.root = np.zeros(3)
        self._carry = 0.0
        self._info_time = 0.0
        self._robot: RobotScene | None = None
        self._follow_frame: Any = None
        self._features: Any = None
        self._highlight: Any = None
        self._build_gui(message)
        if source is not None and source.episodes:
            self.show_episode(source.first or next(iter(source.episodes)))

    # ------------------------------------------------------------------ GUI
    def _build_gui(self, message: str | None) -> None:
        gui = self.client.gui
        self.info = gui.add_markdown(
            message or "No rollout here. Open a run that has a rendered rollout.")
        names = list(self.source.episodes) if self.source else []
        with gui.add_folder("Playback"):
            self.episode_choice = gui.add_dropdown(
                "episode", [Path(n).stem for n in names] or ["none"],
                visible=len(names) > 1)
            self.frame_slider = gui.add_slider("frame", min=0, max=1, step=1, initial_value=0)
            self.playing = gui.add_checkbox("playing", initial_value=True)
            self.speed = gui.add_dropdown("speed", SPEEDS, initial_value="1")
            self.loop = gui.add_checkbox("loop", initial_value=True)
            self.follow = gui.add_checkbox("follow camera", initial_value=True)
            self.step_info = gui.add_markdown("")
        with gui.add_folder("Features"):
            self.cloud_visible = gui.add_checkbox("show projection", initial_value=True)
            self.legend = gui.add_markdown(LEGEND)
        # The embed is small: the scene gets the room, the panel opens on a click.
        gui.main_panel.minimize()

        by_stem = {Path(n).stem: n for n in names}

        @self.episode_choice.on_update
        def _(_event: Any) -> None:
            name = by_stem.get(self.episode_choice.value)
            if name is not None and (self.episode is None or name != self.episode.name):
                self.show_episode(name)

        @self.frame_slider.on_update
        def _(_event: Any) -> None:
            if int(self.frame_slider.value) != self.frame:
                self.show_frame(int(self.frame_slider.value))

        @self.follow.on_update
        def _(_event: Any) -> None:
            if self.follow.value:
                self.show_frame(self.frame)

        @self.cloud_visible.on_update
        def _(_event: Any) -> None:
            with self.lock:
                if self._features is not None:
                    self._features.visible = self.cloud_visible.value

    # ------------------------------------------------------------------ loading
    def show_episode(self, name: str) -> None:
        assert self.source is not None
        episode = load_episode(name, self.source.episodes[name], self.source.projection)
        scene = self.client.scene
        with self.lock, self.client.atomic():
            if self.closed:
                return
            if self._robot is None or self.episode is None or self.episode.task != episode.task:
                if self._robot is not None:
                    self._robot.remove()
                self._robot = RobotScene(scene, self._model_of(episode.task))
            if self._follow_frame is None:
                self._follow_frame = scene.add_frame("/follow", show_axes=False)
            if self._features is not None:
                self._features.remove()  # takes its clouds and highlight along
            self._features, self._highlight = None, None
            if episode.points is not None:
                self._features = self._add_projection(scene, episode)
            self.legend.content = LEGEND + (f"<br><br>{episode.summary}" if episode.summary else "")
            self.episode, self.frame, self._carry = episode, 0, 0.0
            self.frame_slider.max = episode.last_frame
            self.frame_slider.value = 0
            if self.episode_choice.value != Path(name).stem:
                self.episode_choice.value = Path(name).stem
            self.info.content = (f"**{self.source.label} {Path(name).stem}** · {episode.task} · "
                                 f"{len(episode.rewards)} steps · "
                                 f"return {episode.episode_return:.1f}")
            self.show_frame(0, force_info=True)

    def _add_projection(self, scene: Any, episode: Episode) -> Any:
        # Under the followed frame, so the cloud travels with the robot and the camera.
        features = scene.add_frame("/follow/features", show_axes=False,
                                   position=CLOUD_OFFSET, visible=self.cloud_visible.value)
        shown = 0
        for code, name in enumerate(episode.source_names):
            mask = episode.sources == code
            if name == "policy":  # this episode's own steps, not the other episodes'
                mask &= episode.point_frames >= 0
            if not mask.any():
                continue
            shown += int(mask.sum())
            scene.add_point_cloud(f"/follow/features/{name}", episode.points[mask] * CLOUD_SCALE,
                                  colors=SOURCE_COLOURS.get(name, (120, 120, 120)),
                                  point_size=0.025, point_shape="circle")
        self._highlight = scene.add_icosphere("/follow/features/current", radius=0.05,
                                              color=HIGHLIGHT)
        self.legend.content = (f"{LEGEND}<br>source: {episode.feature_source}, "
                               f"PCA of {shown} points")
        return features

    # ------------------------------------------------------------------ frames
    def show_frame(self, frame: int, force_info: bool = False) -> None:
        with self.lock:
            episode, robot = self.episode, self._robot
            if self.closed or episode is None or robot is None:
                return
            frame = min(max(frame, 0), episode.last_frame)
            self.frame = frame
            with self.client.atomic():
                self.root = robot.pose(episode.qpos[frame])
                ground = np.array([self.root[0], self.root[1], 0.0])
                self._follow_frame.position = ground
                if self.follow.value:
                    self._follow_camera()
                if self._highlight is not None and episode.point_frames is not None:
                    # The state before action `frame`; the last state has no action.
                    index = np.flatnonzero(
                        episode.point_frames == min(frame, len(episode.rewards) - 1))
                    if index.size:
                        self._highlight.position = episode.points[index[0]] * CLOUD_SCALE
            now = time.monotonic()
            if not force_info and self.playing.value and now - self._info_time < INFO_EVERY_S:
                return
            self._info_time = now
            reward = episode.rewards[frame - 1] if frame > 0 else 0.0
            self.step_info.content = (
                f"frame {frame} / {episode.last_frame} · t = {frame * episode.dt:.2f} s · "
                f"reward {reward:.2f} · return so far {episode.rewards[:frame].sum():.1f}")

    def _follow_camera(self) -> None:
        camera = self.client.camera
        # Translating the camera (position and look-at together) keeps the distance and
        # angle the user orbited to; only the point looked at moves with the body.
        shift = follow_look_at(self.root) - np.asarray(camera.look_at)
        if np.abs(shift).max() > 1e-6:
            camera.position = np.asarray(camera.position) + shift

    def tick(self, seconds: float) -> None:
        """Advance playback by ``seconds`` of wall time (at the chosen speed)."""
        with self.lock:
            episode = self.episode
            if self.closed or episode is None or not self.playing.value:
                return
            self._carry += float(self.speed.value) * seconds / episode.dt
            advance = int(self._carry)
            if not advance:
                return
            self._carry -= advance
            frame = self.frame + advance
            if frame > episode.last_frame:
                if self.loop.value:
                    frame = 0
                else:
                    frame = episode.last_frame
                    self.playing.value = False
            self.show_frame(frame)
            self.frame_slider.value = frame

    def close(self) -> None:
        """The client left: stop touching its handles (viser drops its scene with it)."""
        with self.lock:
            self.closed = True

    def state(self) -> dict[str, Any]:
        episode = self.episode
        return {"client_id": self.client.client_id,
                "label": self.source.label if self.source else None,
                "episode": episode.name if episode else None,
                "frame": self.frame, "frames": len(episode.qpos) if episode else None,
                "playing": bool(self.playing.value)}
