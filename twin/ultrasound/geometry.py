"""Image geometry of the convex probe: scan lines, pixel ↔ point maps, and scan conversion to a fan image.

The B-mode image is stored *before* scan conversion, as the scanner's beamformer produces it: ``(H, W)`` with
row ``i`` = depth and column ``j`` = scan line.

* Scan line ``j`` (0 … W−1) leaves the face at arc angle θ_j = −sector/2 + (j + ½)·sector/W (radians, measured
  in the probe's x–z plane from the probe axis z, positive towards +x). Column 0 is the probe's −x end, the
  side of the orientation marker in the clinical convention (left on the screen).
* Row ``i`` (0 … H−1) is depth s_i = (i + ½)·depth/H [m] along the scan line, measured from the face.
* The point at arc angle θ and depth s is, in the probe frame, ((R + s) sin θ, 0, (R + s) cos θ − R), with R the
  face's radius of curvature (the face itself is s = 0).

So a point scatterer at (θ, s) lands on pixel (row, col) = (⌊s·H/depth⌋, ⌊(θ + sector/2)·W/sector⌋).
``scan_convert`` resamples the image onto a Cartesian fan (x right, z down, square pixels) for people.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.probe import ConvexProbe


@dataclass(frozen=True, eq=False)
class ImageGeometry:
    """Scan lines and depths of a ``size = (H, W)`` image of ``probe``."""

    probe: ConvexProbe
    size: tuple[int, int]
    angles: np.ndarray = field(init=False)
    depths: np.ndarray = field(init=False)

    def __post_init__(self):
        h, w = self.size
        if h < 8 or w < 8:
            raise ValueError(f"ultrasound image size must be at least 8 x 8, got {self.size}")
        p = self.probe
        object.__setattr__(self, "angles", -p.half_sector + (np.arange(w) + 0.5) * p.sector_rad / w)
        object.__setattr__(self, "depths", (np.arange(h) + 0.5) * p.depth_m / h)

    @property
    def row_m(self) -> float:
        """Depth spacing of the rows [m]."""
        return self.probe.depth_m / self.size[0]

    def face_points(self) -> np.ndarray:
        """(W, 3) start of each scan line on the face (probe frame) [m]."""
        return self.probe.face_points(self.angles)

    def directions(self) -> np.ndarray:
        """(W, 3) unit direction of each scan line (probe frame)."""
        return np.stack([np.sin(self.angles), np.zeros_like(self.angles), np.cos(self.angles)], axis=1)

    def point(self, row: float, col: float) -> np.ndarray:
        """Probe-frame point [m] at (fractional) pixel centre coordinates (row, col)."""
        h, w = self.size
        p = self.probe
        theta = -p.half_sector + (col + 0.5) * p.sector_rad / w
        s = (row + 0.5) * p.depth_m / h
        r = p.radius_m + s
        return np.array([r * np.sin(theta), 0.0, r * np.cos(theta) - p.radius_m])

    def polar(self, points_probe: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(θ [rad], s [m], elevation y [m]) of probe-frame points (N, 3)."""
        q = np.atleast_2d(points_probe)
        zc = q[:, 2] + self.probe.radius_m
        return np.arctan2(q[:, 0], zc), np.hypot(q[:, 0], zc) - self.probe.radius_m, q[:, 1]

    def pixel(self, points_probe: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) of probe-frame points (N, 3); −1 where outside the image."""
        theta, s, _ = self.polar(points_probe)
        h, w = self.size
        p = self.probe
        row = np.floor(s * h / p.depth_m).astype(int)
        col = np.floor((theta + p.half_sector) * w / p.sector_rad).astype(int)
        bad = (row < 0) | (row >= h) | (col < 0) | (col >= w)
        return np.where(bad, -1, row), np.where(bad, -1, col)

    def fan_extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, z_min, z_max) [m] of the fan in the probe frame."""
        p = self.probe
        r_max = p.radius_m + p.depth_m
        x = r_max * np.sin(p.half_sector)
        return -x, x, p.radius_m * np.cos(p.half_sector) - p.radius_m, r_max - p.radius_m

    def fan_map(self, width_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Fractional source (row, col), validity mask and pixel size [m] of a fan image ``width_px`` wide."""
        x0, x1, z0, z1 = self.fan_extent()
        px = (x1 - x0) / width_px
        height_px = int(round((z1 - z0) / px))
        xs = x0 + (np.arange(width_px) + 0.5) * px
        zs = z0 + (np.arange(height_px) + 0.5) * px
        X, Z = np.meshgrid(xs, zs)
        theta, s, _ = self.polar(np.stack([X.ravel(), np.zeros(X.size), Z.ravel()], axis=1))
        h, w = self.size
        p = self.probe
        row = (s * h / p.depth_m - 0.5).reshape(X.shape)
        col = ((theta + p.half_sector) * w / p.sector_rad - 0.5).reshape(X.shape)
        valid = (s.reshape(X.shape) >= 0) & (row <= h - 0.5) & (np.abs(theta.reshape(X.shape)) <= p.half_sector)
        return row, col, valid, px


def scan_convert(image: np.ndarray, geometry: ImageGeometry, width_px: int = 256, nearest: bool = False) -> np.ndarray:
    """Fan image (x to the right, depth down, square pixels of ``fan_extent`` width / ``width_px``).

    Args:
        image: (H, W) or (H, W, C) image in scan-line layout.
        geometry: its ImageGeometry.
        width_px: output width; the height follows from the fan's aspect ratio.
        nearest: nearest-neighbour sampling (for label images); bilinear otherwise.
    """
    row, col, valid, _ = geometry.fan_map(width_px)
    h, w = geometry.size
    img = np.asarray(image)
    if nearest:
        r = np.clip(np.rint(row), 0, h - 1).astype(int)
        c = np.clip(np.rint(col), 0, w - 1).astype(int)
        out = img[r, c]
    else:
        r0 = np.clip(np.floor(row), 0, h - 2).astype(int)
        c0 = np.clip(np.floor(col), 0, w - 2).astype(int)
        fr = np.clip(row - r0, 0, 1)
        fc = np.clip(col - c0, 0, 1)
        if img.ndim == 3:
            fr, fc = fr[..., None], fc[..., None]
        f = img.astype(np.float32)
        out = ((1 - fr) * ((1 - fc) * f[r0, c0] + fc * f[r0, c0 + 1]) + fr * ((1 - fc) * f[r0 + 1, c0]
                                                                           + fc * f[r0 + 1, c0 + 1]))
        out = np.clip(np.rint(out), 0, 255).astype(img.dtype) if img.dtype == np.uint8 else out.astype(img.dtype)
    mask = valid if out.ndim == 2 else valid[..., None]
    return np.where(mask, out, 0).astype(img.dtype)
