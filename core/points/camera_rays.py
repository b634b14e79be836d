"""Primary rays of a Blender camera, one per pixel centre, and scanline order.

The camera render pass (issue 5) shades the first visible surface of every
pixel with the paper's algorithm; TDF's coherence heuristic (paper Section
2.2, "the previous adjacent pixel") then runs along each scanline, so
``scanline_prev`` gives each hit pixel its left neighbour in the same row.

``primary_rays`` reproduces Blender's own projection
(``BKE_camera_params_compute_viewplane``, the one ``Camera.view_frame`` and
``bpy_extras.object_utils.world_to_camera_view`` use):

- sensor size: ``sensor_height`` when the fit is VERTICAL, else
  ``sensor_width`` (AUTO uses the width for the longer side);
- the fit: AUTO resolves to HORIZONTAL when ``aspx * W >= aspy * H``;
- ``viewfac`` = W (horizontal) or ``ycor * H`` (vertical), ``ycor`` =
  ``pixel_aspect_y / pixel_aspect_x``;
- the view plane spans x in [-W/2, W/2], y in [-ycor H/2, ycor H/2], shifted
  by ``shift * viewfac`` and scaled by ``sensor / (lens * viewfac)`` (a plane
  at unit depth, perspective) or ``ortho_scale / viewfac`` (orthographic).

Rows run bottom-up (row 0 at the bottom, like Blender images); pixel (x, y)
is sampled at its centre ((x + 0.5) / W, (y + 0.5) / H) of the frame. The
camera's scale is ignored (``matrix_world.normalized()``, as Blender does).
Rays start on the near clip plane (camera-space depth ``clip_start``) and
``ray_limits`` gives the distance to the far clip plane, as Cycles clips.
numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TYPES = ("PERSP", "ORTHO")
SENSOR_FITS = ("AUTO", "HORIZONTAL", "VERTICAL")
MAX_RESOLUTION = 16384


@dataclass
class CameraModel:
    type: str = "PERSP"
    matrix_world: np.ndarray = None  # (4, 4) camera to world; looks down local -Z, up +Y
    lens_mm: float = 50.0
    sensor_width: float = 36.0
    sensor_height: float = 24.0
    sensor_fit: str = "AUTO"
    ortho_scale: float = 7.0
    shift_x: float = 0.0
    shift_y: float = 0.0
    clip_start: float = 0.1
    clip_end: float = 1000.0
    resolution: tuple = (1920, 1080)  # (W, H) after the render percentage
    pixel_aspect_x: float = 1.0
    pixel_aspect_y: float = 1.0

    def __post_init__(self):
        if self.matrix_world is None:
            self.matrix_world = np.eye(4)
        m = np.asarray(self.matrix_world, dtype=np.float64)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise ValueError(f"matrix_world must be a finite (4, 4) matrix, got shape {m.shape}")
        self.matrix_world = m
        if self.type not in TYPES:
            raise ValueError(f"camera type must be one of {TYPES} (panoramic cameras are not supported), "
                             f"got {self.type!r}")
        if self.sensor_fit not in SENSOR_FITS:
            raise ValueError(f"sensor fit must be one of {SENSOR_FITS}, got {self.sensor_fit!r}")
        w, h = (int(v) for v in self.resolution)
        if not (1 <= w <= MAX_RESOLUTION and 1 <= h <= MAX_RESOLUTION):
            raise ValueError(f"resolution must be between 1 and {MAX_RESOLUTION} pixels per side, got {w}x{h}")
        self.resolution = (w, h)
        for name in ("lens_mm", "sensor_width", "sensor_height", "ortho_scale", "pixel_aspect_x", "pixel_aspect_y"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
            setattr(self, name, v)
        self.clip_start, self.clip_end = float(self.clip_start), float(self.clip_end)
        if not (0 <= self.clip_start < self.clip_end):
            raise ValueError(f"clip range must satisfy 0 <= start < end, got {self.clip_start}..{self.clip_end}")

    # ------------------------------------------------------------------
    def rotation_and_origin(self):
        """Orthonormal camera axes (columns: right, up, backwards) and position."""
        m = self.matrix_world
        axes = m[:3, :3] / np.maximum(np.linalg.norm(m[:3, :3], axis=0), 1e-300)
        return axes, m[:3, 3].copy()

    def resolved_fit(self) -> str:
        w, h = self.resolution
        if self.sensor_fit == "AUTO":
            return "HORIZONTAL" if self.pixel_aspect_x * w >= self.pixel_aspect_y * h else "VERTICAL"
        return self.sensor_fit

    def plane_coordinates(self, px, py):
        """Camera-space (x, y) at unit depth (perspective) or in metres (ortho)
        of frame coordinates px in [0, W], py in [0, H]."""
        w, h = self.resolution
        ycor = self.pixel_aspect_y / self.pixel_aspect_x
        viewfac = w if self.resolved_fit() == "HORIZONTAL" else ycor * h
        if self.type == "ORTHO":
            scale = self.ortho_scale / viewfac
        else:
            sensor = self.sensor_height if self.sensor_fit == "VERTICAL" else self.sensor_width
            scale = sensor / (self.lens_mm * viewfac)
        x = (np.asarray(px, dtype=np.float64) - 0.5 * w + self.shift_x * viewfac) * scale
        y = (ycor * (np.asarray(py, dtype=np.float64) - 0.5 * h) + self.shift_y * viewfac) * scale
        return x, y


def pixel_grid(resolution, rows=None):
    """(H*W, 2) int64 pixel (x, y), rows bottom-up, left to right; with
    ``rows`` = (r0, r1) only the scanlines r0 <= y < r1."""
    w, h = resolution
    r0, r1 = (0, h) if rows is None else rows
    y, x = np.divmod(np.arange(r0 * w, r1 * w, dtype=np.int64), w)
    return np.stack([x, y], axis=1)


def primary_rays(camera: CameraModel, rows=None):
    """(origins (M, 3), unit directions (M, 3), pixel_xy (M, 2) int64)
    through the pixel centres (M = H*W, or W*(r1-r0) for ``rows`` = (r0, r1):
    a band of scanlines); origins on the near clip plane."""
    w, h = camera.resolution
    if rows is not None and not (0 <= rows[0] <= rows[1] <= h):
        raise ValueError(f"rows must satisfy 0 <= r0 <= r1 <= {h}, got {rows!r}")
    xy = pixel_grid((w, h), rows)
    cx, cy = camera.plane_coordinates(xy[:, 0] + 0.5, xy[:, 1] + 0.5)
    axes, eye = camera.rotation_and_origin()
    n = len(xy)
    if camera.type == "ORTHO":
        local_o = np.stack([cx, cy, np.full(n, -camera.clip_start)], axis=1)
        local_d = np.tile([0.0, 0.0, -1.0], (n, 1))
    else:
        local_d = np.stack([cx, cy, -np.ones(n)], axis=1)
        local_d /= np.linalg.norm(local_d, axis=1)[:, None]
        # Near clip plane at camera-space depth clip_start: t = start / cos.
        local_o = local_d * (camera.clip_start / -local_d[:, 2])[:, None]
    origins = eye + local_o @ axes.T
    directions = local_d @ axes.T
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    return origins, directions, xy


def ray_limits(camera: CameraModel, directions) -> np.ndarray:
    """(N,) distance from the near to the far clip plane along each ray."""
    axes, _ = camera.rotation_and_origin()
    cos = np.asarray(directions, dtype=np.float64) @ -axes[:, 2]
    return (camera.clip_end - camera.clip_start) / np.maximum(cos, 1e-12)


def scanline_prev(hit_mask) -> np.ndarray:
    """For the hit pixels of an (H, W) mask, in row-major bottom-up order:
    the index (into the hit pixels) of the pixel at x-1 in the same row when
    it hit too, else -1. TDF's coherence follows these runs."""
    mask = np.asarray(hit_mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"hit_mask must be an (H, W) array, got shape {mask.shape}")
    flat = mask.ravel()
    idx = np.full(flat.shape, -1, dtype=np.int64)
    idx[flat] = np.arange(int(flat.sum()), dtype=np.int64)
    left = np.full(mask.shape, -1, dtype=np.int64)
    left[:, 1:] = idx.reshape(mask.shape)[:, :-1]
    return left.ravel()[flat]
