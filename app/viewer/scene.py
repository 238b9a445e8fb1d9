"""A MuJoCo model as a viser scene: one mesh per visible geom, posed from qpos.

Shared by the live inspector and the HTML export. Posing a frame runs MuJoCo's forward
kinematics only (no dynamics) and sends every geom's pose in one batch.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

SOURCE_COLOURS = {"expert": (40, 170, 90), "auxiliary": (240, 150, 40), "policy": (50, 110, 230)}
HIGHLIGHT = (230, 30, 40)
# The feature cloud floats beside the robot (on its left as the camera sees it, away from
# the GUI panel), at this offset from the ground point under the root body.
CLOUD_OFFSET = np.array([-2.2, 0.0, 1.2])
CLOUD_SCALE = 0.8


def _sphere(radius: float, rings: int = 10, segments: int = 16,
            half_length: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere; with ``half_length`` its halves move apart along z (a capsule)."""
    theta = np.linspace(0, np.pi, rings + 1)
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    vertices = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1) * radius
    vertices[..., 2] += np.where(t < np.pi / 2, half_length, -half_length)
    vertices = vertices.reshape(-1, 3)
    faces = []
    for i in range(rings):
        for j in range(segments):
            a, b = i * segments + j, i * segments + (j + 1) % segments
            c, d = a + segments, b + segments
            faces += [(a, c, b), (b, c, d)]
    return vertices.astype(np.float32), np.asarray(faces, np.uint32)


def _cylinder(radius: float, half_length: float, segments: int = 20) -> tuple[np.ndarray, np.ndarray]:
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(angles) * radius, np.sin(angles) * radius], -1)
    top = np.column_stack([ring, np.full(segments, half_length)])
    bottom = np.column_stack([ring, np.full(segments, -half_length)])
    vertices = np.vstack([top, bottom, [[0, 0, half_length], [0, 0, -half_length]]])
    faces = []
    for j in range(segments):
        k = (j + 1) % segments
        faces += [(j, segments + j, k), (k, segments + j, segments + k),
                  (2 * segments, j, k), (2 * segments + 1, segments + k, segments + j)]
    return vertices.astype(np.float32), np.asarray(faces, np.uint32)


def _box(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float32)
    faces = np.array([(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
                      (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)], np.uint32)
    return corners * half.astype(np.float32), faces


def geom_mesh(model: mujoco.MjModel, geom: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices and faces of a geom in its own frame; None for planes (drawn as a grid)."""
    kind, size = model.geom_type[geom], model.geom_size[geom]
    types = mujoco.mjtGeom
    if kind == types.mjGEOM_SPHERE:
        return _sphere(size[0])
    if kind == types.mjGEOM_CAPSULE:
        return _sphere(size[0], half_length=size[1])
    if kind == types.mjGEOM_ELLIPSOID:
        vertices, faces = _sphere(1.0)
        return vertices * size.astype(np.float32), faces
    if kind == types.mjGEOM_CYLINDER:
        return _cylinder(size[0], size[1])
    if kind == types.mjGEOM_BOX:
        return _box(size)
    if kind == types.mjGEOM_MESH:
        mesh = model.geom_dataid[geom]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        face_start, face_count = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        return (model.mesh_vert[start:start + count].astype(np.float32),
                model.mesh_face[face_start:face_start + face_count].astype(np.uint32))
    return None


def geom_colour(model: mujoco.MjModel, geom: int) -> tuple[tuple[int, int, int], float]:
    # A textured material is white in mat_rgba (the texture carries the colour, and we
    # draw no textures), so the geom's own colour is the better likeness then.
    material = model.geom_matid[geom]
    textured = material >= 0 and (model.mat_texid[material] >= 0).any()
    rgba = model.mat_rgba[material] if material >= 0 and not textured else model.geom_rgba[geom]
    return tuple(int(c * 255) for c in rgba[:3]), float(rgba[3])


class RobotScene:
    """The geoms of ``model`` under ``root`` in a viser scene (server or client)."""

    def __init__(self, scene: Any, model: mujoco.MjModel, root: str = "/robot") -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.handles: list[tuple[int, Any]] = []
        # One parent for every geom, so the robot leaves the scene in one removal.
        self.root = scene.add_frame(root, show_axes=False)
        self.floor: Any = None
        has_plane = False
        for geom in range(model.ngeom):
            colour, alpha = geom_colour(model, geom)
            if alpha == 0:
                continue
            if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_PLANE:
                has_plane = True
                continue
            mesh = geom_mesh(model, geom)
            if mesh is None:
                continue
            handle = scene.add_mesh_simple(f"{root}/geom_{geom}", mesh[0], mesh[1], color=colour,
                                           opacity=None if alpha >= 1 else alpha)
            self.handles.append((geom, handle))
        if has_plane:
            self.floor = scene.add_grid(f"{root}_floor", width=60.0, height=60.0, cell_size=0.5,
                                        section_size=2.0, plane="xy")

    def remove(self) -> None:
        self.root.remove()  # takes the geoms along
        if self.floor is not None:
            self.floor.remove()
        self.handles, self.floor = [], None

    def pose(self, qpos: np.ndarray) -> np.ndarray:
        """Set every geom to the configuration ``qpos``; returns the root body's position."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        quat = np.empty(4)
        for geom, handle in self.handles:
            mujoco.mju_mat2Quat(quat, self.data.geom_xmat[geom])
            handle.position = self.data.geom_xpos[geom].copy()
            handle.wxyz = quat.copy()
        return self.data.xpos[1].copy()


def model_of(task: str) -> mujoco.MjModel:
    from reprdice import envs

    env = envs.make(task)
    try:
        return env.unwrapped.model
    finally:
        env.close()
