"""Speckle fixed to the tissue: a periodic 3-D field of fully developed speckle intensity, sampled at the
tissue coordinates of each image sample (so the same pose gives the same image and moving the probe moves the
speckle with the anatomy).

The field is the squared magnitude of low-pass filtered complex Gaussian noise (the sum of many random
scatterers seen through a band-limited pulse): its intensity is exponentially distributed with mean 1 and its
grains are about two voxels (1.5 mm) across. Sampled at the nearest voxel with wrap-around: the image's pixels
(1.25 mm deep, 1–2.5 mm wide) are coarser than the voxels, and the image-space point-spread blur smooths it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

N_VOXELS = 128  # per axis (power of two: wrap-around by bit masking)
VOXEL_M = 0.00075  # 0.75 mm voxels: a 96 mm period, grains of ~1.5 mm


@lru_cache(maxsize=4)
def speckle_volume(seed: int = 0, n: int = N_VOXELS, corr_voxels: float = 1.0) -> np.ndarray:
    """(n³,) float32 flattened speckle intensity field (mean 1), deterministic from ``seed``."""
    rng = np.random.default_rng([seed, 0x5BEC])
    z = rng.standard_normal((n, n, n)) + 1j * rng.standard_normal((n, n, n))
    k = np.fft.fftfreq(n)
    k2 = k[:, None, None] ** 2 + k[None, :, None] ** 2 + k[None, None, :] ** 2
    filt = np.exp(-2.0 * (np.pi * corr_voxels) ** 2 * k2)
    field = np.fft.ifftn(np.fft.fftn(z) * filt)
    inten = np.abs(field) ** 2
    return (inten / inten.mean()).astype(np.float32).ravel()


def sample_nearest(volume: np.ndarray, coords_vox: np.ndarray, n: int = N_VOXELS) -> np.ndarray:
    """Nearest-voxel samples of the flattened ``volume`` at (..., 3) voxel coordinates (wrap-around)."""
    i = coords_vox.astype(np.int64) & (n - 1)  # coordinates are kept positive by the caller's offsets
    return np.take(volume, (i[..., 0] * n + i[..., 1]) * n + i[..., 2])
