"""Pinhole camera and pose for the synthetic footage generator.

World frame (metres): X to the right (east), Y down (depth below the surface, positive
down), Z forward (north). The camera frame is the usual optical one: x right, y down, z
along the optical axis. A pose is a position plus yaw (positive turns right), pitch
(positive looks down) and roll, and a zoom factor that scales the focal length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

#: horizontal field of view at zoom 1 (a flat port underwater narrows the in-air FOV)
DEFAULT_HFOV_DEG = 65.0


@dataclass(frozen=True)
class CameraPose:
    """Where the virtual camera is and where it looks.

    ``x, y, z`` in metres (world frame, ``y`` is depth, positive down), ``yaw``,
    ``pitch`` and ``roll`` in radians (yaw > 0 turns right, pitch > 0 looks down),
    ``zoom`` multiplies the focal length (2.0 halves the field of view).
    """

    x: float = 0.0
    y: float = 2.0
    z: float = 0.0
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    zoom: float = 1.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z], dtype=np.float64)

    def rotation(self) -> np.ndarray:
        """3x3 camera-to-world rotation; its columns are the camera's right, down, forward."""
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        cr, sr = math.cos(self.roll), math.sin(self.roll)
        r0 = np.array([cy, 0.0, -sy])
        d0 = np.array([0.0, 1.0, 0.0])
        f0 = np.array([sy, 0.0, cy])
        f1 = cp * f0 + sp * d0
        d1 = cp * d0 - sp * f0
        r2 = cr * r0 + sr * d1
        d2 = cr * d1 - sr * r0
        return np.stack([r2, d2, f1], axis=1)

    def moved(
        self,
        forward: float = 0.0,
        right: float = 0.0,
        down: float = 0.0,
        dyaw: float = 0.0,
        dpitch: float = 0.0,
        droll: float = 0.0,
    ) -> CameraPose:
        """A new pose moved in the camera's own frame (what a sim integrates from thrust).

        ``forward`` / ``right`` move in the horizontal plane along the current yaw,
        ``down`` changes depth; the angle increments are added (pitch is clamped to
        +-80 degrees).
        """
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        x = self.x + forward * sy + right * cy
        z = self.z + forward * cy - right * sy
        pitch = max(-1.4, min(1.4, self.pitch + dpitch))
        return replace(
            self,
            x=x,
            y=self.y + down,
            z=z,
            yaw=self.yaw + dyaw,
            pitch=pitch,
            roll=self.roll + droll,
        )


class Camera:
    """Intrinsics for an image of ``size = (width, height)`` pixels."""

    def __init__(self, size: tuple[int, int] = (768, 576), hfov_deg: float = DEFAULT_HFOV_DEG):
        self.width, self.height = int(size[0]), int(size[1])
        if self.width < 16 or self.height < 16:
            raise ValueError(f"image size {size} is too small (need at least 16x16)")
        self.f0 = (self.width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        self.cx = (self.width - 1) / 2.0
        self.cy = (self.height - 1) / 2.0

    def focal(self, pose: CameraPose) -> float:
        return self.f0 * pose.zoom

    def to_camera(self, points: np.ndarray, pose: CameraPose) -> np.ndarray:
        """World points (N,3) -> camera-frame points (N,3)."""
        rot = pose.rotation()
        return (np.asarray(points, dtype=np.float64) - pose.position) @ rot

    def project(self, points: np.ndarray, pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
        """World points (N,3) -> pixel coordinates (N,2) and depth along the axis (N,).

        Points behind the camera get a depth <= 0; their pixel coordinates are
        meaningless and callers must drop them.
        """
        pc = self.to_camera(points, pose)
        z = pc[:, 2]
        zs = np.where(z > 1e-6, z, 1e-6)
        f = self.focal(pose)
        uv = np.empty((pc.shape[0], 2))
        uv[:, 0] = self.cx + f * pc[:, 0] / zs
        uv[:, 1] = self.cy + f * pc[:, 1] / zs
        return uv, z

    def rays(self, pose: CameraPose, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """World-frame ray directions (len(rows), len(cols), 3) through pixel centres."""
        f = self.focal(pose)
        xn = (np.asarray(cols, dtype=np.float64) - self.cx) / f
        yn = (np.asarray(rows, dtype=np.float64) - self.cy) / f
        rot = pose.rotation()
        rays = (
            rot[:, 0][None, None, :] * xn[None, :, None]
            + rot[:, 1][None, None, :] * yn[:, None, None]
            + rot[:, 2][None, None, :]
        )
        return rays
