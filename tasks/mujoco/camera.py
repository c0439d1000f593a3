"""Pinhole cameras from MuJoCo, and projection of 3-D points and boxes to normalised image boxes.

MuJoCo cameras look along their local -z axis with +y up and +x right; ``fovy`` is the vertical
field of view and the horizontal one follows from the image aspect ratio. A world point ``p``
has camera coordinates ``c = R^T (p - t)`` (``R = data.cam_xmat``, ``t = data.cam_xpos``) and
lands at pixel ``u = W/2 + f * c_x / -c_z`` (column), ``v = H/2 - f * c_y / -c_z`` (row from the
top) with ``f = (H/2) / tan(fovy/2)``. Normalised coordinates divide by W and H, so pixel ``j``
covers ``[j/W, (j+1)/W]``; boxes are ``(x1, y1, x2, y2)`` with x = column, y = row, as GraphIRL's
box files.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

_UNIT_CUBE = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)


def camera_intrinsics(model: mujoco.MjModel, camera: str | int, width: int, height: int) -> np.ndarray:
    """The 3x3 pixel intrinsics K of a camera for a ``width`` x ``height`` image (square pixels)."""
    cam_id = model.camera(camera).id
    f = 0.5 * height / math.tan(math.radians(float(model.cam_fovy[cam_id])) / 2)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def camera_extrinsics(data: mujoco.MjData, camera: str | int) -> np.ndarray:
    """The 3x4 world-to-camera matrix ``[R^T | -R^T t]`` in OpenCV axes (x right, y down, z forward)."""
    cam = data.cam(camera)
    R = cam.xmat.reshape(3, 3)
    flip = np.diag([1.0, -1.0, -1.0])  # MuJoCo (x right, y up, looks along -z) -> OpenCV axes
    Rcw = flip @ R.T
    return np.hstack([Rcw, -(Rcw @ cam.xpos)[:, None]])


def camera_matrix(model: mujoco.MjModel, data: mujoco.MjData, camera: str | int, width: int = 1,
                  height: int = 1) -> np.ndarray:
    """The 3x4 projection ``K [R | t]``; with ``width = height = 1`` it maps to normalised coordinates."""
    K = camera_intrinsics(model, camera, width, height)
    return K @ camera_extrinsics(data, camera)


class Projector:
    """Projects world points through one camera to normalised image coordinates.

    ``update(data)`` re-reads the camera pose (needed once for a fixed camera, every frame for a
    moving one); the projection itself is one small matrix product, cheap enough for every step.
    """

    def __init__(self, model: mujoco.MjModel, camera: str, aspect: float = 1.0):
        """``aspect`` = image width / height of the image the boxes refer to."""
        self.model = model
        self.camera = camera
        self.cam_id = model.camera(camera).id
        self.aspect = float(aspect)
        self._M = np.zeros((3, 3))
        self._o = np.zeros(3)
        self._cube_offsets = np.zeros((8, 3))

    def update(self, data: mujoco.MjData) -> None:
        # Normalised image: height 1, width ``aspect`` pixels-worth, then x divided by ``aspect``.
        P = camera_matrix(self.model, data, self.cam_id, width=self.aspect, height=1.0)
        P[0] /= self.aspect
        self._M = np.ascontiguousarray(P[:, :3].T)
        self._o = P[:, 3].copy()
        self._cube_offsets = _UNIT_CUBE @ self._M

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 2) normalised (x = column, y = row from the top)."""
        h = points @ self._M + self._o
        return h[..., :2] / h[..., 2:3]

    def box(self, corners: np.ndarray) -> np.ndarray:
        """(..., K, 3) corner sets -> (..., 4) float32 normalised (x1, y1, x2, y2) of their projections."""
        uv = self.project(corners)
        return np.concatenate([uv.min(axis=-2), uv.max(axis=-2)], axis=-1).astype(np.float32)

    def geom_box(self, data: mujoco.MjData, gid: int, corners: np.ndarray) -> np.ndarray:
        """(4,) float32 box of geom ``gid``'s oriented bounding box, from its local corners (:func:`local_box_corners`).

        The same as ``box(geom_box_corners(model, data, gid))`` (without ``min_z``) in fewer array
        operations, for boxes computed every step.
        """
        # Rotation and projection folded into one affine map: h = c (R^T M) + (p M + o).
        A = data.geom_xmat[gid].reshape(3, 3).T @ self._M
        h = corners @ A + (data.geom_xpos[gid] @ self._M + self._o)
        # min/max of 8 values are cheaper on Python floats than as numpy reductions
        u = (h[:, 0] / h[:, 2]).tolist()
        v = (h[:, 1] / h[:, 2]).tolist()
        return np.array((min(u), min(v), max(u), max(v)), dtype=np.float32)

    def cube_box(self, centre: np.ndarray, half: float) -> np.ndarray:
        """(4,) float32 box of an axis-aligned cube of half-size ``half`` around a 3-D point (an effector's box)."""
        # Homogeneous image coordinates are linear in the point: the centre's plus fixed corner offsets.
        h = (centre @ self._M + self._o) + half * self._cube_offsets
        uv = h[:, :2] / h[:, 2:3]
        out = np.empty(4, dtype=np.float32)
        out[:2] = uv.min(axis=0)
        out[2:] = uv.max(axis=0)
        return out


def cube_corners(centre: np.ndarray, half: float) -> np.ndarray:
    """(8, 3) corners of an axis-aligned cube around ``centre``."""
    return np.asarray(centre, dtype=np.float64) + half * _UNIT_CUBE


def geom_box_corners(model: mujoco.MjModel, data: mujoco.MjData, geom: str | int,
                     min_z: float | None = None) -> np.ndarray:
    """(8, 3) world corners of a geom's (oriented) bounding box; ``min_z`` clips the part below a surface.

    A dome marker is an ellipsoid half inside the table, so only the part above the table top is
    visible: pass the table height as ``min_z``.
    """
    gid = model.geom(geom).id
    aabb = model.geom_aabb[gid]  # local centre (3) and half-sizes (3)
    local = aabb[:3] + aabb[3:] * _UNIT_CUBE
    world = local @ data.geom_xmat[gid].reshape(3, 3).T + data.geom_xpos[gid]
    if min_z is not None:
        world[:, 2] = np.maximum(world[:, 2], min_z)
    return world


def local_box_corners(model: mujoco.MjModel, geom: str | int) -> np.ndarray:
    """(8, 3) corners of a geom's bounding box in the geom's own frame (for :meth:`Projector.geom_box`)."""
    aabb = model.geom_aabb[model.geom(geom).id]
    return aabb[:3] + aabb[3:] * _UNIT_CUBE

